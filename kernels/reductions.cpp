#include "kernels/reductions.hpp"

#include <algorithm>

namespace segforce {

ReductionPlan ReductionPlan::make(const std::vector<std::pair<gid_t, gid_t>>& ranges) {
  ReductionPlan p;
  p.nsystems = static_cast<index_t>(ranges.size());
  std::vector<index_t> sys, g0, g1, first(ranges.size() + 1, 0);
  for (std::size_t s = 0; s < ranges.size(); ++s) {
    first[s] = static_cast<index_t>(sys.size());
    for (gid_t g = ranges[s].first; g < ranges[s].second; g += kChunk) {
      sys.push_back(static_cast<index_t>(s));
      g0.push_back(static_cast<index_t>(g));
      g1.push_back(static_cast<index_t>(g + kChunk < ranges[s].second ? g + kChunk : ranges[s].second));
    }
  }
  first[ranges.size()] = static_cast<index_t>(sys.size());
  p.nchunks = static_cast<index_t>(sys.size());
  index_t most = 0;
  for (std::size_t s = 0; s < ranges.size(); ++s) most = std::max(most, first[s + 1] - first[s]);
  while ((index_t(1) << p.tree_levels) < most) ++p.tree_levels;
  p.one_launch = most <= kTeamChunks;
  p.chunk_scratch = Scratch(
      Kokkos::ViewAllocateWithoutInitializing("segforce::ReductionPlan::chunk_scratch"), p.nchunks, kMaxReduceColumns);
  p.out_scratch = Scratch(
      Kokkos::ViewAllocateWithoutInitializing("segforce::ReductionPlan::out_scratch"), p.nsystems, kMaxReduceColumns);
  p.out_host = Kokkos::create_mirror_view(p.out_scratch);
  auto up = [](const std::vector<index_t>& h, const char* label) {
    IndexView d(std::string(label), h.size());
    auto m = Kokkos::create_mirror_view(d);
    for (std::size_t k = 0; k < h.size(); ++k) m(k) = h[k];
    Kokkos::deep_copy(d, m);
    return d;
  };
  p.chunk_system = up(sys, "segforce::ReductionPlan::chunk_system");
  p.chunk_gid_begin = up(g0, "segforce::ReductionPlan::chunk_gid_begin");
  p.chunk_gid_end = up(g1, "segforce::ReductionPlan::chunk_gid_end");
  p.system_chunk_begin = up(first, "segforce::ReductionPlan::system_chunk_begin");
  return p;
}

}  // namespace segforce
