#pragma once
// Force evaluation: every particle's contact force and torque are summed over its key-ordered
// neighbour slots in slot order (no atomics, so sums are bitwise reproducible), then the body
// forces its system's controls ask for are added: gravity, the stabilising force and the
// vertical tether.
//
// Four schemes, one result. `gather` evaluates each pair from both sides (the contact law is
// written so that the two evaluations are exact negatives); `sliced` is the gather kernel over a
// copy of the rows laid out for a GPU warp (SlicedRows below). `pair-once` evaluates each pair
// once, from the side of the lower order key, into one row per pair, then every particle gathers
// +F from the pairs it owns and -F from the pairs of the others, in the same slot order:
// the same sums of the same numbers, so the schemes give bitwise the same forces and springs
// (tests/test_determinism.cpp, ForceSchemes/ForceSchemeEqualsGather.Bitwise), and pair-once does
// half the contact-law work for 56 bytes more per neighbour slot (96 bytes of rows per pair and
// a link per slot); it reads and writes each pair's spring once per step, in the pair's row.
// On the 2-core development VM (bench/RESULTS.md, "Force schemes"), one thread, 10^4 spheres,
// pair-once runs ~1.4x as fast as gather since its pair pass runs the law as the gather kernel
// does (overlap first, compile time flags) and its gather pass adds every slot without a branch.
// Pair-once ran 2.5 times slower than gather on an H100 (1e5 packing: 2.7e8 against 6.8e8
// particle-steps/s; bench/RESULTS.md, "GPU"). `scatter` (below) goes one step further on the
// host; `automatic` is scatter there and gather on GPUs (default_force_scheme()).
#include "kernels/hertz_mindlin.hpp"
#include "kernels/neighbors.hpp"

#include <cstddef>

