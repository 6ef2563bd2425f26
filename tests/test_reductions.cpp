// Per-system reductions (kernels/reductions.hpp).
//
// Reference: the reduction's documented order, done on the host: each system's gids in chunks of
// kChunk summed serially in gid order, then the chunks combined pairwise, level l adding chunk
// c + 2^l into chunk c for every c a multiple of 2^(l+1) within the system. Both ways of running
// it on the device (one launch with a team per system, or a launch per tree level) must give
// that result bit for bit, whatever the particles' memory order.
#include "kernels/reductions.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <numeric>
#include <random>
#include <utility>
#include <vector>

namespace segforce {
namespace {

std::uint64_t bits(double v) {
  std::uint64_t b;
  std::memcpy(&b, &v, sizeof b);
  return b;
}

// The documented order on the host: column 0 the sum of v, 1 the maximum of v, 2 the sum of v^2.
std::vector<std::array<double, 3>> host_reference(const std::vector<std::pair<gid_t, gid_t>>& ranges,
                                                  const std::vector<double>& by_gid) {
  std::vector<std::array<double, 3>> out;
  for (const auto& r : ranges) {
    std::vector<std::array<double, 3>> chunks;
    for (gid_t g0 = r.first; g0 < r.second; g0 += kChunk) {
      std::array<double, 3> acc = {0.0, -1.0e300, 0.0};
      for (gid_t g = g0; g < std::min<gid_t>(g0 + kChunk, r.second); ++g) {
        const double v = by_gid[static_cast<std::size_t>(g)];
        acc[0] += v;
        acc[1] = v > acc[1] ? v : acc[1];
        acc[2] += v * v;
      }
      chunks.push_back(acc);
    }
    const std::size_t nc = chunks.size();
    for (std::size_t stride = 1; stride < nc; stride *= 2)
      for (std::size_t c = 0; c + stride < nc; c += 2 * stride) {
        chunks[c][0] = chunks[c][0] + chunks[c + stride][0];
        chunks[c][1] = chunks[c + stride][1] > chunks[c][1] ? chunks[c + stride][1] : chunks[c][1];
        chunks[c][2] = chunks[c][2] + chunks[c + stride][2];
      }
    out.push_back(nc > 0 ? chunks[0] : std::array<double, 3>{0.0, -1.0e300, 0.0});
  }
  return out;
}

struct Data {
  std::vector<double> by_gid;
  Kokkos::View<double*, MemSpace> values;  // in a shuffled memory order
  IndexView index_of_gid;
};

Data shuffled_values(gid_t n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Data d;
  d.by_gid.resize(static_cast<std::size_t>(n));
  for (double& v : d.by_gid) v = u(rng) * std::pow(10.0, 6.0 * u(rng));  // rounding matters
  std::vector<index_t> where(static_cast<std::size_t>(n));
  std::iota(where.begin(), where.end(), 0);
  std::shuffle(where.begin(), where.end(), rng);
  d.values = Kokkos::View<double*, MemSpace>("values", n);
  d.index_of_gid = IndexView("index_of_gid", n);
  auto hv = Kokkos::create_mirror_view(d.values);
  auto hm = Kokkos::create_mirror_view(d.index_of_gid);
  for (gid_t g = 0; g < n; ++g) {
    hm(g) = where[static_cast<std::size_t>(g)];
    hv(where[static_cast<std::size_t>(g)]) = d.by_gid[static_cast<std::size_t>(g)];
  }
  Kokkos::deep_copy(d.values, hv);
  Kokkos::deep_copy(d.index_of_gid, hm);
  return d;
}

std::vector<std::array<double, 3>> reduce(const ReductionPlan& plan, const Data& d) {
  auto values = d.values;
  return reduce_systems<3>(plan, d.index_of_gid, {Op::Sum, Op::Max, Op::Sum},
                           KOKKOS_LAMBDA(index_t i, double(&acc)[3]) {
                             const double v = values(i);
                             acc[0] += v;
                             if (v > acc[1]) acc[1] = v;
                             acc[2] += v * v;
                           });
}

void expect_reference(const std::vector<std::array<double, 3>>& got, const std::vector<std::array<double, 3>>& want,
                      const char* how) {
  ASSERT_EQ(got.size(), want.size()) << how;
  for (std::size_t s = 0; s < want.size(); ++s)
    for (int a = 0; a < 3; ++a)
      EXPECT_EQ(bits(got[s][a]), bits(want[s][a])) << how << ": system " << s << " column " << a << ": " << got[s][a]
                                                   << " vs " << want[s][a];
}

// Systems of 0 (an empty range), 1, 63, 64, 65, 700 and 5000 gids (0 to 79 chunks, trees of 0 to
// 7 levels, levels with an odd chunk out), and a gap between ranges: the plan the lid's force
// and a small batch's diagnostics use, within kTeamChunks.
TEST(Reductions, OneLaunchAndPerLevelLaunchesGiveTheDocumentedPairingBitwise) {
  const std::vector<gid_t> sizes = {0, 1, 63, 64, 65, 700, 5000};
  std::vector<std::pair<gid_t, gid_t>> ranges;
  gid_t g = 0;
  for (gid_t n : sizes) {
    ranges.emplace_back(g, g + n);
    g += n + 3;  // gids outside every range
  }
  const Data d = shuffled_values(g, 7);
  const auto want = host_reference(ranges, d.by_gid);
  ReductionPlan plan = ReductionPlan::make(ranges);
  ASSERT_TRUE(plan.one_launch) << "every system within kTeamChunks chunks";
  ASSERT_EQ(plan.tree_levels, 7);
  expect_reference(reduce(plan, d), want, "one launch");
  plan.one_launch = false;
  expect_reference(reduce(plan, d), want, "per-level launches");
  // And it is a sum: against a plain one, to the rounding of 5000 terms.
  double plain = 0;
  for (gid_t k = ranges.back().first; k < ranges.back().second; ++k) plain += d.by_gid[static_cast<std::size_t>(k)];
  EXPECT_NEAR(want.back()[0], plain, 1e-9 * 5000 * 1e6);
}

// A system of more than kTeamChunks chunks runs by launches (one team would walk it alone); both
// ways still agree with the reference.
TEST(Reductions, LargeSystemsRunByLevelLaunchesBothWaysAgree) {
  const gid_t n = (kTeamChunks + 5) * kChunk + 17;
  const std::vector<std::pair<gid_t, gid_t>> ranges = {{0, n}, {n, n + 100}};
  const Data d = shuffled_values(n + 100, 11);
  const auto want = host_reference(ranges, d.by_gid);
  ReductionPlan plan = ReductionPlan::make(ranges);
  ASSERT_FALSE(plan.one_launch);
  expect_reference(reduce(plan, d), want, "per-level launches");
  plan.one_launch = true;
  expect_reference(reduce(plan, d), want, "one launch");
}

}  // namespace
}  // namespace segforce
