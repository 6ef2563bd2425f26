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
#include <vector>

namespace segforce {
namespace {

constexpr double d = 0.005, r = 0.0025, dt = 1e-5, U = 0.9, H = 10 * d, skin = 0.1 * d;

// Layers at z = 1, 4, 7 d and the lid at 10 d, spheres 2.5 d apart in x and y: nothing touches.
// With `floor`, the box starts at z = -d, a frozen layer sits at z = 0 and the mobile layers at
// 2, 5, 8 d (H = 11 d from the box bottom). `lid_u`: the lid's speed (the layers follow it).
SystemSpec sheared_layers(double width_d, double w_extra, bool floor = false, double lid_u = U) {
  SystemSpec s;
  s.len[0] = 20 * d;
  s.len[1] = width_d * d;
  s.len[2] = 12 * d;
  s.lo[2] = floor ? -d : 0.0;
  s.control.rigid_velocity[0] = lid_u;
  const double h = H - s.lo[2];
  const int ny = std::max(1, static_cast<int>(width_d / 2.5));
  const std::vector<double> zs = floor ? std::vector<double>{0, 2 * d, 5 * d, 8 * d, H}
                                       : std::vector<double>{1 * d, 4 * d, 7 * d, H};
  for (double z : zs) {
    for (int i = 0; i < 8; ++i)
      for (int j = 0; j < ny; ++j) {
        const Mobility m = z == H ? RIGID : (floor && z == 0 ? FROZEN : MOBILE);
        const double u = m == MOBILE ? lid_u * (z - s.lo[2]) / h : 0.0;
        s.particles.push_back(test::sphere(Vec3((i + 0.5) * 2.5 * d, (j + 0.5) * s.len[1] / ny, z), Vec3(u, 0, 0), r,
                                           2500, m));
      }
  }
  s.particles[(floor ? 8 * ny : 0) + 9].v.x += w_extra;  // one sphere of the first mobile layer across it
  return s;
}

long rebuilds_in(long steps, const std::vector<SystemSpec>& specs, bool frame, EngineState* end = nullptr) {
  EngineConfig c;
  c.dt = dt;
  c.skin = skin;
  c.sheared_frame = frame;
  Engine e(c, MaterialTable({Material{}}), specs);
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
  EXPECT_EQ(rebuilds_in(N, {sheared_layers(6, 0)}, true, &a), N / p_frame);
  EXPECT_EQ(rebuilds_in(N, {sheared_layers(6, 0)}, false, &b), N / p_rest);
  // Positions and velocities do not depend on when the rebuilds came.
  EXPECT_EQ(test::first_difference(a.x, b.x), -1);
  EXPECT_EQ(test::first_difference(a.v, b.v), -1);
}

TEST(NeighborFrame, ASphereMovingAcrossItsLayerRebuildsSooner) {
  const long N = 2000;
  const double w = 0.2;
  const long p = period(2 * dt * w + dt * U / H * (skin + 2 * r), skin);  // 101
  ASSERT_EQ(p, 101);
  EXPECT_EQ(rebuilds_in(N, {sheared_layers(6, w)}, true), N / p);
  // Against the lid's direction: the same |rho|.
  EXPECT_EQ(rebuilds_in(N, {sheared_layers(6, -w)}, true), N / p);
}

TEST(NeighborFrame, AFrozenFloorAtRestCountsItsDepartureFromTheField) {
  // The field u(z0) = b (z0 - z_ref), z_ref the box bottom at -d: the floor at z = 0 stays at rest,
  // 1 d above z_ref, so |rho| = |b| d for its spheres: 2 |b| d + |b| reach passes the skin first.
  const long N = 2000;
  const double h = H + d;
  const long p = period(dt * U / h * (2 * d + skin + 2 * r), skin);  // 198
  ASSERT_EQ(p, 198);
  EXPECT_EQ(rebuilds_in(N, {sheared_layers(6, 0, true)}, true), N / p);
}

TEST(NeighborFrame, ABatchRebuildsAtTheFirstSystemsNeed) {
  // Two systems in one engine, the second's lid twice as fast: each has its own frame (written by
  // its own first particle), and the batch rebuilds at the shorter period.
  const long N = 2000;
  const long p1 = period(dt * U / H * (skin + 2 * r), skin), p2 = period(dt * 2 * U / H * (skin + 2 * r), skin);
  ASSERT_EQ(p1, 506);
  ASSERT_EQ(p2, 253);
  EXPECT_EQ(rebuilds_in(N, {sheared_layers(6, 0), sheared_layers(6, 0, false, 2 * U)}, true), N / p2);
  EXPECT_EQ(rebuilds_in(N, {sheared_layers(6, 0, false, 2 * U), sheared_layers(6, 0)}, true), N / p2);
}

TEST(NeighborFrame, EachSystemsFrameAdvancesByItsOwnTimeStep) {
  // The second system steps with twice the engine's dt (SystemSpec::dt): its layers and its lid
  // move twice as far per step, and so must its frame, D += dt_s U. The batch then rebuilds at
  // that system's period, half the first's. A frame advanced by the engine's dt or by another
  // system's would leave the fast system's layers a residual that grows every step (|rho| =
  // n dt U z / H at height z: 2 |rho| passes the skin in about 40 steps) and rebuild far sooner.
  const long N = 2000;
  const long p1 = period(dt * U / H * (skin + 2 * r), skin), p2 = period(2 * dt * U / H * (skin + 2 * r), skin);
  ASSERT_EQ(p1, 506);
  ASSERT_EQ(p2, 253);
  SystemSpec fast = sheared_layers(6, 0);
  fast.dt = 2 * dt;
  EXPECT_EQ(rebuilds_in(N, {fast}, true), N / p2);
  EXPECT_EQ(rebuilds_in(N, {sheared_layers(6, 0), fast}, true), N / p2);
  EXPECT_EQ(rebuilds_in(N, {fast, sheared_layers(6, 0)}, true), N / p2);
}

TEST(NeighborFrame, ASystemWithALargerSkinRebuildsAtItsOwnPace) {
  // As above, the second system steps with twice the engine's dt, but with twice the skin of its
  // own (SystemSpec::skin): the batch's rebuilds come when the first of the two bounds, each with
  // its system's skin, passes: (n 2 dt U / H)(2 skin + 2 r) > 2 skin for the fast one (463), not
  // its period at the engine's skin (253); the slow one's (506) comes later. Boxes 8 d wide: the
  // fast lid's guard (a quarter of the width, 0.01 m at 1.8e-5 m a step) would come at 556. A
  // frame whose reach took the engine's skin would give the fast one 506 (3 rebuilds, not 4).
  // The trajectories are those of the uniform skin's run, bit for bit.
  const long N = 2000;
  ASSERT_GT(period(2 * dt * U, 0.25 * 8 * d), 463);
  const long p1 = period(dt * U / H * (skin + 2 * r), skin);
  const long p2 = period(2 * dt * U / H * (2 * skin + 2 * r), 2 * skin);
  ASSERT_EQ(p1, 506);
  ASSERT_EQ(p2, 463);
  SystemSpec fast = sheared_layers(8, 0);
  fast.dt = 2 * dt;
  EngineState uniform, own;
  EXPECT_EQ(rebuilds_in(N, {sheared_layers(8, 0), fast}, true, &uniform), N / 253);
  fast.skin = 2 * skin;
  EXPECT_EQ(rebuilds_in(N, {sheared_layers(8, 0), fast}, true, &own), N / p2);
  EXPECT_EQ(test::first_difference(uniform.x, own.x), -1);
  EXPECT_EQ(test::first_difference(uniform.v, own.v), -1);
}

TEST(NeighborFrame, TheFastestSphereCountsInEveryTeamOfTheReduction) {
  // kick_drift takes the largest displacement in teams of kDriftTeam particles, then over the
  // teams. 600 spheres at rest, 2.5 d apart, none touching, no lid (the rest frame): the one that
  // moves sits in the top layer, the last cells, so after the sort by cell it is in the last team,
  // a partial one. Reference: the rest-frame bound, a rebuild whenever 2 n dt w passes the skin.
  const long N = 2000;
  const double w = 0.3;  // 6 mm in the 2000 steps: it reaches no other sphere (7.5 mm apart)
  const long p = period(2 * dt * w, skin);  // 84
  ASSERT_EQ(p, 84);
  SystemSpec s;
  s.len[0] = s.len[1] = 25 * d;
  s.len[2] = 16 * d;
  for (int k = 0; k < 6; ++k)
    for (int j = 0; j < 10; ++j)
      for (int i = 0; i < 10; ++i)
        s.particles.push_back(test::sphere(Vec3((i + 0.5) * 2.5 * d, (j + 0.5) * 2.5 * d, (k + 0.5) * 2.5 * d), Vec3(), r, 2500));
  ASSERT_EQ(s.particles.size(), 600u);
  ASSERT_GT(s.particles.size(), static_cast<std::size_t>(2 * kDriftTeam));
  s.particles.back().v.x = w;  // the top layer's last sphere
  EXPECT_EQ(rebuilds_in(N, {s}, false), N / p);
}

TEST(NeighborFrame, AWallTooCloseToTheBottomGetsNoFrame) {
  // A lid 1.5 d above the box bottom, below 2 (skin + r_1 + r_2) = 2.2 d, with spheres above it
  // moving at its speed: a frame would rebuild every ~14 steps; without one (b = 0) the rebuilds
  // come as in the rest frame, every 28.
  SystemSpec s;
  s.len[0] = 20 * d;
  s.len[1] = 6 * d;
  s.len[2] = 12 * d;
  s.control.rigid_velocity[0] = U;
  for (double z : {1.5 * d, 4 * d, 7 * d})
    for (int i = 0; i < 8; ++i)
      for (int j = 0; j < 2; ++j)
        s.particles.push_back(test::sphere(Vec3((i + 0.5) * 2.5 * d, (j + 0.5) * 3 * d, z), Vec3(z < 2 * d ? 0 : U, 0, 0),
                                           r, 2500, z < 2 * d ? RIGID : MOBILE));
  const long N = 2000;
  const long rest = rebuilds_in(N, {s}, false);
  EXPECT_EQ(rest, N / period(2 * dt * U, skin));
  EXPECT_EQ(rebuilds_in(N, {s}, true), rest);
}

TEST(NeighborFrame, TheWallsDisplacementStaysBelowAQuarterOfTheBox) {
  const long N = 2000;
  const double width = 3.4 * d;  // guard 0.85 d, below the strain bound's 0.9 d
  const long p_guard = period(dt * U, 0.25 * width);  // 473
  ASSERT_EQ(p_guard, 473);
  ASSERT_LT(p_guard, period(dt * U / H * (skin + 2 * r), skin));
  EXPECT_EQ(rebuilds_in(N, {sheared_layers(3.4, 0)}, true), N / p_guard);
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
  // Without the shift (as a checkpoint of an older version has none) the frame starts at rest: the
  // spheres have moved up to 194 dt U since the rebuild, more than half the skin, so the next step
  // rebuilds (safe, early). (An older version's own checkpoints were written under the rest
  // frame's test: their spheres have moved less than half the skin.)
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
