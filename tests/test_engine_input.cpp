// Failure modes a user can hit through the engine: bad particle data, boxes too small for the
// cell grid or for an intruder, an unstable time step, a particle lost through the floor.
// Each must stop with a message that says what is wrong (reference: the checks in engine.cpp).
#include "test_support.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <string>

namespace {

using namespace segforce;
using namespace segforce::test;

std::string engine_error(const SystemSpec& s, double dt = 1e-6) {
  try {
    EngineConfig cfg;
    cfg.dt = dt;
    Engine e(cfg, MaterialTable({Material{}}), {s});
  } catch (const std::exception& ex) {
    return ex.what();
  }
  return "";
}

TEST(EngineInput, NonPositiveRadiusAndDensity) {
  SystemSpec s = open_box(0.1, -0.05, 0.1);
  s.particles.push_back(sphere(Vec3(0, 0, 0), Vec3(), -0.001, 2500));
  EXPECT_NE(engine_error(s).find("radius must be > 0"), std::string::npos);
  s.particles[0] = sphere(Vec3(0, 0, 0), Vec3(), 0.001, 0);
  EXPECT_NE(engine_error(s).find("density must be > 0"), std::string::npos);
}

TEST(EngineInput, ASystemsOwnTimeStepMustBePositiveOrZero) {
  SystemSpec s = open_box(0.1, -0.05, 0.1);
  s.particles.push_back(sphere(Vec3(0, 0, 0), Vec3(), 0.001, 2500));
  for (const double bad : {-1e-6, std::nan(""), HUGE_VAL}) {
    s.dt = bad;
    EXPECT_NE(engine_error(s).find("system 0: dt must be > 0 (or 0: the engine's)"), std::string::npos)
        << bad << ": " << engine_error(s);
  }
  s.dt = 0;  // the engine's
  EXPECT_EQ(engine_error(s), "");
}

TEST(EngineInput, BoxTooShortForThreeCells) {
  SystemSpec s = open_box(0.005, -0.05, 0.1);  // 2.3 cells of 2 r + skin for r = 1 mm
  s.particles.push_back(sphere(Vec3(0, 0, 0), Vec3(), 0.001, 2500));
  EXPECT_NE(engine_error(s).find("fewer than 3 cells"), std::string::npos) << engine_error(s);
}

TEST(EngineInput, IntruderWouldTouchItsPeriodicImage) {
  SystemSpec s = open_box(0.03, -0.05, 0.1);
  for (int i = 0; i < 5; ++i) s.particles.push_back(sphere(Vec3(-0.012 + 0.006 * i, 0.01, 0), Vec3(), 0.001, 2500));
  // r_intruder + r_bed + skin = 14 + 1 + 0.2 mm >= 30 mm / 2: a contact could be seen twice
  s.particles.push_back(sphere(Vec3(0, -0.005, 0.02), Vec3(), 0.014, 2500));
  EXPECT_NE(engine_error(s).find("would touch its own periodic image"), std::string::npos) << engine_error(s);
}

TEST(EngineInput, UnstableTimeStepStopsWithOverlapMessage) {
  // Two spheres at 1 m/s with dt = 20 us, a third of their contact time (~60 us): the overlap
  // overshoots far beyond the 15 % stop limit (numerics.overlap_stop's default), and the check must say so instead of going on.
  SystemSpec s = open_box(0.05, -0.05, 0.1);
  const double r = 0.0025;
  s.particles.push_back(sphere(Vec3(-r - 1e-5, 0, 0), Vec3(2, 0, 0), r, 2500));
  s.particles.push_back(sphere(Vec3(r + 1e-5, 0, 0), Vec3(-2, 0, 0), r, 2500));
  EngineConfig cfg;
  cfg.dt = 2e-4;
  Engine e(cfg, MaterialTable({Material{}}), {s});
  std::string msg;
  try {
    for (int k = 0; k < 50; ++k) {
      e.step();
      e.check(e.diagnostics());
    }
  } catch (const std::exception& ex) {
    msg = ex.what();
  }
  EXPECT_TRUE(msg.find("overlap") != std::string::npos || msg.find("non-finite") != std::string::npos) << msg;
}

// The stop limit is EngineConfig::overlap_stop (a case's numerics.overlap_stop): two spheres
// created 8 % of a radius into each other pass its default (15 %) and stop at a limit of 5 %, with
// a message that names the field. Reference: the overlap as placed, 2 r - |x_i - x_j| = 0.08 r,
// less what one step of 1 ns moves them apart.
TEST(EngineInput, OverlapStopIsTheConfiguredLimit) {
  const double r = 0.0025;
  SystemSpec s = open_box(0.05, -0.05, 0.1);
  s.particles.push_back(sphere(Vec3(-r + 0.04 * r, 0, 0), Vec3(), r, 2500));
  s.particles.push_back(sphere(Vec3(r - 0.04 * r, 0, 0), Vec3(), r, 2500));
  const auto message = [&](double stop) {
    EngineConfig cfg;
    cfg.dt = 1e-9;
    if (stop > 0) cfg.overlap_stop = stop;
    Engine e(cfg, MaterialTable({Material{}}), {s});
    e.step();
    const auto d = e.diagnostics();
    EXPECT_NEAR(d[0].max_overlap_ratio, 0.08, 1e-4);
    try {
      const std::string warn = e.check(d);
      EXPECT_NE(warn.find("max overlap"), std::string::npos) << warn;  // above overlap_warn (1 %)
    } catch (const std::exception& ex) {
      return std::string(ex.what());
    }
    return std::string();
  };
  EXPECT_DOUBLE_EQ(EngineConfig().overlap_stop, 0.15);
  EXPECT_EQ(message(0), "");
  const std::string m = message(0.05);
  EXPECT_NE(m.find("exceeds the stop limit of 5 % (numerics.overlap_stop)"), std::string::npos) << m;
}

// The highest mobile centre (Diagnostics::z_max_mobile, the drivers' lid check): two mobile
// spheres at z = 0.01 and 0.03 m and a rigid one at 0.06 m give 0.03 m; a system without mobile
// spheres has none above any lid.
TEST(EngineInput, HighestMobileCentreIsReported) {
  SystemSpec s = open_box(0.05, 0.0, 0.1);
  s.particles.push_back(sphere(Vec3(0, 0, 0.01), Vec3(), 0.001, 2500));
  s.particles.push_back(sphere(Vec3(0.01, 0, 0.03), Vec3(), 0.001, 2500));
  ParticleSpec wall = sphere(Vec3(0.02, 0, 0.06), Vec3(), 0.001, 2500);
  wall.mobility = RIGID;
  s.particles.push_back(wall);
  SystemSpec rigid_only = open_box(0.05, 0.0, 0.1);
  rigid_only.particles.push_back(wall);
  EngineConfig cfg;
  cfg.dt = 1e-7;
  Engine e(cfg, MaterialTable({Material{}}), {s, rigid_only});
  const auto d = e.diagnostics();
  EXPECT_DOUBLE_EQ(d[0].z_max_mobile, 0.03);
  EXPECT_DOUBLE_EQ(d[0].z_min_mobile, 0.01);
  EXPECT_LT(d[1].z_max_mobile, -1e299);
}

TEST(EngineInput, LostParticleIsReported) {
  SystemSpec s = open_box(0.05, 0.0, 0.05);  // the domain starts at z = 0; nothing holds the sphere
  s.control.gravity[2] = -9.81;
  s.particles.push_back(sphere(Vec3(0, 0, 0.002), Vec3(), 0.001, 2500));
  EngineConfig cfg;
  cfg.dt = 1e-4;
  Engine e(cfg, MaterialTable({Material{}}), {s});
  std::string msg;
  try {
    for (int k = 0; k < 1000 && msg.empty(); ++k) {
      e.step();
      e.check(e.diagnostics());
    }
  } catch (const std::exception& ex) {
    msg = ex.what();
  }
  EXPECT_NE(msg.find("lost particle"), std::string::npos) << msg;
}

}  // namespace
