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
// pairing done on the host). It is one launch per read instead of 2 + log2(chunks); the time
// that saves was not measured alone (bench/RESULTS.md, 2026-12-23: the small engines' gain
// includes it).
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

namespace detail {

// The reduction's steps, shared by both ways of launching them: a chunk's serial sum, one level
// of a system's tree at one chunk, a system's result.
template <int NV, class F>
struct ChunkTree {
  ReductionPlan::Scratch chunk, out;
  IndexView cb, ce, scb, index_of_gid;
  Kokkos::Array<int, NV> is_max;
  F f;

  KOKKOS_INLINE_FUNCTION double identity(int a) const { return is_max[a] ? -1.0e300 : 0.0; }
  // Chunk c: its gids in order, one after the other. The indices of kAhead gids are read before
  // any of them is folded in, so that a GPU thread has that many particles' loads in flight
  // instead of one dependent pair of loads at a time (the fold order is the same: the same bits).
  static constexpr int kAhead = 8;
  KOKKOS_INLINE_FUNCTION void sum_chunk(index_t c) const {
    double acc[NV];
    for (int a = 0; a < NV; ++a) acc[a] = identity(a);
    gid_t g = cb(c);
    const gid_t e = ce(c);
    for (; g + kAhead <= e; g += kAhead) {
      index_t ii[kAhead];
      for (int k = 0; k < kAhead; ++k) ii[k] = index_of_gid(g + k);
      for (int k = 0; k < kAhead; ++k) f(ii[k], acc);
    }
    for (; g < e; ++g) f(index_of_gid(g), acc);
    for (int a = 0; a < NV; ++a) chunk(c, a) = acc[a];
  }
  // The tree level of `stride` at chunk c of the system whose chunks are [c0, c1).
  KOKKOS_INLINE_FUNCTION void combine(index_t c, index_t c0, index_t c1, index_t stride) const {
    if ((c - c0) % (2 * stride) != 0 || c + stride >= c1) return;
    for (int a = 0; a < NV; ++a) {
      const double p = chunk(c, a), q = chunk(c + stride, a);
      chunk(c, a) = is_max[a] ? (q > p ? q : p) : p + q;
    }
  }
  KOKKOS_INLINE_FUNCTION void result(index_t s) const {
    const index_t c0 = scb(s), c1 = scb(s + 1);
    for (int a = 0; a < NV; ++a) out(s, a) = c0 < c1 ? chunk(c0, a) : identity(a);
  }
};

}  // namespace detail

// f(i, double (&acc)[NV]) folds particle i into acc (add for Sum columns; for Max columns it
// should write max(acc, value)). `index_of_gid` maps a gid to its current index.
template <int NV, class F>
std::vector<std::array<double, NV>> reduce_systems(const ReductionPlan& plan, const IndexView& index_of_gid,
                                                  std::array<Op, NV> ops, F f) {
  static_assert(NV >= 1 && NV <= kMaxReduceColumns, "reduce_systems: too many columns");
  Kokkos::Array<int, NV> is_max;
  for (int a = 0; a < NV; ++a) is_max[a] = ops[a] == Op::Max;
  const detail::ChunkTree<NV, F> t{plan.chunk_scratch, plan.out_scratch, plan.chunk_gid_begin, plan.chunk_gid_end,
                                   plan.system_chunk_begin, index_of_gid, is_max, f};
  auto scb = plan.system_chunk_begin;
  if (plan.one_launch) {
    using Team = Kokkos::TeamPolicy<ExecSpace>::member_type;
    const index_t levels = plan.tree_levels;
    Kokkos::parallel_for(
        "segforce::reduce_systems::teams", team_policy(plan.nsystems), KOKKOS_LAMBDA(const Team& team) {
          const index_t s = team.league_rank();
          const index_t c0 = scb(s), c1 = scb(s + 1);
          Kokkos::parallel_for(Kokkos::TeamThreadRange(team, c0, c1), [&](index_t c) { t.sum_chunk(c); });
          for (index_t level = 0; level < levels; ++level) {
            team.team_barrier();  // the level below is written
            const index_t stride = index_t(1) << level;
            Kokkos::parallel_for(Kokkos::TeamThreadRange(team, c0, c1), [&](index_t c) { t.combine(c, c0, c1, stride); });
          }
          team.team_barrier();
          Kokkos::single(Kokkos::PerTeam(team), [&]() { t.result(s); });
        });
  } else {
    auto csys = plan.chunk_system;
    Kokkos::parallel_for(
        "segforce::reduce_systems::chunks", Kokkos::RangePolicy<ExecSpace>(0, plan.nchunks),
        KOKKOS_LAMBDA(index_t c) { t.sum_chunk(c); });
    for (index_t level = 0; level < plan.tree_levels; ++level) {
      const index_t stride = index_t(1) << level;
      Kokkos::parallel_for(
          "segforce::reduce_systems::tree", Kokkos::RangePolicy<ExecSpace>(0, plan.nchunks), KOKKOS_LAMBDA(index_t c) {
            const index_t s = csys(c);
            t.combine(c, scb(s), scb(s + 1), stride);
          });
    }
    Kokkos::parallel_for(
        "segforce::reduce_systems::systems", Kokkos::RangePolicy<ExecSpace>(0, plan.nsystems),
        KOKKOS_LAMBDA(index_t s) { t.result(s); });
  }
  auto host = plan.out_host;
  Kokkos::deep_copy(host, plan.out_scratch);
  std::vector<std::array<double, NV>> r(plan.nsystems);
  for (index_t s = 0; s < plan.nsystems; ++s)
    for (int a = 0; a < NV; ++a) r[s][a] = host(s, a);
  return r;
}

}  // namespace segforce
