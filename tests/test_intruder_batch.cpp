// Phase B of a campaign batch (host/run/intruder.cpp measure_intruders) does no per-member device
// work in its step loop: the kernel launches, View allocations and deep copies of the loop are
// the same for a batch of 2 and of 8 members. On a GPU each of them costs ~10-100 us whatever
// its size, so anything per member costs S times that per step (with S = 164 members, more than
// the step itself); on the CPU they are counted (bench/kokkos_counts.hpp), which a CPU run can
// check in seconds although it does not feel their cost. (A host backend does not see the mirror
// allocations and mirror copies a GPU would make, but per-member work also launches kernels or
// allocates device Views, which it does see.)
//
// Why the difference must be exactly 0: the members are copies of one tiny member on one bed,
// so every system of both batches has the same trajectory (the engine's systems are independent),
// the neighbour rebuilds (the largest displacement over the systems) fall on the same steps, all
// members take their samples, shell counts and profiles on the same steps and stop together.
// Counts that depend on the batch can then only come from work done per member or per system.
//
// Cost: one phase A of the tiny bed and 2 x 1688 steps of 2 and 8 members, ~4 s at 1 thread.
#include "bench/kokkos_counts.hpp"
#include "host/case/reader.hpp"
#include "host/run/intruder.hpp"
#include "host/run/progress.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

