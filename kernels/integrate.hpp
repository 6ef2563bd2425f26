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

}  // namespace segforce
