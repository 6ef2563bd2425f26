#include "kernels/contact_forces.hpp"

#include "kernels/integrate.hpp"

namespace segforce {

namespace {

// The body forces of a mobile particle: gravity, the stabilising force, the loading drag, the
// vertical tether.
KOKKOS_INLINE_FUNCTION void add_body_forces(Vec3& force, const SystemControl& c, double m, const Vec3& x,
                                            const Vec3& v, std::uint8_t flags) {
  force += m * Vec3(c.gravity[0], c.gravity[1], c.gravity[2]);
  if (c.stab_inv_tau > 0 && !(flags & FLAG_NO_STABILISE))
    force.x += m * c.stab_inv_tau * (c.stab_gammadot * (x.z - c.stab_z_ref) - v.x);
  if (c.drag_inv_tau > 0) force -= (m * c.drag_inv_tau) * v;
  if (flags & FLAG_TETHERED) force.z += -c.tether_k * (x.z - c.tether_z0);
}

// i's side of its pairs, loaded once per particle. Only what every slot needs is held: i's
// velocity, spin and box are read again where they are used (the touching slots, the row's
// end), which keeps the kernel's registers down (sm_90: 110 instead of 120; on an H200 the
// kernel ran 1 % faster, with more L1 load sectors: bench/RESULTS.md, 2026-12-23).
struct Side {
  Vec3 x;
  double r, m;
  index_t i;
  std::uint8_t mob;
  int mat;
  index_t sys;
  double dt;  // i's system's time step (both sides of a pair are of one system)
};

// One evaluation of pair (i, j) from i's side, as both schemes do it. The spring is this side's.
struct PairLaw {
  Vec3View x, v, w;
  ScalarView radius, mass;
  ByteView material, mobility;
  IndexView sys;
  GeometryView geom;
  MaterialTable mats;

  KOKKOS_INLINE_FUNCTION Side side(index_t i) const {
    const index_t s = sys(i);
    return Side{load(x, i), radius(i), mass(i), i, mobility(i), material(i), s, geom(s).dt};
  }
  // The geometry of the pair: dx (minimum image) and rj, enough for the overlap test, so that
  // the slots that do not touch (about a third in a packing) load nothing else of j.
  KOKKOS_FORCEINLINE_FUNCTION void geometry(const Side& a, index_t j, PairKinematics& kin) const {
    kin.dx = BoxImage(geom(a.sys))(a.x - load(x, j));
    kin.ri = a.r;
    kin.rj = radius(j);
  }
  KOKKOS_INLINE_FUNCTION static bool overlaps(const PairKinematics& kin, double& r2) {
    const double rsum = kin.ri + kin.rj;
    r2 = norm2(kin.dx);
    return r2 < rsum * rsum;
  }
  // The law for a touching pair whose geometry() is in kin; sync/advance are the kernels'
  // compile-time flags.
  KOKKOS_FORCEINLINE_FUNCTION PairForce touching(const Side& a, index_t j, PairKinematics& kin, double r2,
                                                 std::uint8_t mob_j, Vec3& spring, bool sync_, bool advance_) const {
    kin.vr = load(v, a.i) - load(v, j);
    kin.wi = load(w, a.i);
    kin.wj = load(w, j);
    kin.meff = pair_mass(a.m, mass(j), a.mob, mob_j);
    return hertz_mindlin_touching(mats.pair[a.mat][material(j)], kin, r2, spring, a.dt, sync_, advance_);
  }
};

// The gather scheme's kernel. Sync and Advance are template arguments (one instantiation per
// combination, as ExaMiniMD's tags): their branches leave the slot loop and dt's factors stay
// in registers (dt is the row's system's, loaded once per row in Side).
template <bool Sync, bool Advance>
struct GatherForces {
  PairLaw law;
  SlotView offset;
  IndexView idx;
  Vec3View hist, f, t;
  ByteView mobility, flags;
  ControlView control;
  // The fused second half kick (compute_forces): into these, when `kick`.
  bool kick = false;
  Vec3View v_out, w_out;
  ScalarView inertia;

