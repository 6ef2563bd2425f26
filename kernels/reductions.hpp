#pragma once
// Per-system reductions that are bitwise reproducible: particles are visited in gid order in
// fixed chunks of kChunk gids, each chunk summed serially by one thread, then the chunks of a
// system combined by a pairwise tree whose pairing is fixed by the chunk numbers (level l adds
// chunk c + 2^l into chunk c for c a multiple of 2^(l+1) within the system). The result depends
// neither on the thread count, nor on the memory order of the particles (sorts), nor on the
// other systems of a batch. Only S x NV doubles reach the host.
//
// Why a tree: a GPU runs one thread per chunk, so a long serial chunk or a serial sum over the
// chunks of a system is one thread walking thousands of entries (milliseconds at 1e6 particles);
// the tree costs log2(chunks) short launches. The scratch lives in the plan, so a reduction
// allocates nothing.
//
// A plan whose systems have at most kTeamChunks chunks each (the lid's force, read every step,
// and the diagnostics of beds up to 16384 spheres) runs all of that in one launch instead: a
// team per system sums its chunks, then walks the same tree levels between team barriers. The
// chunks, the pairing and so every bit of the result are the same (ReductionPlan::one_launch
// chooses; tests/test_reductions.cpp checks both ways against each other and against the
// pairing done on the host). One launch instead of 2 + log2(chunks) matters where a step of a
// small batch costs tens of microseconds.
#include "kernels/particles.hpp"

#include <array>
#include <vector>

namespace segforce {

constexpr index_t kChunk = 64;
// Most chunks per system for the one-launch reduction (ReductionPlan::make sets one_launch).
constexpr index_t kTeamChunks = 256;
// Columns a reduction may have (the scratch in the plan is this wide).
constexpr int kMaxReduceColumns = 16;

// Reduction plan over a gid range per system; gid ranges of systems are disjoint.
struct ReductionPlan {
  IndexView chunk_system;          // per chunk: system
  IndexView chunk_gid_begin;       // per chunk: first gid
  IndexView chunk_gid_end;
  IndexView system_chunk_begin;    // size S+1
  index_t nchunks = 0, nsystems = 0;
  index_t tree_levels = 0;  // ceil(log2(most chunks of one system))
  bool one_launch = false;  // a team per system, one launch (most chunks <= kTeamChunks)
  using Scratch = Kokkos::View<double**, MemSpace>;
  // (spelled through create_mirror_view: View::HostMirror is gone in Kokkos 5)
  using HostScratch = decltype(Kokkos::create_mirror_view(Scratch()));
  Scratch chunk_scratch;  // nchunks x kMaxReduceColumns
  Scratch out_scratch;    // nsystems x kMaxReduceColumns
  HostScratch out_host;
  // gid ranges [g0, g1) per system, from host
  static ReductionPlan make(const std::vector<std::pair<gid_t, gid_t>>& ranges);
};

enum class Op { Sum, Max };

// f(i, double (&acc)[NV]) folds particle i into acc (add for Sum columns; for Max columns it
// should write max(acc, value)). `index_of_gid` maps a gid to its current index.
template <int NV, class F>
std::vector<std::array<double, NV>> reduce_systems(const ReductionPlan& plan, const IndexView& index_of_gid,
                                                  std::array<Op, NV> ops, F f) {
  static_assert(NV >= 1 && NV <= kMaxReduceColumns, "reduce_systems: too many columns");
  auto chunk = plan.chunk_scratch;
  auto out = plan.out_scratch;
  auto cb = plan.chunk_gid_begin;
  auto ce = plan.chunk_gid_end;
  auto csys = plan.chunk_system;
  auto scb = plan.system_chunk_begin;
  Kokkos::Array<int, NV> is_max;
  for (int a = 0; a < NV; ++a) is_max[a] = ops[a] == Op::Max;
  auto host = plan.out_host;
  const auto to_host = [&]() {
    Kokkos::deep_copy(host, out);
    std::vector<std::array<double, NV>> r(plan.nsystems);
    for (index_t s = 0; s < plan.nsystems; ++s)
      for (int a = 0; a < NV; ++a) r[s][a] = host(s, a);
    return r;
  };
  if (plan.one_launch) {
    using Team = Kokkos::TeamPolicy<ExecSpace>::member_type;
    const index_t levels = plan.tree_levels;
    Kokkos::parallel_for(
        "segforce::reduce_systems::teams", team_policy(plan.nsystems), KOKKOS_LAMBDA(const Team& team) {
          const index_t s = team.league_rank();
          const index_t c0 = scb(s), c1 = scb(s + 1);
          Kokkos::parallel_for(Kokkos::TeamThreadRange(team, c0, c1), [&](index_t c) {
            double acc[NV];
            for (int a = 0; a < NV; ++a) acc[a] = is_max[a] ? -1.0e300 : 0.0;
            for (gid_t g = cb(c); g < ce(c); ++g) f(index_of_gid(g), acc);
            for (int a = 0; a < NV; ++a) chunk(c, a) = acc[a];
          });
          for (index_t level = 0; level < levels; ++level) {
            team.team_barrier();  // the level below is written
            const index_t stride = index_t(1) << level;
            Kokkos::parallel_for(Kokkos::TeamThreadRange(team, c0, c1), [&](index_t c) {
              if ((c - c0) % (2 * stride) != 0 || c + stride >= c1) return;
              for (int a = 0; a < NV; ++a) {
                const double p = chunk(c, a), q = chunk(c + stride, a);
                chunk(c, a) = is_max[a] ? (q > p ? q : p) : p + q;
              }
            });
          }
          team.team_barrier();
          Kokkos::single(Kokkos::PerTeam(team), [&]() {
            for (int a = 0; a < NV; ++a) out(s, a) = c0 < c1 ? chunk(c0, a) : (is_max[a] ? -1.0e300 : 0.0);
          });
        });
    return to_host();
  }
  Kokkos::parallel_for(
      "segforce::reduce_systems::chunks", Kokkos::RangePolicy<ExecSpace>(0, plan.nchunks), KOKKOS_LAMBDA(index_t c) {
        double acc[NV];
        for (int a = 0; a < NV; ++a) acc[a] = is_max[a] ? -1.0e300 : 0.0;
        for (gid_t g = cb(c); g < ce(c); ++g) f(index_of_gid(g), acc);
        for (int a = 0; a < NV; ++a) chunk(c, a) = acc[a];
      });
  for (index_t level = 0; level < plan.tree_levels; ++level) {
    const index_t stride = index_t(1) << level;
    Kokkos::parallel_for(
        "segforce::reduce_systems::tree", Kokkos::RangePolicy<ExecSpace>(0, plan.nchunks), KOKKOS_LAMBDA(index_t c) {
          const index_t s = csys(c);
          const index_t local = c - scb(s);
          if (local % (2 * stride) != 0 || c + stride >= scb(s + 1)) return;
          for (int a = 0; a < NV; ++a) {
            const double p = chunk(c, a), q = chunk(c + stride, a);
            chunk(c, a) = is_max[a] ? (q > p ? q : p) : p + q;
          }
        });
  }
  Kokkos::parallel_for(
      "segforce::reduce_systems::systems", Kokkos::RangePolicy<ExecSpace>(0, plan.nsystems),
      KOKKOS_LAMBDA(index_t s) {
        for (int a = 0; a < NV; ++a)
          out(s, a) = scb(s) < scb(s + 1) ? chunk(scb(s), a) : (is_max[a] ? -1.0e300 : 0.0);
      });
  return to_host();
}

}  // namespace segforce
