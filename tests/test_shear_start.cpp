// The loading and the start of the shear in the shear cell (host/run/shear.cpp).
//
// Loading. The pour falls about 0.9 H before it packs; freely, in the paper's 30 d tall cell at
// g = 15 m/s^2, it lands at about 2 m/s and the impacts overlapped spheres by 5.0-5.7 % of a
// radius on the GPU (6.0 % at step 7345 in the 6 d x 6 d x 30 d cell of this test, before
// run.pour_speed), over the engine's 5 % stop of the time (now numerics.overlap_stop, 15 %). The loading drag caps the fall at run.pour_speed.
//
// Shear start. u_w and the stabilising rate grow linearly over shear.ramp_time from the end of
// the loading; a ramp_time outside [0, shear_time / 2] is refused, naming the field.
#include "host/case/reader.hpp"
#include "host/run/shear.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>
#include <string>

namespace {

using segforce::CaseError;
using segforce::CaseReader;
using segforce::ShearCase;

ShearCase shear_case(const std::string& text) {
  CaseReader r = CaseReader::from_string(text, "shear_start_test.toml");
  return segforce::read_shear_case(r);
}

TEST(ShearLoading, TallCellAtG15StaysBelowStopLimit) {
  // The paper's height and its largest g, 6 d x 6 d across (1164 spheres): only the loading.
  const ShearCase c = shear_case(
      "[run]\nsettle_time = 0.3\nshear_time = 0.01\n[bed]\nlength = 6\nwidth = 6\nheight = 30\n"
      "[gravity]\ng = 15\n");
  std::mt19937_64 rng(static_cast<std::uint64_t>(c.seed));
  segforce::ShearCell cell = segforce::build_shear_cell(c, rng);
  segforce::EngineConfig cfg;
  cfg.dt = c.dt;
  cfg.skin = c.skin_d * c.bed.d;
  segforce::Engine engine(cfg, segforce::MaterialTable({c.material}), {cell.spec});
  segforce::ServoWallTerm* servo = nullptr;
  segforce::Controller ctl = segforce::shear_controller(c, cell.wall_mass, false, cell.z_wall, 0, servo);
  const long n = std::lround(c.settle_time / c.dt);
  double worst = 0, t_worst = 0, z_bed_top = 0;
  for (long step = 0; step < n; ++step) {
    ctl.update(engine);
    engine.step();
    if (step % 20 == 0) {  // the contact time is ~20 steps: this samples every impact's peak region
      const double o = engine.diagnostics()[0].max_overlap_ratio;
      if (o > worst) {
        worst = o;
        t_worst = engine.time();
      }
    }
  }
  const auto d = engine.diagnostics()[0];
  z_bed_top = servo->height();
  std::printf("max overlap during the loading at g = 15: %.2f %% of a radius (t = %.3f s); lid at %.1f d, "
              "kinetic energy %.3g J\n",
              100 * worst, t_worst, z_bed_top / c.bed.d, d.kinetic_translational);
  EXPECT_LT(worst, 0.05) << "the engine's stop limit until 2026-12-25 (now numerics.overlap_stop, 15 %)";
  EXPECT_LT(worst, 0.035) << "the margin the drag should give (Hertz estimate at 0.5 m/s: 2.6 %)";
}

TEST(ShearRamp, LidSpeedGrowsOverRampTimeThenHoldsGammadotH) {
  const ShearCase c = shear_case("[run]\nsettle_time = 0.2\nshear_time = 1\n[shear]\ngammadot = 40\nramp_time = 0.1\n");
  const segforce::ShearRamp ramp = segforce::shear_ramp(c);
  EXPECT_NEAR(ramp.start, 0.2, c.dt);
  EXPECT_DOUBLE_EQ(ramp.duration, 0.1);
  const double H = 0.15;  // m, lid above the floor
  segforce::ServoWallTerm lid(segforce::servo_params(c, 0.1, true, ramp), H);
  segforce::StabilisingTerm stab(c.gammadot, c.tau_s, 0.0, ramp);
  segforce::ControlInputs in;
  in.dt = 0;  // the lid stays at H
  in.rigid_force.assign(1, segforce::Vec3(0, 0, 0));
  for (double f : {0.0, 0.1, 0.25, 0.5, 0.9, 1.0, 1.5, 5.0}) {
    in.time = ramp.start + f * ramp.duration;
    segforce::SystemControl sc;
    lid.update(0, in, sc);
    stab.update(0, in, sc);
    const double expect = std::min(1.0, f);
    EXPECT_NEAR(sc.rigid_velocity[0], expect * c.gammadot * H, 1e-12) << "at " << f << " ramp times";
    EXPECT_NEAR(sc.stab_gammadot, expect * c.gammadot, 1e-12) << "at " << f << " ramp times";
  }
  // Before the shear (the loading's lid) nothing moves in x.
  segforce::ServoWallTerm loading(segforce::servo_params(c, 0.1, false), H);
  segforce::SystemControl sc;
  in.time = 0;
  loading.update(0, in, sc);
  EXPECT_EQ(sc.rigid_velocity[0], 0.0);
}

TEST(ShearRamp, DefaultFitsTheShearPhase) {
  EXPECT_DOUBLE_EQ(shear_case("[run]\nshear_time = 2\n").ramp_time, 0.1);
  EXPECT_DOUBLE_EQ(shear_case("[run]\nshear_time = 0.1\n").ramp_time, 0.05);
  EXPECT_DOUBLE_EQ(shear_case("[shear]\nramp_time = 0\n").ramp_time, 0.0);
}

std::string error_of(const std::string& text) {
  try {
    shear_case(text);
  } catch (const CaseError& e) {
    return e.what();
  }
  return "";
}

TEST(ShearRamp, BadRampTimeNamesTheField) {
  const std::string negative = error_of("[shear]\nramp_time = -0.1\n");
  EXPECT_NE(negative.find("shear.ramp_time = -0.1 s is out of range: allowed [0, 1] s"), std::string::npos) << negative;
  const std::string too_long = error_of("[run]\nshear_time = 0.5\n[shear]\nramp_time = 0.3\n");
  EXPECT_NE(too_long.find("shear.ramp_time = 0.3 s is out of range: allowed [0, 0.25] s"), std::string::npos)
      << too_long;
  const std::string hole = error_of("[bed]\nwall_hole = 0.45\n");
  EXPECT_NE(hole.find("bed.wall_hole = 0.45 d is out of range: allowed [0.1, 0.405] d"), std::string::npos) << hole;
}

}  // namespace

