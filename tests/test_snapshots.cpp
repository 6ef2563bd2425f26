// Snapshots and the contact network (kernels/contact_network.hpp, host/io/snapshots.hpp).
//
// References: the touching pairs against a brute-force O(N^2) search over all pairs with the
// minimum image (wall-wall pairs excluded), the per-particle counts against the pairs, the
// normal force of two spheres pressed together at rest against Hertz, F = (4/3) Y* sqrt(R*) delta^1.5,
// and a snapshot file read back against the engine's own arrays, by gid.
#include "host/io/h5.hpp"
#include "host/io/snapshots.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <set>
#include <sstream>

namespace segforce {
namespace {

namespace fs = std::filesystem;

// A packed block: spheres of radius 0.45-0.55 d on a lattice of spacing 0.98 d over a frozen
// floor, many of them overlapping from the start, and moving apart for a few steps.
SystemSpec packed() {
  const double d = 0.005, L = 6 * 0.98 * d;
  std::mt19937_64 rng(9);
  std::uniform_real_distribution<double> u(0, 1);
  SystemSpec s;
  s.len[0] = s.len[1] = L;
  s.lo[2] = -d;
  s.len[2] = 8 * d;
  for (int k = 0; k < 5; ++k)
    for (int i = 0; i < 6; ++i)
      for (int j = 0; j < 6; ++j)
        s.particles.push_back(test::sphere(Vec3((i + 0.5) * 0.98 * d, (j + 0.5) * 0.98 * d, k * 0.98 * d),
                                           Vec3(u(rng) - 0.5, u(rng) - 0.5, u(rng) - 0.5), 0.5 * d * (0.9 + 0.2 * u(rng)),
                                           2500, k == 0 ? FROZEN : MOBILE));
  return s;
}

TEST(ContactNetwork, PairsAreTheBruteForceTouchingPairs) {
  EngineConfig cfg;
  cfg.dt = 1e-6;
  Engine e(cfg, MaterialTable({Material{}}), {packed()});
  e.run(200);
  const ContactNetwork net = e.contact_network(true);
  const EngineState st = e.save();
  const SystemGeometry& g = e.geometry(0);
  std::set<std::pair<gid_t, gid_t>> want;
  std::vector<int> count(st.particles(), 0);
  for (std::size_t i = 0; i < st.particles(); ++i)
    for (std::size_t j = i + 1; j < st.particles(); ++j) {
      if (st.mobility[i] != MOBILE && st.mobility[j] != MOBILE) continue;
      const Vec3 dx = minimum_image(g, Vec3(st.x[3 * i] - st.x[3 * j], st.x[3 * i + 1] - st.x[3 * j + 1],
                                            st.x[3 * i + 2] - st.x[3 * j + 2]));
      if (norm(dx) < st.radius[i] + st.radius[j]) {
        want.insert({static_cast<gid_t>(i), static_cast<gid_t>(j)});
        ++count[i];
        ++count[j];
      }
    }
  ASSERT_GT(want.size(), 200u);
  auto pairs = Kokkos::create_mirror_view_and_copy(HostSpace(), net.pairs);
  auto counts = Kokkos::create_mirror_view_and_copy(HostSpace(), net.count);
  std::set<std::pair<gid_t, gid_t>> got;
  for (index_t p = 0; p < net.npairs; ++p) {
    got.insert({pairs(p, 0), pairs(p, 1)});
    if (p > 0) {
      EXPECT_TRUE(std::make_pair(pairs(p - 1, 0), pairs(p - 1, 1)) < std::make_pair(pairs(p, 0), pairs(p, 1)));
    }
  }
  EXPECT_EQ(got, want);
  for (std::size_t g2 = 0; g2 < st.particles(); ++g2) EXPECT_EQ(counts(g2), count[g2]) << "gid " << g2;
  // Each normal force is its own pair's: the contact law evaluated here on the host for (i, j)
  // from the saved state (the network sorts a particle's pairs by gid, its rows are in order-key
  // order, so a force that did not move with its pair would belong to another pair).
  auto fn = Kokkos::create_mirror_view_and_copy(HostSpace(), net.normal_force);
  const MaterialTable mats({Material{}});
  auto vec = [&](const std::vector<double>& a, gid_t k) { return Vec3(a[3 * k], a[3 * k + 1], a[3 * k + 2]); };
  int checked = 0;
  for (index_t p = 0; p < net.npairs; ++p) {
    const gid_t i = pairs(p, 0), j = pairs(p, 1);
    PairKinematics kin;
    kin.dx = minimum_image(g, vec(st.x, i) - vec(st.x, j));
    kin.vr = vec(st.v, i) - vec(st.v, j);
    kin.wi = vec(st.w, i);
    kin.wj = vec(st.w, j);
    kin.ri = st.radius[i];
    kin.rj = st.radius[j];
    kin.meff = pair_mass(st.mass[i], st.mass[j], st.mobility[i], st.mobility[j]);
    Vec3 spring;  // the normal force does not depend on it
    // As the network evaluates it (kernels/contact_network.cpp): the velocity split at t + dt.
    const PairForce pf = hertz_mindlin(mats.pair[0][0], kin, spring, cfg.dt, /*synchronised=*/false, /*advance=*/false);
    ASSERT_TRUE(pf.touching) << "pair " << i << "-" << j;
    EXPECT_NEAR(fn(p), pf.normal, 1e-9 * std::abs(pf.normal)) << "pair " << i << "-" << j;
    ++checked;
  }
  EXPECT_GT(checked, 200);
}

TEST(ContactNetwork, NormalForceOfSpheresPressedAtRestIsHertz) {
  const double r = 0.0025, delta = 1e-5;
  SystemSpec s = test::open_box(0.1, -0.05, 0.1);
  s.particles.push_back(test::sphere(Vec3(0, 0, 0), Vec3(0, 0, 0), r, 2500));
  s.particles.push_back(test::sphere(Vec3(0, 0, 2 * r - delta), Vec3(0, 0, 0), r, 2500));
  EngineConfig cfg;
  cfg.dt = 1e-6;
  const Material m;
  Engine e(cfg, MaterialTable({m}), {s});
  const ContactNetwork net = e.contact_network(true);
  ASSERT_EQ(net.npairs, 1);
  auto fn = Kokkos::create_mirror_view_and_copy(HostSpace(), net.normal_force);
  const double y_star = 1.0 / (2 * (1 - m.poisson_ratio * m.poisson_ratio) / m.youngs_modulus);
  const double hertz = 4.0 / 3.0 * y_star * std::sqrt(0.5 * r) * std::pow(delta, 1.5);
  EXPECT_NEAR(fn(0), hertz, 1e-9 * hertz);
}

TEST(Snapshots, FileHoldsTheEngineArraysByGidAndTheXdmfListsIt) {
  SystemSpec s = test::random_pile(6, 5, 4, 1.15, 0.1, 4, 10);
  s.particles.back().flags = FLAG_INTRUDER;
  EngineConfig cfg;
  cfg.dt = 2e-6;
  Engine e(cfg, MaterialTable({Material{}}), {s});
  e.run(500);
  const fs::path dir = fs::temp_directory_path() / "segforce_test_snapshots";
  fs::remove_all(dir);
  SnapshotWriter w(dir.string(), "pile", true);
  w.write(e, 0, 0.0);
  w.write(e, 500, e.time());
  const EngineState st = e.save();
  H5Input f((dir / "snapshot_000001.h5").string());
  EXPECT_EQ(f.attr_int("/", "step"), 500);
  EXPECT_EQ(f.attr_double("/", "time"), e.time());
  EXPECT_EQ(f.doubles("/particles/position"), st.x);
  EXPECT_EQ(f.doubles("/particles/velocity"), st.v);
  EXPECT_EQ(f.doubles("/particles/angular_velocity"), st.w);
  EXPECT_EQ(f.doubles("/particles/radius"), st.radius);
  const auto kind = f.bytes("/particles/kind");
  ASSERT_EQ(kind.size(), st.particles());
  EXPECT_EQ(kind.front(), KIND_FROZEN);
  EXPECT_EQ(kind.back(), KIND_INTRUDER);
  EXPECT_EQ(kind[40], KIND_MOBILE);
  std::ifstream in(w.xdmf_path());
  std::stringstream x;
  x << in.rdbuf();
  const std::string xmf = x.str();
  EXPECT_NE(xmf.find("CollectionType=\"Temporal\""), std::string::npos);
  EXPECT_NE(xmf.find("TopologyType=\"Polyvertex\" NumberOfElements=\"" + std::to_string(st.particles()) + "\""),
            std::string::npos);
  EXPECT_NE(xmf.find("snapshot_000001.h5:/particles/radius"), std::string::npos);
  EXPECT_NE(xmf.find("snapshot_000001.h5:/contacts/pairs"), std::string::npos);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace segforce
