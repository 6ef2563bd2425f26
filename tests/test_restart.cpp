// Exact restart. A run saved at step K (Engine::save, the checkpoint's engine part) and restored
// into a fresh engine (Engine::restore) must continue bit for bit as the run that never stopped:
// positions, velocities, spins, forces, rebuild positions, the contact history (tangential springs
// keyed by gid pair) and the controls, compared with memcmp after M more steps.
//
// Why it can hold (docs/physics.md, "Determinism"): each particle sums its forces over
// key-ordered partners (ParticleState::okey) and reductions run in gid order, so nothing depends on memory order; and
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

void continue_bitwise(ForceScheme scheme) {
  EngineConfig cfg = config();
  cfg.force_scheme = scheme;
  const SystemSpec spec = sheared_pile();
  const long K = 1500, M = 1500;
  Engine a(cfg, materials(), {spec});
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
  Engine b(cfg, materials(), {from_state});
  b.restore(saved);
  EXPECT_TRUE(test::same_bits(b.save(), saved)) << "restore did not reproduce the saved state";
  b.run(M);
  EXPECT_TRUE(test::same_bits(b.save(), uninterrupted));

  // And into an engine built from the original systems.
  Engine c(cfg, materials(), {spec});
  c.run(10);  // whatever it did before is overwritten
  c.restore(saved);
  c.run(M);
  EXPECT_TRUE(test::same_bits(c.save(), uninterrupted));
}

// Every force scheme: each keeps the springs somewhere else while it steps (pair-once and scatter
// in their pair rows, sliced in its slices), and a checkpoint and a restore go through the list's
// copies. The rows are in order-key order, so the keys must come back with the checkpoint.
TEST(Restart, EngineContinuesBitwiseWithContactHistory) {
  for (const ForceScheme scheme : {ForceScheme::pair_once, ForceScheme::gather, ForceScheme::sliced, ForceScheme::scatter}) {
    SCOPED_TRACE(force_scheme_name(scheme));
    continue_bitwise(scheme);
    if (HasFatalFailure()) return;
  }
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

// A state refused by restore leaves the engine untouched: its saved state is the same bits as
// before, and it goes on as an engine that was never offered the bad state (reference: that
// engine). One state is refused before anything is uploaded (spring pairs out of order), the other
// only after the list was rebuilt from it (a spring between spheres that are nowhere near each
// other, which no rebuilt list can hold).
TEST(Restart, ARefusedStateLeavesTheEngineAsItWas) {
  const SystemSpec spec = sheared_pile();
  const long M = 400;
  Engine a(config(), materials(), {spec});
  a.run(700);
  EngineState good = a.save();
  ASSERT_GE(good.spring_pairs.size(), 4u);

  EngineState unordered = good;
  std::swap(unordered.spring_pairs[0], unordered.spring_pairs[2]);
  std::swap(unordered.spring_pairs[1], unordered.spring_pairs[3]);
  EngineState far = good;
  {
    // A pair of the first sphere with the sphere farthest from it at the last rebuild.
    const gid_t i = far.spring_pairs[0];
    gid_t j = i;
    double best = -1;
    for (std::size_t g = 0; g < far.radius.size(); ++g) {
      double d2 = 0;
      for (int c = 0; c < 3; ++c) d2 += std::pow(far.x_build[3 * g + c] - far.x_build[3 * i + c], 2);
      if (d2 > best && static_cast<gid_t>(g) > i) best = d2, j = static_cast<gid_t>(g);
    }
    // Insert (i, j) in gid order among i's pairs.
    std::size_t p = 0;
    while (p < far.spring_pairs.size() / 2 && (far.spring_pairs[2 * p] < i || (far.spring_pairs[2 * p] == i && far.spring_pairs[2 * p + 1] < j))) ++p;
    ASSERT_FALSE(p < far.spring_pairs.size() / 2 && far.spring_pairs[2 * p] == i && far.spring_pairs[2 * p + 1] == j);
    far.spring_pairs.insert(far.spring_pairs.begin() + 2 * p, {i, j});
    far.springs.insert(far.springs.begin() + 3 * p, {1e-6, 0, 0});
  }
  for (const EngineState* bad : {&unordered, &far}) {
    Engine b(config(), materials(), {spec});
    b.run(300);
    const EngineState before = b.save();
    EXPECT_THROW(b.restore(*bad), std::invalid_argument);
    EXPECT_TRUE(test::same_bits(b.save(), before)) << "the refused state changed the engine";
    Engine ref(config(), materials(), {spec});
    ref.run(300 + M);
    b.run(M);
    EXPECT_TRUE(test::same_bits(b.save(), ref.save())) << "the engine does not go on as before the refusal";
  }
}

}  // namespace
}  // namespace segforce
