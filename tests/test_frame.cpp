// The neighbour-rebuild test in a sheared cell's affine frame (DriftFrame, kernels/integrate.hpp;
// docs/physics.md, "Neighbour list in a sheared cell"). Reference: the bound itself, worked out
// by hand for spheres that never touch and so move at constant velocity. Layers of spheres at
// heights z move at U z / H in x under a rigid lid at height H moving at U: the affine field u(z0)
// = (D / H) z0 carries every sphere exactly, the residuals stay zero, and the engine must rebuild
// only when |b| (skin + r_1 + r_2) = (n dt U / H)(skin + 2 r) passes the skin, n the steps since
// the last rebuild (or, in a narrow box, when D = n dt U passes a quarter of its width). A sphere
// that moves across its layer at w adds 2 n dt w. In the rest frame (sheared_frame = false) the
// lid alone rebuilds whenever 2 n dt U passes the skin.
#include "kernels/engine.hpp"
#include "tests/restart_support.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace segforce {
namespace {

constexpr double d = 0.005, r = 0.0025, dt = 1e-5, U = 0.9, H = 10 * d, skin = 0.1 * d;

// Layers at z = 1, 4, 7 d and the lid at 10 d, spheres 2.5 d apart in x and y: nothing touches.
SystemSpec sheared_layers(double width_d, double w_extra) {
  SystemSpec s;
  s.len[0] = 20 * d;
  s.len[1] = width_d * d;
  s.len[2] = 12 * d;
  s.control.rigid_velocity[0] = U;
  const int ny = std::max(1, static_cast<int>(width_d / 2.5));
  for (double z : {1 * d, 4 * d, 7 * d, H}) {
    for (int i = 0; i < 8; ++i)
      for (int j = 0; j < ny; ++j) {
        const bool lid = z == H;
        const double u = lid ? 0.0 : U * z / H;
        s.particles.push_back(test::sphere(Vec3((i + 0.5) * 2.5 * d, (j + 0.5) * s.len[1] / ny, z), Vec3(u, 0, 0), r,
                                           2500, lid ? RIGID : MOBILE));
      }
  }
  s.particles[9].v.x += w_extra;  // one sphere of the first layer across its layer
  return s;
}

long rebuilds_in(long steps, const SystemSpec& spec, bool frame, EngineState* end = nullptr) {
  EngineConfig c;
  c.dt = dt;
  c.skin = skin;
  c.sheared_frame = frame;
  Engine e(c, MaterialTable({Material{}}), {spec});
  const long first = e.rebuild_count();
  e.run(steps);
  if (end) *end = e.save();
  return e.rebuild_count() - first;
}

// First n (steps since the rebuild) with rate * n > limit: the period of the rebuilds.
long period(double rate, double limit) { return static_cast<long>(std::floor(limit / rate)) + 1; }

TEST(NeighborFrame, AffineShearRebuildsOnlyWhenTheLidsStrainUsesTheSkin) {
  const long N = 2000;
  const double reach = skin + 2 * r;
  const long p_frame = period(dt * U / H * reach, skin);  // 506
  const long p_rest = period(2 * dt * U, skin);           // 28
  ASSERT_EQ(p_frame, 506);
  ASSERT_EQ(p_rest, 28);
  EngineState a, b;
  EXPECT_EQ(rebuilds_in(N, sheared_layers(6, 0), true, &a), N / p_frame);
  EXPECT_EQ(rebuilds_in(N, sheared_layers(6, 0), false, &b), N / p_rest);
  // Positions and velocities do not depend on when the rebuilds came.
  EXPECT_EQ(test::first_difference(a.x, b.x), -1);
  EXPECT_EQ(test::first_difference(a.v, b.v), -1);
}

TEST(NeighborFrame, ASphereMovingAcrossItsLayerRebuildsSooner) {
  const long N = 2000;
  const double w = 0.2;
  const long p = period(2 * dt * w + dt * U / H * (skin + 2 * r), skin);  // 101
  ASSERT_EQ(p, 101);
  EXPECT_EQ(rebuilds_in(N, sheared_layers(6, w), true), N / p);
  // Against the lid's direction: the same |rho|.
  EXPECT_EQ(rebuilds_in(N, sheared_layers(6, -w), true), N / p);
}

TEST(NeighborFrame, TheWallsDisplacementStaysBelowAQuarterOfTheBox) {
  const long N = 2000;
  const double width = 3.4 * d;  // guard 0.85 d, below the strain bound's 0.9 d
  const long p_guard = period(dt * U, 0.25 * width);  // 473
  ASSERT_EQ(p_guard, 473);
  ASSERT_LT(p_guard, period(dt * U / H * (skin + 2 * r), skin));
  EXPECT_EQ(rebuilds_in(N, sheared_layers(3.4, 0), true), N / p_guard);
}

TEST(NeighborFrame, ACheckpointKeepsTheWallsDisplacementSinceTheRebuild) {
  // Saved between two rebuilds and restored: the next rebuild comes on the same step.
  const SystemSpec spec = sheared_layers(6, 0);
  EngineConfig c;
  c.dt = dt;
  c.skin = skin;
  Engine a(c, MaterialTable({Material{}}), {spec});
  a.run(700);  // 194 steps after the rebuild at 506
  const EngineState saved = a.save();
  ASSERT_EQ(saved.frame_shift.size(), 3u);
  EXPECT_NEAR(saved.frame_shift[0], 194 * dt * U, 1e-12);
  a.run(400);
  Engine b(c, MaterialTable({Material{}}), {spec});
  b.restore(saved);
  b.run(400);
  EXPECT_TRUE(test::same_bits(a.save(), b.save()));
  EXPECT_EQ(a.save().rebuilds, saved.rebuilds + 1);  // at step 1012
  // Without the shift (an older checkpoint) the frame starts at rest: the spheres have moved up to
  // 194 dt U since the rebuild, more than half the skin, so the next step rebuilds (safe, early).
  EngineState old = saved;
  old.frame_shift.clear();
  Engine o(c, MaterialTable({Material{}}), {spec});
  o.restore(old);
  o.run(1);
  EXPECT_EQ(o.save().rebuilds, saved.rebuilds + 1);
  o.run(399);
  EXPECT_EQ(test::first_difference(o.save().x, a.save().x), -1);
}

}  // namespace
}  // namespace segforce
