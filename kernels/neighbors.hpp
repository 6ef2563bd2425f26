#pragma once
// Contact detection: per-system cell grids, particles sorted by cell at every rebuild, and a
// full Verlet list (each particle lists all partners within r_i + r_j + skin) whose entries are
// kept in ascending partner order key (ParticleState::okey, a persistent id of its own). That
// order makes each particle's force sum independent of where particles sit in memory, so the
// trajectory does not depend on when rebuilds happen, on the thread count, or on the other
// systems of a batch.
//
// Particles larger than their system's r_large (intruders) are not binned with the others:
// every particle checks its system's short list of large ones directly, and a large particle
// scans the cells within its own reach. The cell size therefore follows the bed particles.
// A large particle's row (hundreds of partners among thousands of candidates for an intruder of
// 8 bed diameters) is built by a team of threads, so that it does not hold up the launch
// (build_neighbor_list); the gather force kernel sums such rows by a team too.
#include "kernels/particles.hpp"

#include <vector>

namespace segforce {

struct NeighborList {
  SlotView offset;  // size N+1: slots of particle i are [offset(i), offset(i+1))
  IndexView idx;    // partner index per slot
  // Partner's order key per slot (ParticleState::okey, the rows' sort key; keys are below the
  // particle count, so they fit an index_t): what the carry-over, the pair links and the scatter
  // scheme compare, read beside idx instead of looked up through it.
  IndexView key;
  Vec3View xi;      // tangential spring per slot (this side's copy), m
  // The pair-once scheme's rows (filled by build_pair_links; empty when the engine does not
  // need them). A particle owns the pairs whose partner has a higher order key, its slots
  // [owned(i), offset(i + 1)); the results of each pair lie in one row, the rows of all pairs
  // dense in the owners' order: slot k of i, if i owns the pair, at row k + row_shift(i).
  SlotView owned;      // per particle: its first owned slot
  SlotView row_shift;  // per particle: row of an owned slot minus the slot
  SlotView link;       // per slot [offset(i), owned(i)) of a pair j owns: the row of the pair
  slot_t slots = 0;
};

struct CellBins {
  IndexView cell_start;   // per global cell, first sorted index; size ncells+1
  IndexView cell_of;      // global cell of each particle at the last rebuild
  IndexView order;        // scratch: sorted position -> previous index
  IndexView large_prefix; // size N+1: number of large particles before sorted index i
  IndexView large_idx;    // indices of large particles, in sorted order
  index_t nlarge = 0;     // how many (the first nlarge entries of large_idx)
  Vec3View x_build;       // positions at the last rebuild
  // Scratch of the counting sort, kept between rebuilds (allocated on first use): a device
  // allocation and its free cost tens to hundreds of microseconds on a GPU, at every rebuild.
  IndexView cell_count;   // per global cell (size ncells+1)
  IndexView rank;         // per particle: its place among its cell's particles
  // Scratch of build_neighbor_list's one search per bed particle (kept between rebuilds): each
  // particle's partners in order-key order, up to row_cap of them, before they go into the list. In the
  // memory space's own layout: a particle's row contiguous on the host (LayoutRight), the threads
  // of a GPU warp, which search consecutive particles, reading and writing adjacent words at each
  // slot (LayoutLeft; not yet timed on a GPU). The capacity only grows: one long row (a sphere
  // just below r_large, a large skin) costs n x row_cap x 8 bytes (rows and row_keys) for the
  // engine's life.
  using RowView = Kokkos::View<index_t**, MemSpace>;
  RowView rows;
  RowView row_keys;  // the partners' order keys beside rows (the insertion compares these)
  slot_t row_cap = 0;
  Kokkos::View<slot_t, MemSpace> longest;  // the longest bed row of a search whose rows did not fit (0: all did)
  index_t ncells = 0;
};

// Global cell of a particle in its system's grid (periodic x, y; clamped z).
KOKKOS_INLINE_FUNCTION void cell_coords(const SystemGeometry& g, const Vec3& x, int c[3]) {
  const double p[3] = {x.x, x.y, x.z};
  for (int a = 0; a < 3; ++a) {
    int k = static_cast<int>(math::floor((p[a] - g.lo[a]) * (g.ncell[a] / g.len[a])));
    c[a] = k < 0 ? 0 : (k >= g.ncell[a] ? g.ncell[a] - 1 : k);
  }
}
KOKKOS_INLINE_FUNCTION index_t cell_index(const SystemGeometry& g, int cx, int cy, int cz) {
  return g.cell_begin + (cz * g.ncell[1] + cy) * g.ncell[0] + cx;
}

// Host side: sizes the cell grid of each system from its bin radius and its skin (geoms[s].skin).
// Throws with a clear message when a periodic box is too small for three cells.
void size_cell_grids(std::vector<SystemGeometry>& geoms, const std::vector<double>& r_bin);

// Sorts particles of every system by (cell, gid), permuting the whole state; fills bins.
// `scratch` must have the same size as `state`; after the call it holds the previous state.
void sort_by_cell(ParticleState& state, ParticleState& scratch, CellBins& bins, const GeometryView& geom,
                  index_t nsystems);

// Builds `list` (entries in ascending partner order key) from the sorted state and bins, and
// carries each persisting pair's spring over from `old_list`, whose particle i is now at the
// position p with bins.order(p) == i (its rows' keys, NeighborList::key, are what the carry-over
// walks).
// A bed particle's candidates are searched once: its partners go in key order into a scratch row
// of bins.row_cap slots (grown, and the search redone, when a row is longer), then into the list.
void build_neighbor_list(const ParticleState& state, CellBins& bins, const GeometryView& geom,
                         const NeighborList& old_list, NeighborList& list);

// Fills list.owned, list.row_shift and list.link (a particle owns the pairs whose partner has the
// higher order key; every list is symmetric: j lists i whenever i
// lists j, the cut-off being symmetric; a list that is not throws). The rows number
// list.slots / 2 pairs.
void build_pair_links(const ParticleState& state, NeighborList& list);


}  // namespace segforce
