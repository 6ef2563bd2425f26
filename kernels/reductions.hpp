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
#include "kernels/particles.hpp"

#include <array>
#include <vector>

namespace segforce {

constexpr index_t kChunk = 64;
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
  auto host = plan.out_host;
  Kokkos::deep_copy(host, out);
  std::vector<std::array<double, NV>> r(plan.nsystems);
  for (index_t s = 0; s < plan.nsystems; ++s)
    for (int a = 0; a < NV; ++a) r[s][a] = host(s, a);
  return r;
}

}  // namespace segforce
