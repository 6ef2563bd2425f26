#pragma once
// What phase B reads of the intruders, for every system of a batch at once: the position and
// velocity of each system's intruder and the contact statistics around it: N_n, the bed spheres
// whose centres lie within a shell radius of the intruder's centre, and N_c, those of them
// touching it.
//
// Why batched: a kernel launch, an allocation or a device-to-host copy costs ~10-100 us on a GPU
// whatever its size, so reading the systems one by one costs S times that per sample (with
// S = 164 members, more than the step itself). A read is one kernel and one copy (two of each
// with the shells) into views allocated once, whatever the number of systems. The counts are integers
// added with atomics, so they are exact whatever the order.
#include "kernels/particles.hpp"

#include <vector>

namespace segforce {

struct ShellCounts {
  long neighbours = 0;  // N_n
  long contacts = 0;    // N_c
};

// The particle a system's probe follows and its shell.
struct ProbeTarget {
  gid_t gid = 0;
  double radius = 0;        // m, of the followed particle: a bed sphere touches it within radius + r_j
  double shell_radius = 0;  // m, N_n counts the MOBILE centres closer than this, the particle excluded
};

class IntruderProbes {
 public:
  // One target per system of the engine, in system order.
  explicit IntruderProbes(const std::vector<ProbeTarget>& per_system);

  // Reads the position and velocity of every system's target and, with `shells`, the shell
  // counts around it (over the MOBILE particles of its system, the target excluded).
  void read(const ParticleState& state, const IndexView& index_of_gid, const GeometryView& geom, bool shells);

  // Of the last read (shell: of the last read with shells).
  Vec3 position(index_t s) const { return Vec3(kin_h_(s, 0), kin_h_(s, 1), kin_h_(s, 2)); }
  Vec3 velocity(index_t s) const { return Vec3(kin_h_(s, 3), kin_h_(s, 4), kin_h_(s, 5)); }
  ShellCounts shell(index_t s) const { return {counts_h_(s, 0), counts_h_(s, 1)}; }

 private:
  using KinView = Kokkos::View<double* [6], MemSpace>;   // x, v per system
  using CountView = Kokkos::View<long* [2], MemSpace>;  // N_n, N_c per system
  Kokkos::View<ProbeTarget*, MemSpace> targets_;
  KinView kin_;
  CountView counts_;
  // (spelled through create_mirror_view: View::HostMirror is gone in Kokkos 5)
  decltype(Kokkos::create_mirror_view(KinView())) kin_h_;
  decltype(Kokkos::create_mirror_view(CountView())) counts_h_;
};

}  // namespace segforce
