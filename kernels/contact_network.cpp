#include "kernels/contact_network.hpp"

namespace segforce {

namespace {

// Calls visit(slot, pair force) for every touching pair of particle i that has a contact law.
struct ContactScan {
  Vec3View x, v, w;
  ScalarView radius, mass;
  ByteView material, mobility;
  IndexView sys, idx;
  SlotView offset;
  Vec3View hist;
  GeometryView geom;
  MaterialTable mats;

  template <class F>
  KOKKOS_INLINE_FUNCTION void operator()(index_t i, F&& visit) const {
    const SystemGeometry& g = geom(sys(i));
    const Vec3 xi_ = load(x, i);
    for (slot_t k = offset(i); k < offset(i + 1); ++k) {
      const index_t j = idx(k);
      if (mobility(i) != MOBILE && mobility(j) != MOBILE) continue;
      PairKinematics kin;
      kin.dx = minimum_image(g, xi_ - load(x, j));
      kin.vr = load(v, i) - load(v, j);
      kin.wi = load(w, i);
      kin.wj = load(w, j);
      kin.ri = radius(i);
      kin.rj = radius(j);
      kin.meff = pair_mass(mass(i), mass(j), mobility(i), mobility(j));
      Vec3 spring = load(hist, k);
      const PairForce pf = hertz_mindlin(mats.pair[material(i)][material(j)], kin, spring, g.dt, false, false);
      if (pf.touching) visit(k, pf);
    }
  }
};

}  // namespace

ContactNetwork contact_network(const ParticleState& state, const NeighborList& list, const GeometryView& geom,
                               const ForceParams& params, const IndexView& index_of_gid, bool with_pairs) {
  const index_t n = state.size();
  const ContactScan each_contact{state.x,        state.v,        state.w,      state.radius, state.mass,
                                 state.material, state.mobility, state.system, list.idx,     list.offset,
                                 list.xi,        geom,           params.materials};
  auto gid = state.gid;
  auto idx = list.idx;
  auto map = index_of_gid;

  ContactNetwork net;
  net.count = IndexView("segforce::ContactNetwork::count", n);
  IndexView first(Kokkos::ViewAllocateWithoutInitializing("segforce::ContactNetwork::first"), n + 1);
  auto count = net.count;
  Kokkos::parallel_for(
      "segforce::contact_network::count", Kokkos::RangePolicy<ExecSpace>(0, n), KOKKOS_LAMBDA(index_t g) {
        const index_t i = map(g);
        index_t all = 0, upper = 0;
        each_contact(i, [&](slot_t k, const PairForce&) {
          ++all;
          if (gid(idx(k)) > g) ++upper;
        });
        count(g) = all;
        first(g + 1) = upper;
      });
  if (!with_pairs) return net;
  Kokkos::parallel_scan(
      "segforce::contact_network::scan", Kokkos::RangePolicy<ExecSpace>(0, n + 1),
      KOKKOS_LAMBDA(index_t g, index_t & run, bool final) {
        const index_t c = g < n ? first(g + 1) : 0;
        if (final) first(g) = run;
        run += c;
      });
  Kokkos::deep_copy(net.npairs, Kokkos::subview(first, n));
  net.pairs = Kokkos::View<gid_t* [2], MemSpace>("segforce::ContactNetwork::pairs", net.npairs);
  net.normal_force = ScalarView("segforce::ContactNetwork::normal_force", net.npairs);
  auto pairs = net.pairs;
  auto fn = net.normal_force;
  Kokkos::parallel_for(
      "segforce::contact_network::fill", Kokkos::RangePolicy<ExecSpace>(0, n), KOKKOS_LAMBDA(index_t g) {
        const index_t i = map(g);
        index_t p = first(g);
        each_contact(i, [&](slot_t k, const PairForce& pf) {
          const gid_t gj = gid(idx(k));
          if (gj <= g) return;
          pairs(p, 0) = g;
          pairs(p, 1) = gj;
          fn(p) = pf.normal;
          ++p;
        });
        // Rows in order-key order (ParticleState::okey) give the partners out of gid order:
        // an insertion sort of the few.
        for (index_t a = first(g) + 1; a < p; ++a) {
          const gid_t key = pairs(a, 1);
          const double f = fn(a);
          index_t b = a - 1;
          for (; b >= first(g) && pairs(b, 1) > key; --b) {
            pairs(b + 1, 1) = pairs(b, 1);
            fn(b + 1) = fn(b);
          }
          pairs(b + 1, 1) = key;
          fn(b + 1) = f;
        }
      });
  return net;
}

}  // namespace segforce