  // Slot k of i in (slots, springs), the list's or the sliced rows': adds the pair's force and
  // torque on i (nothing for a pair apart or wall against wall) and advances the spring.
  template <class H>
  KOKKOS_FORCEINLINE_FUNCTION void slot(const Side& a, const IndexView& slots, const H& springs, slot_t k,
                                        Vec3& force, Vec3& torque) const {
    const index_t j = slots(k);
    const std::uint8_t mob_j = mobility(j);
    if (a.mob != MOBILE && mob_j != MOBILE) return;  // wall against wall: no contact law
    PairKinematics kin;
    law.geometry(a, j, kin);
    double r2;
    if (!PairLaw::overlaps(kin, r2)) {  // apart: the spring resets, nothing else to do
      if (Advance) store(springs, k, Vec3());
      return;
    }
    Vec3 spring = load(springs, k);
    const PairForce pf = law.touching(a, j, kin, r2, mob_j, spring, Sync, Advance);
    if (Advance) store(springs, k, spring);
    force += pf.force;
    torque += pf.torque;
  }
  KOKKOS_INLINE_FUNCTION void finish(const Side& a, index_t i, Vec3 force, const Vec3& torque) const {
    const Vec3 vi = load(law.v, i);
    if (a.mob == MOBILE) add_body_forces(force, control(a.sys), a.m, a.x, vi, flags(i));
    store(f, i, force);
    store(t, i, torque);
    if (!kick) return;
    const Vec3 wi = load(law.w, i);
    if (a.mob == MOBILE) {
      half_kick_into(v_out, w_out, i, vi, wi, 0.5 * a.dt, a.m, inertia(i), force, torque);
    } else {
      store(v_out, i, vi);
      store(w_out, i, wi);
    }
  }

  KOKKOS_INLINE_FUNCTION void operator()(index_t i) const {
    const Side a = law.side(i);
    if (a.r > law.geom(a.sys).r_large) return;  // GatherLarge
    Vec3 force, torque;
    const slot_t end = offset(i + 1);
    for (slot_t k = offset(i); k < end; ++k) slot(a, idx, hist, k, force, torque);
    finish(a, i, force, torque);
  }
};

// The sliced scheme's bed kernel: the gather kernel's rows, slot by slot in the same order, from
// the sliced copy (SlicedRows).
template <bool Sync, bool Advance>
struct SlicedGather {
  GatherForces<Sync, Advance> g;
  SlotView base, len;
  IndexView idx;
  SlicedRows::SpringView hist;

  KOKKOS_INLINE_FUNCTION void operator()(index_t i) const {
    const Side a = g.law.side(i);
    if (a.r > g.law.geom(a.sys).r_large) return;  // GatherLarge
    constexpr slot_t W = SlicedRows::kWidth;
    Vec3 force, torque;
    const slot_t begin = SlicedRows::first_slot(base, i), end = begin + len(i) * W;
    for (slot_t k = begin; k < end; k += W) g.slot(a, idx, hist, k, force, torque);
    g.finish(a, i, force, torque);
  }
};

// The rows of the large particles (an intruder's: a few hundred slots, which would hold one
// thread, and the whole launch, for far longer than a bed particle's dozen) by a team each, in
// tiles of kTile slots: the team evaluates a tile's slots at once into scratch, then one thread
// adds them to the sums in slot order. That is the one-thread kernel's order and arithmetic, so
// the forces are bitwise those the bed kernel would give, whatever the team's size.
template <bool Sync, bool Advance>
struct GatherLarge {
  static constexpr int kTile = 128;
  using Team = Kokkos::TeamPolicy<ExecSpace>::member_type;
  using Scratch = Kokkos::View<double* [6], Kokkos::LayoutRight, ExecSpace::scratch_memory_space, Kokkos::MemoryUnmanaged>;
  GatherForces<Sync, Advance> g;
  IndexView large_idx;

