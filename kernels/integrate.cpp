#include "kernels/integrate.hpp"

namespace segforce {

double kick_drift(const ParticleState& state, const GeometryView& geom, const ControlView& control,
                  const Vec3View& x_build, const DriftFrameView& frames, int parity, ScalarView& block_worst) {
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
  const int read = parity & 1;
  const index_t n = state.size();
  const index_t league = (n + kDriftTeam - 1) / kDriftTeam;
  if (static_cast<index_t>(block_worst.extent(0)) < league)
    block_worst = ScalarView(Kokkos::ViewAllocateWithoutInitializing("segforce::kick_drift::block_worst"), league);
  auto bw = block_worst;
  const bool host = Kokkos::SpaceAccessibility<Kokkos::HostSpace, MemSpace>::accessible;
  using Team = Kokkos::TeamPolicy<ExecSpace>::member_type;
  Kokkos::parallel_for(
      "segforce::kick_drift", Kokkos::TeamPolicy<ExecSpace>(league, host ? 1 : kDriftTeam),
      KOKKOS_LAMBDA(const Team& team) {
        const index_t first = team.league_rank() * kDriftTeam;
        const index_t last = n - first < kDriftTeam ? n : first + kDriftTeam;
        double team_worst = 0;
        Kokkos::parallel_reduce(Kokkos::TeamThreadRange(team, first, last), [&](index_t i, double& worst) {
          const std::uint8_t mob = mobility(i);
          const index_t s = sys(i);
          const SystemControl& c = control(s);
          const SystemGeometry& g = geom(s);
          const double dt = g.dt, half = 0.5 * dt;
          if (mob == MOBILE) {
            const double inv_m = 1.0 / mass(i);
            const double inv_i = 1.0 / inertia(i);
            for (int a = 0; a < 3; ++a) {
              v(i, a) += half * inv_m * f(i, a);
              w(i, a) += half * inv_i * t(i, a);
            }
          } else if (mob == RIGID) {
            for (int a = 0; a < 3; ++a) {
              v(i, a) = c.rigid_velocity[a];
              w(i, a) = 0.0;
            }
          }
          if (mob != FROZEN) {  // frozen particles never move
            for (int a = 0; a < 3; ++a) x(i, a) += dt * v(i, a);
            x(i, 0) = wrap(x(i, 0), g.lo[0], g.len[0]);
            x(i, 1) = wrap(x(i, 1), g.lo[1], g.len[1]);
          }
          // The frame: D after this step (every thread of the system computes the same bits).
          const DriftFrame& fr = frames(s);
          double d[3] = {0, 0, 0}, b[3] = {0, 0, 0};
          if (fr.inv_height > 0) {
            for (int a = 0; a < 3; ++a) {
              d[a] = fr.shift[read][a] + dt * c.rigid_velocity[a];
              b[a] = d[a] * fr.inv_height;
            }
            if (i == g.begin)
              for (int a = 0; a < 3; ++a) frames(s).shift[1 - read][a] = d[a];
          }
          // Both positions are inside the box (wrapped here and at the rebuild): BoxImage holds.
          const Vec3 p0 = load(x0, i);
          const Vec3 moved = BoxImage(g)(load(x, i) - p0);
          const double zeta = p0.z - fr.z_ref;
          const Vec3 rho(moved.x - b[0] * zeta, moved.y - b[1] * zeta, moved.z - b[2] * zeta);
          // |b| = |D| / H, in units of the system's skin; |D| past the guard: more than any (a rebuild).
          const double nd = math::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
          const double q = nd > fr.guard && fr.inv_height > 0
                               ? 1e300
                               : (2.0 * math::sqrt(norm2(rho)) + nd * fr.inv_height * fr.reach) * g.inv_skin;
          if (q > worst) worst = q;
        }, Kokkos::Max<double>(team_worst));
        Kokkos::single(Kokkos::PerTeam(team), [&]() { bw(team.league_rank()) = team_worst; });
      });
  double result = 0;
  Kokkos::parallel_reduce(
      "segforce::kick_drift::blocks", Kokkos::RangePolicy<ExecSpace>(0, league),
      KOKKOS_LAMBDA(index_t b, double& worst) {
        if (bw(b) > worst) worst = bw(b);
      },
      Kokkos::Max<double>(result));
  return result;
}

void kick(const ParticleState& state, const GeometryView& geom) {
  auto v = state.v;
  auto w = state.w;
  auto f = state.f;
  auto t = state.t;
  auto mass = state.mass;
  auto inertia = state.inertia;
  auto mobility = state.mobility;
  auto sys = state.system;
  Kokkos::parallel_for(
      "segforce::kick", Kokkos::RangePolicy<ExecSpace>(0, state.size()), KOKKOS_LAMBDA(index_t i) {
        if (mobility(i) != MOBILE) return;
        half_kick(v, w, i, 0.5 * geom(sys(i)).dt, mass(i), inertia(i), load(f, i), load(t, i));
      });
}

}  // namespace segforce
