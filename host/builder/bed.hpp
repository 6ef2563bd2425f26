#pragma once
// Bed builder: polydisperse spheres placed without overlaps by random sequential insertion,
// and rough walls of randomly placed spheres, all from a seeded RNG (same seed, same bed).
#include "kernels/engine.hpp"

#include <cstdint>
#include <random>
#include <vector>

namespace segforce {

struct BedGeometry {
  double length = 0, width = 0;  // periodic x, y extents, m (box origin at 0, 0)
  double d = 0.005;              // mean diameter, m
  double polydispersity = 0.1;   // diameters uniform in [(1 - p) d, (1 + p) d]
  double density = 2500;         // kg/m^3
  double wall_hole = 0.35;       // d, widest hole left in a rough wall's contact plane (rough_layer)
};

// Mean of the cube of a diameter drawn uniformly in [(1 - p) d, (1 + p) d], in units of d^3.
double mean_cube_diameter(double p);

// A rough wall: spheres of the bed's sizes with centres in the plane z, random in x, y, no
// overlaps, filled until `coverage_attempts` successive failures; then every hole of that plane
// wider than g.wall_hole (see largest_hole) plugged by a sphere straight behind it (behind = -1
// for a floor, +1 for a ceiling), and a backing layer at z + behind * d. No bed sphere of radius
// above g.wall_hole can cross the plane z.
std::vector<ParticleSpec> rough_layer(const BedGeometry& g, double z, double behind, Mobility mobility,
                                      std::mt19937_64& rng, int coverage_attempts = 2000);

// The widest hole of a wall in the plane z = z_plane, m: the largest radius a sphere centred in
// that plane can have without overlapping a sphere of `wall`, max over p of
// min_j (|(p, z_plane) - x_j| - r_j) (3-d distances, so spheres behind the plane count), in a box
// periodic over length x width. An upper bound: the maximum on a grid of `spacing` plus the most
// the function can grow between grid points (it is 1-Lipschitz). A sphere of larger radius cannot
// cross the plane, so cannot pass the wall, without overlapping a wall sphere by the difference.
double largest_hole(const std::vector<ParticleSpec>& wall, double length, double width, double z_plane,
                    double spacing);

// `count` spheres with centres in [z_lo, z_hi], no overlaps with each other or with `existing`.
// Throws when the region cannot hold them (say how many were placed).
std::vector<ParticleSpec> random_bed(const BedGeometry& g, double z_lo, double z_hi, std::size_t count,
                                     const std::vector<ParticleSpec>& existing, std::mt19937_64& rng);

}  // namespace segforce
