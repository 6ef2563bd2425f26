#pragma once
// Hertz-Mindlin contact law with tangential history, as LIGGGHTS `hertz` +
// `tangential history` (docs/physics.md, section "Contact model").
//
// Derived pair constants (Y*, G*, beta, friction) are computed once on the host by
// MaterialTable's constructor; the device sees a small trivially-copyable value.
#include "kernels/types.hpp"

#include <stdexcept>
#include <string>
#include <vector>

namespace segforce {

constexpr int kMaxMaterials = 4;

struct Material {
  double youngs_modulus = 5e7;  // Pa
  double poisson_ratio = 0.4;
  double restitution = 0.8;  // coefficient of restitution e (pairs use the material pair's e)
  double friction = 0.5;     // Coulomb coefficient mu
};

struct PairConstants {
  double y_star = 0;  // effective Young's modulus Y*, Pa
  double g_star = 0;  // effective shear modulus G*, Pa
  double beta = 0;    // ln(e)/sqrt(ln(e)^2 + pi^2), negative for e < 1
  double friction = 0;
  // Derived by `derive()` (MaterialTable keeps them current), so that the kernel multiplies
  // instead of recomputing them per slot:
  double kn_per_sqrt_rd = 0;  // k_n / sqrt(R* delta) = (4/3) Y*, Pa
  double st_per_sqrt_rd = 0;  // s_t / sqrt(R* delta) = 8 G*, Pa
  double gn_per_sqrt = 0;     // gamma_n / sqrt(sqrt(R* delta) m*) = -2 sqrt(5/6) beta sqrt(2 Y*)
  // gamma_t / gamma_n = sqrt(s_t / s_n) = sqrt(8 G* / (2 Y*)): one square root per pair type
  // instead of one per touching slot.
  double gt_per_gn = 0;

  void derive() {
    constexpr double two_sqrt_5_6 = 1.8257418583505538;  // 2 sqrt(5/6)
    kn_per_sqrt_rd = (4.0 / 3.0) * y_star;
    st_per_sqrt_rd = 8.0 * g_star;
    gn_per_sqrt = -two_sqrt_5_6 * beta * std::sqrt(2.0 * y_star);
    gt_per_gn = std::sqrt(4.0 * g_star / y_star);
  }
};

// The per-material-pair table the kernels carry by value.
struct MaterialTable {
  int count = 0;
  PairConstants pair[kMaxMaterials][kMaxMaterials];

