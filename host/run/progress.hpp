#pragma once
// One progress line (simulated time, steps/s, particle-steps/s, ETA): rewritten in place on a
// terminal, at most every 0.5 s; when stderr is not a terminal (a log file, a Slurm job's output,
// CI), a line of its own every log_interval_s of wall time (default 60 s; 0: none), so that a
// long run's log shows how far it is and when it will end.
#include <functional>
#include <string>

namespace segforce {

// What the progress line shows at one update.
struct ProgressReading {
  double t_sim = 0;                // simulated time on the line's clock (set_offset's t0 added), s
  double fraction = 0;             // t_sim / t_end
  double steps_per_s = 0;          // the running engine's steps since begin_engine, over the wall time since
  double particle_steps_per_s = 0; // steps_per_s times that engine's spheres
  double eta_s = 0;                // wall time left, from the fraction done and the wall time so far
};

class Progress {
 public:
  // Seconds on a monotonic clock; the default is std::chrono::steady_clock (tests pass their own).
  using Clock = std::function<double()>;
  static constexpr double kLogInterval = 60;  // s
  Progress(double t_end, long particles, bool enabled, Clock clock = {}, double log_interval_s = kLogInterval);
  void update(double t_sim, long steps_done);
  // Adds t0 to every later update's t_sim: a run of several engines one after the other (a
  // campaign batch's phase-A groups) shows one clock that ends at t_end.
  void set_offset(double t0) { offset_ = t0; }
  // An engine of `particles` spheres, at step `steps_now`, runs from here on (a phase's engine,
  // a restored one, a batch repacked without its finished members): later updates' steps/s are
  // its steps since then over the wall time since then, and particle-steps/s over its spheres.
  void begin_engine(long particles, long steps_now);
  // The line's numbers for an update (t_sim, steps_done) now; update() prints these.
  ProgressReading reading(double t_sim, long steps_done) const;
  // Prints "warning: TEXT" on a line of its own (ending the in-place line first on a terminal),
  // whether or not the progress line is on.
  void warn(const std::string& text);
  void finish();
  double elapsed_s() const;

 private:
  double t_end_, offset_ = 0;
  long particles_;
  bool terminal_;
  double interval_;  // s between lines: 0.5 on a terminal, else log_interval_s
  bool enabled_;     // asked for, and an interval above 0
  Clock clock_;
  long steps0_ = 0;
  double start_, stretch_start_, last_;
  bool printed_ = false;
};

// The warning for a system's largest overlap (over the smaller radius of its pair): a message
// when `overlap` is above warn_above and above 1.25 times the largest one warned of so far
// (`warned`, then set to it), else empty; so a loaded bed whose overlaps hover above warn_above
// warns a few times, not at every sample. stop: the limit at which the run stops.
std::string overlap_warning(double overlap, double warn_above, double stop, double& warned);
// overlap_warning's message, if any, printed through progress.warn.
void warn_overlap(Progress& progress, double overlap, double warn_above, double stop, double& warned);

}  // namespace segforce
