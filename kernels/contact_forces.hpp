#pragma once
// Force evaluation: every particle gathers its own contact force and torque over its gid-ordered
// neighbour slots (no atomics, so sums are bitwise reproducible), then adds the body forces its
// system's controls ask for: gravity, the stabilising force and the vertical tether.
//
// Two schemes, one result. `gather` evaluates each pair from both sides (the contact law is
// written so that the two evaluations are exact negatives). `pair-once` evaluates each pair
// once, from the side of the lower gid, into one row per pair, then every particle gathers
// +F from the pairs it owns and -F from the pairs of the others, in the same slot order:
// the same sums of the same numbers, so both schemes give bitwise the same forces and springs
// (tests/test_determinism.cpp, ForceSchemes.PairOnceEqualsGatherBitwise), and pair-once does
// half the contact-law work for 56 bytes more per neighbour slot (96 bytes of rows per pair and
// a link per slot). On the 2-core development VM (bench/RESULTS.md, "Force schemes"), one
// thread, 10^4 spheres, pair-once runs ~1.4x as fast as gather since its pair pass runs the law
// as the gather kernel does (overlap first, compile time flags) and its gather pass adds every
// slot without a branch. So `automatic` is pair-once where the kernels run on the host (OpenMP,
// Serial) and gather on GPUs, where pair-once is not measured yet (default_force_scheme()).
#include "kernels/hertz_mindlin.hpp"
#include "kernels/neighbors.hpp"

#include <cstddef>

namespace segforce {

enum class ForceScheme { automatic, gather, pair_once };

// What `automatic` means with this build's execution space: pair_once on host backends, gather
// on device backends.
inline ForceScheme default_force_scheme() {
  return Kokkos::SpaceAccessibility<Kokkos::HostSpace, MemSpace>::accessible ? ForceScheme::pair_once
                                                                             : ForceScheme::gather;
}

// Per-pair results of the pair-once scheme, one row per pair, dense in the owners' order
// (NeighborList::row_shift), written by the owner (the lower gid) and read by the partner through
// NeighborList::link. Two rows per pair, laid out row by row on every backend: `shared` (9
// doubles: the force on the owner, N, the torque on the partner, N m, and the owner's advanced
// spring, m), all that the partner's gather reads, in one or two cache lines, so that the
// partner writes its own spring (the negative) in slot order instead of the owner scattering
// it; `own` (3 doubles: the torque on the owner), read by the owner in slot order. A pair that
// does not touch has all-(+0.0) rows, so that the gather adds every slot without a branch: a
// sum that starts at +0.0 never becomes -0.0 (x + (-x) rounds to +0.0), so adding +0.0 changes
// none of its bits, and the sums equal the gather scheme's, which skips those slots.
struct PairBuffer {
  static constexpr int kForce = 0, kTorqueJ = 3, kSpring = 6, kSharedWidth = 9;
  using SharedView = Kokkos::View<double* [kSharedWidth], Kokkos::LayoutRight, MemSpace>;
  using OwnView = Kokkos::View<double* [3], Kokkos::LayoutRight, MemSpace>;
  SharedView shared;
  OwnView own;
  // Sizes the buffer for `pairs` pairs (keeps it when large enough).
  void reserve(slot_t pairs);
  std::size_t bytes() const;
};

struct ForceParams {
  MaterialTable materials;
  double dt = 0;
  bool synchronised = true;
};

// `pairs` null: the gather scheme; else the pair-once scheme (needs build_pair_links, a buffer for
// list.slots / 2 pairs). With `kick_dt` > 0 the pair-once scheme also does the second half kick
// of a step of kick_dt (kernels/integrate.hpp) in its gather pass, each particle's as soon as
// its force is summed; the gather scheme cannot (its kernel reads the partners' velocities).
// Returns whether it kicked.
bool compute_forces(const ParticleState& state, const NeighborList& list, const GeometryView& geom,
                    const ControlView& control, const ForceParams& params, bool advance_springs = true,
                    const PairBuffer* pairs = nullptr, double kick_dt = 0);

// Reduced mass of a pair: the mobile particle's mass against a frozen or rigid partner.
KOKKOS_INLINE_FUNCTION double pair_mass(double mi, double mj, std::uint8_t mob_i, std::uint8_t mob_j) {
  if (mob_i == MOBILE && mob_j == MOBILE) return mi * mj / (mi + mj);
  return mob_i == MOBILE ? mi : mj;
}

}  // namespace segforce
