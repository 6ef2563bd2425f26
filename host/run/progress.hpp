#pragma once
// One progress line, rewritten in place on a terminal (simulated time, steps/s,
// particle-steps/s, ETA); silent when stderr is not a terminal (logs, CI).
#include <chrono>
#include <string>

namespace segforce {

class Progress {
 public:
  Progress(double t_end, long particles, bool enabled);
  void update(double t_sim, long steps_done);
  // Adds t0 to every later update's t_sim: a run of several engines one after the other (a
  // campaign batch's phase-A groups) shows one clock that ends at t_end.
  void set_offset(double t0) { offset_ = t0; }
  void finish();
  double elapsed_s() const;

 private:
  double t_end_, offset_ = 0;
  long particles_;
  bool enabled_;
  std::chrono::steady_clock::time_point start_, last_;
  bool printed_ = false;
};

}  // namespace segforce
