// Bitwise determinism.
//
// References:
//  - thread count: the determinism probe (tests/determinism_probe.cpp) run with 1 and with 2
//    OpenMP threads must print the same hash of its final state;
//  - batching: each system of a batch against the same system run alone. By design
//    (kernels/particles.hpp, kernels/reductions.hpp) a system keeps its own index range, its
//    force sums run over key-ordered slots (ParticleState::okey) and its reductions over gid-ordered chunks that
//    start at the system's first gid, so nothing of the other systems (nor the batch's
//    rebuild schedule, which follows the fastest system) may change a single bit.
#include "host/io/checkpoint.hpp"
#include "host/run/kokkos_init.hpp"
#include "tests/restart_support.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <functional>
#include <random>
#include <string>
#include <vector>

namespace segforce {
namespace {

using test::sphere;

std::uint64_t bits(double v) {
  std::uint64_t b;
  std::memcpy(&b, &v, sizeof b);
  return b;
}

std::string run_probe(int threads) {
  const std::string cmd = "OMP_NUM_THREADS=" + std::to_string(threads) + " OMP_PROC_BIND=false '" +
                          std::string(SEGFORCE_PROBE) + "' 2>/dev/null";
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return "popen failed";
  std::string out;
  char buf[256];
  while (std::fgets(buf, sizeof buf, p)) out += buf;
  const int rc = pclose(p);
  if (rc != 0) return "exit status " + std::to_string(rc) + ": " + out;
  return out;
}

// Reference: the probe's hash at 1 thread. On a GPU backend OMP_NUM_THREADS does not reach the
// kernels, so there the same comparison checks that two runs agree bit for bit.
TEST(Determinism, ProbeHashIndependentOfThreadCount) {
  const std::string one = run_probe(1), two = run_probe(2);
  const std::string h1 = one.substr(0, one.find(' ')), h2 = two.substr(0, two.find(' '));
  ASSERT_EQ(h1.size(), 16u) << "unexpected probe output: " << one;
  ASSERT_EQ(h2.size(), 16u) << "unexpected probe output: " << two;
  if (std::string(ExecSpace::name()) == "OpenMP") {
    EXPECT_NE(one.find("threads=1"), std::string::npos) << one;
    EXPECT_NE(two.find("threads=2"), std::string::npos) << two;
  }
  std::printf("probe: %s", one.c_str());
  EXPECT_EQ(h1, h2) << "1 thread: " << one << "2 threads: " << two;
}

// System A: a pile on a frozen floor, d = 5 mm, plain gravity, random velocities.
SystemSpec pile_system() {
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<double> u(0, 1);
  const double d = 0.005;
  SystemSpec s = test::open_box(6 * d, 0, 5 * d);
  s.control.gravity[2] = -9.81;
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j)
      s.particles.push_back(sphere(Vec3(s.lo[0] + (i + 0.5) * d, s.lo[1] + (j + 0.5) * d, 0.5 * d), Vec3(), 0.5 * d,
                                   2500, FROZEN));
  for (int k = 0; k < 3; ++k)
    for (int i = 0; i < 5; ++i)
      for (int j = 0; j < 5; ++j)
        s.particles.push_back(sphere(Vec3(s.lo[0] + (i + 0.6 + 0.2 * u(rng)) * 1.15 * d,
                                          s.lo[1] + (j + 0.6 + 0.2 * u(rng)) * 1.15 * d, (1.6 + 1.1 * k) * d),
                                     Vec3(u(rng) - 0.5, u(rng) - 0.5, u(rng) - 0.5), 0.5 * d * (0.9 + 0.2 * u(rng)),
                                     2500));
  return s;
}

// System B: another box (not square, other origin), d = 4 mm, tilted stronger gravity, a
// frozen floor and an intruder of 4 bed radii (the large-particle search path).
SystemSpec intruder_system() {
  std::mt19937_64 rng(2);
  std::uniform_real_distribution<double> u(0, 1);
  const double d = 0.004;
  SystemSpec s;
  s.lo[0] = 0.3; s.lo[1] = -0.1; s.lo[2] = -0.01;
  s.len[0] = 8 * d; s.len[1] = 9 * d; s.len[2] = 8 * d;
  s.control.gravity[0] = 2.0;
  s.control.gravity[2] = -15.0;
  for (int i = 0; i < 8; ++i)
    for (int j = 0; j < 9; ++j)
      s.particles.push_back(sphere(Vec3(s.lo[0] + (i + 0.5) * d, s.lo[1] + (j + 0.5) * d, s.lo[2] + 0.5 * d), Vec3(),
                                   0.5 * d, 2500, FROZEN));
  for (int k = 0; k < 2; ++k)
    for (int i = 0; i < 7; ++i)
      for (int j = 0; j < 8; ++j)
        s.particles.push_back(sphere(Vec3(s.lo[0] + (i + 0.6 + 0.2 * u(rng)) * 1.12 * d,
                                          s.lo[1] + (j + 0.6 + 0.2 * u(rng)) * 1.12 * d, s.lo[2] + (1.6 + 1.1 * k) * d),
                                     Vec3(0.4 * (u(rng) - 0.5), 0.4 * (u(rng) - 0.5), 0), 0.5 * d * (0.9 + 0.2 * u(rng)),
                                     2500));
  s.particles.push_back(
      sphere(Vec3(s.lo[0] + 4 * d, s.lo[1] + 4.5 * d, s.lo[2] + 5.0 * d), Vec3(0.05, 0, -0.2), 2 * d, 2500));
  return s;
}

// System C: a gas without gravity, r = 1 mm, material 1 (softer), 90 spheres.
SystemSpec gas_system() {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(0, 1);
  std::normal_distribution<double> n(0, 0.3);
  const double r = 0.001, L = 12 * r;
  SystemSpec s;
  s.lo[0] = -1; s.lo[1] = 2; s.lo[2] = 0;
  s.len[0] = s.len[1] = s.len[2] = L;
  SystemGeometry g;
  g.len[0] = g.len[1] = L;
  while (s.particles.size() < 90) {
    const Vec3 x(s.lo[0] + u(rng) * L, s.lo[1] + u(rng) * L, u(rng) * L);
    const double ri = r * (0.9 + 0.2 * u(rng));
    bool ok = true;
    for (const ParticleSpec& q : s.particles)
      if (norm(minimum_image(g, x - q.x)) < ri + q.radius) ok = false;
    if (!ok) continue;
    ParticleSpec p = sphere(x, Vec3(n(rng), n(rng), n(rng)), ri, 2000, MOBILE, 1);
    p.w = Vec3(100 * n(rng), 100 * n(rng), 100 * n(rng));
    s.particles.push_back(p);
  }
  return s;
}

struct Snap {
  std::vector<double> xvw;  // 9 doubles per gid
};

Snap snap(const Engine& e, index_t s) {
  auto gid = Kokkos::create_mirror_view_and_copy(HostSpace(), e.state().gid);
  auto x = Kokkos::create_mirror_view_and_copy(HostSpace(), e.state().x);
  auto v = Kokkos::create_mirror_view_and_copy(HostSpace(), e.state().v);
  auto w = Kokkos::create_mirror_view_and_copy(HostSpace(), e.state().w);
  const SystemGeometry& g = e.geometry(s);
  Snap out;
  out.xvw.resize(9 * (g.end - g.begin));
  for (index_t i = g.begin; i < g.end; ++i) {
    const gid_t local = gid(i) - g.begin;  // gid relative to the system's first
    for (int a = 0; a < 3; ++a) {
      out.xvw[9 * local + a] = x(i, a);
      out.xvw[9 * local + 3 + a] = v(i, a);
      out.xvw[9 * local + 6 + a] = w(i, a);
    }
  }
  return out;
}

void expect_same_diagnostics(const Diagnostics& a, const Diagnostics& b, const std::string& what) {
  EXPECT_EQ(bits(a.kinetic_translational), bits(b.kinetic_translational)) << what;
  EXPECT_EQ(bits(a.kinetic_rotational), bits(b.kinetic_rotational)) << what;
  EXPECT_EQ(bits(a.elastic), bits(b.elastic)) << what;
  EXPECT_EQ(bits(a.contacts), bits(b.contacts)) << what;
  EXPECT_EQ(bits(a.max_overlap_ratio), bits(b.max_overlap_ratio)) << what;
  for (int k = 0; k < 3; ++k) EXPECT_EQ(bits(a.momentum[k]), bits(b.momentum[k])) << what << " momentum " << k;
  EXPECT_EQ(bits(a.nonfinite_gid), bits(b.nonfinite_gid)) << what;
}

// System A with a tethered, stabilised sphere and a rigid lid of 25 spheres moving sideways and
// down (the lid's frame of the rebuild test, kernels/integrate.hpp).
SystemSpec lidded_pile_system() {
  SystemSpec p = pile_system();
  p.control.stab_inv_tau = 1 / 0.02;
  p.control.stab_gammadot = 10;
  p.control.tether_k = 50;
  p.control.tether_z0 = 2.5 * 0.005;
  p.particles[40].flags = FLAG_TETHERED;
  p.control.rigid_velocity[0] = 0.05;
  p.control.rigid_velocity[2] = -0.02;
  for (int i = 0; i < 5; ++i)
    for (int j = 0; j < 5; ++j)
      p.particles.push_back(
          sphere(Vec3(p.lo[0] + (i + 0.6) * 1.15 * 0.005, p.lo[1] + (j + 0.6) * 1.15 * 0.005, 4.6 * 0.005), Vec3(),
                 0.0025, 2500, RIGID));
  return p;
}

// Each system's stress and momentum profile in 6 slabs of its box (the virial reads the
// tangential force of both sides of every contact, and the law's synchronised split uses dt).
std::vector<double> slab_profiles(const Engine& e) {
  const index_t S = e.nsystems();
  constexpr int nslab = 6;
  Kokkos::View<ProfileSpec*, MemSpace> spec("spec", S);
  auto h = Kokkos::create_mirror_view(spec);
  for (index_t s = 0; s < S; ++s) h(s) = ProfileSpec{e.geometry(s).lo[2], e.geometry(s).len[2] / nslab};
  Kokkos::deep_copy(spec, h);
  ProfileView acc("acc", S, nslab, profile::NCOL), scratch;
  e.accumulate_profiles(spec, acc, scratch);
  auto out = Kokkos::create_mirror_view_and_copy(Kokkos::HostSpace(), acc);
  // In system, slab, column order whatever the View's layout (a GPU's is LayoutLeft).
  std::vector<double> rows;
  for (index_t s = 0; s < S; ++s)
    for (int k = 0; k < nslab; ++k)
      for (int c = 0; c < profile::NCOL; ++c) rows.push_back(out(s, k, c));
  return rows;
}

// Systems of different time steps in one engine (SystemSpec::dt), with both force schemes.
// Reference: each system run alone in an engine whose one time step is that system's
// (EngineConfig::dt). Every kernel that uses dt (the kicks and the drift, the rigid lid's frame
// shift, the law's synchronised split and spring advance, the pair-once fused kick, the
// profiles' virial) must take the particle's own system's: one that took another system's
// changes that system's trajectory at its first step. Each system's clock is its own.
TEST(Determinism, SystemsOfDifferentTimeStepsInOneBatchEqualEachAloneBitwise) {
  // The lidded pile (rigid lid, tether, stabilising force) is not system 0, so that code reading
  // system 0's dt or geometry in their paths fails too.
  std::vector<SystemSpec> specs = {intruder_system(), lidded_pile_system(), gas_system()};
  const double dts[3] = {1e-5, 0.7e-5, 1.3e-5};
  const MaterialTable mats({Material{5e7, 0.4, 0.8, 0.5}, Material{5e6, 0.3, 0.7, 0.3}});
  for (const ForceScheme scheme : {ForceScheme::gather, ForceScheme::pair_once, ForceScheme::sliced, ForceScheme::scatter}) {
    SCOPED_TRACE(force_scheme_name(scheme));
    EngineConfig cfg;
    cfg.dt = 1e-3;  // used by no system of the batch (each has its own)
    cfg.skin = 2e-4;
    cfg.force_scheme = scheme;
    std::vector<SystemSpec> own = specs;
    for (int s = 0; s < 3; ++s) own[s].dt = dts[s];
    Engine batch(cfg, mats, own);
    // The same batch with skins that follow the time steps (SystemSpec::skin, as pace_skins sets
    // them in a campaign's phase B): the lists and the rebuilds differ, the trajectories may not.
    std::vector<SystemSpec> paced = own;
    for (int s = 0; s < 3; ++s) paced[s].skin = cfg.skin * dts[s] / dts[1];  // from the smallest dt up
    Engine batch_paced(cfg, mats, paced);
    std::vector<Engine> alone;
    alone.reserve(3);
    for (int s = 0; s < 3; ++s) {
      EngineConfig c1 = cfg;
      c1.dt = dts[s];
      alone.emplace_back(c1, mats, std::vector<SystemSpec>{specs[s]});
    }
    for (int chunk = 1; chunk <= 3; ++chunk) {
      batch.run(250);
      batch_paced.run(250);
      for (Engine& e : alone) e.run(250);
      const std::vector<Diagnostics> db = batch.diagnostics(), dc = batch_paced.diagnostics();
      const std::vector<double> pb = slab_profiles(batch), pc = slab_profiles(batch_paced);
      for (index_t s = 0; s < 3; ++s) {
        const std::string what = "system " + std::to_string(s) + " step " + std::to_string(batch.step_count());
        EXPECT_EQ(batch.dt(s), dts[s]);
        EXPECT_EQ(bits(batch.time(s)), bits(alone[s].time())) << what;
        const Snap a = snap(batch, s), b = snap(alone[s], 0);
        ASSERT_EQ(a.xvw.size(), b.xvw.size());
        for (std::size_t k = 0; k < a.xvw.size(); ++k)
          ASSERT_EQ(bits(a.xvw[k]), bits(b.xvw[k])) << what << ": gid " << k / 9 << " component " << k % 9 << ": "
                                                     << a.xvw[k] << " vs " << b.xvw[k];
        const Snap c = snap(batch_paced, s);
        for (std::size_t k = 0; k < c.xvw.size(); ++k)
          ASSERT_EQ(bits(c.xvw[k]), bits(b.xvw[k]))
              << what << " (paced skins): gid " << k / 9 << " component " << k % 9;
        expect_same_diagnostics(db[s], alone[s].diagnostics()[0], what);
        expect_same_diagnostics(dc[s], alone[s].diagnostics()[0], what + " (paced skins)");
        const std::vector<double> pa = slab_profiles(alone[s]);
        ASSERT_EQ(pa.size() * 3, pb.size());
        EXPECT_EQ(std::memcmp(pa.data(), pb.data() + s * pa.size(), pa.size() * sizeof(double)), 0)
            << what << ": profiles differ";
        EXPECT_EQ(std::memcmp(pa.data(), pc.data() + s * pa.size(), pa.size() * sizeof(double)), 0)
            << what << ": profiles differ (paced skins)";
      }
    }
    EXPECT_GT(batch.rebuild_count(), 2);
    EXPECT_NE(batch_paced.rebuild_count(), batch.rebuild_count()) << "the skins made no difference to test";
  }
}

// Reference: each system run alone with the same configuration.
TEST(Determinism, BatchEqualsSingleBitwise) {
  const std::vector<SystemSpec> specs = {pile_system(), intruder_system(), gas_system()};
  const MaterialTable mats({Material{5e7, 0.4, 0.8, 0.5}, Material{5e6, 0.3, 0.7, 0.3}});
  EngineConfig cfg;
  cfg.dt = 1e-5;
  cfg.skin = 2e-4;
  Engine batch(cfg, mats, specs);
  std::vector<Engine> alone;
  alone.reserve(specs.size());
  for (const SystemSpec& s : specs) alone.emplace_back(cfg, mats, std::vector<SystemSpec>{s});
  ASSERT_EQ(batch.nsystems(), 3);
  // the intruder really takes the large-particle path
  EXPECT_GT(specs[1].particles.back().radius, batch.geometry(1).r_large);

  for (int chunk = 1; chunk <= 3; ++chunk) {
    batch.run(200);
    for (Engine& e : alone) e.run(200);
    const std::vector<Diagnostics> db = batch.diagnostics();
    for (index_t s = 0; s < 3; ++s) {
      const std::string what = "system " + std::to_string(s) + " step " + std::to_string(batch.step_count());
      ASSERT_EQ(batch.geometry(s).end - batch.geometry(s).begin, static_cast<index_t>(specs[s].particles.size()));
      const Snap a = snap(batch, s), b = snap(alone[s], 0);
      ASSERT_EQ(a.xvw.size(), b.xvw.size());
      for (std::size_t k = 0; k < a.xvw.size(); ++k)
        ASSERT_EQ(bits(a.xvw[k]), bits(b.xvw[k])) << what << ": gid " << k / 9 << " component " << k % 9 << ": "
                                                   << a.xvw[k] << " vs " << b.xvw[k];
      const Diagnostics ds = alone[s].diagnostics()[0];
      expect_same_diagnostics(db[s], ds, what);
      EXPECT_GT(ds.contacts, 0) << what << ": nothing touches";
    }
  }
  // The batch rebuilds whenever any system needs it: its schedule differs from the single runs.
  long max_alone = 0;
  for (const Engine& e : alone) max_alone = std::max(max_alone, e.rebuild_count());
  EXPECT_GE(batch.rebuild_count(), max_alone);
  bool differs = false;
  for (const Engine& e : alone) differs = differs || e.rebuild_count() != batch.rebuild_count();
  EXPECT_TRUE(differs) << "all rebuild schedules equal: the test would not exercise schedule independence";
}


// Reference: the gather scheme (each pair evaluated from both sides). The pair-once scheme
// evaluates each pair once and gathers +F / -F in the same slot order, the sliced scheme is the
// gather kernel over the same slots laid out in slices, and the scatter scheme adds each pair's
// force to both particles as it goes through them in the rows' order (order keys), in any number
// of ranges at once; so every force, torque, spring and hence the whole trajectory must be the
// same bit for bit (kernels/contact_forces.hpp). Three systems of a batch (two materials, a frozen floor, a large intruder,
// a gas), one of them with a tethered, stabilised particle and a rigid lid moving sideways, over
// 1500 steps with rebuilds; compared with memcmp through the saved states (springs by gid pair
// included).
struct SchemeCase {
  ForceScheme scheme;
  index_t chunks;  // scatter only (0: the thread count)
  const char* name;
  bool reverse = false;  // scatter only: each launch's ranges numbered backwards (PairBuffer::reverse)
};

class ForceSchemeEqualsGather : public ::testing::TestWithParam<SchemeCase> {};

TEST_P(ForceSchemeEqualsGather, Bitwise) {
  const SchemeCase c = GetParam();
  std::vector<SystemSpec> specs = {lidded_pile_system(), intruder_system(), gas_system()};
  const MaterialTable mats({Material{5e7, 0.4, 0.8, 0.5}, Material{5e6, 0.3, 0.7, 0.3}});
  EngineConfig cfg;
  cfg.dt = 1e-5;
  cfg.skin = 2e-4;
  cfg.force_scheme = ForceScheme::gather;
  Engine gather(cfg, mats, specs);
  cfg.force_scheme = c.scheme;
  cfg.scatter_chunks = c.chunks;
  cfg.scatter_reverse = c.reverse;
  Engine once(cfg, mats, specs);
  ASSERT_EQ(gather.force_scheme(), ForceScheme::gather);
  ASSERT_EQ(once.force_scheme(), c.scheme);
  // More than one slice of SlicedRows::kWidth particles, the last one partial; more particles
  // than ranges of the scatter scheme (64 ranges of a few particles: most pairs cross two).
  ASSERT_GT(once.state().size(), 2 * SlicedRows::kWidth);
  ASSERT_NE(once.state().size() % SlicedRows::kWidth, 0);
  ASSERT_GT(once.state().size(), c.chunks);
  for (int chunk = 0; chunk < 3; ++chunk) {
    gather.run(500);
    once.run(500);
    // Pair-once and scatter advance the springs in their pair rows only, the sliced scheme in
    // its slices; every reader of the per-slot springs must see them written back. Each chunk
    // asks a different reader first.
    auto compare_diagnostics = [&] {
      // The elastic energy reads both sides' springs.
      const std::vector<Diagnostics> da = gather.diagnostics(), db = once.diagnostics();
      ASSERT_EQ(da.size(), db.size());
      for (std::size_t s = 0; s < da.size(); ++s) {
        EXPECT_EQ(std::memcmp(&da[s].elastic, &db[s].elastic, sizeof(double)), 0) << "system " << s;
        EXPECT_EQ(da[s].contacts, db[s].contacts) << "system " << s;
      }
    };
    auto compare_saves = [&] {
      const EngineState a = gather.save(), b = once.save();
      ASSERT_TRUE(test::same_bits(a, b)) << "after " << gather.step_count() << " steps";
      EXPECT_GT(a.springs.size() / 3, 20u) << "too few contacts with history";
    };
    auto compare_profiles = [&] {
      const std::vector<double> pa = slab_profiles(gather), pb = slab_profiles(once);
      ASSERT_EQ(pa.size(), pb.size());
      EXPECT_EQ(std::memcmp(pa.data(), pb.data(), pa.size() * sizeof(double)), 0) << "stress profiles differ";
    };
    const std::function<void()> readers[3] = {compare_profiles, compare_saves, compare_diagnostics};
    for (int r = 0; r < 3; ++r) readers[(chunk + r) % 3]();
  }
  EXPECT_GT(gather.rebuild_count(), 2);
}

INSTANTIATE_TEST_SUITE_P(ForceSchemes, ForceSchemeEqualsGather,
                         ::testing::Values(SchemeCase{ForceScheme::pair_once, 0, "PairOnce"},
                                           SchemeCase{ForceScheme::sliced, 0, "Sliced"},
                                           SchemeCase{ForceScheme::scatter, 0, "Scatter"},
                                           SchemeCase{ForceScheme::scatter, 1, "Scatter1Range"},
                                           SchemeCase{ForceScheme::scatter, 2, "Scatter2Ranges"},
                                           SchemeCase{ForceScheme::scatter, 7, "Scatter7Ranges"},
                                           SchemeCase{ForceScheme::scatter, 64, "Scatter64Ranges"},
                                           // a range that depended on another of its launch
                                           // would see it run in the other order
                                           SchemeCase{ForceScheme::scatter, 64, "Scatter64RangesBackwards", true}),
                         [](const ::testing::TestParamInfo<SchemeCase>& p) { return std::string(p.param.name); });

// Reference: the documented rule (ParticleState::okey, Engine's constructor): each system's order
// keys are a permutation of its own gids, drawn from the particles' cells (z first) on the grid
// of the default skin, whatever the skin and the other systems of the batch; a
// restore takes the saved keys, or the gids from a checkpoint without keys, and refuses keys
// that are not such a permutation.
TEST(OrderKeys, ArePerSystemPermutationsByCellAndTravelWithCheckpoints) {
  std::vector<SystemSpec> specs = {lidded_pile_system(), intruder_system(), gas_system()};
  const MaterialTable mats({Material{5e7, 0.4, 0.8, 0.5}, Material{5e6, 0.3, 0.7, 0.3}});
  EngineConfig cfg;
  cfg.dt = 1e-5;
  cfg.skin = 2e-4;
  const Engine batch(cfg, mats, specs);
  const EngineState st = batch.save();
  ASSERT_EQ(st.okey.size(), st.particles());
  std::size_t begin = 0;
  int z_ordered = 0, pairs = 0;
  for (std::size_t s = 0; s < specs.size(); ++s) {
    const std::size_t n = specs[s].particles.size();
    std::vector<char> seen(n, 0);
    for (std::size_t g = begin; g < begin + n; ++g) {
      ASSERT_GE(st.okey[g], static_cast<gid_t>(begin)) << "system " << s;
      ASSERT_LT(st.okey[g], static_cast<gid_t>(begin + n)) << "system " << s;
      ASSERT_FALSE(seen[st.okey[g] - begin]) << "system " << s << ": key " << st.okey[g] << " twice";
      seen[st.okey[g] - begin] = 1;
    }
    // Alone, with another skin: the same keys, less the system's offset.
    EngineConfig other = cfg;
    other.skin = 5e-4;
    const EngineState alone = Engine(other, mats, {specs[s]}).save();
    for (std::size_t g = 0; g < n; ++g) ASSERT_EQ(alone.okey[g] + static_cast<gid_t>(begin), st.okey[begin + g]) << "system " << s;
    // Cells z first: a particle well below another has the lower key.
    const double h = 2 * specs[s].particles[n / 2].radius;
    for (std::size_t a = 0; a < n; ++a)
      for (std::size_t b = 0; b < n; ++b)
        if (st.x[3 * (begin + b) + 2] - st.x[3 * (begin + a) + 2] > 2.5 * h) {
          ++pairs;
          z_ordered += st.okey[begin + a] < st.okey[begin + b] ? 1 : 0;
        }
    begin += n;
  }
  ASSERT_GT(pairs, 1000);
  EXPECT_EQ(z_ordered, pairs);
  // Not the gids: the test would not see keys that are ignored.
  int moved = 0;
  for (std::size_t g = 0; g < st.particles(); ++g) moved += st.okey[g] != static_cast<gid_t>(g) ? 1 : 0;
  EXPECT_GT(moved, static_cast<int>(st.particles() / 4));
  // Restored, the keys come back (after sorts of their own); kept systems renumber them as their
  // gids; a checkpoint file holds them.
  {
    Engine a(cfg, mats, specs), b(cfg, mats, specs);
    a.run(300);
    const EngineState sa = a.save();
    b.restore(sa);
    EXPECT_EQ(b.save().okey, sa.okey);
    EXPECT_EQ(sa.okey, st.okey) << "the keys travel with the particles: 300 steps and their sorts leave them as drawn";
    const std::size_t n0 = specs[0].particles.size();
    const EngineState kept = systems_of(sa, {1, 2});
    ASSERT_EQ(kept.okey.size(), sa.particles() - n0);
    for (std::size_t g = n0; g < sa.particles(); ++g) EXPECT_EQ(kept.okey[g - n0], sa.okey[g] - static_cast<gid_t>(n0));
    Checkpoint ck;
    ck.job = "shear";
    ck.engine = sa;
    const std::string path = (std::filesystem::temp_directory_path() / "segforce_order_keys.checkpoint.h5").string();
    write_checkpoint(path, ck);
    EXPECT_EQ(read_checkpoint(path).engine.okey, sa.okey);
    std::filesystem::remove(path);
  }
  // A checkpoint without keys: the gids.
  EngineState old = st;
  old.okey.clear();
  Engine e(cfg, mats, specs);
  e.restore(old);
  const EngineState back = e.save();
  for (std::size_t g = 0; g < back.particles(); ++g) ASSERT_EQ(back.okey[g], static_cast<gid_t>(g));
  // Keys that are not a permutation of each system's gids.
  EngineState bad = st;
  std::swap(bad.okey[0], bad.okey.back());  // across two systems
  EXPECT_THROW(e.restore(bad), std::invalid_argument);
  bad = st;
  bad.okey[1] = bad.okey[0];
  EXPECT_THROW(e.restore(bad), std::invalid_argument);
  bad = st;
  bad.okey.pop_back();
  EXPECT_THROW(e.restore(bad), std::invalid_argument);
}

// Reference: the documented meaning of `automatic` (docs/case-format.md, numerics.force_scheme):
// scatter on CPU builds, which is what the tests run on (OpenMP), gather on GPU builds (where
// pair-once measured 2.5 times slower: bench/RESULTS.md); gather whenever asked.
TEST(ForceSchemes, AutomaticIsScatterOnTheHostBackendGatherOnADevice) {
  const MaterialTable mats({Material{5e7, 0.4, 0.8, 0.5}});
  EngineConfig cfg;
  ASSERT_EQ(cfg.force_scheme, ForceScheme::automatic);
  const Engine automatic(cfg, mats, {pile_system()});
  EXPECT_EQ(automatic.scatter(), host_backend());  // host/run/kokkos_init.hpp
  EXPECT_EQ(automatic.force_scheme(), host_backend() ? ForceScheme::scatter : ForceScheme::gather);
  cfg.force_scheme = ForceScheme::gather;
  const Engine gather(cfg, mats, {pile_system()});
  EXPECT_EQ(gather.force_scheme(), ForceScheme::gather);
}

}  // namespace
}  // namespace segforce
