#pragma once
// Profiles in z: per system, slabs of equal height between z0 and z0 + nslab dz. Each slab sums
// mass, momentum, the kinetic tensor sum m v v, the solid volume (each sphere's exact volume
// inside the slab) and the contact virial (each contact's dx (x) f split half to each sphere,
// binned at the sphere's centre). The sums are bitwise reproducible, as the other reductions
// (kernels/reductions.hpp): particles are visited in gid order in the chunks of a ReductionPlan,
// each chunk summed serially into its own slab row, then the chunks of a system summed in order.
// So profiles, like the trajectory, depend neither on the thread count nor on a restart.
#include "kernels/contact_forces.hpp"
#include "kernels/reductions.hpp"

#include <vector>

namespace segforce {

struct ProfileSpec {
  double z0 = 0;  // m, bottom of slab 0
  double dz = 1;  // m, slab height
};

namespace profile {
enum Column : int {
  MASS = 0, MOM_X, MOM_Y, MOM_Z,
  KIN_XX, KIN_YY, KIN_ZZ, KIN_XY, KIN_XZ, KIN_YZ,  // sum m v_a v_b
  VOLUME,                                           // solid volume in the slab, m^3
  VIR_XX, VIR_YY, VIR_ZZ, VIR_XZ, VIR_ZX,           // sum over contacts of dx_a f_b (f on i, dx = x_i - x_j)
  MASS_Z,                                           // sum m z (for the mean stabilising force)
  COUNT,
  NCOL
};
}

using ProfileView = Kokkos::View<double***, MemSpace>;  // (system, slab, column)
// Its host mirror (spelled through create_mirror_view: View::HostMirror is gone in Kokkos 5).
using ProfileHostView = decltype(Kokkos::create_mirror_view(ProfileView()));

// Adds this instant's slab sums of mobile particles into `acc` (S x nslab x NCOL). `plan` covers
// every particle of each system (the engine's), `index_of_gid` maps gids to indices. `scratch`
// holds a slab row per chunk of the plan (nchunks x nslab x NCOL): the caller keeps it between
// calls, so that a sample allocates nothing (a GPU allocation is ~100 us and this one grows with
// the batch); it is (re)sized here when it does not fit.
void accumulate_profiles(const ParticleState& state, const NeighborList& list, const GeometryView& geom,
                         const ForceParams& params, const Kokkos::View<ProfileSpec*, MemSpace>& spec,
                         const ProfileView& acc, ProfileView& scratch, const ReductionPlan& plan,
                         const IndexView& index_of_gid);

// Volume of a sphere (centre zc, radius r) between the planes z = a and z = b.
KOKKOS_INLINE_FUNCTION double sphere_slab_volume(double zc, double r, double a, double b) {
  const double lo = (a - zc) < -r ? -r : ((a - zc) > r ? r : (a - zc));
  const double hi = (b - zc) < -r ? -r : ((b - zc) > r ? r : (b - zc));
  if (hi <= lo) return 0;
  // integral of pi (r^2 - s^2) ds from lo to hi
  return 3.14159265358979323846 * (r * r * (hi - lo) - (hi * hi * hi - lo * lo * lo) / 3.0);
}

}  // namespace segforce
