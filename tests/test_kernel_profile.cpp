// `segforce --profile` (host/run/kernel_profile.hpp): the per-kernel table must count what the
// engine really launched and must not claim more time than went by.
//
// References: the engine's own counters (one contact-force launch per step, Engine::rebuild_count
// for the rebuild region), and the wall clock (the fenced kernel times are disjoint intervals of
// it, so their sum cannot exceed it).
#include "host/run/kernel_profile.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <chrono>
#include <stdexcept>

namespace segforce {
namespace {

TEST(KernelProfile, CountsTheEnginesLaunchesAndRebuildsWithinTheWallTime) {
  EngineConfig cfg;
  cfg.dt = 5e-6;  // the falling spheres (up to 0.5 m/s) cross half the skin in ~100 steps
  cfg.force_scheme = ForceScheme::gather;  // one kernel per step, named segforce::compute_forces
  const MaterialTable mats({Material{5e7, 0.4, 0.8, 0.5}});
  Engine e(cfg, mats, {test::random_pile(6, 5, 3, 1.15, 0.1, 3, 8)});
  e.run(5);  // set-up launches outside the profile
  const long rebuilds0 = e.rebuild_count();
  const auto t0 = std::chrono::steady_clock::now();
  double wall = 0;
  {
    KernelProfile profile;
    EXPECT_THROW(KernelProfile second, std::logic_error);
    const long steps = 400, inner = 150;
    {
      ProfileRegion phase("test::phase");  // an outermost region, with the rebuild region inside
      e.run(inner);
      e.force_rebuild();
    }
    e.run(steps - inner);
    e.force_rebuild();
    const auto& k = profile.kernels();
    ASSERT_TRUE(k.count("segforce::compute_forces"));
    EXPECT_EQ(k.at("segforce::compute_forces").count, steps);
    const auto& regions = profile.regions();
    ASSERT_TRUE(regions.count("segforce::Engine::rebuild"));
    EXPECT_EQ(regions.at("segforce::Engine::rebuild").count, e.rebuild_count() - rebuilds0);
    EXPECT_GE(e.rebuild_count() - rebuilds0, 1);
    double sum = profile.copies().seconds;
    for (const auto& [name, entry] : k) {
      EXPECT_GT(entry.count, 0) << name;
      EXPECT_GE(entry.seconds, 0) << name;
      sum += entry.seconds;
    }
    // The profile's clock is read first: it started after t0, so it has run no longer than
    // `wall` read after it (read the other way round, the two reads' gap can exceed the time
    // the profile took to start, and the test failed by 0.1 us in a CI run).
    const double profiled = profile.wall_seconds();
    wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    EXPECT_GT(sum, 0);
    EXPECT_LE(sum, wall);
    EXPECT_LE(profiled, wall);
    const std::string text = profile.report(3);
    EXPECT_NE(text.find("segforce::compute_forces"), std::string::npos) << text;
    EXPECT_NE(text.find("more kernels"), std::string::npos) << text;
    EXPECT_NE(text.find("region segforce::Engine::rebuild"), std::string::npos) << text;
    // The kernels of an outermost region: its own launches only, never those outside it, with
    // those of the regions inside it (the rebuild's neighbour build in the phase). A rebuild
    // outside the phase is an outermost region of its own, which holds no force launch.
    const auto within = profile.kernels_within("test::phase");
    ASSERT_TRUE(within.count("segforce::compute_forces"));
    EXPECT_EQ(within.at("segforce::compute_forces").count, inner);
    EXPECT_LE(within.at("segforce::compute_forces").seconds, k.at("segforce::compute_forces").seconds);
    EXPECT_TRUE(within.count("segforce::build_neighbor_list::fill"));
    const auto rebuild_alone = profile.kernels_within("segforce::Engine::rebuild");
    EXPECT_TRUE(rebuild_alone.count("segforce::build_neighbor_list::fill"));
    EXPECT_FALSE(rebuild_alone.count("segforce::compute_forces"));
    // The per-phase tables: an outermost region's when it holds the given share of the wall (a
    // region's time lies within the profile's wall, so no region holds more than all of it).
    const std::string all_phases = profile.report(3, 0.0), no_phase = profile.report(3, 1.01);
    EXPECT_NE(all_phases.find("within region test::phase"), std::string::npos) << all_phases;
    EXPECT_EQ(no_phase.find("within region"), std::string::npos) << no_phase;
  }
  // Removed with the profile: a new one may be made, and it starts from nothing.
  KernelProfile again;
  EXPECT_TRUE(again.kernels().empty());
  e.run(1);
  EXPECT_EQ(again.kernels().at("segforce::compute_forces").count, 1);
}

// Every force scheme does the second half kick in its force kernels (Engine::step: kick() runs
// only when compute_forces did not kick): a step launches no separate kick kernel. Reference:
// the launches counted, kick_drift and the force kernel once per step, the kick kernel never.
TEST(KernelProfile, EveryForceSchemeKicksInItsForceKernels) {
  for (const ForceScheme scheme : {ForceScheme::gather, ForceScheme::pair_once, ForceScheme::sliced, ForceScheme::scatter}) {
    const char* name = force_scheme_name(scheme);
    EngineConfig cfg;
    cfg.dt = 5e-6;
    cfg.force_scheme = scheme;
    Engine e(cfg, MaterialTable({Material{5e7, 0.4, 0.8, 0.5}}), {test::random_pile(6, 5, 3, 1.15, 0.1, 3, 8)});
    e.run(2);
    KernelProfile profile;
    e.run(20);
    const auto& k = profile.kernels();
    const char* force = scheme == ForceScheme::pair_once ? "segforce::compute_forces::gather"
                        : scheme == ForceScheme::scatter ? "segforce::compute_forces::scatter"
                                                         : "segforce::compute_forces";
    ASSERT_TRUE(k.count(force)) << force;
    EXPECT_EQ(k.at(force).count, 20) << force;
    ASSERT_TRUE(k.count("segforce::kick_drift"));
    EXPECT_EQ(k.at("segforce::kick_drift").count, 20);
    EXPECT_FALSE(k.count("segforce::kick")) << name;
  }
}

}  // namespace
}  // namespace segforce
