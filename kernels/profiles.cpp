#include "kernels/profiles.hpp"

namespace segforce {

void accumulate_profiles(const ParticleState& state, const NeighborList& list, const GeometryView& geom,
                         const ForceParams& params, const Kokkos::View<ProfileSpec*, MemSpace>& spec,
                         const ProfileView& acc, ProfileView& scratch, const ReductionPlan& plan,
                         const IndexView& index_of_gid) {
  auto x = state.x;
  auto v = state.v;
  auto w = state.w;
  auto radius = state.radius;
  auto mass = state.mass;
  auto material = state.material;
  auto mobility = state.mobility;
  auto sys = state.system;
  auto offset = list.offset;
  auto idx = list.idx;
  auto hist = list.xi;
  const MaterialTable mats = params.materials;
  const bool sync = params.synchronised;
  const int nslab = static_cast<int>(acc.extent(1));
  auto map = index_of_gid;
  auto chunk_begin = plan.chunk_gid_begin;
  auto chunk_end = plan.chunk_gid_end;
  auto system_chunk_begin = plan.system_chunk_begin;
  // One slab row per chunk, summed serially: no atomics, so every bit is reproducible. Each
  // chunk clears its own row first (the scratch is reused from the last call).
  if (scratch.extent(0) != static_cast<std::size_t>(plan.nchunks) || scratch.extent(1) != static_cast<std::size_t>(nslab))
    scratch = ProfileView(Kokkos::ViewAllocateWithoutInitializing("segforce::accumulate_profiles::part"), plan.nchunks,
                          nslab, profile::NCOL);
  auto part = scratch;
  using namespace profile;
  Kokkos::parallel_for(
      "segforce::accumulate_profiles", Kokkos::RangePolicy<ExecSpace>(0, plan.nchunks), KOKKOS_LAMBDA(index_t c) {
        for (int k = 0; k < nslab; ++k)
          for (int col = 0; col < NCOL; ++col) part(c, k, col) = 0;
        for (gid_t gi = chunk_begin(c); gi < chunk_end(c); ++gi) {
          const index_t i = map(gi);
          if (mobility(i) != MOBILE) continue;
          const index_t s = sys(i);
          const ProfileSpec ps = spec(s);
          const Vec3 xi_ = load(x, i);
          const double ri = radius(i);
          // solid volume, split exactly over the slabs the sphere spans
          const int k_lo = static_cast<int>(math::floor((xi_.z - ri - ps.z0) / ps.dz));
          const int k_hi = static_cast<int>(math::floor((xi_.z + ri - ps.z0) / ps.dz));
          for (int k = k_lo; k <= k_hi; ++k) {
            if (k < 0 || k >= nslab) continue;
            const double a = ps.z0 + k * ps.dz;
            part(c, k, VOLUME) += sphere_slab_volume(xi_.z, ri, a, a + ps.dz);
          }
          const int k = static_cast<int>(math::floor((xi_.z - ps.z0) / ps.dz));
          if (k < 0 || k >= nslab) continue;
          const Vec3 vi = load(v, i);
          const double m = mass(i);
          part(c, k, MASS) += m;
          part(c, k, MOM_X) += m * vi.x;
          part(c, k, MOM_Y) += m * vi.y;
          part(c, k, MOM_Z) += m * vi.z;
          part(c, k, KIN_XX) += m * vi.x * vi.x;
          part(c, k, KIN_YY) += m * vi.y * vi.y;
          part(c, k, KIN_ZZ) += m * vi.z * vi.z;
          part(c, k, KIN_XY) += m * vi.x * vi.y;
          part(c, k, KIN_XZ) += m * vi.x * vi.z;
          part(c, k, KIN_YZ) += m * vi.y * vi.z;
          part(c, k, MASS_Z) += m * xi_.z;
          part(c, k, COUNT) += 1.0;
          // contact virial: half of each of this sphere's contacts
          const SystemGeometry& g = geom(s);
          double vir[5] = {0, 0, 0, 0, 0};
          for (slot_t q = offset(i); q < offset(i + 1); ++q) {
            const index_t j = idx(q);
            PairKinematics kin;
            kin.dx = minimum_image(g, xi_ - load(x, j));
            kin.vr = vi - load(v, j);
            kin.wi = load(w, i);
            kin.wj = load(w, j);
            kin.ri = ri;
            kin.rj = radius(j);
            kin.meff = pair_mass(m, mass(j), MOBILE, mobility(j));
            Vec3 spring = load(hist, q);
            const PairForce pf = hertz_mindlin(mats.pair[material(i)][material(j)], kin, spring, g.dt, sync, false);
            if (!pf.touching) continue;
            vir[0] += 0.5 * kin.dx.x * pf.force.x;
            vir[1] += 0.5 * kin.dx.y * pf.force.y;
            vir[2] += 0.5 * kin.dx.z * pf.force.z;
            vir[3] += 0.5 * kin.dx.x * pf.force.z;
            vir[4] += 0.5 * kin.dx.z * pf.force.x;
          }
          for (int q = 0; q < 5; ++q) part(c, k, VIR_XX + q) += vir[q];
        }
      });
  const index_t nsys = plan.nsystems;
  Kokkos::parallel_for(
      "segforce::accumulate_profiles::systems", Kokkos::RangePolicy<ExecSpace>(0, nsys * nslab),
      KOKKOS_LAMBDA(index_t sk) {
        const index_t s = sk / nslab;
        const int k = static_cast<int>(sk % nslab);
        for (int col = 0; col < NCOL; ++col) {
          double sum = 0;
          for (index_t c = system_chunk_begin(s); c < system_chunk_begin(s + 1); ++c) sum += part(c, k, col);
          acc(s, k, col) += sum;
        }
      });
}

}  // namespace segforce
