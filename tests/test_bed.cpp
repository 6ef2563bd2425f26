// The rough walls of the bed builder (host/builder/bed.cpp): no hole of a wall admits a bed
// sphere. A sphere of radius r centred in the wall's contact plane must stay r + r_j from every
// wall sphere j, so it cannot cross that plane (nor pass the wall) when the plane's widest hole,
// max over p of min_j (|(p, z) - x_j| - r_j), is below r. largest_hole computes that on a grid
// (an upper bound); it is checked first against a lattice whose holes are known.
//
// Measured with this check (grid 0.02 d), the walls of the builder before bed.wall_hole (a jammed
// random layer and two RSA layers 0.5 d and 1 d behind it), seeds 1-5: widest hole in the contact
// plane 0.47 d (6 x 6 d), 0.49 (10 x 10), 0.50 (30 x 10), 0.54 (24 x 24), 0.52 (30 x 30), and
// 0.45-0.52 d even in the best-blocking plane behind it: holes a sphere of 0.45-0.55 d passes. In
// the GPU fit campaign a bed sphere left a 24 d x 24 d cell through its floor.
#include "host/builder/bed.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

namespace {

using segforce::BedGeometry;
using segforce::largest_hole;
using segforce::ParticleSpec;

constexpr double kD = 0.005;

TEST(RoughWall, LargestHoleOfASquareLattice) {
  // Spheres of radius 0.5 d on a square lattice of spacing a: the widest hole is at the centre of
  // a square, a / sqrt 2 - r in the plane; from a plane h in front of it sqrt(a^2 / 2 + h^2) - r.
  const double a = 1.2 * kD, r = 0.5 * kD;
  const int n = 5;
  std::vector<ParticleSpec> wall;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) {
      ParticleSpec p;
      p.x = segforce::Vec3((i + 0.5) * a, (j + 0.5) * a, 0);
      p.radius = r;
      wall.push_back(p);
    }
  const double spacing = 0.01 * kD, slack = spacing / std::sqrt(2.0);
  for (double h : {0.0, 0.3 * kD}) {
    const double exact = std::sqrt(0.5 * a * a + h * h) - r;
    const double bound = largest_hole(wall, n * a, n * a, h, spacing);
    EXPECT_GE(bound, exact - 1e-12) << "h = " << h / kD << " d";
    EXPECT_LE(bound, exact + slack + 1e-12) << "h = " << h / kD << " d";
  }
}

TEST(RoughWall, NoHoleAdmitsABedSphere) {
  BedGeometry g;  // d = 5 mm, polydispersity 0.1: bed radii 0.45-0.55 d
  const double r_min = 0.5 * (1 - g.polydispersity);  // d
  ASSERT_LT(g.wall_hole, 0.9 * r_min);
  const struct { double length, width; } boxes[] = {{6, 6}, {10, 10}, {30, 10}, {24, 24}};
  double widest = 0;
  std::size_t small_total = 0, total = 0;
  for (const auto& box : boxes)
    for (std::uint64_t seed = 1; seed <= 4; ++seed)
      for (double behind : {-1.0, 1.0}) {
        g.length = box.length * kD;
        g.width = box.width * kD;
        std::mt19937_64 rng(seed);
        const double z = behind < 0 ? 0.0 : 0.2;
        const auto wall = segforce::rough_layer(g, z, behind, segforce::FROZEN, rng);
        const double hole = largest_hole(wall, g.length, g.width, z, 0.02 * kD) / kD;
        widest = std::max(widest, hole);
        // The builder's own bound comes from a coarser grid, this one from a finer: both hold, so
        // the true widest hole is below g.wall_hole; the finer bound may exceed it by its slack.
        EXPECT_LE(hole, g.wall_hole + 0.02 / std::sqrt(2.0))
            << box.length << " x " << box.width << " d, seed " << seed << ", behind " << behind;
        EXPECT_LT(hole, 0.9 * r_min) << "a bed sphere of radius " << r_min << " d would pass";
        // Nearly all wall spheres have the bed's sizes: the small plugs fill narrow gaps only
        // (measured: 1-2 % of a wall's spheres, 5 % in the smallest box).
        std::size_t small = 0;
        for (const auto& p : wall) small += p.radius < 0.5 * (1 - g.polydispersity) * kD * (1 - 1e-12);
        EXPECT_LT(small, wall.size() / 10) << small << " of " << wall.size() << " wall spheres are smaller than the bed's";
        small_total += small;
        total += wall.size();
      }
  std::printf("widest hole of 32 walls: %.3f d (bound %.2f d, smallest bed radius %.2f d); %zu of %zu wall spheres "
              "smaller than the bed's\n",
              widest, g.wall_hole, r_min, small_total, total);
}

}  // namespace