namespace {

// The lid starts above the loose pour and comes down at most at shear.wall_max_speed, so it
// reaches its loaded height no sooner than (start height - loaded height) / wall_max_speed
// (reference: that kinematic bound, computed here from the built cell). A loading shorter than
// that is warned about, one that outlasts it is not.
TEST(ShearLoading, WarnsWhenTheLoadingEndsBeforeTheLidCanLand) {
  const std::string box = "[bed]\nlength = 6\nwidth = 6\nheight = 30\n";
  const ShearCase short_load = shear_case("[run]\nsettle_time = 0.2\nshear_time = 0.2\n" + box);
  std::mt19937_64 rng(1);
  const segforce::ShearCell cell = segforce::build_shear_cell(short_load, rng);
  const double drop = cell.z_wall - short_load.height_d * short_load.bed.d;
  ASSERT_GT(drop, 0);
  const double t = segforce::lid_landing_time(short_load, cell);
  EXPECT_GE(t, drop / short_load.wall_max_speed * (1 - 1e-12));
  EXPECT_GT(t, 0.2) << "the 30 d cell's lid needs longer than 0.2 s";
  const std::string w = segforce::short_loading_warning(short_load, cell);
  EXPECT_NE(w.find("run.settle_time"), std::string::npos) << w;
  const ShearCase long_load = shear_case("[run]\nsettle_time = " + std::to_string(t + 0.1) + "\nshear_time = 0.2\n" + box);
  EXPECT_EQ(segforce::short_loading_warning(long_load, cell), "");
}

}  // namespace
