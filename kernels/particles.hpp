#pragma once
// Device-resident particle state (structure of arrays; a three-vector's components side by side,
// Vec3View in types.hpp) and the per-system records of a batch.
//
// Particles of system s occupy the contiguous index range [begin, end) of that system, for
// the whole run: sorting only reorders particles inside their system's range, so per-system
// reductions and the batch-equals-single property need no indirection.
#include "kernels/types.hpp"

namespace segforce {

struct ParticleState {
  Vec3View x, v, w;  // position (m), velocity (m/s), angular velocity (rad/s)
  Vec3View f, t;     // force (N), torque (N m) from the last force evaluation
  ScalarView radius, mass, inertia;  // m, kg, kg m^2
  ByteView material, mobility, flags;
  IndexView system;
  GidView gid;  // persistent id: global order of creation, unique across the batch
  // Persistent order key: the order in which each particle's pairs are summed (the neighbour
  // rows' order, kernels/neighbors.hpp). A permutation of its system's gids, which the engine
  // draws once, from the particles' places when it is built (Engine: by the cells of the first
  // sort at the default skin, then gid), and which moves with the particle from then on: so a
  // sum in key order is as independent of sorts, rebuilds, skins and batches as one in gid
  // order, while particles of close keys start close in memory (the scatter scheme goes
  // through them in key order).
  GidView okey;

  index_t size() const { return static_cast<index_t>(x.extent(0)); }

