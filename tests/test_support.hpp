#pragma once
// Small builders shared by the tests: systems of a few spheres, host copies of device arrays.
#include "kernels/engine.hpp"

#include <cstdint>
#include <random>
#include <vector>

namespace segforce::test {

inline SystemSpec open_box(double len_xy, double z_lo, double z_len) {
  SystemSpec s;
  s.lo[0] = s.lo[1] = -0.5 * len_xy;
  s.lo[2] = z_lo;
  s.len[0] = s.len[1] = len_xy;
  s.len[2] = z_len;
  return s;
}

inline ParticleSpec sphere(Vec3 x, Vec3 v, double r, double rho, Mobility m = MOBILE, int material = 0) {
  ParticleSpec p;
  p.x = x;
  p.v = v;
  p.radius = r;
  p.density = rho;
  p.mobility = m;
  p.material = material;
  return p;
}

// `layers` layers of m x m polydisperse spheres (radii 0.45-0.55 d, random velocities, positions
// on a lattice of `spacing` d with a random shift of up to `jitter` of it) above a frozen floor of
// n x n spheres at z = 0, in a periodic box n d wide and height_d d high from z = -d; gravity on,
// d = 5 mm.
inline SystemSpec random_pile(int n, int m, int layers, double spacing, double jitter, std::uint64_t seed,
                              double height_d) {
  const double d = 0.005;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  SystemSpec s;
  s.len[0] = s.len[1] = n * d;
  s.lo[2] = -d;
  s.len[2] = height_d * d;
  s.control.gravity[2] = -9.81;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j)
      s.particles.push_back(sphere(Vec3((i + 0.5) * d, (j + 0.5) * d, 0), Vec3(0, 0, 0), 0.5 * d, 2500, FROZEN));
  for (int k = 0; k < layers; ++k)
    for (int i = 0; i < m; ++i)
      for (int j = 0; j < m; ++j) {
        const Vec3 x((i + 0.5 + jitter * u(rng)) * spacing * d, (j + 0.5 + jitter * u(rng)) * spacing * d,
                     (1.05 + 1.02 * k) * d);
        s.particles.push_back(
            sphere(x, Vec3(u(rng) - 0.5, u(rng) - 0.5, -0.5 * u(rng)), 0.5 * d * (0.9 + 0.2 * u(rng)), 2500));
      }
  return s;
}

// Host copy of a particle's vector quantity by gid.
inline Vec3 by_gid(const Engine& e, const Vec3View& view, gid_t g) {
  auto map = Kokkos::create_mirror_view_and_copy(HostSpace(), e.index_of_gid());
  auto h = Kokkos::create_mirror_view_and_copy(HostSpace(), view);
  const index_t i = map(g);
  return Vec3(h(i, 0), h(i, 1), h(i, 2));
}

}  // namespace segforce::test
