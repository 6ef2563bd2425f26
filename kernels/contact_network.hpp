#pragma once
// The contact network for output: per particle the number of touching partners, and optionally
// every touching pair once with its normal force (the force chains of Jing et al.'s Fig. 3b).
// Wall-wall pairs have no contact law and are left out. The normal force is the law's with the
// velocity split at t + dt (not synchronised), from the state as it is. Pairs come in ascending (gid_i, gid_j),
// gid_i < gid_j, so the output does not depend on memory order or thread count.
#include "kernels/contact_forces.hpp"

namespace segforce {

struct ContactNetwork {
  IndexView count;                           // per gid: touching partners
  Kokkos::View<gid_t* [2], MemSpace> pairs;  // gid pairs
  ScalarView normal_force;                   // N, per pair (positive: repulsive)
  index_t npairs = 0;
};

// Evaluated at one instant, after a full step: positions and velocities refer to the same time,
// so the normal force is the contact law's without the half-step velocity correction.
ContactNetwork contact_network(const ParticleState& state, const NeighborList& list, const GeometryView& geom,
                               const ForceParams& params, const IndexView& index_of_gid, bool with_pairs);

}  // namespace segforce