  MaterialTable() = default;
  // Pair rules: Y*, G* from both materials (Hertz/Mindlin); restitution and friction of a
  // mixed pair are the smaller of the two (a documented choice; LIGGGHTS takes them from a
  // user matrix, for which `set_pair` exists).
  explicit MaterialTable(const std::vector<Material>& m) {
    if (m.empty() || m.size() > static_cast<std::size_t>(kMaxMaterials))
      throw std::invalid_argument("MaterialTable: between 1 and " + std::to_string(kMaxMaterials) +
                                  " materials allowed, got " + std::to_string(m.size()));
    count = static_cast<int>(m.size());
    for (int a = 0; a < count; ++a) {
      for (int b = 0; b < count; ++b) {
        const Material& i = m[a];
        const Material& j = m[b];
        validate(i);
        validate(j);
        PairConstants& p = pair[a][b];
        p.y_star = 1.0 / ((1 - i.poisson_ratio * i.poisson_ratio) / i.youngs_modulus +
                          (1 - j.poisson_ratio * j.poisson_ratio) / j.youngs_modulus);
        p.g_star = 1.0 / (2 * (2 - i.poisson_ratio) * (1 + i.poisson_ratio) / i.youngs_modulus +
                          2 * (2 - j.poisson_ratio) * (1 + j.poisson_ratio) / j.youngs_modulus);
        p.beta = beta_of(i.restitution < j.restitution ? i.restitution : j.restitution);
        p.friction = i.friction < j.friction ? i.friction : j.friction;
        p.derive();
      }
    }
  }
  void set_pair(int a, int b, double restitution, double friction) {
    pair[a][b].beta = pair[b][a].beta = beta_of(restitution);
    pair[a][b].friction = pair[b][a].friction = friction;
    pair[a][b].derive();
    pair[b][a].derive();
  }
  static double beta_of(double e) {
    const double le = std::log(e);
    return le / std::sqrt(le * le + M_PI * M_PI);
  }
  static void validate(const Material& m) {
    if (!(m.youngs_modulus > 0)) throw std::invalid_argument("material: youngs_modulus must be > 0 Pa");
    if (!(m.poisson_ratio > -1 && m.poisson_ratio < 0.5))
      throw std::invalid_argument("material: poisson_ratio must lie in (-1, 0.5)");
    if (!(m.restitution > 0 && m.restitution <= 1))
      throw std::invalid_argument("material: restitution must lie in (0, 1]");
    if (!(m.friction >= 0)) throw std::invalid_argument("material: friction must be >= 0");
  }
};

// What one side of a contact sees. dx = x_i - x_j (minimum image), vr = v_i - v_j.
struct PairKinematics {
  Vec3 dx, vr, wi, wj;
  double ri = 0, rj = 0;
  double meff = 0;  // m_i m_j/(m_i + m_j), or the mobile mass against a frozen/rigid partner
};

struct PairForce {
  Vec3 force;     // on i
  Vec3 torque;    // on i
  Vec3 torque_j;  // on j: exactly the torque j's own evaluation of the pair gives (pair-once scheme)
  double delta = 0;
  double normal = 0;  // N, the normal force along n (positive: pushes i away from j)
  bool touching = false;
};

// One evaluation of the contact law for particle i against j, advancing the tangential spring
// xi (stored per side; the formulas are written so that i's and j's evaluations are exact
// negatives of each other in IEEE arithmetic: every term is odd in (dx, vr, w) or even in it).
//
// `synchronised` (Vyas et al. 2025): the velocities available are half-step ones, v(t+dt/2),
// while the positions are at t+dt. The velocity split into normal and tangential parts then
// uses the normal at t+dt/2, reconstructed as dx - (dt/2) vr, so that velocity and geometry
// refer to the same instant. Elastic terms use the geometry at t+dt.
//
// `advance` = false evaluates the force without moving the spring (the set-up evaluation
// before the first step, as LAMMPS/LIGGGHTS do).
//
// hertz_mindlin_touching is the law for a pair known to overlap, r2 = |dx|^2 < (ri + rj)^2
// computed by the caller (the gather loop tests the overlap first and loads the rest of j only
// for touching slots); hertz_mindlin tests the overlap itself.
KOKKOS_INLINE_FUNCTION PairForce hertz_mindlin_touching(const PairConstants& c, const PairKinematics& k, double r2,
                                                        Vec3& xi, double dt, bool synchronised, bool advance) {
  PairForce out;
  const double rsum = k.ri + k.rj;
  const double r = math::sqrt(r2);
  const double inv_r = 1.0 / r;
  const Vec3 n = k.dx * inv_r;
  out.delta = rsum - r;
  out.touching = true;

  Vec3 nh = n;
  if (synchronised) {
    const Vec3 dxh = k.dx - (0.5 * dt) * k.vr;
    nh = dxh * (1.0 / norm(dxh));
  }
  const double vn = dot(k.vr, nh);
  const double ci = k.ri - 0.5 * out.delta;
  const double cj = k.rj - 0.5 * out.delta;
  const Vec3 vt = k.vr - vn * nh - cross(ci * k.wi + cj * k.wj, nh);

  // k_n = (4/3) Y* sqrt(R* delta), k_t = s_t = 8 G* sqrt(R* delta),
  // gamma_n = -2 sqrt(5/6) beta sqrt(s_n m*) with s_n = 2 Y* sqrt(R* delta),
  // gamma_t = -2 sqrt(5/6) beta sqrt(s_t m*) = gamma_n sqrt(s_t / s_n).
  const double r_star = k.ri * k.rj / rsum;
  const double sqrt_rd = math::sqrt(r_star * out.delta);
  const double k_n = c.kn_per_sqrt_rd * sqrt_rd;
  const double k_t = c.st_per_sqrt_rd * sqrt_rd;
  const double gamma_n = c.gn_per_sqrt * math::sqrt(sqrt_rd * k.meff);
  const double gamma_t = c.gt_per_gn * gamma_n;

  const double fn = k_n * out.delta - gamma_n * vn;

  if (advance) xi += dt * vt;
  xi -= dot(xi, n) * n;
  Vec3 ft = -k_t * xi;
  const double ft_max = c.friction * math::abs(fn);
  const double ft2 = norm2(ft);
  if (ft2 > ft_max * ft_max) {
    ft *= ft_max / math::sqrt(ft2);
    xi = ft * (-1.0 / k_t);
  } else {
    ft -= gamma_t * vt;
  }
  out.normal = fn;
  out.force = fn * n + ft;
  const Vec3 n_x_ft = cross(n, ft);
  out.torque = -ci * n_x_ft;
  // j sees n' = -n and ft' = -ft, so cross(n', ft') is this same product bit for bit.
  out.torque_j = -cj * n_x_ft;
  return out;
}

KOKKOS_INLINE_FUNCTION PairForce hertz_mindlin(const PairConstants& c, const PairKinematics& k, Vec3& xi,
                                               double dt, bool synchronised, bool advance = true) {
  const double rsum = k.ri + k.rj;
  const double r2 = norm2(k.dx);
  if (r2 >= rsum * rsum) {
    xi = Vec3();
    return PairForce();
  }
  return hertz_mindlin_touching(c, k, r2, xi, dt, synchronised, advance);
}

// Elastic energy stored in one contact (both springs), for diagnostics: the Hertz normal
// potential (8/15) Y* sqrt(R*) delta^(5/2) plus the tangential spring (1/2) k_t |xi|^2.
KOKKOS_INLINE_FUNCTION double contact_elastic_energy(const PairConstants& c, double ri, double rj, double delta,
                                                     const Vec3& xi) {
  if (delta <= 0) return 0;
  const double r_star = ri * rj / (ri + rj);
  const double sqrt_rd = math::sqrt(r_star * delta);
  return (8.0 / 15.0) * c.y_star * sqrt_rd * delta * delta + 4.0 * c.g_star * sqrt_rd * norm2(xi);
}

}  // namespace segforce
