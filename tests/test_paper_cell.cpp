// The bed-particle check of the intruder measurement in the paper's cell (30 x 10 x 30 d, about
// 10,500 spheres), batched as a campaign: a GPU-sized test. It is DISABLED_ (gtest skips it unless
// run with --gtest_also_run_disabled_tests) because on the CPU it costs hours; on a GPU build:
//   build/cuda/tests/segforce_tests --gtest_also_run_disabled_tests --gtest_filter='PaperCell*'
// (scripts/device.sh builds build/cuda). The same members as the R = 1 part of
// cases/checks/r_report_gpu.toml, which `segforce campaign` ran on an H100 on 2026-12-17:
// F/(m_i g) = 1.465 +- 0.298 (docs/physics.md). The small-cell version of the check is
// IntruderPhysics.DISABLED_BedParticleFeelsItsWeight (tests/test_intruder.cpp).
#include "host/campaign/campaign.hpp"
#include "host/campaign/runner.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

namespace {

namespace fs = std::filesystem;

// Reference: a tethered intruder with the size and density of a bed particle is a bed particle,
// and in a stationary flow the time-averaged vertical force on any bed particle is its weight
// (<dv_z/dt> = 0), so F / (m_i g) = 1. Criterion: the inverse-variance mean of 24 independent
// replicas (bed seeds 1 .. 24, 3 s measured each) lies within 2 of its standard errors of 1 (a
// 95 % interval), and that error is below 0.5 so that the check can tell F = m_i g from no
// support (F = 0) and from twice the weight.
TEST(PaperCell, DISABLED_BedParticleFeelsItsWeight) {
  const fs::path dir = fs::temp_directory_path() / "segforce_test_paper_cell_r1";
  fs::remove_all(dir);
  fs::create_directories(dir);
  std::string seeds;
  for (int s = 1; s <= 24; ++s) seeds += (s > 1 ? ", " : "") + std::to_string(s);
  const std::string text = "[campaign]\nname = \"paper_cell_r1\"\noutput = \"" + (dir / "table.h5").string() +
                           "\"\n[[sweep]]\nlabel = \"bed particle\"\nR = [1]\nseed = [" + seeds +
                           "]\n"
                           "[run]\nsettle_time = 0.5\nshear_time = 1.0\nprogress = false\n"
                           "[bed]\nlength = 30\nwidth = 10\nheight = 30\nseed = 1\n"
                           "[shear]\npressure = 600\ngammadot = 10\ntau_s = 0.02\n"
                           "[intruder]\nspring = 20\nsettle_in_time = 0.5\nmeasure_time = 3\ntarget_rel_error = 0\n";
  const fs::path file = dir / "campaign.toml";
  std::ofstream(file) << text;
  const segforce::Campaign c = segforce::read_campaign(file.string());
  segforce::CampaignOptions o;
  o.progress = false;
  const segforce::CampaignRun run = segforce::run_campaign(c, o);
  ASSERT_EQ(run.failed, 0u);
  double sw = 0, swf = 0;
  for (std::size_t i = 0; i < run.table.rows.size(); ++i) {
    const double f = run.table.at(i, "f_over_mg"), e = run.table.at(i, "f_over_mg_err");
    ASSERT_TRUE(std::isfinite(f) && e > 0) << "member " << i;
    sw += 1 / (e * e);
    swf += f / (e * e);
  }
  const double mean = swf / sw, u = 1 / std::sqrt(sw);
  std::printf("[paper cell] R = 1: F/(m_i g) = %.3f +- %.3f over %zu replicas\n", mean, u, run.table.rows.size());
  EXPECT_EQ(run.table.rows.size(), 24u);
  EXPECT_NEAR(mean, 1.0, 2 * u);
  EXPECT_LT(u, 0.5) << "too short to resolve F = m_i g";
  fs::remove_all(dir);
}

}  // namespace
