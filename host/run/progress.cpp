#include "host/run/progress.hpp"

#include <cstdio>
#include <unistd.h>

namespace segforce {

Progress::Progress(double t_end, long particles, bool enabled)
    : t_end_(t_end), particles_(particles), enabled_(enabled && isatty(STDERR_FILENO)),
      start_(std::chrono::steady_clock::now()), last_(start_) {}

double Progress::elapsed_s() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

void Progress::update(double t_sim, long steps_done) {
  if (!enabled_) return;
  const auto now = std::chrono::steady_clock::now();
  if (std::chrono::duration<double>(now - last_).count() < 0.5) return;
  last_ = now;
  t_sim += offset_;
  const double el = elapsed_s();
  const double sps = el > 0 ? steps_done / el : 0;
  const double frac = t_end_ > 0 ? t_sim / t_end_ : 0;
  const double eta = frac > 0 ? el * (1 - frac) / frac : 0;
  std::fprintf(stderr, "\r  t = %.4f / %.4f s  %5.1f%%  %8.0f steps/s  %.3g particle-steps/s  ETA %6.0f s   ", t_sim,
               t_end_, 100 * frac, sps, sps * particles_, eta);
  std::fflush(stderr);
  printed_ = true;
}

void Progress::finish() {
  if (printed_) std::fprintf(stderr, "\n");
  printed_ = false;
}

}  // namespace segforce
