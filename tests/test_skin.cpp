// The Verlet skin (numerics.skin) sets only how often the neighbour list is rebuilt and how long
// it is, never the trajectory. Reference: each particle's list holds every partner within
// r_i + r_j + skin in ascending order key (ParticleState::okey, which the skin does not change), a slot whose pair does not touch adds nothing and has
// its spring at zero, and a persisting contact keeps its spring through every rebuild
// (kernels/neighbors.hpp). So a larger skin lists more non-touching pairs and rebuilds less often,
// and a whole intruder run (loading, shear, measurement) must give bitwise the same results. So
// must the pair-once force scheme, which sums the same numbers in the same order.
#include "host/case/reader.hpp"
#include "host/run/intruder.hpp"
#include "host/run/progress.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <string>
#include <vector>

namespace {

using namespace segforce;

struct SkinRun {
  IntruderResult result;
  IntruderSeries series;
  std::vector<double> bed;          // after phase A: the lid's height and speed, every position
  long rebuilds = 0;                // in phase B
};

SkinRun run_with_skin(double skin, const std::string& scheme = "automatic", bool frame = true) {
  CaseReader reader = CaseReader::from_string(
      "[run]\nsettle_time = 0.12\nshear_time = 0.05\nprogress = false\n"
      "[bed]\nlength = 6\nwidth = 6\nheight = 8\nseed = 4\n"
      "[numerics]\nskin = " + std::to_string(skin) + "\nforce_scheme = \"" + scheme + "\"\n" +
      "sheared_frame = " + (frame ? "true" : "false") + "\n"
      "[intruder]\nsize_ratio = 1.5\nsettle_in_time = 0.005\nmeasure_time = 0.02\nmin_time = 0\n"
      "target_rel_error = 0\n",
      "skin");
  const IntruderCase c = read_intruder_case(reader);
  Progress progress(1, 0, false);
  SkinRun out;
  const std::vector<ShearedBed> bed = shear_beds({c.shear}, progress);
  EXPECT_TRUE(bed[0].error.empty()) << bed[0].error;
  // (Not phi: its slab sums use atomics, whose order may differ from run to run.)
  out.bed = {bed[0].z_wall, bed[0].vz_wall};
  for (const ParticleSpec& p : bed[0].state) out.bed.insert(out.bed.end(), {p.x.x, p.x.y, p.x.z});
  PhaseHooks hooks;
  long first = -1;
  hooks.after_step = [&](const Engine& e, long, double, const PhaseHooks::Save&) {
    if (first < 0) first = e.rebuild_count();
    out.rebuilds = e.rebuild_count() - first;
  };
  const IntruderDone done = [&](std::size_t, const IntruderResult& r, const IntruderSeries& s) {
    out.result = r;
    out.series = s;
  };
  measure_intruders({&c}, {&bed[0]}, progress, done, hooks);
  return out;
}

TEST(Skin, IntruderRunIsBitwiseTheSameForEverySkin) {
  const SkinRun thin = run_with_skin(0.1);
  const SkinRun thick = run_with_skin(0.35);
  ASSERT_TRUE(thin.result.error.empty()) << thin.result.error;
  ASSERT_TRUE(thick.result.error.empty()) << thick.result.error;
  EXPECT_LT(thick.rebuilds, thin.rebuilds);  // the skin did change the rebuilds
  EXPECT_GT(thick.rebuilds, 0);
  EXPECT_EQ(thin.bed, thick.bed);
  EXPECT_EQ(thin.result.force, thick.result.force);
  EXPECT_EQ(thin.result.force_err, thick.result.force_err);
  ASSERT_GT(thin.series.z.size(), 10u);
  EXPECT_EQ(thin.series.z, thick.series.z);
  EXPECT_EQ(thin.series.wall_height, thick.series.wall_height);
  EXPECT_EQ(thin.series.contact_ratio, thick.series.contact_ratio);
  EXPECT_EQ(thin.series.lag_bed, thick.series.lag_bed);
  // The other force scheme (numerics.force_scheme; ForceSchemes tests of the engine) as well.
  const SkinRun pairs = run_with_skin(0.1, "pair-once");
  EXPECT_EQ(pairs.rebuilds, thin.rebuilds);
  EXPECT_EQ(pairs.bed, thin.bed);
  EXPECT_EQ(pairs.series.z, thin.series.z);
  EXPECT_EQ(pairs.result.force, thin.result.force);
}

// The rebuild test in the lid's affine frame (numerics.sheared_frame, docs/physics.md) changes
// only when the rebuilds come: a whole intruder run gives the same bits with fewer rebuilds.
TEST(Skin, ShearedFrameRebuildsLessWithTheSameTrajectory) {
  const SkinRun frame = run_with_skin(0.1);
  const SkinRun rest = run_with_skin(0.1, "automatic", false);
  ASSERT_TRUE(frame.result.error.empty()) << frame.result.error;
  ASSERT_TRUE(rest.result.error.empty()) << rest.result.error;
  EXPECT_LT(frame.rebuilds, rest.rebuilds);
  EXPECT_GT(frame.rebuilds, 0);
  EXPECT_EQ(frame.bed, rest.bed);
  EXPECT_EQ(frame.result.force, rest.result.force);
  ASSERT_GT(frame.series.z.size(), 10u);
  EXPECT_EQ(frame.series.z, rest.series.z);
  EXPECT_EQ(frame.series.wall_height, rest.series.wall_height);
  EXPECT_EQ(frame.series.contact_ratio, rest.series.contact_ratio);
  std::printf("[sheared frame] phase B rebuilds: %ld in the lid's frame, %ld at rest\n", frame.rebuilds, rest.rebuilds);
}

}  // namespace
