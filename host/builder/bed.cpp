#include "host/builder/bed.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <unordered_map>

namespace segforce {

double mean_cube_diameter(double p) {
  if (p <= 0) return 1.0;
  const double a = 1 - p, b = 1 + p;
  return (std::pow(b, 4) - std::pow(a, 4)) / (4 * (b - a));
}

namespace {

// Host hash grid for overlap checks during insertion (periodic in x, y).
class Grid {
 public:
  Grid(double lx, double ly, double cell) : lx_(lx), ly_(ly), h_(cell) {
    nx_ = std::max(1, static_cast<int>(lx / cell));
    ny_ = std::max(1, static_cast<int>(ly / cell));
  }
  void add(const ParticleSpec& p) {
    pts_.push_back(p);
    cells_.emplace(key(p.x), pts_.size() - 1);
  }
  // Calls f(q, dx) for every stored sphere q that may overlap a sphere of radius r at x, with
  // dx = x - q.x (minimum image in x, y; dz = 0 when `planar`), until f returns false.
  template <class F>
  void near(const Vec3& x, double r, bool planar, F&& f) const {
    const long cz = static_cast<long>(std::floor(x.z / h_));
    const int cx = cell_x(x.x), cy = cell_y(x.y);
    const int reach = 1 + static_cast<int>(r / h_);
    for (int dz = -reach; dz <= reach; ++dz)
      for (int dy = -reach; dy <= reach; ++dy)
        for (int dx = -reach; dx <= reach; ++dx) {
          const long k = pack((cx + dx + 1000 * nx_) % nx_, (cy + dy + 1000 * ny_) % ny_, cz + dz);
          auto range = cells_.equal_range(k);
          for (auto it = range.first; it != range.second; ++it) {
            const ParticleSpec& q = pts_[it->second];
            Vec3 d(x.x - q.x.x, x.y - q.x.y, planar ? 0 : x.z - q.x.z);
            d.x -= lx_ * std::nearbyint(d.x / lx_);
            d.y -= ly_ * std::nearbyint(d.y / ly_);
            if (!f(q, d)) return;
          }
        }
  }
  bool free(const Vec3& x, double r, bool planar) const {
    bool ok = true;
    near(x, r, planar, [&](const ParticleSpec& q, const Vec3& d) {
      const double rr = r + q.radius;
      ok = norm2(d) >= rr * rr;
      return ok;
    });
    return ok;
  }

 private:
  int cell_x(double x) const { return ((static_cast<int>(std::floor(x / lx_ * nx_)) % nx_) + nx_) % nx_; }
  int cell_y(double y) const { return ((static_cast<int>(std::floor(y / ly_ * ny_)) % ny_) + ny_) % ny_; }
  long pack(int cx, int cy, long cz) const { return (cz * ny_ + cy) * nx_ + cx; }
  long key(const Vec3& x) const { return pack(cell_x(x.x), cell_y(x.y), static_cast<long>(std::floor(x.z / h_))); }
  double lx_, ly_, h_;
  int nx_, ny_;
  std::vector<ParticleSpec> pts_;
  std::unordered_multimap<long, std::size_t> cells_;
};

ParticleSpec make(const BedGeometry& g, std::mt19937_64& rng, Mobility m) {
  std::uniform_real_distribution<double> u(0, 1);
  ParticleSpec p;
  p.radius = 0.5 * g.d * (1 - g.polydispersity + 2 * g.polydispersity * u(rng));
  p.density = g.density;
  p.mobility = m;
  return p;
}

// The hole function of a wall in the plane z = z_plane on a periodic grid of points p:
//   f(p) = min_j (|(p, z_plane) - x_j| - r_j),
// the radius of the largest sphere centred at p clear of every wall sphere. Kept exact under
// additions (a sphere lowers f only within r_j + cap of its centre); values at or above `cap`
// mean "a hole at least cap wide".
class HoleField {
 public:
  HoleField(double lx, double ly, double z_plane, double spacing, double cap)
      : lx_(lx), ly_(ly), z_(z_plane), cap_(cap) {
    nx_ = std::max(1, static_cast<int>(std::ceil(lx / spacing)));
    ny_ = std::max(1, static_cast<int>(std::ceil(ly / spacing)));
    hx_ = lx / nx_;
    hy_ = ly / ny_;
    f_.assign(static_cast<std::size_t>(nx_) * ny_, cap);
  }
  void add(const ParticleSpec& q) {
    const double dz = q.x.z - z_;
    const double reach = q.radius + cap_;
    if (std::fabs(dz) >= reach) return;
    const int wx = std::min(nx_ / 2, static_cast<int>(std::ceil(reach / hx_)));
    const int wy = std::min(ny_ / 2, static_cast<int>(std::ceil(reach / hy_)));
    const int ix = static_cast<int>(std::floor(q.x.x / hx_)), iy = static_cast<int>(std::floor(q.x.y / hy_));
    for (int j = iy - wy; j <= iy + wy + 1; ++j)
      for (int i = ix - wx; i <= ix + wx + 1; ++i) {
        double dx = i * hx_ - q.x.x, dy = j * hy_ - q.x.y;
        dx -= lx_ * std::nearbyint(dx / lx_);
        dy -= ly_ * std::nearbyint(dy / ly_);
        double& f = f_[index(i, j)];
        f = std::min(f, std::sqrt(dx * dx + dy * dy + dz * dz) - q.radius);
      }
  }
  std::size_t size() const { return f_.size(); }
  double value(std::size_t k) const { return f_[k]; }
  Vec3 point(std::size_t k) const {
    return Vec3(static_cast<double>(k % nx_) * hx_, static_cast<double>(k / nx_) * hy_, z_);
  }
  // f on the grid is within this of f anywhere (f is 1-Lipschitz in p).
  double slack() const { return 0.5 * std::sqrt(hx_ * hx_ + hy_ * hy_); }
  double max() const { return *std::max_element(f_.begin(), f_.end()); }