  KOKKOS_INLINE_FUNCTION void operator()(const Team& team) const {
    const index_t i = large_idx(team.league_rank());
    const Side a = g.law.side(i);
    Scratch tile(team.team_scratch(0), kTile);
    Vec3 force, torque;  // the sums, on the thread that adds (team rank 0)
    const slot_t begin = g.offset(i), end = g.offset(i + 1);
    for (slot_t t0 = begin; t0 < end; t0 += kTile) {
      const int len = end - t0 < kTile ? static_cast<int>(end - t0) : kTile;
      Kokkos::parallel_for(Kokkos::TeamThreadRange(team, len), [&](int q) {
        Vec3 fq, tq;
        g.slot(a, g.idx, g.hist, t0 + q, fq, tq);
        tile(q, 0) = fq.x, tile(q, 1) = fq.y, tile(q, 2) = fq.z;
        tile(q, 3) = tq.x, tile(q, 4) = tq.y, tile(q, 5) = tq.z;
      });
      team.team_barrier();
      if (team.team_rank() == 0)
        for (int q = 0; q < len; ++q) {
          force += Vec3(tile(q, 0), tile(q, 1), tile(q, 2));
          torque += Vec3(tile(q, 3), tile(q, 4), tile(q, 5));
        }
      team.team_barrier();
    }
    if (team.team_rank() == 0) g.finish(a, i, force, torque);
  }
};

// The bed rows from the list, or from `sliced`; then the large rows from the list.
template <bool Sync, bool Advance>
void gather_forces(const GatherForces<Sync, Advance>& kernel, index_t n, const CellBins& bins,
                   const SlicedRows* sliced) {
  if (sliced != nullptr)
    Kokkos::parallel_for("segforce::compute_forces", Kokkos::RangePolicy<ExecSpace>(0, n),
                         SlicedGather<Sync, Advance>{kernel, sliced->base, sliced->len, sliced->idx, sliced->xi});
  else
    Kokkos::parallel_for("segforce::compute_forces", Kokkos::RangePolicy<ExecSpace>(0, n), kernel);
  if (bins.nlarge == 0) return;
  using Large = GatherLarge<Sync, Advance>;
  Kokkos::TeamPolicy<ExecSpace> policy = team_policy(bins.nlarge);
  policy.set_scratch_size(0, Kokkos::PerTeam(Large::Scratch::shmem_size(Large::kTile)));
  Kokkos::parallel_for("segforce::compute_forces::large", policy, Large{kernel, bins.large_idx});
}

// Three doubles of a row from `at` (by value: a static constexpr member bound to a reference
// would need a definition in device code).
template <class V>
KOKKOS_INLINE_FUNCTION Vec3 row3(const V& v, slot_t k, int at) {
  return Vec3(v(k, at), v(k, at + 1), v(k, at + 2));
}
template <class V>
KOKKOS_INLINE_FUNCTION void put3(const V& v, slot_t k, int at, const Vec3& a) {
  v(k, at) = a.x;
  v(k, at + 1) = a.y;
  v(k, at + 2) = a.z;
}

// One pair from its owner's side, as the pair-once and scatter schemes evaluate it: the law as
// the gather kernel runs it (overlap first, Sync and Advance fixed at compile time), the spring
// read from and advanced in the pair's row m. Returns false, leaving `pf` alone, for a pair with
// no force: wall against wall (the spring stays as it is) or apart (the spring becomes +0.0, as
// each side's own evaluation leaves it).
template <bool Sync, bool Advance>
struct RowPair {
  PairLaw law;
  ByteView mobility;
  PairBuffer::OwnView own;

  KOKKOS_FORCEINLINE_FUNCTION bool operator()(const Side& a, index_t j, slot_t m, PairForce& pf) const {
    const std::uint8_t mob_j = mobility(j);
    if (a.mob != MOBILE && mob_j != MOBILE) return false;
    PairKinematics kin;
    law.geometry(a, j, kin);
    double r2;
    if (!PairLaw::overlaps(kin, r2)) {
      if (Advance && !is_positive_zero(row3(own, m, PairBuffer::kSpring))) put3(own, m, PairBuffer::kSpring, Vec3());
      return false;
    }
    Vec3 s = row3(own, m, PairBuffer::kSpring);
    pf = law.touching(a, j, kin, r2, mob_j, s, Sync, Advance);
    if (Advance) put3(own, m, PairBuffer::kSpring, s);
    return true;
  }
  // The pair's whole row: its forces and torques (zero for a pair with no force).
  KOKKOS_FORCEINLINE_FUNCTION void put(const PairBuffer::SharedView& out, slot_t m, const PairForce* pf) const {
    const PairForce zero;
    const PairForce& p = pf != nullptr ? *pf : zero;
    put3(out, m, PairBuffer::kForce, p.force);
    put3(out, m, PairBuffer::kTorqueJ, p.torque_j);
    put3(own, m, PairBuffer::kTorqueI, p.torque);
  }
};

// The pair-once scheme's pair pass: each pair from its owner's side into the pair's row.
template <bool Sync, bool Advance>
struct PairOncePairs {
  RowPair<Sync, Advance> pair;
  SlotView offset, owned, shift;
  IndexView idx;
  PairBuffer::SharedView out;

