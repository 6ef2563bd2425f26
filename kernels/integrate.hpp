#pragma once
// Velocity Verlet for translation and rotation of spheres, split in the two halves that
// bracket the force evaluation. Frozen particles never move; rigid ones move with their
// system's rigid-group velocity (set by the host controller) and are not integrated.
#include "kernels/particles.hpp"

namespace segforce {

// v += dt/2 a, w += dt/2 alpha, x += dt v (then wrap into the periodic box). Returns the largest
// squared displacement (minimum image) from x_build, the positions of the last neighbour rebuild:
// the engine's rebuild test, in the same pass over the particles.
double kick_drift(const ParticleState& state, const GeometryView& geom, const ControlView& control, double dt,
                  const Vec3View& x_build);

// v += dt/2 a, w += dt/2 alpha with the new forces.
void kick(const ParticleState& state, double dt);

// The second half kick of one mobile particle from its new force and torque: the arithmetic of
// kick(), shared with the pair-once gather, which kicks each particle as soon as its force is
// summed (the same bits as kick() after it).
KOKKOS_INLINE_FUNCTION void half_kick(const Vec3View& v, const Vec3View& w, index_t i, double half, double mass,
                                      double inertia, const Vec3& force, const Vec3& torque) {
  const double inv_m = 1.0 / mass;
  const double inv_i = 1.0 / inertia;
  const double fa[3] = {force.x, force.y, force.z};
  const double ta[3] = {torque.x, torque.y, torque.z};
  for (int a = 0; a < 3; ++a) {
    v(i, a) += half * inv_m * fa[a];
    w(i, a) += half * inv_i * ta[a];
  }
}

}  // namespace segforce
