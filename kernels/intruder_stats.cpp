#include "kernels/intruder_stats.hpp"

namespace segforce {

IntruderProbes::IntruderProbes(const std::vector<ProbeTarget>& per_system)
    : targets_("segforce::IntruderProbes::targets", per_system.size()),
      kin_("segforce::IntruderProbes::kinematics", per_system.size()),
      counts_("segforce::IntruderProbes::counts", per_system.size()) {
  auto th = Kokkos::create_mirror_view(targets_);
  for (std::size_t s = 0; s < per_system.size(); ++s) th(s) = per_system[s];
  Kokkos::deep_copy(targets_, th);
  kin_h_ = Kokkos::create_mirror_view(kin_);
  counts_h_ = Kokkos::create_mirror_view(counts_);
}

void IntruderProbes::read(const ParticleState& state, const IndexView& index_of_gid, const GeometryView& geom,
                          bool shells) {
  auto x = state.x;
  auto v = state.v;
  auto targets = targets_;
  auto kin = kin_;
  auto counts = counts_;
  Kokkos::parallel_for(
      "segforce::IntruderProbes::read", Kokkos::RangePolicy<ExecSpace>(0, static_cast<index_t>(targets.extent(0))),
      KOKKOS_LAMBDA(index_t s) {
        const index_t i = index_of_gid(targets(s).gid);
        for (int a = 0; a < 3; ++a) {
          kin(s, a) = x(i, a);
          kin(s, 3 + a) = v(i, a);
        }
        counts(s, 0) = counts(s, 1) = 0;
      });
  Kokkos::deep_copy(kin_h_, kin_);
  if (!shells) return;
  auto radius = state.radius;
  auto mobility = state.mobility;
  auto gid = state.gid;
  auto sys = state.system;
  Kokkos::parallel_for(
      "segforce::IntruderProbes::shells", Kokkos::RangePolicy<ExecSpace>(0, state.size()), KOKKOS_LAMBDA(index_t i) {
        const index_t s = sys(i);
        const ProbeTarget t = targets(s);
        if (mobility(i) != MOBILE || gid(i) == t.gid) return;
        const Vec3 centre(kin(s, 0), kin(s, 1), kin(s, 2));
        const double r2 = norm2(minimum_image(geom(s), load(x, i) - centre));
        if (r2 >= t.shell_radius * t.shell_radius) return;
        Kokkos::atomic_add(&counts(s, 0), 1L);
        const double touch = radius(i) + t.radius;
        if (r2 < touch * touch) Kokkos::atomic_add(&counts(s, 1), 1L);
      });
  Kokkos::deep_copy(counts_h_, counts_);
}

}  // namespace segforce
