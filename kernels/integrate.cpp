#include "kernels/integrate.hpp"

namespace segforce {

double kick_drift(const ParticleState& state, const GeometryView& geom, const ControlView& control, double dt,
                  const Vec3View& x_build) {
  auto x = state.x;
  auto v = state.v;
  auto w = state.w;
  auto f = state.f;
  auto t = state.t;
  auto mass = state.mass;
  auto inertia = state.inertia;
  auto mobility = state.mobility;
  auto sys = state.system;
  auto x0 = x_build;
  const double half = 0.5 * dt;
  double result = 0;
  Kokkos::parallel_reduce(
      "segforce::kick_drift", Kokkos::RangePolicy<ExecSpace>(0, state.size()),
      KOKKOS_LAMBDA(index_t i, double& max_d2) {
        const std::uint8_t mob = mobility(i);
        if (mob == FROZEN) return;  // never moves: its displacement stays 0
        const index_t s = sys(i);
        if (mob == MOBILE) {
          const double inv_m = 1.0 / mass(i);
          const double inv_i = 1.0 / inertia(i);
          for (int a = 0; a < 3; ++a) {
            v(i, a) += half * inv_m * f(i, a);
            w(i, a) += half * inv_i * t(i, a);
          }
        } else {  // RIGID
          const SystemControl& c = control(s);
          for (int a = 0; a < 3; ++a) {
            v(i, a) = c.rigid_velocity[a];
            w(i, a) = 0.0;
          }
        }
        for (int a = 0; a < 3; ++a) x(i, a) += dt * v(i, a);
        const SystemGeometry& g = geom(s);
        x(i, 0) = wrap(x(i, 0), g.lo[0], g.len[0]);
        x(i, 1) = wrap(x(i, 1), g.lo[1], g.len[1]);
        // Both positions are inside the box (wrapped here and at the rebuild): BoxImage holds.
        const double d2 = norm2(BoxImage(g)(load(x, i) - load(x0, i)));
        if (d2 > max_d2) max_d2 = d2;
      },
      Kokkos::Max<double>(result));
  return result;
}

void kick(const ParticleState& state, double dt) {
  auto v = state.v;
  auto w = state.w;
  auto f = state.f;
  auto t = state.t;
  auto mass = state.mass;
  auto inertia = state.inertia;
  auto mobility = state.mobility;
  const double half = 0.5 * dt;
  Kokkos::parallel_for(
      "segforce::kick", Kokkos::RangePolicy<ExecSpace>(0, state.size()), KOKKOS_LAMBDA(index_t i) {
        if (mobility(i) != MOBILE) return;
        half_kick(v, w, i, half, mass(i), inertia(i), load(f, i), load(t, i));
      });
}

}  // namespace segforce