namespace segforce {

// `sliced` is the gather scheme over a copy of the bed rows laid out in slices (SlicedRows):
// the same slots in the same order, so the same forces and springs bit for bit.
// `scatter` is pair-once's rows and springs with another force pass: each pair's force added to
// both of its particles in order-key order (PairBuffer::chunks), the same sums in the same order.
enum class ForceScheme { automatic, gather, pair_once, sliced, scatter };

// The scheme's name as a case file spells it (numerics.force_scheme).
inline const char* force_scheme_name(ForceScheme s) {
  switch (s) {
    case ForceScheme::gather: return "gather";
    case ForceScheme::pair_once: return "pair-once";
    case ForceScheme::sliced: return "sliced";
    case ForceScheme::scatter: return "scatter";
    default: return "automatic";
  }
}

// What `automatic` means with this build's execution space: scatter on host backends, gather on
// device backends. On the 2-core development VM, the 1e5 packing at rest ran 1.20 / 1.17 times
// as fast with scatter as with pair-once on 1 / 2 threads, and the sheared phase-B bench 1.02
// times (bench/RESULTS.md, 2026-12-23, session 17). Scatter is a host scheme: its ranges are one
// per thread (on a GPU, thousands of ranges of a few particles: most pairs cross two). Not sliced on GPUs: on an H200 its bed kernel ran
// 6 % faster than gather's on a 1e6 packing at rest, but the campaign's sheared batch, which
// rebuilds every 25 steps and copies the rows at each rebuild, ran 6 % slower (bench/RESULTS.md,
// 2026-12-23).
inline ForceScheme default_force_scheme() {
  return Kokkos::SpaceAccessibility<Kokkos::HostSpace, MemSpace>::accessible ? ForceScheme::scatter
                                                                             : ForceScheme::gather;
}

// Per-pair results of the pair-once scheme, one row per pair, dense in the owners' order
// (NeighborList::row_shift), written by the owner (the lower order key). Two rows per pair, laid out
// row by row on every backend: `shared` (6 doubles: the force on the owner, N, and the torque on
// the partner, N m), all that the partner's gather reads through NeighborList::link; `own`
// (6 doubles: the torque on the owner, N m, and the pair's tangential spring, m, the owner's
// copy), read by the owner in slot order. The spring lives in the row while the engine steps:
// the pair pass reads and advances it there, and nobody writes the per-slot copies
// (NeighborList::xi) until a reader needs them (springs_to_slots; the partner's copy is the exact
// negative, as its own evaluation would leave it). A pair that does not touch has all-(+0.0) force
// and torque rows, so that the gather adds every slot without a branch: a sum that starts at +0.0
// never becomes -0.0 (x + (-x) rounds to +0.0), so adding +0.0 changes none of its bits, and the
// sums equal the gather scheme's, which skips those slots.
struct PairBuffer {
  static constexpr int kForce = 0, kTorqueJ = 3, kSharedWidth = 6;
  static constexpr int kTorqueI = 0, kSpring = 3, kOwnWidth = 6;
  using SharedView = Kokkos::View<double* [kSharedWidth], Kokkos::LayoutRight, MemSpace>;
  using OwnView = Kokkos::View<double* [kOwnWidth], Kokkos::LayoutRight, MemSpace>;
  SharedView shared;
  OwnView own;
  // The scatter scheme: with chunks > 0, compute_forces does not gather but goes through the
  // particles in the rows' order (ParticleState::okey), `chunks` ranges of it at once, adding
  // each pair's force to both of its particles as it is evaluated (contact_forces.cpp,
  // ScatterHalo and ScatterOwn). Only the rows of pairs across two ranges then hold forces;
  // every row holds its spring. by_key: the index of each order key in the state (the engine's
  // map, current after every sort).
  index_t chunks = 0;
  IndexView by_key;
  // For tests: each launch numbers its ranges backwards (range c runs as chunks - 1 - c), so
  // that a range that read what another range of the same launch writes would show.
  bool reverse = false;
  // Sizes the buffer for `pairs` pairs (keeps it when large enough; the contents are undefined
  // after a reallocation: springs_to_rows fills the springs).
  void reserve(slot_t pairs);
  std::size_t bytes() const;
};

// The pair-once springs between the rows and the per-slot list (build_pair_links done):
// springs_to_rows copies each owned slot's spring into its pair's row (after a rebuild or a
// restore has written list.xi); springs_to_slots writes every slot's spring from the rows, the
// owner's as it is and the partner's as 0 - s (+0.0 where s is a zero component), which is what
// the gather scheme leaves in both slots.
void springs_to_rows(const NeighborList& list, const PairBuffer& pairs);
void springs_to_slots(const NeighborList& list, const PairBuffer& pairs);

// The sliced scheme's copy of the bed rows (the rows of the particles not larger than their
// system's r_large; a large particle's row stays in the list, summed by a team as in the gather
// scheme). The particles are cut into slices of kWidth consecutive ones, a GPU warp's, and a
// slice's rows are stored interleaved: the q-th slot of particle i is at
//   base(i / kWidth) + q kWidth + i % kWidth,   0 <= q < len(i),
// a slice holding as many slots per particle as its longest row (the shorter rows' padding is
// never read). When the threads of a warp sum their rows, each slot step reads kWidth adjacent
// partner indices and springs instead of kWidth scattered ones (in the list, a particle's slots
// are contiguous, so its neighbours' are a row apart). The springs are held component by
// component (LayoutLeft) for the same reason. While the engine steps, the bed rows' springs live
// here only; springs_from_slices writes them back into the list for a reader or a rebuild.
struct SlicedRows {
  static constexpr int kWidth = 32;
  using SpringView = Kokkos::View<double* [3], Kokkos::LayoutLeft, MemSpace>;
  SlotView base;   // per slice: its first slot (size slices + 1)
  SlotView len;    // per particle: its row's length here (0 for a large particle)
  IndexView idx;   // partner per slot
  SpringView xi;   // tangential spring per slot, m (this side's copy)
  slot_t slots = 0;  // slots in use, padding included
  // Where particle i's slot 0 is (its slot q is kWidth q further on).
  KOKKOS_INLINE_FUNCTION static slot_t first_slot(const SlotView& base, index_t i) {
    return base(i / kWidth) + i % kWidth;
  }
  // Lays out the bed rows of `list` (built for `state`), partners and springs.
  void build(const ParticleState& state, const GeometryView& geom, const NeighborList& list);
  std::size_t bytes() const;
};
// Copies the bed rows' springs from `rows` back into list.xi (the large rows are there already).
void springs_from_slices(const NeighborList& list, const SlicedRows& rows);

// The time step is not here: each system has its own (SystemGeometry::dt), which the law's
// synchronised split and spring advance use for the particles of that system.
struct ForceParams {
  MaterialTable materials;
  bool synchronised = true;
};

// `pairs` null: the gather scheme; else the pair-once scheme, or with pairs->chunks > 0 the
// scatter scheme (both need build_pair_links, a buffer for list.slots / 2 pairs whose springs
// springs_to_rows has filled; they read and advance the springs there and leave list.xi as it
// was). With `fuse_kick` the kernels also do the second
// half kick (kernels/integrate.hpp, each particle's system's dt), each particle's as soon as its
// force is summed: the pair-once scheme in place in its gather pass (the pair pass before has
// read every velocity), the scatter scheme in place as each particle's last pair is added; the gather scheme, whose kernel reads the partners' velocities while
// others are summed, into `v_out` and `w_out` (every particle's: the kicked velocities of the
// mobile ones, the others' as they are), which the caller then swaps with state.v and state.w;
// without them (size other than the state's) it does not kick. Returns whether it kicked.
// `bins` names the large particles (those of the last sort_by_cell), whose rows the gather
// scheme sums with a team each. `sliced` (with `pairs` null): the sliced scheme, the gather
// kernel over rows laid out by SlicedRows::build for this list, whose springs it reads and
// advances there (the large rows' in list.xi).
bool compute_forces(const ParticleState& state, const NeighborList& list, const CellBins& bins,
                    const GeometryView& geom, const ControlView& control, const ForceParams& params,
                    bool advance_springs = true, const PairBuffer* pairs = nullptr, bool fuse_kick = false,
                    const Vec3View& v_out = Vec3View(), const Vec3View& w_out = Vec3View(),
                    const SlicedRows* sliced = nullptr);

// Reduced mass of a pair: the mobile particle's mass against a frozen or rigid partner.
KOKKOS_INLINE_FUNCTION double pair_mass(double mi, double mj, std::uint8_t mob_i, std::uint8_t mob_j) {
  if (mob_i == MOBILE && mob_j == MOBILE) return mi * mj / (mi + mj);
  return mob_i == MOBILE ? mi : mj;
}

}  // namespace segforce
