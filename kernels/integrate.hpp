#pragma once
// Velocity Verlet for translation and rotation of spheres, split in the two halves that
// bracket the force evaluation. Frozen particles never move; rigid ones move with their
// system's rigid-group velocity (set by the host controller) and are not integrated.
#include "kernels/particles.hpp"

namespace segforce {

// The frame in which a system's displacements since the last neighbour rebuild are measured
// (the engine's rebuild test; docs/physics.md, "Neighbour list"). A sheared cell carries its
// spheres along with the rigid top wall, so that displacements from the rebuild positions grow
// like the wall's, D, though neighbours move together. They are measured instead from the affine
// field u(x0) = b (z0 - z_ref), b = D / H, H = z0 of the system's first rigid particle - z_ref
// (z0: heights at the rebuild): the residual of particle i is rho_i = (x_i - x0_i) - u(x0_i).
// A pair (i, j) not in the list was at least r_i + r_j + skin apart at the rebuild (every
// periodic image too); since |z0_i - z0_j| is at most that distance D0, the two can touch only if
// D0 (1 - |b|) < r_i + r_j + |rho_i| + |rho_j|. So the list holds every touching pair as long as,
// in every system, 2 max|rho| + |b| (skin + r_1 + r_2) <= skin, r_1 and r_2 its two largest
// radii. Without rigid particles (inv_height = 0) b = 0: the familiar max|x - x0| <= skin / 2.
// The bound holds for any b, so the frame is only a choice of b: none (b = 0) when H is below
// 2 (skin + r_1 + r_2), where |b| reach would grow faster than the lid's own displacement does in
// the rest frame's test. |D| is also kept below a quarter of the shorter periodic length (a
// margin: the bound itself holds for any periodic image of the displacements).
struct DriftFrame {
  double shift[2][3] = {{0, 0, 0}, {0, 0, 0}};  // D, m: alternately read and written by kick_drift
  double z_ref = 0;       // m: the bottom of the system's box
  double inv_height = 0;  // 1/H, 1/m (set at each rebuild); 0: no frame, b = 0 (no wall, or H < 2 reach)
  double reach = 0;       // skin + r_1 + r_2, m
  double guard = 0;       // m: |D| above this forces a rebuild (a quarter of the shorter periodic length)
  gid_t rigid_gid = -1;   // the system's first rigid particle; -1: none (or frames switched off)
};
using DriftFrameView = Kokkos::View<DriftFrame*, MemSpace>;

// v += dt/2 a, w += dt/2 alpha, x += dt v (then wrap into the periodic box), dt each particle's
// system's (SystemGeometry::dt). Returns the largest over the particles of (2 |rho_i| + |b| reach)
// / skin of their system (DriftFrame, SystemGeometry::skin): the engine rebuilds when it exceeds 1.
// `parity` selects the frames' shift read (D before this step); the first particle of each system
// writes D + dt v_rigid into the other one.
// The reduction is in two stages: a team of kDriftTeam particles (one thread each on a device;
// one thread walking them on the host) takes the largest of its particles into `block_worst`
// (resized on first use, kept between calls), then the blocks' largest is taken. A maximum is
// exact in any order, so the result is the same bits as one reduction over the particles; a
// single RangePolicy reduction was a grid of at most one block per thread of a block (Kokkos 3.4's
// CUDA reduction), too few threads in flight to stream the state (2.6x the time of kick on an
// H200; bench/RESULTS.md, "Where phase B's time goes").
constexpr int kDriftTeam = 256;
double kick_drift(const ParticleState& state, const GeometryView& geom, const ControlView& control,
                  const Vec3View& x_build, const DriftFrameView& frames, int parity,
                  ScalarView& block_worst);

// v += dt/2 a, w += dt/2 alpha with the new forces, dt each particle's system's.
void kick(const ParticleState& state, const GeometryView& geom);

// The second half kick of one mobile particle from its new force and torque, one arithmetic for
// kick() and the fused kick of both force schemes (which kick each particle as soon as its force
// is summed: the same bits as kick() after them). (kick_drift writes the same arithmetic out for
// its first half: through half_kick its integration ran about 7 % slower on the CPU.) half_kick_into
// writes the kicked velocities, from (v_i, w_i), into (v_out, w_out) (the gather scheme's fused
// kick); half_kick kicks in place.
KOKKOS_INLINE_FUNCTION void half_kick_into(const Vec3View& v_out, const Vec3View& w_out, index_t i, const Vec3& v_i,
                                           const Vec3& w_i, double half, double mass, double inertia,
                                           const Vec3& force, const Vec3& torque) {
  const double inv_m = 1.0 / mass;
  const double inv_i = 1.0 / inertia;
  const double fa[3] = {force.x, force.y, force.z}, ta[3] = {torque.x, torque.y, torque.z};
  const double va[3] = {v_i.x, v_i.y, v_i.z}, wa[3] = {w_i.x, w_i.y, w_i.z};
  for (int a = 0; a < 3; ++a) {
    v_out(i, a) = va[a] + half * inv_m * fa[a];
    w_out(i, a) = wa[a] + half * inv_i * ta[a];
  }
}
KOKKOS_INLINE_FUNCTION void half_kick(const Vec3View& v, const Vec3View& w, index_t i, double half, double mass,
                                      double inertia, const Vec3& force, const Vec3& torque) {
  half_kick_into(v, w, i, load(v, i), load(w, i), half, mass, inertia, force, torque);
}

}  // namespace segforce
