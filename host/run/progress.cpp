#include "host/run/progress.hpp"

#include <chrono>
#include <cstdio>
#include <unistd.h>

namespace segforce {

namespace {
double steady_seconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}
}  // namespace

Progress::Progress(double t_end, long particles, bool enabled, Clock clock, double log_interval_s)
    : t_end_(t_end), particles_(particles), terminal_(isatty(STDERR_FILENO) != 0),
      interval_(terminal_ ? 0.5 : log_interval_s), enabled_(enabled && interval_ > 0), clock_(clock ? std::move(clock) : Clock(steady_seconds)), start_(clock_()), stretch_start_(start_), last_(start_) {}

double Progress::elapsed_s() const { return clock_() - start_; }

void Progress::begin_engine(long particles, long steps_now) {
  particles_ = particles;
  steps0_ = steps_now;
  stretch_start_ = clock_();
}

ProgressReading Progress::reading(double t_sim, long steps_done) const {
  const double now = clock_();
  ProgressReading r;
  r.t_sim = t_sim + offset_;
  const double el = now - start_, stretch = now - stretch_start_;
  r.steps_per_s = stretch > 0 ? static_cast<double>(steps_done - steps0_) / stretch : 0;
  r.particle_steps_per_s = r.steps_per_s * static_cast<double>(particles_);
  r.fraction = t_end_ > 0 ? r.t_sim / t_end_ : 0;
  r.eta_s = r.fraction > 0 ? el * (1 - r.fraction) / r.fraction : 0;
  return r;
}

void Progress::update(double t_sim, long steps_done) {
  if (!enabled_) return;
  const double now = clock_();
  if (now - last_ < interval_) return;
  last_ = now;
  const ProgressReading r = reading(t_sim, steps_done);
  if (terminal_) {
    std::fprintf(stderr, "\r  t = %.4f / %.4f s  %5.1f%%  %8.0f steps/s  %.3g particle-steps/s  ETA %6.0f s   ",
                 r.t_sim, t_end_, 100 * r.fraction, r.steps_per_s, r.particle_steps_per_s, r.eta_s);
    printed_ = true;
  } else {
    std::fprintf(stderr, "  progress: t = %.4f / %.4f s  %5.1f%%  %.0f steps/s  %.3g particle-steps/s  %.0f s so far, ETA %.0f s\n",
                 r.t_sim, t_end_, 100 * r.fraction, r.steps_per_s, r.particle_steps_per_s, now - start_, r.eta_s);
  }
  std::fflush(stderr);
}

void Progress::warn(const std::string& text) {
  if (printed_) std::fprintf(stderr, "\n");
  printed_ = false;
  std::fprintf(stderr, "warning: %s\n", text.c_str());
  std::fflush(stderr);
}

std::string overlap_warning(double overlap, double warn_above, double stop, double& warned) {
  constexpr double kFactor = 1.25;
  if (!(overlap > warn_above) || !(overlap > kFactor * warned)) return {};
  warned = overlap;
  char buf[256];
  std::snprintf(buf, sizeof buf,
                "max overlap %.2f %% of a radius, the largest so far (warned above %g %%, again above %.2f %%; "
                "the run stops above %g %%, numerics.overlap_stop)",
                100 * overlap, 100 * warn_above, 100 * kFactor * overlap, 100 * stop);
  return buf;
}

void warn_overlap(Progress& progress, double overlap, double warn_above, double stop, double& warned) {
  const std::string text = overlap_warning(overlap, warn_above, stop, warned);
  if (!text.empty()) progress.warn(text);
}

void Progress::finish() {
  if (printed_) std::fprintf(stderr, "\n");
  printed_ = false;
}

}  // namespace segforce