namespace {

using namespace segforce;

struct LoopCounts {
  KokkosCounts counts;  // from the first after_step to the last
  long steps = 0;
  std::size_t shell_samples = 0;  // contact-ratio samples of member 0 (the shell counts ran)
  std::vector<double> z0_series;  // member 0's height series
};

LoopCounts count_phase_b(const IntruderCase& c, const ShearedBed& bed, std::size_t S) {
  const std::vector<const IntruderCase*> cases(S, &c);
  const std::vector<const ShearedBed*> beds(S, &bed);
  Progress progress(c.measure_time, 0, false);
  LoopCounts out;
  KokkosCounter counter;
  KokkosCounts first;
  long first_step = -1;
  PhaseHooks hooks;
  hooks.after_step = [&](const Engine&, long step, double, const PhaseHooks::Save&) {
    if (first_step < 0) {
      first = counter.counts();
      first_step = step;
    }
    out.counts = counter.counts() - first;
    out.steps = step - first_step;
  };
  const IntruderDone done = [&](std::size_t k, const IntruderResult& r, const IntruderSeries& s) {
    EXPECT_TRUE(r.error.empty()) << r.error;
    if (k != 0) return;
    out.shell_samples = s.contact_ratio.size();
    out.z0_series = s.z;
  };
  measure_intruders(cases, beds, progress, done, hooks);
  return out;
}

TEST(IntruderBatch, PhaseBStepLaunchesAllocationsAndCopiesDoNotGrowWithTheBatch) {
  // The campaign tests' tiny cell (6 x 6 x 8 d, ~310 spheres, R = 2): 0.03 s of measurement with
  // a sample every 1 ms gives 30 samples, so shell counts and profiles (every 10th sample) run 3 times.
  CaseReader reader = CaseReader::from_string(
      "[run]\nsettle_time = 0.1\nshear_time = 0.1\nprogress = false\n"
      "[bed]\nlength = 6\nwidth = 6\nheight = 8\nseed = 1\n"
      "[intruder]\nsettle_in_time = 0\nmeasure_time = 0.03\nmin_time = 0\ntarget_rel_error = 0\n",
      "batch_launches");
  const IntruderCase c = read_intruder_case(reader);
  Progress progress_a(1, 0, false);
  const std::vector<ShearedBed> bed = shear_beds({c.shear}, progress_a);
  ASSERT_TRUE(bed[0].error.empty()) << bed[0].error;

  const LoopCounts two = count_phase_b(c, bed[0], 2);
  const LoopCounts eight = count_phase_b(c, bed[0], 8);
  ASSERT_GT(two.steps, 0);
  ASSERT_EQ(two.steps, eight.steps);
  ASSERT_GE(two.shell_samples, 2u);  // the every-10th-sample branch ran
  EXPECT_EQ(two.shell_samples, eight.shell_samples);
  EXPECT_EQ(two.z0_series, eight.z0_series);  // member 0's trajectory, bit for bit
  const double n = static_cast<double>(two.steps);
  std::printf("[batch] %ld steps; per step, S = 2: %.3f launches, %.3f allocations, %.3f deep copies; "
              "S = 8: %.3f, %.3f, %.3f\n",
              two.steps, two.counts.launches / n, two.counts.allocations / n, two.counts.deep_copies / n,
              eight.counts.launches / n, eight.counts.allocations / n, eight.counts.deep_copies / n);
  EXPECT_GT(two.counts.launches, 0);
  EXPECT_EQ(eight.counts.launches, two.counts.launches);
  EXPECT_EQ(eight.counts.allocations, two.counts.allocations);
  EXPECT_EQ(eight.counts.deep_copies, two.counts.deep_copies);
}

// Repacking (IntruderCase::repack_below): phase B rebuilds its engine without the systems of the
// members that have finished. Reference: the engine's systems are independent (a system's
// trajectory does not change by one bit with its batch; Batch tests of the engine), and the
// rebuilt engine continues from the saved state bitwise (Engine::restore, Restart tests). So
// every member's results and series must be identical with repacks after each finish and with
// none, and the repacked run must step fewer particles.
struct PhaseBRun {
  std::vector<IntruderResult> results;
  std::vector<IntruderSeries> series;
  PhaseBStats stats;
};

PhaseBRun run_members(const std::vector<IntruderCase>& cs, const std::vector<const ShearedBed*>& beds) {
  std::vector<const IntruderCase*> cases;
  for (const IntruderCase& c : cs) cases.push_back(&c);
  Progress progress(1, 0, false);
  PhaseBRun out;
  out.results.resize(cs.size());
  out.series.resize(cs.size());
  std::vector<int> done_count(cs.size(), 0);
  const IntruderDone done = [&](std::size_t k, const IntruderResult& r, const IntruderSeries& s) {
    ++done_count[k];
    out.results[k] = r;
    out.series[k] = s;
  };
  measure_intruders(cases, beds, progress, done, {}, &out.stats);
  for (std::size_t k = 0; k < cs.size(); ++k) EXPECT_EQ(done_count[k], 1) << "member " << k;
  return out;
}

PhaseBRun run_members(const std::vector<IntruderCase>& cs, const ShearedBed& bed) {
  return run_members(cs, std::vector<const ShearedBed*>(cs.size(), &bed));
}

// Every member of two runs of the same members: no error, and the same result and series bits.
void expect_same_results(const PhaseBRun& a, const PhaseBRun& b) {
  ASSERT_EQ(a.results.size(), b.results.size());
  for (std::size_t k = 0; k < a.results.size(); ++k) {
    SCOPED_TRACE("member " + std::to_string(k));
    ASSERT_TRUE(a.results[k].error.empty()) << a.results[k].error;
    ASSERT_TRUE(b.results[k].error.empty()) << b.results[k].error;
    EXPECT_EQ(a.results[k].force, b.results[k].force);
    EXPECT_EQ(a.results[k].z_eq, b.results[k].z_eq);
    EXPECT_EQ(a.results[k].measured_time, b.results[k].measured_time);
    EXPECT_EQ(a.series[k].z, b.series[k].z);
    EXPECT_EQ(a.series[k].wall_height, b.series[k].wall_height);
    EXPECT_EQ(a.series[k].contact_ratio, b.series[k].contact_ratio);
  }
}

IntruderCase repack_member(double measure, double density_ratio, double size_ratio, double repack) {
  CaseReader reader = CaseReader::from_string(
      "[run]\nsettle_time = 0.1\nshear_time = 0.1\nprogress = false\n"
      "[bed]\nlength = 6\nwidth = 6\nheight = 8\nseed = 1\n"
      "[intruder]\nsettle_in_time = 0.005\nmin_time = 0\ntarget_rel_error = 0\nmeasure_time = " +
          std::to_string(measure) + "\ndensity_ratio = " + std::to_string(density_ratio) +
          "\nsize_ratio = " + std::to_string(size_ratio) + "\nrepack_below = " + std::to_string(repack) + "\n",
      "repack");
  return read_intruder_case(reader);
}

TEST(IntruderBatch, RepackingFinishedMembersAwayChangesNoResultBitwise) {
  const IntruderCase base = repack_member(0.01, 1, 2, 0);
  Progress progress_a(1, 0, false);
  const std::vector<ShearedBed> bed = shear_beds({base.shear}, progress_a);
  ASSERT_TRUE(bed[0].error.empty()) << bed[0].error;
  // Three members that finish one after the other (0.03, 0.01, 0.02 s): repack_below = 1 repacks
  // after each of the first two finishes; 0 never does.
  std::vector<IntruderCase> never, always;
  const double measure[3] = {0.03, 0.01, 0.02}, rho[3] = {1, 2, 1.5}, size[3] = {2, 1.5, 1};
  for (int k = 0; k < 3; ++k) {
    never.push_back(repack_member(measure[k], rho[k], size[k], 0));
    always.push_back(repack_member(measure[k], rho[k], size[k], 1));
  }
  const PhaseBRun a = run_members(never, bed[0]);
  const PhaseBRun b = run_members(always, bed[0]);
  EXPECT_EQ(a.stats.repacks, 0);
  EXPECT_EQ(b.stats.repacks, 2);
  EXPECT_EQ(a.stats.steps, b.stats.steps);
  EXPECT_LT(b.stats.particle_steps, 0.8 * a.stats.particle_steps);
  for (int k = 0; k < 3; ++k) {
    SCOPED_TRACE("member " + std::to_string(k));
    const IntruderResult &ra = a.results[k], &rb = b.results[k];
    ASSERT_TRUE(ra.error.empty()) << ra.error;
    ASSERT_TRUE(rb.error.empty()) << rb.error;
    EXPECT_EQ(ra.measured_time, rb.measured_time);
    EXPECT_NEAR(ra.measured_time, measure[k], 1e-3);
    EXPECT_EQ(ra.force, rb.force);
    EXPECT_EQ(ra.force_err, rb.force_err);
    EXPECT_EQ(ra.z_eq, rb.z_eq);
    EXPECT_NE(ra.force, 0.0);
    const IntruderSeries &sa = a.series[k], &sb = b.series[k];
    ASSERT_GT(sa.z.size(), 5u);
    EXPECT_EQ(sa.time, sb.time);
    EXPECT_EQ(sa.z, sb.z);
    EXPECT_EQ(sa.wall_height, sb.wall_height);
    EXPECT_EQ(sa.contact_ratio, sb.contact_ratio);
    EXPECT_EQ(sa.lag_intruder, sb.lag_intruder);
    EXPECT_EQ(sa.lag_bed, sb.lag_bed);
  }
}

// PhaseBStats::particle_steps (the campaign log's phase-B rate divides it by the wall time) must
// count the spheres the engine really stepped. Reference: each member run alone, whose engine
// holds its one system: n_k = particle_steps / steps must be a whole number of spheres, and it
// finishes after steps_k. Three together without repacks step n_0 + n_1 + n_2 spheres every step
// until the last finishes; with a repack after each finish, member k's spheres are stepped for
// steps_k steps only.
TEST(IntruderBatch, PhaseBCountsTheParticleStepsItsEngineRan) {
  Progress progress_a(1, 0, false);
  const std::vector<ShearedBed> bed = shear_beds({repack_member(0.01, 1, 2, 0).shear}, progress_a);
  ASSERT_TRUE(bed[0].error.empty()) << bed[0].error;
  const double measure[3] = {0.02, 0.01, 0.015}, rho[3] = {1, 2, 1.5}, size[3] = {2, 1.5, 1};
  std::vector<IntruderCase> never, always;
  double n[3];
  long steps[3];
  for (int k = 0; k < 3; ++k) {
    never.push_back(repack_member(measure[k], rho[k], size[k], 0));
    always.push_back(repack_member(measure[k], rho[k], size[k], 1));
    const PhaseBRun alone = run_members({never.back()}, bed[0]);
    ASSERT_TRUE(alone.results[0].error.empty()) << alone.results[0].error;
    ASSERT_GT(alone.stats.steps, 0);
    steps[k] = alone.stats.steps;
    n[k] = alone.stats.particle_steps / static_cast<double>(steps[k]);
    EXPECT_EQ(n[k], std::floor(n[k])) << "member " << k << ": not a whole number of spheres";
    EXPECT_GT(n[k], 200) << "member " << k;
  }
  EXPECT_LT(steps[1], steps[2]);
  EXPECT_LT(steps[2], steps[0]);
  const PhaseBRun a = run_members(never, bed[0]);
  EXPECT_EQ(a.stats.steps, steps[0]);
  EXPECT_EQ(a.stats.particle_steps, (n[0] + n[1] + n[2]) * static_cast<double>(steps[0]));
  const PhaseBRun b = run_members(always, bed[0]);
  EXPECT_EQ(b.stats.repacks, 2);
  EXPECT_EQ(b.stats.particle_steps, n[0] * steps[0] + n[1] * steps[1] + n[2] * steps[2]);
}

// numerics.skin_follows_dt in a batch of three bed densities (1250, 2500 and 5000 kg/m^3: dt grows
// with sqrt(rho)): with it the 5000 member's system gets a skin 1.41 times the case's, the others
// (rho = 2500 holds the most spheres: the reference; 1250, a smaller dt) the case's own, and the
// batch rebuilds less often than with one skin for all, which the denser bed's larger steps set.
// The dense member measures longest, so that its system is carried, skin and all, through the
// repacks that drop the others as they finish. Reference: the batch with one skin
// (skin_follows_dt = false); the trajectories do not depend on the skins, so every result and
// series is the same bit for bit.
TEST(IntruderBatch, SkinsThatFollowTheTimeStepRebuildLessWithTheSameResults) {
  const auto member = [](double rho, double size, double measure, bool follow) {
    CaseReader reader = CaseReader::from_string(
        "[run]\nsettle_time = 0.1\nshear_time = 0.1\nprogress = false\n"
        "[bed]\nlength = 6\nwidth = 6\nheight = 8\nseed = 1\ndensity = " + std::to_string(rho) +
            "\n[numerics]\nskin_follows_dt = " + (follow ? "true" : "false") +
            "\n[intruder]\nsettle_in_time = 0.005\nmin_time = 0\ntarget_rel_error = 0\nmeasure_time = " +
            std::to_string(measure) + "\nsize_ratio = " + std::to_string(size) + "\n",
        "follow_dt");
    return read_intruder_case(reader);
  };
  const IntruderCase light = member(1250, 2, 0.03, true), mid = member(2500, 2, 0.04, true),
                     dense = member(5000, 2, 0.08, true);
  ASSERT_NEAR(dense.shear.dt / mid.shear.dt, std::sqrt(2.0), 1e-12);
  ASSERT_NEAR(mid.shear.dt / light.shear.dt, std::sqrt(2.0), 1e-12);
  Progress pa(1, 0, false), pb(1, 0, false), pc(1, 0, false);
  const std::vector<ShearedBed> bl = shear_beds({light.shear}, pa), bm = shear_beds({mid.shear}, pb),
                                bd = shear_beds({dense.shear}, pc);
  ASSERT_TRUE(bl[0].error.empty() && bm[0].error.empty() && bd[0].error.empty());
  const std::vector<const ShearedBed*> beds = {&bm[0], &bm[0], &bd[0], &bl[0]};
  const auto members = [&](bool follow) {
    return std::vector<IntruderCase>{member(2500, 2, 0.04, follow), member(2500, 1.5, 0.04, follow),
                                     member(5000, 2, 0.08, follow), member(1250, 2, 0.03, follow)};
  };
  const PhaseBRun a = run_members(members(false), beds), b = run_members(members(true), beds);
  EXPECT_EQ(a.stats.steps, b.stats.steps);
  EXPECT_GE(b.stats.repacks, 1);
  EXPECT_EQ(a.stats.repacks, b.stats.repacks);
  EXPECT_LT(b.stats.rebuilds, a.stats.rebuilds);
  std::printf("[ info ] rebuilds: %ld with one skin, %ld with skins that follow dt (%ld steps, %d repacks)\n",
              a.stats.rebuilds, b.stats.rebuilds, a.stats.steps, a.stats.repacks);
  expect_same_results(a, b);
}

// n spheres of radius 0.01 m, apart (0.025 m in x and y, 0.1 m in z), in a box of box x box x 1 m,
// stepping with dt: a system for pace_skins.
SystemSpec spaced_system(double dt, int n, double box = 1) {
  SystemSpec s;
  s.dt = dt;
  s.len[0] = s.len[1] = box;
  s.len[2] = 1;
  for (int k = 0; k < n; ++k) {
    ParticleSpec p;
    p.x = Vec3(0.01 + 0.025 * (k % 2), 0.01 + 0.025 * ((k / 2) % 2), 0.05 + 0.1 * (k / 4));
    p.radius = 0.01;
    p.density = 2500;
    s.particles.push_back(p);
  }
  return s;
}

// pace_skins' rule (reference: worked by hand). The time step of the most spheres is the
// reference (ties: the smaller); a system of a larger dt gets the engine's skin x dt_s / dt_ref,
// capped where its box would refuse it (largest_skin), never below the engine's; the others the
// engine's; one time step leaves every skin alone.
TEST(IntruderBatch, PaceSkinsScalesEachSystemsSkinByItsTimeStep) {
  const auto system = spaced_system;
  EngineConfig cfg;
  cfg.dt = 1e-5;
  cfg.skin = 0.002;
  std::vector<SystemSpec> specs = {system(1e-5, 10, 1), system(2e-5, 4, 1), system(0.5e-5, 4, 1), system(0, 3, 1)};
  pace_skins(specs, cfg);
  EXPECT_DOUBLE_EQ(specs[0].skin, 0.002);
  EXPECT_DOUBLE_EQ(specs[1].skin, 0.004);
  EXPECT_DOUBLE_EQ(specs[2].skin, 0.002);  // a smaller dt: the engine's
  EXPECT_DOUBLE_EQ(specs[3].skin, 0.002);  // dt 0: the engine's, the reference
  // Ties: the smaller dt is the reference.
  std::vector<SystemSpec> tie = {system(2e-5, 5, 1), system(1e-5, 5, 1)};
  pace_skins(tie, cfg);
  EXPECT_DOUBLE_EQ(tie[0].skin, 0.004);
  EXPECT_DOUBLE_EQ(tie[1].skin, 0.002);
  // A box of 0.065 m: 3 cells of 2 r + skin allow a skin below 0.065 / 3 - 0.02 = 0.00167, and
  // the periodic image below 0.0325 - 0.02 = 0.0125: the skin of 0.004 is capped at the cell
  // bound, under the engine's 0.002, so the system keeps the engine's.
  std::vector<SystemSpec> capped = {system(1e-5, 10, 1), system(2e-5, 4, 0.065)};
  pace_skins(capped, cfg);
  EXPECT_DOUBLE_EQ(capped[1].skin, 0.002);
  std::vector<SystemSpec> roomy = {system(1e-5, 10, 1), system(3e-5, 4, 0.07)};
  pace_skins(roomy, cfg);  // 0.07 / 3 - 0.02 = 0.00333: between 0.002 and the wanted 0.006
  EXPECT_NEAR(roomy[1].skin, 0.07 / 3 - 0.02, 1e-9);
  EXPECT_LE(roomy[1].skin, largest_skin(roomy[1], cfg.large_ratio));
  EXPECT_NO_THROW(Engine(cfg, MaterialTable({Material{}}), {roomy[1]}));
  SystemSpec over = roomy[1];  // just above the bound: fewer than 3 cells along x and y
  over.skin = (0.07 / 3 - 0.02) * (1 + 1e-6);
  EXPECT_THROW(Engine(cfg, MaterialTable({Material{}}), {over}), std::invalid_argument);
  std::vector<SystemSpec> one = {system(1e-5, 10, 1), system(1e-5, 4, 1)};
  pace_skins(one, cfg);
  EXPECT_EQ(one[0].skin, 0.0);
  EXPECT_EQ(one[1].skin, 0.0);
}

// The lids' speeds in pace_skins (numerics.skin_speed_exponent; reference: worked by hand). The pace
// is dt u^a; the pace of the most spheres is the reference; a faster lid's system gets the
// engine's skin x (dt_s / dt_ref) (u_s / u_ref)^a, a slower one the engine's. No speeds, the
// exponent 0 or a lid at rest: dt alone. Speeds must be one per system.
TEST(IntruderBatch, PaceSkinsScalesBySpeedToTheExponent) {
  EngineConfig cfg;
  cfg.dt = 1e-5;
  cfg.skin = 0.002;
  const std::vector<SystemSpec> base = {spaced_system(1e-5, 10), spaced_system(1e-5, 4), spaced_system(1e-5, 4),
                                        spaced_system(2e-5, 4), spaced_system(1e-5, 4)};
  const std::vector<double> u = {1.5, 6.0, 3.0, 1.5, 0.75};
  std::vector<SystemSpec> specs = base;
  pace_skins(specs, cfg, u, 2.0 / 3.0);
  EXPECT_DOUBLE_EQ(specs[0].skin, 0.002);                // the reference: 10 spheres at 1.5 m/s
  EXPECT_NEAR(specs[1].skin, 0.002 * 2.519842, 1e-8);   // 4^(2/3)
  EXPECT_NEAR(specs[2].skin, 0.002 * 1.587401, 1e-8);   // 2^(2/3)
  EXPECT_DOUBLE_EQ(specs[3].skin, 0.004);                // twice the dt at the reference's speed
  EXPECT_DOUBLE_EQ(specs[4].skin, 0.002);                // a slower lid: the engine's
  std::vector<SystemSpec> linear = base;
  pace_skins(linear, cfg, u, 1.0);
  EXPECT_NEAR(linear[1].skin, 0.008, 1e-15);
  EXPECT_NEAR(linear[2].skin, 0.004, 1e-15);
  for (const double a : {0.0, 2.0 / 3.0}) {
    std::vector<SystemSpec> dt_only = base;
    pace_skins(dt_only, cfg, a == 0 ? u : std::vector<double>{1.5, 6.0, 0.0, 1.5, 0.75}, a);
    EXPECT_DOUBLE_EQ(dt_only[0].skin, 0.002) << a;
    EXPECT_DOUBLE_EQ(dt_only[1].skin, 0.002) << a;
    EXPECT_DOUBLE_EQ(dt_only[3].skin, 0.004) << a;
  }
  // Speeds make a pace class of their own even at one dt; the most spheres may be the fast ones.
  std::vector<SystemSpec> fast_most = {spaced_system(1e-5, 3), spaced_system(1e-5, 8)};
  pace_skins(fast_most, cfg, {1.5, 3.0}, 1.0);
  EXPECT_DOUBLE_EQ(fast_most[0].skin, 0.002);
  EXPECT_DOUBLE_EQ(fast_most[1].skin, 0.002);
  std::vector<SystemSpec> wrong = base;
  EXPECT_THROW(pace_skins(wrong, cfg, {1.5, 3.0}, 1.0), std::invalid_argument);
}

// numerics.skin_speed_exponent in a batch of one bed density and two lid speeds (gammadot 10 and
// 40 1/s in a 8 d high cell: lids at 0.4 and 1.6 m/s), as --batch-speed-ratio puts them together:
// with the exponent 2/3 the fast lid's system gets 4^(2/3) = 2.5 times the case's skin, the two
// slow ones (the most spheres: the reference) the case's. Reference: the same batch with the
// exponent 0 (skins by dt alone, which here is one); the trajectories do not depend on the skins,
// so every result and series is the same bit for bit, and the batch rebuilds less often. The same
// for the two beds in one phase-A engine, except with hooks (a run that checkpoints), which keeps
// the case's skin: the exponent 0's rebuilds.
TEST(IntruderBatch, SkinsThatFollowTheLidsSpeedRebuildLessWithTheSameResults) {
  const auto member = [](double gammadot, double size, double exponent) {
    CaseReader reader = CaseReader::from_string(
        "[run]\nsettle_time = 0.1\nshear_time = 0.1\nprogress = false\n"
        "[bed]\nlength = 6\nwidth = 6\nheight = 8\nseed = 1\n[shear]\ngammadot = " + std::to_string(gammadot) +
            "\n[numerics]\nskin_speed_exponent = " + std::to_string(exponent) +
            "\n[intruder]\nsettle_in_time = 0.005\nmin_time = 0\ntarget_rel_error = 0\nmeasure_time = 0.04\n"
            "size_ratio = " + std::to_string(size) + "\n",
        "follow_speed");
    return read_intruder_case(reader);
  };
  const IntruderCase slow = member(10, 2, 2.0 / 3.0), fast = member(40, 2, 2.0 / 3.0);
  ASSERT_EQ(slow.shear.dt, fast.shear.dt);
  Progress pa(1, 0, false), pb(1, 0, false);
  const std::vector<ShearedBed> bs = shear_beds({slow.shear}, pa), bf = shear_beds({fast.shear}, pb);
  ASSERT_TRUE(bs[0].error.empty() && bf[0].error.empty());
  const std::vector<const ShearedBed*> beds = {&bs[0], &bs[0], &bf[0]};
  const auto members = [&](double exponent) {
    return std::vector<IntruderCase>{member(10, 2, exponent), member(10, 1.5, exponent), member(40, 2, exponent)};
  };
  const PhaseBRun a = run_members(members(0), beds), b = run_members(members(2.0 / 3.0), beds);
  EXPECT_EQ(a.stats.steps, b.stats.steps);
  EXPECT_LT(b.stats.rebuilds, a.stats.rebuilds);
  std::printf("[ info ] rebuilds: %ld with skins by dt alone, %ld with skins that follow the lids' speeds (%ld steps)\n",
              a.stats.rebuilds, b.stats.rebuilds, a.stats.steps);
  expect_same_results(a, b);
  // Phase A likewise: both beds in one engine (shear_beds, as a campaign's phase-A group), the
  // exponent 0 against 2/3: fewer rebuilds, every bed's state and servo the same bits.
  const auto beds_together = [&](double exponent, long* rebuilds) {
    Progress p(1, 0, false);
    return shear_beds({member(10, 2, exponent).shear, member(40, 2, exponent).shear}, p, {}, rebuilds);
  };
  long ra = 0, rb = 0;
  const std::vector<ShearedBed> ba = beds_together(0, &ra), bb = beds_together(2.0 / 3.0, &rb);
  EXPECT_LT(rb, ra);
  // With hooks (a run that checkpoints) the case's skin stays: the rebuilds of the exponent 0.
  {
    PhaseHooks hooks;
    hooks.start = [](const Engine&) {};
    Progress p(1, 0, false);
    long rh = 0;
    shear_beds({member(10, 2, 2.0 / 3.0).shear, member(40, 2, 2.0 / 3.0).shear}, p, hooks, &rh);
    EXPECT_EQ(rh, ra);
  }
  std::printf("[ info ] phase A rebuilds: %ld with one skin, %ld with skins that follow the lids' speeds\n", ra, rb);
  for (std::size_t s = 0; s < 2; ++s) {
    ASSERT_TRUE(ba[s].error.empty() && bb[s].error.empty()) << ba[s].error << bb[s].error;
    EXPECT_EQ(ba[s].z_wall, bb[s].z_wall) << s;
    EXPECT_EQ(ba[s].vz_wall, bb[s].vz_wall) << s;
    EXPECT_EQ(ba[s].phi.mean, bb[s].phi.mean) << s;
    ASSERT_EQ(ba[s].state.size(), bb[s].state.size());
    for (std::size_t k = 0; k < ba[s].state.size(); ++k)
      ASSERT_TRUE(std::memcmp(&ba[s].state[k].x, &bb[s].state[k].x, sizeof(Vec3)) == 0 &&
                  std::memcmp(&ba[s].state[k].v, &bb[s].state[k].v, sizeof(Vec3)) == 0)
          << "bed " << s << ", particle " << k;
    EXPECT_EQ(ba[s].cell.spec.skin, bb[s].cell.spec.skin) << "the bed's own spec keeps the case's skin";
  }
}

}  // namespace