  KOKKOS_INLINE_FUNCTION void operator()(index_t i) const {
    const Side a = pair.law.side(i);
    const slot_t end = offset(i + 1);
    const slot_t row = shift(i);  // slot k's pair is row k + row
    for (slot_t k = owned(i); k < end; ++k) {
      PairForce pf;
      const bool force = pair(a, idx(k), k + row, pf);
      pair.put(out, k + row, force ? &pf : nullptr);
    }
  }
};

template <bool Sync, bool Advance>
void pair_once_pairs(const PairOncePairs<Sync, Advance>& kernel, index_t n) {
  Kokkos::parallel_for("segforce::compute_forces::pairs", Kokkos::RangePolicy<ExecSpace>(0, n), kernel);
}

// The scatter scheme (PairBuffer::chunks > 0). The particles are taken in the rows' order, by
// order key (ParticleState::okey), the keys 0 .. n-1 cut into `chunks` ranges [lo(c), lo(c + 1));
// a thread takes a range and goes through its particles in key order. Each pair is evaluated
// once, from its owner's side (the lower key), and its force is added to both particles at once,
// so that particle i receives its pairs in its row's order: from the owners before it, in their
// order, then from its own part of the row. That is the gather scheme's order over the same rows,
// so the sums are bitwise the gather scheme's, whatever the number of chunks.
// A pair whose partner lies in a later range than its owner's would be added by two threads;
// those (ScatterHalo) are evaluated first, into their rows, by the partner's range, which adds
// them to the partner before anything else (they come from the lowest keys). The owner's range
// then adds the row's result when its turn comes (ScatterOwn). Between the two launches every
// such row is written, and no thread writes another range's particles.
KOKKOS_INLINE_FUNCTION gid_t chunk_lo(index_t c, index_t chunks, index_t n) {
  return static_cast<gid_t>(static_cast<long long>(c) * n / chunks);
}
// The keys [lo, hi) of the launch's c0-th range (numbered backwards with PairBuffer::reverse).
KOKKOS_INLINE_FUNCTION void chunk_keys(index_t c0, index_t chunks, index_t n, bool reverse, gid_t& lo, gid_t& hi) {
  const index_t c = reverse ? chunks - 1 - c0 : c0;
  lo = chunk_lo(c, chunks, n);
  hi = chunk_lo(c + 1, chunks, n);
}

template <bool Sync, bool Advance>
struct ScatterHalo {
  RowPair<Sync, Advance> pair;
  SlotView offset, owned, link;
  IndexView idx, key, by_key;  // key: NeighborList::key; by_key: the particle of each order key
  PairBuffer::SharedView out;
  Vec3View f, t;
  index_t chunks, n;
  bool reverse;

  KOKKOS_INLINE_FUNCTION void operator()(index_t c0) const {
    gid_t lo, hi;
    chunk_keys(c0, chunks, n, reverse, lo, hi);
    for (gid_t g = lo; g < hi; ++g) {
      const index_t i = by_key(g);
      Vec3 force, torque;
      // Its partners before it, in order: those before lo are the earlier ranges'.
      for (slot_t k = offset(i); k < owned(i); ++k) {
        if (key(k) >= lo) break;
        const index_t j = idx(k);
        const slot_t m = link(k);
        PairForce pf;
        const bool touch = pair(pair.law.side(j), i, m, pf);
        pair.put(out, m, touch ? &pf : nullptr);
        if (!touch) continue;
        force -= pf.force;  // i's own evaluation of the pair would be -F exactly
        torque += pf.torque_j;
      }
      store(f, i, force);
      store(t, i, torque);
    }
  }
};

template <bool Sync, bool Advance>
struct ScatterOwn {
  RowPair<Sync, Advance> pair;
  SlotView offset, owned, shift;
  IndexView idx, key, by_key;
  PairBuffer::SharedView rec;
  Vec3View f, t;
  index_t chunks, n;
  ByteView flags;
  ControlView control;
  ScalarView inertia;
  bool kick;
  bool reverse;

