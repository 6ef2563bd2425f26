// Neighbour list and tangential history.
//
// References:
//  - the list is compared against a brute-force O(N^2) search on the host, with the same
//    cutoff |dx| < r_i + r_j + skin and the same minimum image in x, y (kernels/particles.hpp);
//  - history carry-over and skin independence are checked against a second run of the same
//    system with a different rebuild schedule: by design (kernels/neighbors.hpp) every force
//    sum runs over slots in order-key order (ParticleState::okey), so the two runs must agree bit for bit;
//  - a spring starts from zero and is reset to zero when the contact ends (Hertz-Mindlin with
//    tangential history, LIGGGHTS `tangential history`; kernels/hertz_mindlin.hpp), and the two
//    sides of a contact carry exact negatives of each other.
#include "bench/kokkos_counts.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <map>
#include <random>
#include <utility>
#include <vector>

namespace segforce {
namespace {

using test::sphere;

std::uint64_t bits(double v) {
  std::uint64_t b;
  std::memcpy(&b, &v, sizeof b);
  return b;
}
bool same(const Vec3& a, const Vec3& b) { return bits(a.x) == bits(b.x) && bits(a.y) == bits(b.y) && bits(a.z) == bits(b.z); }

// Host copy of the particle state, indexed by gid.
struct HostState {
  std::vector<Vec3> x, v, w;
  std::vector<double> r;
  std::vector<std::uint8_t> mob;
};

HostState host_state(const Engine& e) {
  auto gid = Kokkos::create_mirror_view_and_copy(HostSpace(), e.state().gid);
  auto x = Kokkos::create_mirror_view_and_copy(HostSpace(), e.state().x);
  auto v = Kokkos::create_mirror_view_and_copy(HostSpace(), e.state().v);
  auto w = Kokkos::create_mirror_view_and_copy(HostSpace(), e.state().w);
  auto r = Kokkos::create_mirror_view_and_copy(HostSpace(), e.state().radius);
  auto mob = Kokkos::create_mirror_view_and_copy(HostSpace(), e.state().mobility);
  const index_t n = e.state().size();
  HostState h;
  h.x.resize(n); h.v.resize(n); h.w.resize(n); h.r.resize(n); h.mob.resize(n);
  for (index_t i = 0; i < n; ++i) {
    const gid_t g = gid(i);
    h.x[g] = Vec3(x(i, 0), x(i, 1), x(i, 2));
    h.v[g] = Vec3(v(i, 0), v(i, 1), v(i, 2));
    h.w[g] = Vec3(w(i, 0), w(i, 1), w(i, 2));
    h.r[g] = r(i);
    h.mob[g] = mob(i);
  }
  return h;
}

// Host copy of the neighbour list, indexed by gid: partner gids and springs in ascending partner
// gid, and the partners' order keys in list order (the list's own order: ParticleState::okey).
struct HostList {
  std::vector<std::vector<gid_t>> partners;
  std::vector<std::vector<Vec3>> springs;
  std::vector<std::vector<gid_t>> keys;
  std::size_t stale_keys = 0;  // slots whose NeighborList::key is not the partner's order key
};

HostList host_list(const Engine& e) {
  const NeighborList& l = e.neighbors();
  auto off = Kokkos::create_mirror_view_and_copy(HostSpace(), l.offset);
  auto idx = Kokkos::create_mirror_view_and_copy(HostSpace(), l.idx);
  auto xi = Kokkos::create_mirror_view_and_copy(HostSpace(), l.xi);
  auto gid = Kokkos::create_mirror_view_and_copy(HostSpace(), e.state().gid);
  auto okey = Kokkos::create_mirror_view_and_copy(HostSpace(), e.state().okey);
  auto key = Kokkos::create_mirror_view_and_copy(HostSpace(), l.key);
  const index_t n = e.state().size();
  HostList h;
  h.partners.resize(n);
  h.springs.resize(n);
  h.keys.resize(n);
  std::vector<std::pair<gid_t, Vec3>> row;
  for (index_t i = 0; i < n; ++i) {
    row.clear();
    for (slot_t k = off(i); k < off(i + 1); ++k) {
      row.emplace_back(gid(idx(k)), Vec3(xi(k, 0), xi(k, 1), xi(k, 2)));
      h.keys[gid(i)].push_back(okey(idx(k)));
      if (static_cast<gid_t>(key(k)) != okey(idx(k))) ++h.stale_keys;
    }
    std::sort(row.begin(), row.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
    for (const auto& [j, spring] : row) {
      h.partners[gid(i)].push_back(j);
      h.springs[gid(i)].push_back(spring);
    }
  }
  return h;
}

// Every slot's spring by ordered pair (gid_i, gid_j).
std::map<std::pair<gid_t, gid_t>, Vec3> spring_map(const Engine& e) {
  const HostList l = host_list(e);
  std::map<std::pair<gid_t, gid_t>, Vec3> m;
  for (std::size_t g = 0; g < l.partners.size(); ++g)
    for (std::size_t k = 0; k < l.partners[g].size(); ++k) m[{static_cast<gid_t>(g), l.partners[g][k]}] = l.springs[g][k];
  return m;
}

// The system a gid belongs to.
index_t system_of(const Engine& e, gid_t g) {
  for (index_t s = 0; s < e.nsystems(); ++s)
    if (g >= e.geometry(s).begin && g < e.geometry(s).end) return s;
  return -1;
}

// Brute force: partner gids of every gid with |dx| < r_i + r_j + extra (minimum image), ascending;
// extra < 0: each system's own skin (SystemGeometry::skin).
std::vector<std::vector<gid_t>> brute_force(const Engine& e, const HostState& h, double extra) {
  std::vector<std::vector<gid_t>> out(h.x.size());
  for (index_t s = 0; s < e.nsystems(); ++s) {
    const SystemGeometry& g = e.geometry(s);
    const double add = extra < 0 ? g.skin : extra;
    for (gid_t i = g.begin; i < g.end; ++i)
      for (gid_t j = g.begin; j < g.end; ++j) {
        if (i == j) continue;
        const double cut = h.r[i] + h.r[j] + add;
        if (norm2(minimum_image(g, h.x[i] - h.x[j])) < cut * cut) out[i].push_back(j);
      }
  }
  return out;
}

// The list invariants: particles stay in their system's index range, index_of_gid inverts gid,
// every particle's partners are strictly ascending in order key (in the list), and the list is
// symmetric.
void check_structure(const Engine& e, const HostList& l, const char* when) {
  auto gid = Kokkos::create_mirror_view_and_copy(HostSpace(), e.state().gid);
  auto sys = Kokkos::create_mirror_view_and_copy(HostSpace(), e.state().system);
  auto map = Kokkos::create_mirror_view_and_copy(HostSpace(), e.index_of_gid());
  for (index_t s = 0; s < e.nsystems(); ++s)
    for (index_t i = e.geometry(s).begin; i < e.geometry(s).end; ++i) {
      ASSERT_EQ(sys(i), s) << when;
      ASSERT_EQ(system_of(e, gid(i)), s) << when << ": gid " << gid(i) << " left its system's range";
      ASSERT_EQ(map(gid(i)), i) << when;
    }
  ASSERT_EQ(l.stale_keys, 0u) << when << ": slots whose key is not their partner's order key";
  for (std::size_t g = 0; g < l.partners.size(); ++g) {
    const auto& p = l.partners[g];
    const auto& keys = l.keys[g];
    for (std::size_t k = 1; k < keys.size(); ++k)
      ASSERT_LT(keys[k - 1], keys[k]) << when << ": partners of gid " << g << " not strictly ascending in order key";
    for (std::size_t k = 1; k < p.size(); ++k) ASSERT_LT(p[k - 1], p[k]) << when << ": a partner twice for gid " << g;
    for (gid_t q : p) {
      const auto& back = l.partners[q];
      ASSERT_TRUE(std::binary_search(back.begin(), back.end(), static_cast<gid_t>(g)))
          << when << ": " << g << " -> " << q << " listed but not " << q << " -> " << g;
    }
  }
}

struct GasCase {
  const char* name;
  std::vector<double> large_radii;  // in units of r
  double len_xy, len_z;             // cell grid (units of r)
  double z_lo, z_hi;                // where particles are placed (units of r)
  int n_small;
};

// Random sequential addition of non-overlapping spheres in a periodic box, random velocities.
SystemSpec random_gas(const GasCase& c, double r, double sigma_v, std::mt19937_64& rng, bool spin = false) {
  SystemSpec s;
  s.lo[0] = s.lo[1] = 0;
  s.lo[2] = 0;
  s.len[0] = s.len[1] = c.len_xy * r;
  s.len[2] = c.len_z * r;
  std::uniform_real_distribution<double> u(0, 1);
  std::normal_distribution<double> nv(0, sigma_v);
  SystemGeometry g;
  g.len[0] = g.len[1] = c.len_xy * r;
  std::vector<double> radii;
  for (double big : c.large_radii) radii.push_back(big * r);
  for (int k = 0; k < c.n_small; ++k) radii.push_back(r * (0.9 + 0.2 * u(rng)));
  for (double ri : radii) {
    for (int attempt = 0;; ++attempt) {
      if (attempt > 100000) throw std::runtime_error("random_gas: too dense");
      const Vec3 x(u(rng) * s.len[0], u(rng) * s.len[1], c.z_lo * r + u(rng) * (c.z_hi - c.z_lo) * r);
      bool ok = true;
      for (const ParticleSpec& q : s.particles) {
        const double cut = ri + q.radius + 0.02 * r;
        if (norm2(minimum_image(g, x - q.x)) < cut * cut) { ok = false; break; }
      }
      if (!ok) continue;
      const double scale = ri > 2 * r ? 0.3 : 1.0;  // intruders move more slowly
      ParticleSpec p = sphere(x, Vec3(scale * nv(rng), scale * nv(rng), scale * nv(rng)), ri, 2500);
      if (spin) p.w = Vec3(nv(rng) / r, nv(rng) / r, nv(rng) / r);
      s.particles.push_back(p);
      break;
    }
  }
  return s;
}

void PrintTo(const GasCase& c, std::ostream* os) { *os << c.name; }

class NeighborBruteForce : public ::testing::TestWithParam<GasCase> {};

// Reference: brute-force O(N^2) search on the host (minimum image in x, y).
TEST_P(NeighborBruteForce, ListEqualsBruteForceBeforeAndAfterMotion) {
  const GasCase c = GetParam();
  const double r = 1e-3;
  std::mt19937_64 rng(12345);
  SystemSpec s = random_gas(c, r, 0.3, rng);
  EngineConfig cfg;
  cfg.dt = 2e-5;  // ~1/25 of the contact time of the soft material below at 0.3 m/s
  cfg.skin = 0.2 * r;
  const MaterialTable mats({Material{1e6, 0.4, 0.8, 0.5}});
  Engine e(cfg, mats, {s});
  const long rebuilds0 = e.rebuild_count();
  int outside = 0;
  for (const ParticleSpec& p : s.particles)
    if (p.x.z < s.lo[2] || p.x.z >= s.lo[2] + s.len[2]) ++outside;
  if (c.z_lo < 0) {
    ASSERT_GT(outside, 20) << "the case must put particles outside the z grid";
  }

  for (int check = 0; check <= 4; ++check) {
    if (check > 0) {
      e.run(100);
      // Between rebuilds the list must still hold every touching pair (the skin's promise).
      const HostState h = host_state(e);
      const HostList l = host_list(e);
      const auto touching = brute_force(e, h, 0.0);
      for (std::size_t g = 0; g < touching.size(); ++g)
        for (gid_t q : touching[g])
          ASSERT_TRUE(std::binary_search(l.partners[g].begin(), l.partners[g].end(), q))
              << c.name << " step " << e.step_count() << ": touching pair " << g << "-" << q << " missing";
      e.force_rebuild();
    }
    const HostState h = host_state(e);
    const HostList l = host_list(e);
    const std::string when = std::string(c.name) + " step " + std::to_string(e.step_count());
    check_structure(e, l, when.c_str());
    const auto ref = brute_force(e, h, cfg.skin);
    std::size_t pairs = 0;
    for (std::size_t g = 0; g < ref.size(); ++g) {
      ASSERT_EQ(l.partners[g], ref[g]) << when << ": partners of gid " << g << " (radius " << h.r[g] / r << " r)";
      pairs += ref[g].size();
    }
    EXPECT_GT(4 * pairs, h.x.size()) << when << ": too sparse to test anything";
  }
  EXPECT_GT(e.rebuild_count() - rebuilds0, 20) << "motion should trigger many rebuilds";
}

INSTANTIATE_TEST_SUITE_P(
    NeighborCases, NeighborBruteForce,
    ::testing::Values(GasCase{"polydisperse", {}, 14, 14, 0, 14, 200},
                      GasCase{"large_4r_8r", {8, 4}, 28, 20, 0, 20, 600},
                      GasCase{"outside_z_grid", {4}, 14, 6, -8, 14, 230}),
    [](const ::testing::TestParamInfo<GasCase>& i) { return std::string(i.param.name); });

// A large sphere's cell box must reach r_i + r_bin + skin, the skin included. Built by hand so that
// the skin decides: bed spheres of radius r, skin s = 0.2 r, cells of width w = L / floor(L / (2 r
// + s)); the large sphere's radius R = 2 w - r - s / 2 puts (R + r) / w just below 2 and (R + r +
// s) / w just above, so a box without the skin reaches 2 cells, with it 3. A bed sphere at
// R + r + 0.75 s along x (in the list's cut, not touching), with the large sphere at 0.99 of its
// cell, sits 3 cells away. Reference: the brute-force search with the skin.
TEST(NeighborSkin, ALargeSpheresCellBoxReachesItsSkin) {
  const double r = 1e-3, skin = 0.2 * r, L = 20 * r;
  const int ncell = static_cast<int>(L / (2 * r + skin));
  const double w = L / ncell, R = 2 * w - r - skin / 2;
  ASSERT_EQ(ncell, 9);  // more than 2 x 3 + 1: the box does not cover the row
  ASSERT_GT(R, 1.6 * r);  // large (EngineConfig::large_ratio)
  SystemSpec sp;
  sp.len[0] = sp.len[1] = sp.len[2] = L;
  const double xl = 1.99 * w, yz = 0.5 * L;
  sp.particles.push_back(sphere(Vec3(xl, yz, yz), Vec3(), R, 2500));
  sp.particles.push_back(sphere(Vec3(xl + R + r + 0.75 * skin, yz, yz), Vec3(), r, 2500));
  ASSERT_EQ(static_cast<int>(std::floor((xl + R + r + 0.75 * skin) / w)) - static_cast<int>(std::floor(xl / w)), 3);
  for (int k = 0; k < 6; ++k)  // bed spheres away from both (the median radius is r)
    sp.particles.push_back(sphere(Vec3((k + 0.5) * 3 * r, 0.1 * L, 0.1 * L), Vec3(), r, 2500));
  EngineConfig cfg;
  cfg.skin = skin;
  Engine e(cfg, MaterialTable({Material{1e6, 0.4, 0.8, 0.5}}), {sp});
  ASSERT_EQ(e.geometry(0).ncell[0], ncell);
  const HostState h = host_state(e);
  const HostList l = host_list(e);
  const auto ref = brute_force(e, h, skin);
  ASSERT_EQ(ref[0], std::vector<gid_t>({1}));
  for (std::size_t g = 0; g < ref.size(); ++g) EXPECT_EQ(l.partners[g], ref[g]) << "partners of gid " << g;
}

// Systems of one engine with skins of their own (SystemSpec::skin; 0: the engine's): each
// system's list holds its pairs within r_i + r_j + its skin. Reference: the brute-force search
// with each system's skin, before and after motion (rebuilds at the pace of the system that
// needs one first).
TEST(NeighborSkin, EachSystemsListIsCutAtItsOwnSkin) {
  const double r = 1e-3;
  std::mt19937_64 rng(777);
  std::vector<SystemSpec> specs = {random_gas(GasCase{"a", {}, 14, 14, 0, 14, 200}, r, 0.3, rng),
                                   random_gas(GasCase{"b", {4}, 20, 14, 0, 14, 300}, r, 0.3, rng),
                                   random_gas(GasCase{"c", {}, 14, 14, 0, 14, 200}, r, 0.3, rng)};
  specs[0].skin = 0.1 * r;
  specs[1].skin = 0.6 * r;  // specs[2]: 0, the engine's
  EngineConfig cfg;
  cfg.dt = 2e-5;
  cfg.skin = 0.3 * r;
  Engine e(cfg, MaterialTable({Material{1e6, 0.4, 0.8, 0.5}}), specs);
  ASSERT_EQ(e.geometry(0).skin, 0.1 * r);
  ASSERT_EQ(e.geometry(1).skin, 0.6 * r);
  ASSERT_EQ(e.geometry(2).skin, 0.3 * r);
  std::vector<std::size_t> pairs(3, 0), pairs_at_engine_skin(3, 0);
  for (int check = 0; check < 3; ++check) {
    if (check > 0) e.run(150);
    const HostState h = host_state(e);
    const HostList l = host_list(e);
    check_structure(e, l, "per-system skins");
    const auto ref = brute_force(e, h, -1);
    const auto uniform = brute_force(e, h, cfg.skin);
    for (std::size_t g = 0; g < ref.size(); ++g) {
      ASSERT_EQ(l.partners[g], ref[g]) << "step " << e.step_count() << ": partners of gid " << g;
      pairs[system_of(e, static_cast<gid_t>(g))] += ref[g].size();
      pairs_at_engine_skin[system_of(e, static_cast<gid_t>(g))] += uniform[g].size();
    }
  }
  // The skins made a difference: fewer pairs than the engine's skin would list in system 0, more in 1.
  EXPECT_LT(pairs[0], pairs_at_engine_skin[0]);
  EXPECT_GT(pairs[1], pairs_at_engine_skin[1]);
  EXPECT_EQ(pairs[2], pairs_at_engine_skin[2]);
  specs[0].skin = -1e-4;
  EXPECT_THROW(Engine(cfg, MaterialTable({Material{1e6, 0.4, 0.8, 0.5}}), specs), std::invalid_argument);
}

// Reference: the brute-force search, as above. With a skin of 2.5 r a bed particle of the gas
// (solid fraction 0.34) lists some 30 partners, more than the first capacity of the one-search rows (24, kernels/
// neighbors.cpp): the search finds rows that do not fit, grows the capacity and searches again,
// and the list must still be the brute-force one, before and after motion.
TEST(NeighborRows, RowsLongerThanTheFirstCapacityGrowItAndEqualBruteForce) {
  const double r = 1e-3;
  std::mt19937_64 rng(99);
  const GasCase c{"dense", {}, 20, 14, 0, 14, 450};
  SystemSpec s = random_gas(c, r, 0.3, rng);
  EngineConfig cfg;
  cfg.dt = 2e-5;
  cfg.skin = 2.5 * r;
  const MaterialTable mats({Material{1e6, 0.4, 0.8, 0.5}});
  Engine e(cfg, mats, {s});
  std::size_t longest = 0;
  for (int check = 0; check < 3; ++check) {
    if (check > 0) {
      e.run(200);
      e.force_rebuild();
    }
    const HostState h = host_state(e);
    const HostList l = host_list(e);
    const auto ref = brute_force(e, h, cfg.skin);
    for (std::size_t g = 0; g < ref.size(); ++g) {
      ASSERT_EQ(l.partners[g], ref[g]) << "step " << e.step_count() << ": partners of gid " << g;
      longest = std::max(longest, ref[g].size());
    }
  }
  EXPECT_GT(longest, 24u) << "no row beyond the first capacity: the test would not grow it";
}

// A pile on a frozen floor with random horizontal velocities: many sliding frictional contacts
// that start, slide at the Coulomb limit and end. d = 5 mm, paper material.
SystemSpec sliding_pile(double d, int n_side, int layers, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  SystemSpec s = test::open_box(n_side * d, 0, (1 + layers) * d);
  s.control.gravity[2] = -9.81;
  const double h = d / std::sqrt(2.0);  // layer spacing of spheres resting in square hollows
  for (int i = 0; i < n_side; ++i)
    for (int j = 0; j < n_side; ++j)
      s.particles.push_back(sphere(Vec3((i + 0.5) * d + s.lo[0], (j + 0.5) * d + s.lo[1], 0.5 * d), Vec3(), 0.5 * d,
                                   2500, FROZEN));
  for (int k = 1; k <= layers; ++k)
    for (int i = 0; i < n_side; ++i)
      for (int j = 0; j < n_side; ++j) {
        const double off = (k % 2) ? 1.0 : 0.5;
        const Vec3 x((i + off) * d + s.lo[0], (j + off) * d + s.lo[1], 0.5 * d + k * h + 0.02 * d);
        const Vec3 v(0.6 * (u(rng) - 0.5), 0.6 * (u(rng) - 0.5), 0.2 * (u(rng) - 0.5));
        s.particles.push_back(sphere(x, v, 0.5 * d * (0.92 + 0.08 * u(rng)), 2500));
      }
  return s;
}

// A sphere dragged across a frozen rail: a line of frozen spheres at half a diameter spacing
// along x, and a mobile sphere on top pressed down by gravity, launched at 0.15 m/s without
// spin. It slides (Coulomb limit) and then rolls along the rail; its contacts keep ending and
// starting on the next rail spheres. y = 0 for all, so the motion stays in the x-z plane.
SystemSpec single_slider(double d) {
  SystemSpec s = test::open_box(6 * d, 0, 3 * d);
  s.lo[1] = -2 * d;
  s.len[1] = 4 * d;
  s.control.gravity[2] = -100;  // presses the slider onto the rail: short hops only
  for (int i = 0; i < 12; ++i)
    s.particles.push_back(sphere(Vec3(s.lo[0] + (i + 0.5) * 0.5 * d, 0, 0.5 * d), Vec3(), 0.5 * d, 2500, FROZEN));
  const double valley = std::sqrt(1.0 - 0.0625) * d;  // resting on two rail spheres
  s.particles.push_back(sphere(Vec3(s.lo[0] + d, 0, 0.5 * d + valley - 1e-6), Vec3(0.15, 0, 0), 0.5 * d, 2500));
  return s;
}

int touching_with_spring(const Engine& e) {
  const auto m = spring_map(e);
  int n = 0;
  for (const auto& kv : m)
    if (norm2(kv.second) > 0) ++n;
  return n;
}

// Compares two engines bit for bit: x, v, w per gid and every non-zero spring per pair (a pair
// listed by only one of them must carry a zero spring, i.e. be out of contact).
void expect_bitwise_equal(const Engine& a, const Engine& b, const std::string& what) {
  const HostState ha = host_state(a), hb = host_state(b);
  ASSERT_EQ(ha.x.size(), hb.x.size());
  for (std::size_t g = 0; g < ha.x.size(); ++g) {
    ASSERT_TRUE(same(ha.x[g], hb.x[g]) && same(ha.v[g], hb.v[g]) && same(ha.w[g], hb.w[g]))
        << what << ": state of gid " << g << " differs (x.z " << ha.x[g].z << " vs " << hb.x[g].z << ")";
  }
  const auto sa = spring_map(a), sb = spring_map(b);
  for (const auto& kv : sa) {
    auto it = sb.find(kv.first);
    const Vec3 other = it == sb.end() ? Vec3() : it->second;
    ASSERT_TRUE(same(kv.second, other)) << what << ": spring " << kv.first.first << "->" << kv.first.second;
  }
  for (const auto& kv : sb) {
    if (sa.find(kv.first) == sa.end()) {
      ASSERT_TRUE(same(kv.second, Vec3())) << what;
    }
  }
}

// The sliding pile with a sphere of radius 2 d (four times the bed's: a "large" particle, whose
// row a team of threads builds) landing on it and sliding across: its own slots hold springs
// of dozens of contacts that start, slide and end.
SystemSpec large_on_pile(double d) {
  SystemSpec s = sliding_pile(d, 12, 2, 5);
  s.len[2] = 8 * d;
  const double top = 0.5 * d + 2 * d / std::sqrt(2.0);  // the second layer's centres
  s.particles.push_back(sphere(Vec3(s.lo[0] + 6 * d, s.lo[1] + 6 * d, top + 2.5 * d), Vec3(0.4, 0.15, -1.0), 2 * d, 2500));
  return s;
}

// Reference: the same system without forced rebuilds. Rebuilding (sort + list + spring
// carry-over by partner gid) before every step must change nothing, not even the last bit.
// Both force schemes: gather reads each side's own copy of a spring (a large particle's too),
// pair-once only the pair's owner's.
TEST(NeighborHistory, SpringsSurviveForcedRebuildsBitwise) {
  const double d = 0.005;
  struct Case { const char* name; SystemSpec spec; long steps; ForceScheme scheme; };
  const Case cases[] = {{"single_slider", single_slider(d), 1000, ForceScheme::automatic},
                        {"sliding_pile", sliding_pile(d, 6, 3, 3), 400, ForceScheme::automatic},
                        {"large_on_pile gather", large_on_pile(d), 600, ForceScheme::gather},
                        {"large_on_pile pair-once", large_on_pile(d), 600, ForceScheme::pair_once},
                        {"large_on_pile sliced", large_on_pile(d), 600, ForceScheme::sliced},
                        {"large_on_pile scatter", large_on_pile(d), 600, ForceScheme::scatter}};
  for (const Case& c : cases) {
    EngineConfig cfg;
    cfg.dt = 1e-5;
    cfg.force_scheme = c.scheme;
    const MaterialTable mats({Material{5e7, 0.4, 0.8, 0.5}});
    Engine a(cfg, mats, {c.spec}), b(cfg, mats, {c.spec});
    int max_springs = 0;
    // The large sphere (the last one) and its loaded springs, summed over the checks: the case
    // must load some for the comparison to test their carry-over (17 when written).
    const gid_t big = c.spec.particles.back().radius > 1.5 * d ? static_cast<gid_t>(c.spec.particles.size() - 1) : -1;
    int big_springs = 0;
    for (long k = 0; k < c.steps; ++k) {
      a.force_rebuild();
      a.step();
      b.step();
      if ((k + 1) % 50 == 0) {
        expect_bitwise_equal(a, b, std::string(c.name) + " step " + std::to_string(k + 1));
        if (HasFatalFailure()) return;
        max_springs = std::max(max_springs, touching_with_spring(b));
        if (big >= 0) {
          for (const auto& kv : spring_map(b))
            big_springs += kv.first.first == big && norm2(kv.second) > 0 ? 1 : 0;
        }
      }
    }
    EXPECT_GT(a.rebuild_count(), b.rebuild_count() + c.steps / 2) << c.name;
    EXPECT_GE(max_springs, 2) << c.name << ": no loaded tangential springs to carry";
    if (big >= 0) {
      EXPECT_GE(big_springs, 8) << c.name << ": too few loaded springs on the large sphere's side (" << big_springs << ")";
    }
  }
}

// Reference: the layout SlicedRows documents (kernels/contact_forces.hpp), checked slot by slot
// on the host against the list it copies: the q-th slot of bed particle i at
// base(i / W) + q W + i % W, a slice W times as long as its longest bed row, a large particle's
// row left out; and springs_from_slices writes every bed slot's spring back and no other.
TEST(SlicedRows, HoldTheListsBedRowsInterleavedBySlices) {
  const double d = 0.005;
  EngineConfig cfg;
  cfg.dt = 1e-5;
  cfg.force_scheme = ForceScheme::gather;
  const MaterialTable mats({Material{5e7, 0.4, 0.8, 0.5}});
  Engine e(cfg, mats, {large_on_pile(d)});
  e.run(300);
  const NeighborList& list = e.neighbors();
  SlicedRows rows;
  rows.build(e.state(), e.geometries(), list);
  constexpr slot_t W = SlicedRows::kWidth;
  const index_t n = e.state().size();
  ASSERT_NE(n % W, 0) << "the last slice should be partial";
  auto off = Kokkos::create_mirror_view_and_copy(HostSpace(), list.offset);
  auto idx = Kokkos::create_mirror_view_and_copy(HostSpace(), list.idx);
  auto xi = Kokkos::create_mirror_view_and_copy(HostSpace(), list.xi);
  auto radius = Kokkos::create_mirror_view_and_copy(HostSpace(), e.state().radius);
  auto base = Kokkos::create_mirror_view_and_copy(HostSpace(), rows.base);
  auto len = Kokkos::create_mirror_view_and_copy(HostSpace(), rows.len);
  auto sidx = Kokkos::create_mirror_view_and_copy(HostSpace(), rows.idx);
  auto sxi = Kokkos::create_mirror_view_and_copy(HostSpace(), rows.xi);
  const double r_large = e.geometry(0).r_large;
  const index_t nslices = (n + W - 1) / W;
  ASSERT_EQ(static_cast<index_t>(base.extent(0)), nslices + 1);
  EXPECT_EQ(base(0), 0);
  EXPECT_EQ(base(nslices), rows.slots);
  int large = 0, loaded = 0;
  for (index_t c = 0; c < nslices; ++c) {
    slot_t widest = 0;
    for (index_t i = c * W; i < std::min<index_t>(n, (c + 1) * W); ++i) {
      const slot_t row = off(i + 1) - off(i);
      if (radius(i) > r_large) {
        ++large;
        EXPECT_EQ(len(i), 0) << "large particle " << i;
        continue;
      }
      ASSERT_EQ(len(i), row) << "particle " << i;
      widest = std::max(widest, row);
      for (slot_t q = 0; q < row; ++q) {
        const slot_t k = base(c) + q * W + i % W;
        ASSERT_EQ(sidx(k), idx(off(i) + q)) << "particle " << i << " slot " << q;
        for (int a = 0; a < 3; ++a) ASSERT_EQ(bits(sxi(k, a)), bits(xi(off(i) + q, a))) << "particle " << i;
        loaded += norm2(Vec3(xi(off(i) + q, 0), xi(off(i) + q, 1), xi(off(i) + q, 2))) > 0 ? 1 : 0;
      }
    }
    EXPECT_EQ(base(c + 1) - base(c), widest * W) << "slice " << c;
  }
  EXPECT_EQ(large, 1);
  EXPECT_GT(loaded, 50) << "too few loaded springs to test their copy";

  // Back: into a list whose springs are all NaN, every bed slot's comes back bit for bit, and
  // the large row's slots are left as they were.
  NeighborList back = list;
  back.xi = Vec3View("xi", list.xi.extent(0));
  Kokkos::deep_copy(back.xi, std::numeric_limits<double>::quiet_NaN());
  springs_from_slices(back, rows);
  auto bxi = Kokkos::create_mirror_view_and_copy(HostSpace(), back.xi);
  for (index_t i = 0; i < n; ++i)
    for (slot_t k = off(i); k < off(i + 1); ++k)
      for (int a = 0; a < 3; ++a) {
        if (radius(i) > r_large)
          ASSERT_TRUE(std::isnan(bxi(k, a))) << "large particle " << i << ": its slots were written";
        else
          ASSERT_EQ(bits(bxi(k, a)), bits(xi(k, a))) << "particle " << i << " slot " << k - off(i);
      }
}

// A rebuild of an engine whose sizes do not change allocates no device memory: the sort's
// scratch and the lists are kept (on a GPU every allocation and free costs tens to hundreds of
// microseconds, and a sheared batch rebuilds every few steps). Reference: Kokkos Tools'
// allocation callback (bench/kokkos_counts.hpp) counts every View allocation.
TEST(NeighborHistory, RebuildsOfAnUnchangedEngineAllocateNothing) {
  const double d = 0.005;
  EngineConfig cfg;
  cfg.dt = 1e-5;
  const MaterialTable mats({Material{5e7, 0.4, 0.8, 0.5}});
  for (ForceScheme scheme : {ForceScheme::gather, ForceScheme::pair_once, ForceScheme::sliced, ForceScheme::scatter}) {
    cfg.force_scheme = scheme;
    Engine e(cfg, mats, {sliding_pile(d, 6, 3, 3)});
    e.step();
    e.force_rebuild();  // list sizes settle
    KokkosCounter counter;
    for (int k = 0; k < 3; ++k) e.force_rebuild();
    EXPECT_EQ(counter.counts().allocations, 0)
        << (force_scheme_name(scheme));
    EXPECT_GT(counter.counts().launches, 3 * 10) << "the rebuilds ran";
  }
}

// Reference: LIGGGHTS tangential history. In a frictional gas (collisions start and end all
// the time, pairs leave the list and come back), every step: a slot out of contact holds
// exactly zero; a slot that just came into contact holds at most one increment dt |v_t|
// (it started from zero, not from a stale value); the two sides are exact negatives.
TEST(NeighborHistory, SpringStartsAtZeroAndResetsWhenContactEnds) {
  const double r = 1e-3;
  std::mt19937_64 rng(99);
  const GasCase c{"gas", {}, 12, 12, 0, 12, 110};
  SystemSpec s = random_gas(c, r, 0.3, rng, /*spin=*/true);
  EngineConfig cfg;
  cfg.dt = 2e-5;
  cfg.skin = 0.2 * r;
  const MaterialTable mats({Material{1e6, 0.4, 0.8, 0.5}});
  Engine e(cfg, mats, {s});
  std::map<std::pair<gid_t, gid_t>, bool> was_touching;
  std::map<std::pair<gid_t, gid_t>, int> contacts_of_pair;
  int started = 0, ended = 0, recontacts = 0;
  for (int k = 0; k < 500; ++k) {
    e.step();
    const HostState h = host_state(e);
    const HostList l = host_list(e);
    const SystemGeometry& g = e.geometry(0);
    std::map<std::pair<gid_t, gid_t>, bool> now;
    for (std::size_t i = 0; i < l.partners.size(); ++i) {
      for (std::size_t q = 0; q < l.partners[i].size(); ++q) {
        const gid_t j = l.partners[i][q];
        const Vec3 xi = l.springs[i][q];
        const double rsum = h.r[i] + h.r[j];
        const bool touching = norm2(minimum_image(g, h.x[i] - h.x[j])) < rsum * rsum;
        const auto key = std::make_pair(static_cast<gid_t>(i), j);
        now[key] = touching;
        // exact antisymmetry of the two sides' springs
        const auto& back = l.partners[j];
        const std::size_t p = std::lower_bound(back.begin(), back.end(), static_cast<gid_t>(i)) - back.begin();
        const Vec3 o = l.springs[j][p];  // == on doubles: exact, and +0 == -0
        ASSERT_TRUE(xi.x == -o.x && xi.y == -o.y && xi.z == -o.z) << "step " << k << ": springs " << i << "<->" << j;
        if (!touching) {
          ASSERT_TRUE(same(xi, Vec3())) << "step " << k << ": pair " << i << "-" << j << " out of contact, |xi| = " << norm(xi);
          if (was_touching.count(key) && was_touching[key]) ++ended;
          continue;
        }
        if (!(was_touching.count(key) && was_touching[key])) {
          const double vt_bound = norm(h.v[i] - h.v[j]) + h.r[i] * norm(h.w[i]) + h.r[j] * norm(h.w[j]);
          ASSERT_LE(norm(xi), 1.5 * cfg.dt * vt_bound + 1e-18)
              << "step " << k << ": new contact " << i << "-" << j << " did not start from zero";
          ++started;
          if (++contacts_of_pair[key] > 1) ++recontacts;
        }
      }
    }
    was_touching.swap(now);
  }
  // Both directions count: each physical contact appears twice.
  EXPECT_GT(started, 100);
  EXPECT_GT(ended, 100);
  EXPECT_GT(recontacts, 0) << "no pair came back into contact";
}

// Reference: the same pile with another skin. The skin only moves the rebuilds; the
// trajectory, springs and diagnostics must be identical bit for bit.
TEST(NeighborSkin, TrajectoryBitwiseIndependentOfSkin) {
  const double d = 0.005, r = 0.5 * d;
  const SystemSpec s = sliding_pile(d, 6, 3, 11);
  const MaterialTable mats({Material{5e7, 0.4, 0.8, 0.5}});
  EngineConfig thin, thick;
  thin.dt = thick.dt = 1e-5;
  thin.skin = 0.1 * r;
  thick.skin = 0.4 * r;
  Engine a(thin, mats, {s}), b(thick, mats, {s});
  for (int k = 0; k < 4; ++k) {
    a.run(200);
    b.run(200);
    expect_bitwise_equal(a, b, "step " + std::to_string(a.step_count()));
    if (HasFatalFailure()) return;
    const Diagnostics da = a.diagnostics()[0], db = b.diagnostics()[0];
    EXPECT_EQ(bits(da.kinetic_translational), bits(db.kinetic_translational));
    EXPECT_EQ(bits(da.kinetic_rotational), bits(db.kinetic_rotational));
    EXPECT_EQ(bits(da.elastic), bits(db.elastic));
    EXPECT_EQ(da.contacts, db.contacts);
  }
  EXPECT_GT(a.rebuild_count(), b.rebuild_count() + 2) << "the skins should give different rebuild schedules";
}

// wrap (kernels/particles.hpp): every position comes back into [lo, lo + len), shifted by a whole
// number of box lengths (reference: the definition of the periodic image), and a position inside
// the box keeps the bits of the general formula lo + (s - len floor(s / len)), s = x - lo, which
// the short path skips (reference: that formula, written out here). Boxes: three, two of them
// with the rounding cases at the faces (lo + s rounding up to the upper face; s / len rounding up
// to a whole number); positions inside, just past either face, many boxes away, the faces
// themselves and one ulp either side of them.
TEST(Wrap, BringsEveryPositionIntoTheBoxByWholeBoxLengths) {
  struct Box {
    double lo, len;
  };
  const Box boxes[] = {{-0.0513, 0.1031}, {-0.4990302968831145, 1.5663834508269392},
                       {0.0023987616094766494, 0.07870640200116975}};
  std::mt19937_64 rng(11);
  int inside = 0, crossed = 0;
  for (const Box& b : boxes) {
    const double lo = b.lo, len = b.len, hi = lo + len;
    std::vector<double> xs;
    for (int k = 0; k < 40000; ++k) xs.push_back(lo + len * (7.0 * std::generate_canonical<double, 64>(rng) - 3.0));
    for (double e : {lo, hi, lo + 2 * len, lo + 3 * len, lo - len, 0.0, -0.0})
      for (double x : {e, std::nextafter(e, -1e9), std::nextafter(e, 1e9)}) xs.push_back(x);
    for (const double x : xs) {
      const double w = wrap(x, lo, len);
      ASSERT_GE(w, lo) << "x = " << x << ", box " << lo << " + " << len;
      ASSERT_LT(w, hi) << "x = " << x << ", box " << lo << " + " << len;
      const double k = (x - w) / len;
      ASSERT_NEAR(k, std::round(k), 1e-9) << "not a whole number of boxes, x = " << x;
      double s = x - lo;
      s -= len * std::floor(s / len);
      if (x >= lo && x < hi && s >= 0 && s < len && lo + s < hi) {
        ++inside;
        ASSERT_EQ(bits(w), bits(lo + s)) << "an inside position moved, x = " << x;
      } else {
        ++crossed;
      }
    }
  }
  EXPECT_GT(inside, 15000);
  EXPECT_GT(crossed, 60000);
}

// Reference: the definition of the minimum image, d' = d - k len with k an integer and
// |d'| <= len/2, for differences of two positions inside the box (what the hot loops feed
// BoxImage); plus exact oddness, image(-d) == -image(d) bit for bit, which the two sides of a
// pair rely on, and agreement with the general minimum_image (nearbyint) away from |d| = len/2.
TEST(BoxImage, ExactlyOddNearestImageOfInBoxDifferences) {
  SystemGeometry g;
  g.lo[0] = -0.0513;
  g.lo[1] = 0.0217;
  g.len[0] = 0.1031;
  g.len[1] = 0.0779;
  const BoxImage image(g);
  std::mt19937_64 rng(7);
  std::vector<Vec3> d;
  for (int k = 0; k < 200000; ++k) {
    Vec3 a, b;
    for (Vec3* p : {&a, &b}) {
      p->x = g.lo[0] + g.len[0] * std::generate_canonical<double, 64>(rng);
      p->y = g.lo[1] + g.len[1] * std::generate_canonical<double, 64>(rng);
      p->z = std::generate_canonical<double, 64>(rng) - 0.5;
    }
    d.push_back(a - b);
  }
  // the edges: half a box (a tie, kept), one ulp either side of it, a whole box, zeros
  for (double hx : {0.5 * g.len[0], std::nextafter(0.5 * g.len[0], 1.0), std::nextafter(0.5 * g.len[0], 0.0),
                    std::nextafter(g.len[0], 0.0), 0.0, -0.0, 1e-300})
    d.push_back(Vec3(hx, 0.5 * g.len[1], 0.25));
  int ties = 0;
  for (const Vec3& v : d) {
    const Vec3 p = image(v), m = image(-v);
    ASSERT_TRUE(same(m, -p)) << "not odd at d = (" << v.x << ", " << v.y << ")";
    const double len[2] = {g.len[0], g.len[1]};
    const double din[2] = {v.x, v.y}, dout[2] = {p.x, p.y};
    for (int a = 0; a < 2; ++a) {
      ASSERT_LE(std::abs(dout[a]), 0.5 * len[a]) << "not the nearest image, axis " << a << ", d = " << din[a];
      const double k = (din[a] - dout[a]) / len[a];
      ASSERT_NEAR(k, std::round(k), 1e-12) << "shift not a whole box, axis " << a << ", d = " << din[a];
      ASSERT_LE(std::abs(std::round(k)), 1.0);
    }
    ASSERT_EQ(bits(p.z), bits(v.z));
    const Vec3 q = minimum_image(g, v);
    if (std::abs(std::abs(v.x) - 0.5 * len[0]) < 1e-12 * len[0] ||
        std::abs(std::abs(v.y) - 0.5 * len[1]) < 1e-12 * len[1]) {
      ++ties;
      continue;
    }
    ASSERT_TRUE(p.x == q.x && p.y == q.y) << "differs from minimum_image at d = (" << v.x << ", " << v.y << ")";
  }
  EXPECT_GE(ties, 4);
}

}  // namespace
}  // namespace segforce