 private:
  std::size_t index(int i, int j) const {
    const int a = ((i % nx_) + nx_) % nx_, b = ((j % ny_) + ny_) % ny_;
    return static_cast<std::size_t>(b) * nx_ + a;
  }
  double lx_, ly_, z_, cap_;
  int nx_, ny_;
  double hx_, hy_;
  std::vector<double> f_;
};

// Grid spacing of the hole field, in d: fine enough that the guaranteed bound (grid maximum +
// slack, slack = 0.035 d) stays well below the largest hole allowed.
constexpr double kHoleSpacingD = 0.05;
// Positions tried for each plug (straight behind the hole, then random ones beside it).
constexpr int kPlugTrials = 32;

// A plug for the hole at p (plane z, `behind` = -1 below it, +1 above): a sphere of radius r
// centred at p, in the plane if it fits there, else moved straight behind the plane just far
// enough to clear every sphere of the wall. Returns its depth behind the plane.
double plug_depth(const Grid& grid, Vec3 p, double r, double behind) {
  const double z = p.z;
  double depth = 0;
  for (bool moved = true; moved;) {
    moved = false;
    p.z = z + behind * depth;
    grid.near(p, r, false, [&](const ParticleSpec& q, const Vec3& d) {
      const double rr = r + q.radius;
      const double s2 = d.x * d.x + d.y * d.y;
      if (s2 + d.z * d.z >= rr * rr) return true;
      // clear q: |depth - depth_q| >= sqrt(rr^2 - s2), on the far side of q (plus a rounding
      // margin, so that the test above then passes)
      depth = behind * (q.x.z - z) + std::sqrt(rr * rr - s2) + 1e-9 * rr;
      moved = true;
      return false;
    });
  }
  return depth;
}

}  // namespace

double largest_hole(const std::vector<ParticleSpec>& wall, double length, double width, double z_plane,
                    double spacing) {
  double r_max = 0;
  for (const auto& q : wall) r_max = std::max(r_max, q.radius);
  HoleField field(length, width, z_plane, spacing, 2 * r_max);
  for (const auto& q : wall) field.add(q);
  return field.max() + field.slack();
}

std::vector<ParticleSpec> rough_layer(const BedGeometry& g, double z, double behind, Mobility mobility,
                                      std::mt19937_64& rng, int coverage_attempts) {
  std::uniform_real_distribution<double> u(0, 1);
  Grid grid(g.length, g.width, 1.1 * (1 + g.polydispersity) * g.d);
  std::vector<ParticleSpec> out;
  const auto keep = [&](const ParticleSpec& p) {
    grid.add(p);
    out.push_back(p);
  };
  // (1) A jammed random layer in the contact plane (random sequential insertion in the plane).
  const auto fill = [&](double zp, bool planar) {
    int misses = 0;
    while (misses < coverage_attempts) {
      ParticleSpec p = make(g, rng, mobility);
      p.x = Vec3(u(rng) * g.length, u(rng) * g.width, zp);
      if (grid.free(p.x, p.radius, planar)) {
        keep(p);
        misses = 0;
      } else {
        ++misses;
      }
    }
  };
  fill(z, true);
  // (2) Its holes plugged until none is wider than g.wall_hole: a jammed random layer still has
  // holes as wide as the smallest sphere it could not fit (0.47-0.54 d measured in the planes of
  // the old three-layer walls, 6 x 6 to 30 x 30 d), and a bed sphere passes through them. The
  // hole field is exact on its grid; the grid points above the bound, widest first, each get a
  // plug unless an earlier plug closed them, so the bound holds everywhere when the loop ends.
  // Memory: 8 bytes per grid point, 3.2 kB per d^2 of wall.
  const double bound = g.wall_hole * g.d;
  const double r_max = 0.5 * g.d * (1 + g.polydispersity);
  HoleField field(g.length, g.width, z, kHoleSpacingD * g.d, 2 * r_max);
  for (const auto& q : out) field.add(q);
  const double limit = bound - field.slack();
  std::vector<std::size_t> holes;
  for (std::size_t k = 0; k < field.size(); ++k)
    if (field.value(k) > limit) holes.push_back(k);
  std::stable_sort(holes.begin(), holes.end(), [&](std::size_t a, std::size_t b) {
    return field.value(a) > field.value(b);
  });
  for (std::size_t k : holes) {
    const double f = field.value(k);
    if (f <= limit) continue;  // closed by an earlier plug
    // A sphere of the bed's sizes behind the plane closes the hole at c where
    // sqrt(offset^2 + depth^2) - r <= limit: straight behind c, or, where an earlier plug
    // pushes that one deep, a little to the side.
    ParticleSpec p = make(g, rng, mobility);
    const Vec3 c = field.point(k);
    double best = std::numeric_limits<double>::infinity();
    for (int t = 0; t < kPlugTrials; ++t) {
      const double a = 2 * M_PI * u(rng), s = t == 0 ? 0.0 : p.radius * std::sqrt(u(rng));
      const Vec3 x(std::fmod(c.x + s * std::cos(a) + g.length, g.length),
                   std::fmod(c.y + s * std::sin(a) + g.width, g.width), z);
      const double depth = plug_depth(grid, x, p.radius, behind);
      const double closes = std::sqrt(s * s + depth * depth) - p.radius;
      if (closes < best) {
        best = closes;
        p.x = Vec3(x.x, x.y, z + behind * depth);
      }
    }
    // Else (a narrow gap between plane spheres and earlier plugs, which no sphere of the bed's
    // sizes can reach): a smaller sphere that just fits it, in the plane.
    if (best > limit) {
      p.radius = f;
      p.x = c;
    }
    keep(p);
    field.add(p);
  }
  // (3) A backing layer one diameter behind, clear of both: a second barrier, and the wall's mass.
  fill(z + behind * g.d, false);
  return out;
}

std::vector<ParticleSpec> random_bed(const BedGeometry& g, double z_lo, double z_hi, std::size_t count,
                                     const std::vector<ParticleSpec>& existing, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(0, 1);
  Grid grid(g.length, g.width, 1.1 * (1 + g.polydispersity) * g.d);
  for (const auto& p : existing) grid.add(p);
  std::vector<ParticleSpec> out;
  out.reserve(count);
  // Each sphere keeps the radius it was drawn with and only its position is retried: redrawing
  // the radius after a rejection would favour small spheres and bias the size distribution.
  const int max_tries = 20000;
  while (out.size() < count) {
    ParticleSpec p = make(g, rng, MOBILE);
    bool placed = false;
    for (int t = 0; t < max_tries && !placed; ++t) {
      p.x = Vec3(u(rng) * g.length, u(rng) * g.width, z_lo + u(rng) * (z_hi - z_lo));
      placed = grid.free(p.x, p.radius, false);
    }
    if (!placed) break;
    grid.add(p);
    out.push_back(p);
  }
  if (out.size() < count)
    throw std::invalid_argument("bed builder: placed only " + std::to_string(out.size()) + " of " +
                                std::to_string(count) + " spheres without overlap in the insertion region; "
                                "make the region taller or ask for fewer particles");
  return out;
}

}  // namespace segforce
