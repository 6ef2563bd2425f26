#pragma once
// One progress line, rewritten in place on a terminal (simulated time, steps/s,
// particle-steps/s, ETA); silent when stderr is not a terminal (logs, CI).
#include <chrono>
#include <functional>
#include <string>

namespace segforce {

// What the progress line shows at one update.
struct ProgressReading {
  double t_sim = 0;                // simulated time on the line's clock (the stretch's offset added), s
  double fraction = 0;             // t_sim / t_end
  double steps_per_s = 0;          // steps of the current stretch's engine over its wall time
  double particle_steps_per_s = 0; // steps_per_s times the stretch's spheres
  double eta_s = 0;                // wall time left, from the fraction done and the wall time so far
};

class Progress {
 public:
  // Seconds on a monotonic clock; the default is std::chrono::steady_clock (tests pass their own).
  using Clock = std::function<double()>;
  Progress(double t_end, long particles, bool enabled, Clock clock = {});
  void update(double t_sim, long steps_done);
  // Starts a stretch run by another engine (a campaign batch's next phase-A group, then its
  // phase B): later updates add t0 to their t_sim, so that the line shows one clock that ends at
  // t_end, and count their steps (that engine's, from 0) over the wall time since this call and
  // `particles` spheres (that engine's).
  void begin_stretch(double t0, long particles);
  // The line's numbers for an update (t_sim, steps_done) now; update() prints these.
  ProgressReading reading(double t_sim, long steps_done) const;
  void finish();
  double elapsed_s() const;

 private:
  double t_end_, offset_ = 0;
  long particles_;
  bool enabled_;
  Clock clock_;
  double start_, stretch_start_, last_;
  bool printed_ = false;
};

}  // namespace segforce
