#include "kernels/neighbors.hpp"

#include <stdexcept>
#include <string>

namespace segforce {

void size_cell_grids(std::vector<SystemGeometry>& geoms, const std::vector<double>& r_bin) {
  index_t next = 0;
  for (std::size_t s = 0; s < geoms.size(); ++s) {
    SystemGeometry& g = geoms[s];
    g.cell_size = 2.0 * r_bin[s] + g.skin;
    for (int a = 0; a < 3; ++a) {
      int n = static_cast<int>(g.len[a] / g.cell_size);
      if (a < 2 && n < 3)
        throw std::invalid_argument("system " + std::to_string(s) + ": periodic box length " +
                                    std::to_string(g.len[a]) + " m along " + "xy"[a] +
                                    " holds fewer than 3 cells of " + std::to_string(g.cell_size) +
                                    " m (2 r_max + skin); make the box at least 3 cells long");
      g.ncell[a] = n < 1 ? 1 : n;
    }
    g.cell_begin = next;
    const long long cells = 1LL * g.ncell[0] * g.ncell[1] * g.ncell[2];
    if (cells > (1LL << 30)) throw std::invalid_argument("system " + std::to_string(s) + ": cell grid too large");
    next += static_cast<index_t>(cells);
  }
}

namespace {

template <class V>
void permute_into(const V& dst, const V& src, const IndexView& order) {
  using T = typename V::value_type;
  const index_t n = static_cast<index_t>(src.extent(0));
  if constexpr (V::rank == 2) {
    Kokkos::parallel_for(
        "segforce::sort_by_cell::permute3", Kokkos::RangePolicy<ExecSpace>(0, n), KOKKOS_LAMBDA(index_t p) {
          const index_t q = order(p);
          for (int a = 0; a < 3; ++a) dst(p, a) = src(q, a);
        });
  } else {
    Kokkos::parallel_for(
        "segforce::sort_by_cell::permute", Kokkos::RangePolicy<ExecSpace>(0, n),
        KOKKOS_LAMBDA(index_t p) { dst(p) = static_cast<T>(src(order(p))); });
  }
}

}  // namespace

void sort_by_cell(ParticleState& state, ParticleState& scratch, CellBins& bins, const GeometryView& geom,
                  index_t nsystems) {
  const index_t n = state.size();
  const index_t ncells = bins.ncells;
  auto x = state.x;
  auto sys = state.system;
  auto gid = state.gid;
  auto cell_of = bins.cell_of;
  auto order = bins.order;
  auto cell_start = bins.cell_start;
  if (bins.cell_count.extent(0) != static_cast<std::size_t>(ncells + 1))
    bins.cell_count = IndexView(Kokkos::ViewAllocateWithoutInitializing("segforce::CellBins::cell_count"), ncells + 1);
  if (bins.rank.extent(0) != static_cast<std::size_t>(n))
    bins.rank = IndexView(Kokkos::ViewAllocateWithoutInitializing("segforce::CellBins::rank"), n);
  auto count = bins.cell_count;
  auto slot = bins.rank;
  Kokkos::deep_copy(count, 0);

  // Counting sort by cell; the order inside a cell comes out of atomics (arbitrary) and is
  // then made canonical by sorting each cell's few entries by gid.
  Kokkos::parallel_for(
      "segforce::sort_by_cell::bin", Kokkos::RangePolicy<ExecSpace>(0, n), KOKKOS_LAMBDA(index_t i) {
        const SystemGeometry& g = geom(sys(i));
        int c[3];
        cell_coords(g, load(x, i), c);
        const index_t cell = cell_index(g, c[0], c[1], c[2]);
        cell_of(i) = cell;
        slot(i) = Kokkos::atomic_fetch_add(&count(cell), 1);
      });
  Kokkos::parallel_scan(
      "segforce::sort_by_cell::scan", Kokkos::RangePolicy<ExecSpace>(0, ncells + 1),
      KOKKOS_LAMBDA(index_t c, index_t & run, bool final) {
        const index_t v = c < ncells ? count(c) : 0;
        if (final) cell_start(c) = run;
        run += v;
      });
  Kokkos::parallel_for(
      "segforce::sort_by_cell::place", Kokkos::RangePolicy<ExecSpace>(0, n),
      KOKKOS_LAMBDA(index_t i) { order(cell_start(cell_of(i)) + slot(i)) = i; });
  Kokkos::parallel_for(
      "segforce::sort_by_cell::canonical", Kokkos::RangePolicy<ExecSpace>(0, ncells), KOKKOS_LAMBDA(index_t c) {
        const index_t b = cell_start(c), e = cell_start(c + 1);
        for (index_t k = b + 1; k < e; ++k) {
          const index_t v = order(k);
          const gid_t key = gid(v);
          index_t m = k - 1;
          while (m >= b && gid(order(m)) > key) {
            order(m + 1) = order(m);
            --m;
          }
          order(m + 1) = v;
        }
      });

  // Apply the permutation to every array of the state (scratch receives the sorted copy,
  // then the two swap so that `scratch` holds the previous order).
  permute_into(scratch.x, state.x, order);
  permute_into(scratch.v, state.v, order);
  permute_into(scratch.w, state.w, order);
  permute_into(scratch.f, state.f, order);
  permute_into(scratch.t, state.t, order);
  permute_into(scratch.radius, state.radius, order);
  permute_into(scratch.mass, state.mass, order);
  permute_into(scratch.inertia, state.inertia, order);
  permute_into(scratch.material, state.material, order);
  permute_into(scratch.mobility, state.mobility, order);
  permute_into(scratch.flags, state.flags, order);
  permute_into(scratch.system, state.system, order);
  permute_into(scratch.gid, state.gid, order);
  permute_into(scratch.okey, state.okey, order);
  std::swap(state, scratch);
  // cell_of was written in the old order; rewrite it in the new one.
  auto x2 = state.x;
  auto sys2 = state.system;
  Kokkos::parallel_for(
      "segforce::sort_by_cell::cells", Kokkos::RangePolicy<ExecSpace>(0, n), KOKKOS_LAMBDA(index_t i) {
        const SystemGeometry& g = geom(sys2(i));
        int c[3];
        cell_coords(g, load(x2, i), c);
        cell_of(i) = cell_index(g, c[0], c[1], c[2]);
      });
  (void)nsystems;

  // Large particles: a prefix count over the sorted order, then their indices.
  auto radius = state.radius;
  auto large_prefix = bins.large_prefix;
  Kokkos::parallel_scan(
      "segforce::sort_by_cell::large_scan", Kokkos::RangePolicy<ExecSpace>(0, n + 1),
      KOKKOS_LAMBDA(index_t i, index_t & run, bool final) {
        const index_t v = (i < n && radius(i) > geom(sys2(i)).r_large) ? 1 : 0;
        if (final) large_prefix(i) = run;
        run += v;
      });
  index_t nlarge = 0;
  Kokkos::deep_copy(nlarge, Kokkos::subview(large_prefix, n));
  bins.nlarge = nlarge;
  if (static_cast<index_t>(bins.large_idx.extent(0)) < nlarge)
    bins.large_idx = IndexView("segforce::CellBins::large_idx", nlarge);
  auto large_idx = bins.large_idx;
  Kokkos::parallel_for(
      "segforce::sort_by_cell::large_fill", Kokkos::RangePolicy<ExecSpace>(0, n), KOKKOS_LAMBDA(index_t i) {
        if (large_prefix(i + 1) != large_prefix(i)) large_idx(large_prefix(i)) = i;
      });
  Kokkos::deep_copy(bins.x_build, state.x);
}

namespace {

// The cells a particle's candidates lie in: the box [lo, hi] of cells around its own (wrapped in
// x and y, clamped in z), one cell deep for a bed particle and as deep as r_i + r_bin + skin for
// a large one; `cover` marks a periodic axis whose box spans every cell once.
struct CellBox {
  int lo[3], hi[3];
  bool cover[2];
  KOKKOS_INLINE_FUNCTION int count() const { return (hi[0] - lo[0] + 1) * (hi[1] - lo[1] + 1) * (hi[2] - lo[2] + 1); }
  // f(cell) for every global cell of the box (nested loops: no divisions, for the bed's rows).
  template <class F>
  KOKKOS_INLINE_FUNCTION void for_each_cell(const SystemGeometry& g, F&& f) const {
    for (int cz = lo[2]; cz <= hi[2]; ++cz)
      for (int yy = lo[1]; yy <= hi[1]; ++yy) {
        const int cy = cover[1] ? yy : (yy + g.ncell[1]) % g.ncell[1];
        for (int xx = lo[0]; xx <= hi[0]; ++xx) f(cell_index(g, cover[0] ? xx : (xx + g.ncell[0]) % g.ncell[0], cy, cz));
      }
  }
  // Global cell of the box's t-th cell (x fastest), 0 <= t < count(): for a team's threads.
  KOKKOS_INLINE_FUNCTION index_t cell(const SystemGeometry& g, int t) const {
    const int nx = hi[0] - lo[0] + 1, ny = hi[1] - lo[1] + 1;
    const int xx = lo[0] + t % nx, yy = lo[1] + (t / nx) % ny, cz = lo[2] + t / (nx * ny);
    const int cx = cover[0] ? xx : (xx + g.ncell[0]) % g.ncell[0];
    const int cy = cover[1] ? yy : (yy + g.ncell[1]) % g.ncell[1];
    return cell_index(g, cx, cy, cz);
  }
};

KOKKOS_INLINE_FUNCTION CellBox cell_box(const SystemGeometry& g, const Vec3& xi, double ri) {
  int c[3];
  cell_coords(g, xi, c);
  // Reach in cells: one for bed particles; enough to cover r_i + r_bin + skin for a large one.
  int reach[3] = {1, 1, 1};
  if (ri > g.r_large) {
    const double cut = ri + 0.5 * (g.cell_size + g.skin);  // r_i + r_bin + skin
    for (int a = 0; a < 3; ++a) {
      const double width = g.len[a] / g.ncell[a];
      reach[a] = 1 + static_cast<int>(cut / width);
    }
  }
  CellBox box;
  for (int a = 0; a < 3; ++a) {
    if (a < 2 && 2 * reach[a] + 1 >= g.ncell[a]) {  // periodic and covering: every cell once
      box.lo[a] = 0;
      box.hi[a] = g.ncell[a] - 1;
    } else if (a < 2) {
      box.lo[a] = c[a] - reach[a];
      box.hi[a] = c[a] + reach[a];
    } else {
      box.lo[a] = c[a] - reach[a] < 0 ? 0 : c[a] - reach[a];
      box.hi[a] = c[a] + reach[a] >= g.ncell[a] ? g.ncell[a] - 1 : c[a] + reach[a];
    }
    if (a < 2) box.cover[a] = 2 * reach[a] + 1 >= g.ncell[a];
  }
  return box;
}

// Calls visit(j) for every candidate partner j != i of particle i (unordered), exactly once:
// the bed particles of its cell box, then its system's large particles. One thread per
// particle; a large particle's row is built by a team instead (groups(), count_large and
// fill_large below), from the same candidates.
struct CandidateScan {
  Vec3View x;
  ScalarView radius;
  IndexView sys;
  GeometryView geom;
  IndexView cell_start, large_prefix, large_idx;

