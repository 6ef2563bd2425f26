// Exact restart. A run saved at step K (Engine::save, the checkpoint's engine part) and restored
// into a fresh engine (Engine::restore) must continue bit for bit as the run that never stopped:
// positions, velocities, spins, forces, rebuild positions, the contact history (tangential springs
// keyed by gid pair) and the controls, compared with memcmp after M more steps.
//
// Why it can hold (docs/physics.md, "Determinism"): each particle sums its forces over
// gid-ordered partners and reductions run in gid order, so nothing depends on memory order; and
// the restored engine redoes the interrupted run's last neighbour rebuild from the saved rebuild
// positions, so even the sorted order, the list and the rebuild schedule are the same.
#include "kernels/engine.hpp"
#include "tests/restart_support.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace segforce {
namespace {

// A frictional pile on a frozen floor under a RIGID lid that moves down and sideways: sliding,
// rolling and sticking contacts with history, a moving rigid group, particles crossing the
// periodic boundary. d = 5 mm.
SystemSpec sheared_pile() {
  const double d = 0.005;
  SystemSpec s = test::random_pile(8, 7, 5, 1.1, 0.2, 11, 12);
  s.control.rigid_velocity[0] = 0.05;
  s.control.rigid_velocity[2] = -0.02;
  for (int i = 0; i < 8; ++i)
    for (int j = 0; j < 8; ++j)
      s.particles.push_back(test::sphere(Vec3((i + 0.5) * d, (j + 0.5) * d, 6.6 * d), Vec3(0, 0, 0), 0.5 * d, 2500, RIGID));
  return s;
}

EngineConfig config() {
  EngineConfig c;
  c.dt = 2e-6;
  c.skin = 0.0005;
  return c;
}

MaterialTable materials() {
  Material m;
  m.friction = 0.5;
  return MaterialTable({m});
}

TEST(Restart, EngineContinuesBitwiseWithContactHistory) {
  const SystemSpec spec = sheared_pile();
  const long K = 1500, M = 1500;
  Engine a(config(), materials(), {spec});
  a.run(K);
  const EngineState saved = a.save();
  const long rebuilds_at_save = a.rebuild_count();
  a.run(M);
  const EngineState uninterrupted = a.save();

  // The checkpoint must carry history worth the name: sticking and sliding springs.
  ASSERT_GT(saved.springs.size() / 3, 100u) << "too few contacts with history at the checkpoint";
  EXPECT_GT(a.rebuild_count(), rebuilds_at_save) << "no rebuild after the checkpoint: the test would not see one";

  // Restored into an engine built from the saved particles (as a restart does).
  SystemSpec from_state = spec;
  from_state.particles = particles_of(saved, 0);
  Engine b(config(), materials(), {from_state});
  b.restore(saved);
  EXPECT_TRUE(test::same_bits(b.save(), saved)) << "restore did not reproduce the saved state";
  b.run(M);
  EXPECT_TRUE(test::same_bits(b.save(), uninterrupted));

  // And into an engine built from the original systems.
  Engine c(config(), materials(), {spec});
  c.run(10);  // whatever it did before is overwritten
  c.restore(saved);
  c.run(M);
  EXPECT_TRUE(test::same_bits(c.save(), uninterrupted));
}

TEST(Restart, EngineRefusesAStateOfOtherParticles) {
  const SystemSpec spec = sheared_pile();
  Engine a(config(), materials(), {spec});
  a.run(5);
  EngineState saved = a.save();
  SystemSpec fewer = spec;
  fewer.particles.pop_back();
  Engine b(config(), materials(), {fewer});
  EXPECT_THROW(b.restore(saved), std::invalid_argument);
  Engine c(config(), materials(), {spec});
  saved.radius[70] *= 1.01;
  try {
    c.restore(saved);
    FAIL() << "a changed radius was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("gid 70"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace segforce