  KOKKOS_INLINE_FUNCTION void operator()(index_t c0) const {
    gid_t lo, hi;
    chunk_keys(c0, chunks, n, reverse, lo, hi);
    const PairLaw& law = pair.law;
    for (gid_t g = lo; g < hi; ++g) {
      const index_t i = by_key(g);
      const Side a = law.side(i);
      Vec3 force = load(f, i), torque = load(t, i);  // the pairs of the owners before it, summed already
      const slot_t row = shift(i);
      for (slot_t k = owned(i); k < offset(i + 1); ++k) {
        const index_t j = idx(k);
        const slot_t m = k + row;
        if (key(k) >= hi) {  // a later range's partner: ScatterHalo evaluated the pair
          force += row3(rec, m, PairBuffer::kForce);
          torque += row3(pair.own, m, PairBuffer::kTorqueI);
          continue;
        }
        PairForce pf;
        if (!pair(a, j, m, pf)) continue;
        force += pf.force;
        torque += pf.torque;
        store(f, j, load(f, j) - pf.force);  // j's turn comes later: a - b is a + (-b) exactly
        store(t, j, load(t, j) + pf.torque_j);
      }
      // Every pair of i is in its sums now.
      const Vec3 vi = load(law.v, i);
      if (a.mob == MOBILE) add_body_forces(force, control(a.sys), a.m, a.x, vi, flags(i));
      store(f, i, force);
      store(t, i, torque);
      // Nobody reads i's velocity after this: the pairs left in this range have later owners
      // and partners; an earlier range adds i's pairs from their rows.
      if (kick && a.mob == MOBILE) half_kick(law.v, law.w, i, 0.5 * a.dt, a.m, inertia(i), force, torque);
    }
  }
};

template <bool Sync, bool Advance>
void scatter_forces(const RowPair<Sync, Advance>& pair, const ParticleState& state, const NeighborList& list,
                    const PairBuffer& pairs, const ControlView& control, bool kick) {
  const index_t n = state.size();
  const index_t chunks = pairs.chunks < n ? pairs.chunks : (n > 0 ? n : 1);
  Kokkos::parallel_for("segforce::compute_forces::halo", Kokkos::RangePolicy<ExecSpace>(0, chunks),
                       ScatterHalo<Sync, Advance>{pair, list.offset, list.owned, list.link, list.idx, list.key,
                                                  pairs.by_key, pairs.shared, state.f, state.t, chunks, n, pairs.reverse});
  Kokkos::parallel_for("segforce::compute_forces::scatter", Kokkos::RangePolicy<ExecSpace>(0, chunks),
                       ScatterOwn<Sync, Advance>{pair, list.offset, list.owned, list.row_shift, list.idx, list.key,
                                                 pairs.by_key, pairs.shared, state.f, state.t, chunks, n, state.flags,
                                                 control, state.inertia, kick, pairs.reverse});
}

}  // namespace

void PairBuffer::reserve(slot_t pairs) {
  if (static_cast<slot_t>(shared.extent(0)) >= pairs) return;
  shared = SharedView(Kokkos::ViewAllocateWithoutInitializing("segforce::PairBuffer::shared"), pairs);
  own = OwnView(Kokkos::ViewAllocateWithoutInitializing("segforce::PairBuffer::own"), pairs);
}

std::size_t PairBuffer::bytes() const { return shared.extent(0) * (kSharedWidth + kOwnWidth) * sizeof(double); }

void springs_to_rows(const NeighborList& list, const PairBuffer& pairs) {
  auto offset = list.offset;
  auto owned = list.owned;
  auto shift = list.row_shift;
  auto hist = list.xi;
  auto own = pairs.own;
  Kokkos::parallel_for(
      "segforce::springs_to_rows", Kokkos::RangePolicy<ExecSpace>(0, static_cast<index_t>(offset.extent(0)) - 1),
      KOKKOS_LAMBDA(index_t i) {
        const slot_t row = shift(i);
        for (slot_t k = owned(i); k < offset(i + 1); ++k) put3(own, k + row, PairBuffer::kSpring, load(hist, k));
      });
}

void springs_to_slots(const NeighborList& list, const PairBuffer& pairs) {
  auto offset = list.offset;
  auto owned = list.owned;
  auto shift = list.row_shift;
  auto link = list.link;
  auto hist = list.xi;
  auto own = pairs.own;
  Kokkos::parallel_for(
      "segforce::springs_to_slots", Kokkos::RangePolicy<ExecSpace>(0, static_cast<index_t>(offset.extent(0)) - 1),
      KOKKOS_LAMBDA(index_t i) {
        const slot_t split = owned(i);
        for (slot_t k = offset(i); k < split; ++k)  // the partner's copy: 0 - s
          store(hist, k, Vec3() - row3(own, link(k), PairBuffer::kSpring));
        const slot_t row = shift(i);
        for (slot_t k = split; k < offset(i + 1); ++k) store(hist, k, row3(own, k + row, PairBuffer::kSpring));
      });
}

void SlicedRows::build(const ParticleState& state, const GeometryView& geom, const NeighborList& list) {
  const index_t n = state.size();
  constexpr slot_t W = kWidth;
  const index_t nslices = (n + W - 1) / W;
  if (static_cast<index_t>(len.extent(0)) != n) len = SlotView(Kokkos::ViewAllocateWithoutInitializing("segforce::SlicedRows::len"), n);
  if (static_cast<index_t>(base.extent(0)) != nslices + 1)
    base = SlotView(Kokkos::ViewAllocateWithoutInitializing("segforce::SlicedRows::base"), nslices + 1);
  auto offset = list.offset;
  auto radius = state.radius;
  auto sys = state.system;
  auto row_len = len;
  auto first = base;
  Kokkos::parallel_for(
      "segforce::SlicedRows::len", Kokkos::RangePolicy<ExecSpace>(0, n), KOKKOS_LAMBDA(index_t i) {
        row_len(i) = radius(i) > geom(sys(i)).r_large ? 0 : offset(i + 1) - offset(i);
      });
  Kokkos::parallel_scan(
      "segforce::SlicedRows::base", Kokkos::RangePolicy<ExecSpace>(0, nslices + 1),
      KOKKOS_LAMBDA(index_t c, slot_t & run, bool final) {
        slot_t width = 0;
        if (c < nslices)
          for (index_t i = c * W; i < n && i < (c + 1) * W; ++i) width = row_len(i) > width ? row_len(i) : width;
        if (final) first(c) = run;
        run += width * W;
      });
  Kokkos::deep_copy(slots, Kokkos::subview(base, nslices));
  if (static_cast<slot_t>(idx.extent(0)) < slots) {
    const slot_t cap = slots + slots / 5 + 16;  // headroom, as the list's
    idx = IndexView(Kokkos::ViewAllocateWithoutInitializing("segforce::SlicedRows::idx"), cap);
    xi = SpringView(Kokkos::ViewAllocateWithoutInitializing("segforce::SlicedRows::xi"), cap);
  }
  auto list_idx = list.idx;
  auto list_xi = list.xi;
  auto slot_idx = idx;
  auto slot_xi = xi;
  Kokkos::parallel_for(
      "segforce::SlicedRows::fill", Kokkos::RangePolicy<ExecSpace>(0, n), KOKKOS_LAMBDA(index_t i) {
        const slot_t b = SlicedRows::first_slot(first, i);
        for (slot_t q = 0; q < row_len(i); ++q) {
          slot_idx(b + q * W) = list_idx(offset(i) + q);
          store(slot_xi, b + q * W, load(list_xi, offset(i) + q));
        }
      });
}

std::size_t SlicedRows::bytes() const {
  return base.extent(0) * sizeof(slot_t) + len.extent(0) * sizeof(slot_t) + idx.extent(0) * sizeof(index_t) +
         xi.extent(0) * 3 * sizeof(double);
}

void springs_from_slices(const NeighborList& list, const SlicedRows& rows) {
  constexpr slot_t W = SlicedRows::kWidth;
  auto offset = list.offset;
  auto list_xi = list.xi;
  auto first = rows.base;
  auto row_len = rows.len;
  auto slot_xi = rows.xi;
  Kokkos::parallel_for(
      "segforce::springs_from_slices", Kokkos::RangePolicy<ExecSpace>(0, static_cast<index_t>(row_len.extent(0))),
      KOKKOS_LAMBDA(index_t i) {
        const slot_t b = SlicedRows::first_slot(first, i);
        for (slot_t q = 0; q < row_len(i); ++q) store(list_xi, offset(i) + q, load(slot_xi, b + q * W));
      });
}

bool compute_forces(const ParticleState& state, const NeighborList& list, const CellBins& bins,
                    const GeometryView& geom, const ControlView& control, const ForceParams& params,
                    bool advance_springs, const PairBuffer* pairs, bool fuse_kick, const Vec3View& v_out,
                    const Vec3View& w_out, const SlicedRows* sliced) {
  const PairLaw law{state.x,        state.v,        state.w,      state.radius, state.mass,
                    state.material, state.mobility, state.system, geom,         params.materials};
  auto x = state.x;
  auto v = state.v;
  auto f = state.f;
  auto t = state.t;
  auto mass = state.mass;
  auto mobility = state.mobility;
  auto flags = state.flags;
  auto sys = state.system;
  auto offset = list.offset;
  auto idx = list.idx;
  auto hist = list.xi;
  const bool advance = advance_springs;

  const index_t n = state.size();
  if (pairs == nullptr) {
    const bool kick = fuse_kick && static_cast<index_t>(v_out.extent(0)) == n &&
                      static_cast<index_t>(w_out.extent(0)) == n;
    const auto inertia = state.inertia;
    const auto run = [&](auto sync, auto adv) {  // std::integral_constant<bool, ...>: the kernel's flags
      gather_forces(GatherForces<decltype(sync)::value, decltype(adv)::value>{law, offset, idx, hist, f, t, mobility,
                                                                             flags, control, kick, v_out, w_out,
                                                                             inertia},
                    n, bins, sliced);
    };
    if (params.synchronised && advance)
      run(std::true_type(), std::true_type());
    else if (params.synchronised)
      run(std::true_type(), std::false_type());
    else if (advance)
      run(std::false_type(), std::true_type());
    else
      run(std::false_type(), std::false_type());
    return kick;
  }

  const auto dispatch = [&](auto sync, auto adv) {  // std::integral_constant<bool, ...>: the kernels' flags
    constexpr bool S = decltype(sync)::value, A = decltype(adv)::value;
    const RowPair<S, A> pair{law, mobility, pairs->own};
    if (pairs->chunks > 0)
      scatter_forces(pair, state, list, *pairs, control, fuse_kick);
    else
      pair_once_pairs(PairOncePairs<S, A>{pair, offset, list.owned, list.row_shift, idx, pairs->shared}, n);
  };
  if (params.synchronised && advance)
    dispatch(std::true_type(), std::true_type());
  else if (params.synchronised)
    dispatch(std::true_type(), std::false_type());
  else if (advance)
    dispatch(std::false_type(), std::true_type());
  else
    dispatch(std::false_type(), std::false_type());
  if (pairs->chunks > 0) return fuse_kick;

  // Pair-once: 1. (above) each pair from its owner (the lower key: a suffix of its slots), into
  // the pair's row, where its spring is advanced; 2. every particle gathers.
  auto link = list.link;
  auto owned = list.owned;
  auto shift = list.row_shift;
  auto rec = pairs->shared;
  auto own = pairs->own;
  auto w = state.w;
  auto inertia = state.inertia;
  const bool fused = fuse_kick;
  // 2. every particle gathers in its slot order (the gather scheme's order): +F of its own
  // pairs, -F of its partners' (a + (-b) is a - b exactly), every slot (a pair apart adds +0.0).
  Kokkos::parallel_for(
      "segforce::compute_forces::gather", Kokkos::RangePolicy<ExecSpace>(0, n), KOKKOS_LAMBDA(index_t i) {
        Vec3 force, torque;
        const slot_t split = owned(i);
        for (slot_t k = offset(i); k < split; ++k) {  // partners of lower key: their pairs
          const slot_t m = link(k);
          force -= row3(rec, m, PairBuffer::kForce);
          torque += row3(rec, m, PairBuffer::kTorqueJ);
        }
        const slot_t row = shift(i);
        for (slot_t k = split; k < offset(i + 1); ++k) {  // its own pairs
          force += row3(rec, k + row, PairBuffer::kForce);
          torque += row3(own, k + row, PairBuffer::kTorqueI);
        }
        if (mobility(i) == MOBILE) add_body_forces(force, control(sys(i)), mass(i), load(x, i), load(v, i), flags(i));
        store(f, i, force);
        store(t, i, torque);
        // No other particle's sum reads i's velocity: the pair pass before has read them all.
        if (fused && mobility(i) == MOBILE)
          half_kick(v, w, i, 0.5 * geom(sys(i)).dt, mass(i), inertia(i), force, torque);
      });
  return fused;
}

}  // namespace segforce