namespace {

// A run with checkpoints (PhaseHooks) counts its clock in steps of one time step, so phase B
// refuses members of different time steps there, before it touches a bed; without hooks (a
// campaign batch) they share the engine (CampaignRun tests). Reference: the bed density sets dt
// (a fraction of the Rayleigh time, which grows with sqrt(rho)).
TEST(IntruderBatch, ARunWithCheckpointsRefusesMembersOfDifferentTimeSteps) {
  const auto member = [](double rho) {
    CaseReader reader = CaseReader::from_string(
        "[run]\nsettle_time = 0.1\nshear_time = 0.1\nprogress = false\n"
        "[bed]\nlength = 6\nwidth = 6\nheight = 8\nseed = 1\ndensity = " + std::to_string(rho) + "\n",
        "dt_hooks");
    return read_intruder_case(reader);
  };
  const IntruderCase a = member(2500), b = member(1250);
  ASSERT_NE(a.shear.dt, b.shear.dt);
  const ShearedBed bed;  // not reached
  Progress progress(1, 0, false);
  PhaseHooks hooks;
  hooks.after_step = [](const Engine&, long, double, const PhaseHooks::Save&) {};
  try {
    measure_intruders({&a, &b}, {&bed, &bed}, progress, {}, hooks);
    ADD_FAILURE() << "no error";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("needs one time step and the same phase-A steps"), std::string::npos) << e.what();
  }
}

}  // namespace
