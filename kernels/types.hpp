#pragma once
// One header of types for every kernel: execution and memory spaces, the View aliases, a
// small Vec3 for device arithmetic, and the index widths (each with its reason).
#include <Kokkos_Core.hpp>

#include <cmath>
#include <cstdint>
#include <cstring>

namespace segforce {

// Device math that compiles on Kokkos 3.4 (Kokkos::Experimental::) and on 3.7+ (Kokkos::).
namespace math {
#if KOKKOS_VERSION >= 30700
using Kokkos::abs;
using Kokkos::floor;
using Kokkos::nearbyint;
using Kokkos::pow;
using Kokkos::sqrt;
#else
using Kokkos::Experimental::fabs;
using Kokkos::Experimental::floor;
using Kokkos::Experimental::nearbyint;
using Kokkos::Experimental::pow;
using Kokkos::Experimental::sqrt;
KOKKOS_INLINE_FUNCTION double abs(double x) { return fabs(x); }
#endif
}  // namespace math

using ExecSpace = Kokkos::DefaultExecutionSpace;
using MemSpace = ExecSpace::memory_space;
using HostSpace = Kokkos::HostSpace;

// Threads (CPU) or concurrent work items (GPU) of the default execution space. An instance
// call: concurrency() is no longer static in Kokkos 4+.
inline int concurrency() { return ExecSpace().concurrency(); }

// Particle index: 32 bits. 2^31 particles is far beyond one device's memory (~250 B/particle).
using index_t = std::int32_t;
// Neighbour-slot index: 64 bits, because slots = particles x neighbours can pass 2^31.
using slot_t = std::int64_t;
// Persistent particle id: survives every sort, orders ties deterministically.
using gid_t = std::int64_t;

// Mobility of a particle. RIGID particles are moved by the host controller with the velocity
// of their system's rigid group (the top wall); FROZEN particles never move (the bottom wall).
enum Mobility : std::uint8_t { MOBILE = 0, FROZEN = 1, RIGID = 2 };

// Per-particle flag bits.
enum ParticleFlag : std::uint8_t {
  FLAG_NONE = 0,
  FLAG_TETHERED = 1,    // vertical spring to the system's tether height
  FLAG_NO_STABILISE = 2, // exempt from the stabilising force
  FLAG_INTRUDER = 4      // the intruder (marks it in output; no effect on the dynamics)
};

template <class T>
using View1 = Kokkos::View<T*, MemSpace>;
// Three doubles of a particle (or a slot) side by side on every backend: a partner's position,
// velocity or spring is one 24-byte record, not three loads from three arrays (the default
// layout of a device is LayoutLeft).
using Vec3View = Kokkos::View<double* [3], Kokkos::LayoutRight, MemSpace>;
using ScalarView = Kokkos::View<double*, MemSpace>;
using IndexView = Kokkos::View<index_t*, MemSpace>;
using SlotView = Kokkos::View<slot_t*, MemSpace>;
using GidView = Kokkos::View<gid_t*, MemSpace>;
using ByteView = Kokkos::View<std::uint8_t*, MemSpace>;

struct Vec3 {
  double x = 0, y = 0, z = 0;
  Vec3() = default;
  KOKKOS_INLINE_FUNCTION Vec3(double a, double b, double c) : x(a), y(b), z(c) {}
  KOKKOS_INLINE_FUNCTION Vec3& operator+=(const Vec3& o) {
    x += o.x; y += o.y; z += o.z;
    return *this;
  }
  KOKKOS_INLINE_FUNCTION Vec3& operator-=(const Vec3& o) {
    x -= o.x; y -= o.y; z -= o.z;
    return *this;
  }
  KOKKOS_INLINE_FUNCTION Vec3& operator*=(double s) {
    x *= s; y *= s; z *= s;
    return *this;
  }
};
KOKKOS_INLINE_FUNCTION Vec3 operator+(Vec3 a, const Vec3& b) { return a += b; }
KOKKOS_INLINE_FUNCTION Vec3 operator-(Vec3 a, const Vec3& b) { return a -= b; }
KOKKOS_INLINE_FUNCTION Vec3 operator-(const Vec3& a) { return Vec3(-a.x, -a.y, -a.z); }
KOKKOS_INLINE_FUNCTION Vec3 operator*(double s, Vec3 a) { return a *= s; }
KOKKOS_INLINE_FUNCTION Vec3 operator*(Vec3 a, double s) { return a *= s; }
KOKKOS_INLINE_FUNCTION double dot(const Vec3& a, const Vec3& b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
KOKKOS_INLINE_FUNCTION Vec3 cross(const Vec3& a, const Vec3& b) {
  return Vec3(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}
KOKKOS_INLINE_FUNCTION double norm2(const Vec3& a) { return dot(a, a); }
KOKKOS_INLINE_FUNCTION double norm(const Vec3& a) { return math::sqrt(norm2(a)); }

// True when every component is +0.0 (bit pattern all zero; -0.0 is not).
KOKKOS_INLINE_FUNCTION bool is_positive_zero(const Vec3& a) {
  std::uint64_t bits[3];
  std::memcpy(&bits[0], &a.x, sizeof(double));
  std::memcpy(&bits[1], &a.y, sizeof(double));
  std::memcpy(&bits[2], &a.z, sizeof(double));
  return (bits[0] | bits[1] | bits[2]) == 0;
}

template <class V>
KOKKOS_INLINE_FUNCTION Vec3 load(const V& v, slot_t i) {
  return Vec3(v(i, 0), v(i, 1), v(i, 2));
}
template <class V>
KOKKOS_INLINE_FUNCTION void store(const V& v, slot_t i, const Vec3& a) {
  v(i, 0) = a.x;
  v(i, 1) = a.y;
  v(i, 2) = a.z;
}

}  // namespace segforce