  void allocate(index_t n) {
    x = Vec3View("segforce::ParticleState::x", n);
    v = Vec3View("segforce::ParticleState::v", n);
    w = Vec3View("segforce::ParticleState::w", n);
    f = Vec3View("segforce::ParticleState::f", n);
    t = Vec3View("segforce::ParticleState::t", n);
    radius = ScalarView("segforce::ParticleState::radius", n);
    mass = ScalarView("segforce::ParticleState::mass", n);
    inertia = ScalarView("segforce::ParticleState::inertia", n);
    material = ByteView("segforce::ParticleState::material", n);
    mobility = ByteView("segforce::ParticleState::mobility", n);
    flags = ByteView("segforce::ParticleState::flags", n);
    system = IndexView("segforce::ParticleState::system", n);
    gid = GidView("segforce::ParticleState::gid", n);
    okey = GidView("segforce::ParticleState::okey", n);
  }
};

// Geometry and cell grid of one system. Periodic in x and y; z is bounded by walls (or open):
// the cell grid covers [z_lo, z_hi] and particles outside are clamped into the end layers,
// which keeps the search correct (clamping only merges cells) while walls move.
struct SystemGeometry {
  double lo[3] = {0, 0, 0};
  double len[3] = {1, 1, 1};  // box lengths; len[2] only sizes the cell grid
  double cell_size = 1;       // >= 2 r_bin + skin
  double r_large = 1e300;     // particles with radius above this are searched separately
  int ncell[3] = {1, 1, 1};
  index_t cell_begin = 0;  // first global cell index of this system
  index_t begin = 0, end = 0;  // particle range
  double dt = 0;               // s: the system's time step (SystemSpec::dt, else EngineConfig::dt)
  double skin = 0;             // m: the system's Verlet skin (SystemSpec::skin, else EngineConfig::skin)
  double inv_skin = 0;         // 1/m: 1 / skin (the rebuild test multiplies, kick_drift)
};

// What the host controller sets per system each step: a few scalars, copied up when changed.
struct SystemControl {
  double gravity[3] = {0, 0, 0};  // m/s^2
  double rigid_velocity[3] = {0, 0, 0};  // velocity of RIGID particles (the top wall), m/s
  // Stabilising force F_x = (m / tau_s) (gammadot (z - z_ref) - u_x); off when inv_tau_s = 0.
  double stab_inv_tau = 0;  // 1/s
  double stab_gammadot = 0;  // 1/s
  double stab_z_ref = 0;     // m
  // Drag F = -(m / tau) v on mobile particles (the gentle loading of a pour); off when 0.
  double drag_inv_tau = 0;  // 1/s
  // Vertical tether on FLAG_TETHERED particles: F_z = -k (z - z0).
  double tether_k = 0;   // N/m
  double tether_z0 = 0;  // m
};

using GeometryView = Kokkos::View<SystemGeometry*, MemSpace>;
using ControlView = Kokkos::View<SystemControl*, MemSpace>;

// Minimum image in the periodic directions of a system, for any displacement.
KOKKOS_INLINE_FUNCTION Vec3 minimum_image(const SystemGeometry& g, Vec3 d) {
  d.x -= g.len[0] * math::nearbyint(d.x / g.len[0]);
  d.y -= g.len[1] * math::nearbyint(d.y / g.len[1]);
  return d;
}

// Minimum image of the difference of two positions inside the box (kick_drift wraps x and y
// every step), i.e. |d| < 1.5 len: one shift of +-len where |d| passes half the box. The hot
// loops (contact forces, neighbour build) use it instead of minimum_image: no division and no
// nearbyint, which a generic x86-64 build calls in libm through the PLT. Exactly odd,
// image(-d) == -image(d) bit for bit (the shift is odd, IEEE subtraction is sign-symmetric),
// which the two sides of a pair rely on. It agrees with minimum_image except within rounding of
// |d| = len/2, where both images are equally near (tests/test_neighbors.cpp, BoxImage*).
// Built once per particle: the half lengths stay in registers across its slots.
struct BoxImage {
  double len_x, len_y, half_x, half_y;
  KOKKOS_INLINE_FUNCTION explicit BoxImage(const SystemGeometry& g)
      : len_x(g.len[0]), len_y(g.len[1]), half_x(0.5 * g.len[0]), half_y(0.5 * g.len[1]) {}
  KOKKOS_INLINE_FUNCTION static double shift(double d, double len, double half) {
    return d > half ? len : (d < -half ? -len : 0.0);
  }
  KOKKOS_INLINE_FUNCTION Vec3 operator()(Vec3 d) const {
    d.x -= shift(d.x, len_x, half_x);
    d.y -= shift(d.y, len_y, half_y);
    return d;
  }
};

// Back into [lo, lo + len). A particle inside the box (every one but the few that crossed a face
// this step) takes no division: lo + (x - lo), the bits the general case gives it too, except
// within an ulp of the upper face, where s / len rounds up to 1 and the general case would put
// the particle just below lo. Rounding at the ends is folded back in: s / len rounding up to a
// whole number leaves s just below 0, and lo + s can round up to lo + len, whose image is lo.
KOKKOS_INLINE_FUNCTION double wrap(double x, double lo, double len) {
  double s = x - lo;
  if (s < 0 || s >= len) {
    s -= len * math::floor(s / len);
    if (s >= len) s -= len;  // floor rounding at the upper edge
    if (s < 0) s += len;     // and at a whole number of boxes
  }
  const double w = lo + s;
  return w < lo + len ? w : lo;
}

// A launch of a team per item (`league` of them: the large particles' rows, the one-launch
// reductions' systems): the team size the backend picks on a device; on the host backends every
// thread of the pool up to 8, so that the CPU runs, and the OpenMP tests with several threads
// check, these kernels with teams of more than one thread as a GPU does. No result depends on
// the team size.
inline Kokkos::TeamPolicy<ExecSpace> team_policy(index_t league) {
  if (Kokkos::SpaceAccessibility<Kokkos::HostSpace, MemSpace>::accessible) {
    const int threads = concurrency();
    return Kokkos::TeamPolicy<ExecSpace>(league, threads < 8 ? threads : 8);
  }
  return Kokkos::TeamPolicy<ExecSpace>(league, Kokkos::AUTO);
}

}  // namespace segforce
