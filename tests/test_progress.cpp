// The progress line's numbers (host/run/progress.hpp), on a clock the test sets. Reference: the
// definitions: steps/s = the running engine's steps since begin_engine over the wall time since,
// particle-steps/s = that times the engine's spheres, fraction = (offset + t_sim) / t_end, ETA =
// the wall time so far times (1 - fraction) / fraction. A campaign batch runs its phase-A groups
// and then phase B on engines of different sizes (phase B's shrinking at each repack), and a
// restored engine starts at its checkpoint's step: the rates must be the running engine's, not
// its steps over the whole run's wall time and the batch's spheres.
#include "host/run/progress.hpp"

#include <gtest/gtest.h>

namespace {

using namespace segforce;

TEST(Progress, OneEngineRatesFractionAndEta) {
  double now = 100.0;
  Progress p(1.0, 200, false, [&] { return now; });
  now += 10.0;
  const ProgressReading r = p.reading(0.25, 1000);
  EXPECT_DOUBLE_EQ(r.t_sim, 0.25);
  EXPECT_DOUBLE_EQ(r.fraction, 0.25);
  EXPECT_DOUBLE_EQ(r.steps_per_s, 100.0);
  EXPECT_DOUBLE_EQ(r.particle_steps_per_s, 2.0e4);
  EXPECT_DOUBLE_EQ(r.eta_s, 30.0);
  EXPECT_DOUBLE_EQ(p.elapsed_s(), 10.0);
}

TEST(Progress, EachEngineCountsItsOwnStepsAndSpheres) {
  double now = 0.0;
  Progress p(3.0, 999, false, [&] { return now; });  // 999: the batch's spheres, not any engine's
  p.begin_engine(100, 0);                             // phase-A group 1: 100 spheres
  now = 10.0;
  ProgressReading r = p.reading(1.0, 1000);
  EXPECT_DOUBLE_EQ(r.steps_per_s, 100.0);
  EXPECT_DOUBLE_EQ(r.particle_steps_per_s, 1.0e4);
  p.set_offset(1.0);       // the next engine's clock starts at 1 s of the line's
  p.begin_engine(50, 0);   // 50 spheres, its steps from 0
  now = 14.0;
  r = p.reading(0.5, 200);
  EXPECT_DOUBLE_EQ(r.t_sim, 1.5);
  EXPECT_DOUBLE_EQ(r.fraction, 0.5);
  EXPECT_DOUBLE_EQ(r.steps_per_s, 50.0);            // 200 steps in its 4 s, not in 14 s
  EXPECT_DOUBLE_EQ(r.particle_steps_per_s, 2500.0); // over its 50 spheres
  EXPECT_DOUBLE_EQ(r.eta_s, 14.0);                  // the whole run's wall time: half done in 14 s
  p.begin_engine(20, 200);  // repacked at step 200 without the finished members: 20 spheres left
  now = 16.0;
  r = p.reading(0.75, 300);
  EXPECT_DOUBLE_EQ(r.t_sim, 1.75);                  // the offset stays
  EXPECT_DOUBLE_EQ(r.steps_per_s, 50.0);            // 100 steps since the repack, in 2 s
  EXPECT_DOUBLE_EQ(r.particle_steps_per_s, 1000.0);
}

TEST(Progress, ARestoredEngineCountsFromItsCheckpointsStep) {
  double now = 0.0;
  Progress p(1.0, 10, false, [&] { return now; });
  p.begin_engine(10, 5000);  // restored at step 5000
  now = 2.0;
  EXPECT_DOUBLE_EQ(p.reading(0.5, 5100).steps_per_s, 50.0);  // 100 steps in 2 s, not 5100
}

TEST(Progress, NoWallTimeYetGivesZeroRatesNotInfinity) {
  double now = 5.0;
  Progress p(2.0, 10, false, [&] { return now; });
  const ProgressReading r = p.reading(0.0, 0);
  EXPECT_EQ(r.steps_per_s, 0.0);
  EXPECT_EQ(r.particle_steps_per_s, 0.0);
  EXPECT_EQ(r.eta_s, 0.0);
  p.set_offset(1.0);
  p.begin_engine(10, 0);
  const ProgressReading q = p.reading(0.0, 7);  // steps but no time on this engine yet
  EXPECT_EQ(q.steps_per_s, 0.0);
  EXPECT_DOUBLE_EQ(q.fraction, 0.5);
}

}  // namespace