  template <class F>
  KOKKOS_INLINE_FUNCTION void operator()(index_t i, F&& visit) const {
    const SystemGeometry& g = geom(sys(i));
    cell_box(g, load(x, i), radius(i)).for_each_cell(g, [&](index_t cell) {
      for (index_t j = cell_start(cell); j < cell_start(cell + 1); ++j) {
        if (j == i || radius(j) > g.r_large) continue;
        visit(j);
      }
    });
    for (index_t k = large_prefix(g.begin); k < large_prefix(g.end); ++k) {
      const index_t j = large_idx(k);
      if (j != i) visit(j);
    }
  }

  // The same candidates of a large particle i in groups, for a team: group q < box.count() is
  // the q-th cell of its box, the others its system's large particles, one each.
  struct Groups {
    index_t i;
    Vec3 xi;
    double ri;
    BoxImage image;
    CellBox box;
    int ncells;
    index_t large_begin;
    int count;
  };
  KOKKOS_INLINE_FUNCTION Groups groups(index_t i) const {
    const SystemGeometry& g = geom(sys(i));
    Groups gr{i, load(x, i), radius(i), BoxImage(g), cell_box(g, load(x, i), radius(i)), 0, large_prefix(g.begin), 0};
    gr.ncells = gr.box.count();
    gr.count = gr.ncells + (large_prefix(g.end) - gr.large_begin);
    return gr;
  }
  // Calls partner(j) for every candidate j of group q within the list's cut-off of i.
  template <class F>
  KOKKOS_INLINE_FUNCTION void partners_in_group(const Groups& gr, int q, F&& partner) const {
    const SystemGeometry& g = geom(sys(gr.i));
    const auto within = [&](index_t j) {
      const double cut = gr.ri + radius(j) + g.skin;
      if (norm2(gr.image(gr.xi - load(x, j))) < cut * cut) partner(j);
    };
    if (q < gr.ncells) {
      const index_t cell = gr.box.cell(g, q);
      for (index_t j = cell_start(cell); j < cell_start(cell + 1); ++j)
        if (j != gr.i && radius(j) <= g.r_large) within(j);
    } else {
      const index_t j = large_idx(gr.large_begin + (q - gr.ncells));
      if (j != gr.i) within(j);
    }
  }
};

using TeamPolicy = Kokkos::TeamPolicy<ExecSpace>;
using TeamMember = TeamPolicy::member_type;
using ScratchCounter = Kokkos::View<slot_t*, ExecSpace::scratch_memory_space, Kokkos::MemoryUnmanaged>;

}  // namespace

void build_neighbor_list(const ParticleState& state, CellBins& bins, const GeometryView& geom,
                         const NeighborList& old_list, NeighborList& list) {
  const index_t n = state.size();
  CandidateScan scan{state.x, state.radius, state.system, geom, bins.cell_start, bins.large_prefix, bins.large_idx};
  auto x = state.x;
  auto radius = state.radius;
  auto sys = state.system;
  auto okey = state.okey;  // the rows' order (ParticleState::okey)
  auto large_idx = bins.large_idx;
  const index_t nlarge = bins.nlarge;
  // A large particle (an intruder: a few hundred partners among thousands of candidates) would
  // hold up a one-thread-per-particle launch for milliseconds on a GPU, whatever the batch's
  // size; its row is built by a team of threads instead: candidates spread over the team, the
  // row sorted by rank (order keys are distinct) and the springs carried by binary search.
  TeamPolicy large_policy = team_policy(nlarge > 0 ? nlarge : 1);
  if (static_cast<index_t>(list.offset.extent(0)) != n + 1) list.offset = SlotView("segforce::NeighborList::offset", n + 1);
  auto offset = list.offset;
  // 1. Each bed particle's partners, searched once, in order-key order into its scratch row (insertion:
  // a row holds a dozen or two), their count into offset(i + 1). A row longer than the capacity
  // records its length in `longest`; the capacity then grows to it and the search runs again.
  if (!bins.longest.is_allocated()) bins.longest = Kokkos::View<slot_t, MemSpace>("segforce::CellBins::longest");
  if (bins.row_cap == 0) bins.row_cap = 24;
  auto longest = bins.longest;
  for (;;) {
    const slot_t cap = bins.row_cap;
    if (static_cast<index_t>(bins.rows.extent(0)) != n || static_cast<slot_t>(bins.rows.extent(1)) < cap) {
      bins.rows = CellBins::RowView(Kokkos::ViewAllocateWithoutInitializing("segforce::CellBins::rows"), n, cap);
      bins.row_keys = CellBins::RowView(Kokkos::ViewAllocateWithoutInitializing("segforce::CellBins::row_keys"), n, cap);
    }
    auto rows = bins.rows;
    auto row_keys = bins.row_keys;
    Kokkos::parallel_for(
        "segforce::build_neighbor_list::search", Kokkos::RangePolicy<ExecSpace>(0, n), KOKKOS_LAMBDA(index_t i) {
          const SystemGeometry& g = geom(sys(i));
          const double ri = radius(i);
          if (ri > g.r_large) return;  // count_large
          const BoxImage image(g);
          const Vec3 xi = load(x, i);
          slot_t len = 0;
          scan(i, [&](index_t j) {
            const double cut = ri + radius(j) + g.skin;
            if (!(norm2(image(xi - load(x, j))) < cut * cut)) return;
            if (len < cap) {  // insertion into the ordered row
              const index_t key = static_cast<index_t>(okey(j));
              slot_t m = len - 1;
              while (m >= 0 && row_keys(i, m) > key) {
                rows(i, m + 1) = rows(i, m);
                row_keys(i, m + 1) = row_keys(i, m);
                --m;
              }
              rows(i, m + 1) = j;
              row_keys(i, m + 1) = key;
            }
            ++len;
          });
          offset(i + 1) = len;
          if (len > cap) Kokkos::atomic_fetch_max(&longest(), len);
        });
    slot_t need = 0;
    Kokkos::deep_copy(need, longest);
    if (need == 0) break;
    bins.row_cap = need + need / 4 + 1;  // the rows that did not fit, and headroom
    Kokkos::deep_copy(longest, slot_t(0));
  }
  if (nlarge > 0) {
    Kokkos::parallel_for(
        "segforce::build_neighbor_list::count_large", large_policy, KOKKOS_LAMBDA(const TeamMember& team) {
          const auto gr = scan.groups(large_idx(team.league_rank()));
          slot_t cnt = 0;
          Kokkos::parallel_reduce(
              Kokkos::TeamThreadRange(team, gr.count),
              [&](int q, slot_t& c) { scan.partners_in_group(gr, q, [&](index_t) { ++c; }); }, cnt);
          Kokkos::single(Kokkos::PerTeam(team), [&]() { offset(gr.i + 1) = cnt; });
        });
  }
  Kokkos::parallel_scan(
      "segforce::build_neighbor_list::scan", Kokkos::RangePolicy<ExecSpace>(0, n + 1),
      KOKKOS_LAMBDA(index_t i, slot_t & run, bool final) {
        const slot_t v = i < n ? offset(i + 1) : 0;
        if (final) offset(i) = run;
        run += v;
      });
  slot_t total = 0;
  Kokkos::deep_copy(total, Kokkos::subview(offset, n));
  list.slots = total;
  if (static_cast<slot_t>(list.idx.extent(0)) < total) {
    const slot_t cap = total + total / 5 + 16;  // headroom: fewer reallocations as the bed compacts
    list.idx = IndexView(Kokkos::ViewAllocateWithoutInitializing("segforce::NeighborList::idx"), cap);
    list.key = IndexView(Kokkos::ViewAllocateWithoutInitializing("segforce::NeighborList::key"), cap);
    list.xi = Vec3View(Kokkos::ViewAllocateWithoutInitializing("segforce::NeighborList::xi"), cap);
  }
  auto idx = list.idx;
  auto key = list.key;
  auto hist = list.xi;
  auto order = bins.order;
  auto old_offset = old_list.offset;
  auto old_key = old_list.key;
  auto old_hist = old_list.xi;
  const bool have_old = old_list.offset.extent(0) == static_cast<std::size_t>(n + 1) &&
                        static_cast<slot_t>(old_list.key.extent(0)) >= old_list.slots;

  auto rows = bins.rows;
  auto row_keys = bins.row_keys;
  // 2. The rows into the list, with the springs of the pairs that persist.
  Kokkos::parallel_for(
      "segforce::build_neighbor_list::fill", Kokkos::RangePolicy<ExecSpace>(0, n), KOKKOS_LAMBDA(index_t i) {
        const SystemGeometry& g = geom(sys(i));
        if (radius(i) > g.r_large) return;  // fill_large
        const slot_t b = offset(i);
        const slot_t e = offset(i + 1);
        for (slot_t s = b; s < e; ++s) {
          idx(s) = rows(i, s - b);
          key(s) = row_keys(i, s - b);
        }
        // Carry the springs of persisting pairs: both rows are in order-key order, so one merge walk.
        slot_t k = have_old ? old_offset(order(i)) : 0;
        const slot_t ke = have_old ? old_offset(order(i) + 1) : 0;
        for (slot_t s = b; s < e; ++s) {
          const index_t want = key(s);
          while (k < ke && old_key(k) < want) ++k;
          if (k < ke && old_key(k) == want) {
            for (int a = 0; a < 3; ++a) hist(s, a) = old_hist(k, a);
          } else {
            for (int a = 0; a < 3; ++a) hist(s, a) = 0.0;
          }
        }
      });
  if (nlarge > 0) {
    // 1. The partners in any order (a team counter), each slot's hist(s, 0) and hist(s, 1)
    // holding the partner's index and order key for now (both exact in a double: < 2^53);
    // 2. every partner to its rank among the row's order keys; 3. the springs, by binary search in
    // the old row (in order-key order too).
    large_policy.set_scratch_size(0, Kokkos::PerTeam(ScratchCounter::shmem_size(1)));
    Kokkos::parallel_for(
        "segforce::build_neighbor_list::fill_large", large_policy, KOKKOS_LAMBDA(const TeamMember& team) {
          const auto gr = scan.groups(large_idx(team.league_rank()));
          const index_t i = gr.i;
          const slot_t b = offset(i), len = offset(i + 1) - b;
          ScratchCounter filled(team.team_scratch(0), 1);
          Kokkos::single(Kokkos::PerTeam(team), [&]() { filled(0) = 0; });
          team.team_barrier();
          Kokkos::parallel_for(Kokkos::TeamThreadRange(team, gr.count), [&](int q) {
            scan.partners_in_group(gr, q, [&](index_t j) {
              const slot_t s = b + Kokkos::atomic_fetch_add(&filled(0), slot_t(1));
              hist(s, 0) = static_cast<double>(j);
              hist(s, 1) = static_cast<double>(okey(j));
            });
          });
          team.team_barrier();
          Kokkos::parallel_for(Kokkos::TeamThreadRange(team, len), [&](slot_t s) {
            const double k_s = hist(b + s, 1);
            slot_t rank = 0;
            for (slot_t u = 0; u < len; ++u) rank += hist(b + u, 1) < k_s ? 1 : 0;
            idx(b + rank) = static_cast<index_t>(hist(b + s, 0));
            key(b + rank) = static_cast<index_t>(k_s);
          });
          team.team_barrier();
          const slot_t k0 = have_old ? old_offset(order(i)) : 0;
          const slot_t k1 = have_old ? old_offset(order(i) + 1) : 0;
          Kokkos::parallel_for(Kokkos::TeamThreadRange(team, len), [&](slot_t s) {
            const index_t want = key(b + s);
            slot_t lo = k0, hi = k1;
            while (lo < hi) {
              const slot_t mid = lo + (hi - lo) / 2;
              if (old_key(mid) < want) lo = mid + 1;
              else hi = mid;
            }
            const bool found = lo < k1 && old_key(lo) == want;
            for (int a = 0; a < 3; ++a) hist(b + s, a) = found ? old_hist(lo, a) : 0.0;
          });
        });
  }
}

void build_pair_links(const ParticleState& state, NeighborList& list) {
  const index_t n = state.size();
  if (static_cast<slot_t>(list.link.extent(0)) < static_cast<slot_t>(list.idx.extent(0)))
    list.link = SlotView(Kokkos::ViewAllocateWithoutInitializing("segforce::NeighborList::link"), list.idx.extent(0));
  if (list.owned.extent(0) != static_cast<std::size_t>(n)) {
    list.owned = SlotView(Kokkos::ViewAllocateWithoutInitializing("segforce::NeighborList::owned"), n);
    list.row_shift = SlotView(Kokkos::ViewAllocateWithoutInitializing("segforce::NeighborList::row_shift"), n);
  }
  auto offset = list.offset;
  auto idx = list.idx;
  auto link = list.link;
  auto owned = list.owned;
  auto shift = list.row_shift;
  auto okey = state.okey;  // the rows' order (ParticleState::okey)
  auto key = list.key;     // the partners' keys
  // 1. Each particle's first owned slot, and its rows: an exclusive prefix sum of the owned
  // counts, so that the rows of all pairs are dense in particle order.
  Kokkos::parallel_scan(
      "segforce::build_pair_links::rows", Kokkos::RangePolicy<ExecSpace>(0, n),
      KOKKOS_LAMBDA(index_t i, slot_t & row, bool final) {
        const index_t own = static_cast<index_t>(okey(i));
        slot_t first_owned = offset(i + 1);
        for (slot_t k = offset(i + 1) - 1; k >= offset(i) && key(k) > own; --k) first_owned = k;
        if (final) {
          owned(i) = first_owned;
          shift(i) = row - first_owned;
        }
        row += offset(i + 1) - first_owned;
      });
  // 2. The links of the partners' slots: j's slots are in ascending partner order key, a binary search
  // finds i among them (for an owned slot too: the check that the list is symmetric).
  index_t missing = 0;
  Kokkos::parallel_reduce(
      "segforce::build_pair_links", Kokkos::RangePolicy<ExecSpace>(0, n),
      KOKKOS_LAMBDA(index_t i, index_t & bad) {
        const index_t own = static_cast<index_t>(okey(i));
        const slot_t split = owned(i);
        for (slot_t k = offset(i); k < offset(i + 1); ++k) {
          const index_t j = idx(k);
          slot_t lo = offset(j), hi = offset(j + 1);
          while (lo < hi) {
            const slot_t mid = lo + (hi - lo) / 2;
            if (key(mid) < own) lo = mid + 1;
            else hi = mid;
          }
          if (lo < offset(j + 1) && idx(lo) == i) {
            if (k < split) link(k) = lo + shift(j);  // an owned slot's row is k + shift(i)
          } else {
            link(k) = -1;
            ++bad;
          }
        }
      },
      missing);
  if (missing != 0)
    throw std::logic_error("build_pair_links: " + std::to_string(missing) +
                           " neighbour slots without the partner's slot (the list is not symmetric)");
}

}  // namespace segforce
