#include "kernels/engine.hpp"

#include <algorithm>
#include <array>
#include <functional>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <utility>

namespace segforce {

namespace {

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

void map_gids(const GidView& gid, const IndexView& map, index_t n) {
  Kokkos::parallel_for(
      "segforce::Engine::index_of_gid", Kokkos::RangePolicy<ExecSpace>(0, n),
      KOKKOS_LAMBDA(index_t i) { map(gid(i)) = i; });
}

// At a rebuild: D = 0, and H from the system's first rigid particle at its new rebuild position
// (no frame, b = 0, when H is below 2 reach).
// (A free function: CUDA's extended lambdas may not sit in a private member.)
void reset_drift_frames(const DriftFrameView& frames, const IndexView& map, const Vec3View& x0, index_t nsystems) {
  Kokkos::parallel_for(
      "segforce::Engine::reset_frames", Kokkos::RangePolicy<ExecSpace>(0, nsystems), KOKKOS_LAMBDA(index_t s) {
        DriftFrame& f = frames(s);
        for (int k = 0; k < 2; ++k)
          for (int a = 0; a < 3; ++a) f.shift[k][a] = 0.0;
        // A wall closer to z_ref than 2 reach would make |b| reach outgrow the rest frame's test.
        const double h = f.rigid_gid >= 0 ? x0(map(f.rigid_gid), 2) - f.z_ref : 0.0;
        f.inv_height = h > 2.0 * f.reach ? 1.0 / h : 0.0;
      });
}

std::string where(index_t s, std::size_t p) {
  return "system " + std::to_string(s) + ", particle " + std::to_string(p);
}

// A system's radii as the engine sizes and checks it (the constructor and largest_skin): the
// median, the large threshold large_ratio x median, the bin radius r_bin (the largest radius at
// or below it) and the two largest mobile radii r1 >= r2 (r2 = r1 for one; none: mobile false).
struct SystemRadii {
  double median = 0, r_large = 0, r_bin = 0, r1 = 0, r2 = 0;
  bool mobile = false;
};

SystemRadii radii_of(const SystemSpec& sp, double large_ratio) {
  SystemRadii out;
  std::vector<double> radii, big;
  for (const ParticleSpec& q : sp.particles) {
    radii.push_back(q.radius);
    if (q.mobility == MOBILE) big.push_back(q.radius);
  }
  out.median = median(radii);
  out.r_large = large_ratio * out.median;
  for (double r : radii)
    if (r <= out.r_large) out.r_bin = std::max(out.r_bin, r);
  if (!big.empty()) {
    std::partial_sort(big.begin(), big.begin() + std::min<std::size_t>(2, big.size()), big.end(), std::greater<>());
    out.mobile = true;
    out.r1 = big[0];
    out.r2 = big.size() > 1 ? big[1] : big[0];
  }
  return out;
}

}  // namespace

double largest_skin(const SystemSpec& sp, double large_ratio) {
  if (sp.particles.empty()) return std::numeric_limits<double>::infinity();
  const SystemRadii rd = radii_of(sp, large_ratio);
  const double shorter = std::min(sp.len[0], sp.len[1]);
  double most = shorter / 3 - 2 * rd.r_bin;  // size_cell_grids: at least 3 cells along x and y
  if (rd.mobile) most = std::min(most, 0.5 * shorter - rd.r1 - rd.r2);  // the periodic image
  return (1 - 1e-9) * most;  // strictly inside both checks, rounding included
}

Engine::Engine(const EngineConfig& config, const MaterialTable& materials, const std::vector<SystemSpec>& systems)
    : config_(config) {
  if (systems.empty()) throw std::invalid_argument("Engine: at least one system is needed");
  if (!(config_.dt > 0) || !std::isfinite(config_.dt)) throw std::invalid_argument("Engine: dt must be > 0");
  force_params_.materials = materials;
  force_params_.synchronised = config_.synchronised;
  scheme_ = config_.force_scheme == ForceScheme::automatic ? default_force_scheme() : config_.force_scheme;

  const index_t S = static_cast<index_t>(systems.size());
  index_t n = 0;
  std::vector<double> r_bin(S), medians(S);
  std::vector<std::pair<gid_t, gid_t>> all_ranges, rigid_ranges, frozen_ranges, tether_ranges;
  std::vector<DriftFrame> frames(S);
  for (index_t s = 0; s < S; ++s) {
    const SystemSpec& sp = systems[s];
    if (sp.particles.empty()) throw std::invalid_argument("Engine: system " + std::to_string(s) + " has no particles");
    std::vector<double> radii;
    gid_t rg0 = -1, rg1 = -1, fg0 = -1, fg1 = -1, tg0 = -1, tg1 = -1;
    for (std::size_t p = 0; p < sp.particles.size(); ++p) {
      const ParticleSpec& q = sp.particles[p];
      if (!(q.radius > 0) || !std::isfinite(q.radius))
        throw std::invalid_argument("Engine: " + where(s, p) + ": radius must be > 0");
      if (!(q.density > 0) || !std::isfinite(q.density))
        throw std::invalid_argument("Engine: " + where(s, p) + ": density must be > 0");
      if (q.material < 0 || q.material >= materials.count)
        throw std::invalid_argument("Engine: " + where(s, p) + ": material " + std::to_string(q.material) +
                                    " outside [0, " + std::to_string(materials.count - 1) + "]");
      radii.push_back(q.radius);
      const gid_t g = n + static_cast<gid_t>(p);
      if (q.mobility == RIGID) { if (rg0 < 0) rg0 = g; rg1 = g + 1; }
      if (q.mobility == FROZEN) { if (fg0 < 0) fg0 = g; fg1 = g + 1; }
      if (q.flags & FLAG_TETHERED) { if (tg0 < 0) tg0 = g; tg1 = g + 1; }
    }
    const SystemRadii rd = radii_of(sp, config_.large_ratio);
    medians[s] = rd.median;
    {
      // The two largest radii of any mobility (walls included: they are partners too).
      std::vector<double> top(radii);
      std::partial_sort(top.begin(), top.begin() + std::min<std::size_t>(2, top.size()), top.end(), std::greater<>());
      frames[s].reach = top[0] + (top.size() > 1 ? top[1] : top[0]);  // + skin, below
      frames[s].z_ref = sp.lo[2];
      frames[s].guard = 0.25 * std::min(sp.len[0], sp.len[1]);
      frames[s].rigid_gid = config_.sheared_frame && rg0 >= 0 ? rg0 : -1;
    }
    SystemGeometry g;
    g.dt = sp.dt > 0 ? sp.dt : config_.dt;
    if (!(sp.dt >= 0) || !std::isfinite(sp.dt))
      throw std::invalid_argument("Engine: system " + std::to_string(s) + ": dt must be > 0 (or 0: the engine's)");
    if (!(sp.skin >= 0) || !std::isfinite(sp.skin))
      throw std::invalid_argument("Engine: system " + std::to_string(s) + ": skin must be > 0 (or 0: the engine's)");
    g.skin = sp.skin;  // 0: the engine's, set below
    for (int a = 0; a < 3; ++a) {
      g.lo[a] = sp.lo[a];
      g.len[a] = sp.len[a];
      if (!(g.len[a] > 0)) throw std::invalid_argument("Engine: system " + std::to_string(s) + ": box length must be > 0");
    }
    // Minimum image keeps one copy of each partner: the two largest mobile spheres plus the skin
    // must fit in half the periodic box, or a moving intruder would miss contacts with periodic
    // images (and could touch its own). Wall spheres stay where the builder put them.
    if (rd.mobile) {
      const double r1 = rd.r1, r2 = rd.r2;
      const double half = 0.5 * std::min(sp.len[0], sp.len[1]);
      const double skin_guess = sp.skin > 0 ? sp.skin : (config_.skin > 0 ? config_.skin : 0.2 * medians[s]);
      if (r1 + r2 + skin_guess >= half)
        throw std::invalid_argument("Engine: system " + std::to_string(s) + ": the largest mobile sphere (radius " +
                                    std::to_string(r1) + " m) would touch its own periodic image: the box must be "
                                    "longer than 2 (r1 + r2 + skin) = " + std::to_string(2 * (r1 + r2 + skin_guess)) +
                                    " m in x and y");
    }
    g.r_large = rd.r_large;
    r_bin[s] = rd.r_bin;
    g.begin = n;
    g.end = n + static_cast<index_t>(sp.particles.size());
    geom_host_.push_back(g);
    controls_host_.push_back(sp.control);
    all_ranges.emplace_back(g.begin, g.end);
    rigid_ranges.emplace_back(rg0 < 0 ? g.begin : rg0, rg0 < 0 ? g.begin : rg1);
    frozen_ranges.emplace_back(fg0 < 0 ? g.begin : fg0, fg0 < 0 ? g.begin : fg1);
    tether_ranges.emplace_back(tg0 < 0 ? g.begin : tg0, tg0 < 0 ? g.begin : tg1);
    n = g.end;
  }
  if (!(config_.skin > 0)) config_.skin = 0.2 * medians[0];
  for (SystemGeometry& g : geom_host_) {
    if (!(g.skin > 0)) g.skin = config_.skin;
    g.inv_skin = 1.0 / g.skin;
  }
  size_cell_grids(geom_host_, r_bin);
  frames_ = DriftFrameView("segforce::Engine::frames", S);
  {
    auto fh = Kokkos::create_mirror_view(frames_);
    for (index_t s = 0; s < S; ++s) {
      frames[s].reach += geom_host_[s].skin;
      fh(s) = frames[s];
    }
    Kokkos::deep_copy(frames_, fh);
  }

  geom_ = GeometryView("segforce::Engine::geometry", S);
  control_ = ControlView("segforce::Engine::control", S);
  control_mirror_ = Kokkos::create_mirror_view(control_);
  {
    auto gh = Kokkos::create_mirror_view(geom_);
    for (index_t s = 0; s < S; ++s) gh(s) = geom_host_[s];
    Kokkos::deep_copy(geom_, gh);
  }
  push_controls();

  state_.allocate(n);
  scratch_.allocate(n);
  if (!pair_rows()) {  // the gather scheme's fused kick writes the velocities here (compute_forces)
    v_next_ = Vec3View(Kokkos::ViewAllocateWithoutInitializing("segforce::Engine::v_next"), n);
    w_next_ = Vec3View(Kokkos::ViewAllocateWithoutInitializing("segforce::Engine::w_next"), n);
  }
  bins_.ncells = geom_host_.back().cell_begin + geom_host_.back().ncell[0] * geom_host_.back().ncell[1] *
                                                     geom_host_.back().ncell[2];
  bins_.cell_start = IndexView("segforce::CellBins::cell_start", bins_.ncells + 1);
  bins_.cell_of = IndexView("segforce::CellBins::cell_of", n);
  bins_.order = IndexView("segforce::CellBins::order", n);
  bins_.large_prefix = IndexView("segforce::CellBins::large_prefix", n + 1);
  bins_.large_idx = IndexView("segforce::CellBins::large_idx", 0);
  bins_.x_build = Vec3View("segforce::CellBins::x_build", n);
  index_of_gid_ = IndexView("segforce::Engine::index_of_gid", n);
  if (scatter()) {  // the scatter pass's map and ranges, for the engine's life
    index_of_key_ = IndexView("segforce::Engine::index_of_key", n);
    pairs_.by_key = index_of_key_;
    pairs_.chunks = config_.scatter_chunks > 0 ? config_.scatter_chunks : ExecSpace().concurrency();
    pairs_.reverse = config_.scatter_reverse;
  }

  {
    auto x = Kokkos::create_mirror_view(state_.x);
    auto v = Kokkos::create_mirror_view(state_.v);
    auto w = Kokkos::create_mirror_view(state_.w);
    auto radius = Kokkos::create_mirror_view(state_.radius);
    auto mass = Kokkos::create_mirror_view(state_.mass);
    auto inertia = Kokkos::create_mirror_view(state_.inertia);
    auto material = Kokkos::create_mirror_view(state_.material);
    auto mobility = Kokkos::create_mirror_view(state_.mobility);
    auto flags = Kokkos::create_mirror_view(state_.flags);
    auto system = Kokkos::create_mirror_view(state_.system);
    auto gid = Kokkos::create_mirror_view(state_.gid);
    index_t i = 0;
    for (index_t s = 0; s < S; ++s) {
      for (const ParticleSpec& q : systems[s].particles) {
        const Vec3 p(q.x.x, q.x.y, q.x.z);
        x(i, 0) = wrap(p.x, geom_host_[s].lo[0], geom_host_[s].len[0]);
        x(i, 1) = wrap(p.y, geom_host_[s].lo[1], geom_host_[s].len[1]);
        x(i, 2) = p.z;
        const bool moves = q.mobility == MOBILE;
        v(i, 0) = moves ? q.v.x : 0; v(i, 1) = moves ? q.v.y : 0; v(i, 2) = moves ? q.v.z : 0;
        w(i, 0) = moves ? q.w.x : 0; w(i, 1) = moves ? q.w.y : 0; w(i, 2) = moves ? q.w.z : 0;
        if (q.mobility == RIGID)
          for (int a = 0; a < 3; ++a) v(i, a) = controls_host_[s].rigid_velocity[a];
        radius(i) = q.radius;
        mass(i) = q.density * (4.0 / 3.0) * M_PI * q.radius * q.radius * q.radius;
        inertia(i) = 0.4 * mass(i) * q.radius * q.radius;
        material(i) = static_cast<std::uint8_t>(q.material);
        mobility(i) = q.mobility;
        flags(i) = q.flags;
        system(i) = s;
        gid(i) = i;
        ++i;
      }
    }
    Kokkos::deep_copy(state_.x, x);
    Kokkos::deep_copy(state_.v, v);
    Kokkos::deep_copy(state_.w, w);
    Kokkos::deep_copy(state_.radius, radius);
    Kokkos::deep_copy(state_.mass, mass);
    Kokkos::deep_copy(state_.inertia, inertia);
    Kokkos::deep_copy(state_.material, material);
    Kokkos::deep_copy(state_.mobility, mobility);
    Kokkos::deep_copy(state_.flags, flags);
    Kokkos::deep_copy(state_.system, system);
    Kokkos::deep_copy(state_.gid, gid);
    // The order keys (ParticleState::okey): each system's particles by the cells they start in,
    // then gid, on the grid the neighbour search would use with a skin of 0.2 of the system's
    // own median radius, whatever the skin is. Where that is the skin (the default's, for
    // system 0 and systems of its median), the keys start in the state's own order after the
    // first sort (the scatter scheme then goes through memory in order); with another skin they
    // start close to it. No skin and no other system of the batch changes them.
    auto okey = Kokkos::create_mirror_view(state_.okey);
    std::vector<std::pair<long long, gid_t>> keys;  // (cell, gid)
    for (index_t s = 0; s < S; ++s) {
      SystemGeometry g = geom_host_[s];
      g.cell_size = 2.0 * r_bin[s] + 0.2 * medians[s];
      for (int a = 0; a < 3; ++a) g.ncell[a] = std::max(1, static_cast<int>(g.len[a] / g.cell_size));
      keys.clear();
      for (index_t k = g.begin; k < g.end; ++k) {
        int c[3];
        cell_coords(g, Vec3(x(k, 0), x(k, 1), x(k, 2)), c);
        // In 64 bits: this grid is not size-checked as the search's is (its cells may be finer).
        const long long cell = (1LL * c[2] * g.ncell[1] + c[1]) * g.ncell[0] + c[0];
        keys.emplace_back(cell, static_cast<gid_t>(k));
      }
      std::sort(keys.begin(), keys.end());
      for (std::size_t r = 0; r < keys.size(); ++r) okey(keys[r].second) = g.begin + static_cast<gid_t>(r);
    }
    Kokkos::deep_copy(state_.okey, okey);
  }
  all_plan_ = ReductionPlan::make(all_ranges);
  rigid_plan_ = ReductionPlan::make(rigid_ranges);
  frozen_plan_ = ReductionPlan::make(frozen_ranges);
  tether_plan_ = ReductionPlan::make(tether_ranges);

  rebuild();
  compute_forces(state_, list_, bins_, geom_, control_, force_params_, /*advance_springs=*/false, pair_buffer(),
                 /*fuse_kick=*/false, Vec3View(), Vec3View(), sliced_rows());
}

void Engine::push_controls() {
  for (std::size_t s = 0; s < controls_host_.size(); ++s) control_mirror_(s) = controls_host_[s];
  Kokkos::deep_copy(control_, control_mirror_);
}

void Engine::sync_springs() const {
  if (springs_in_slots_) return;
  if (sliced())
    springs_from_slices(list_, rows_);
  else
    springs_to_slots(list_, pairs_);
  springs_in_slots_ = true;
}

void Engine::rebuild() {
  Kokkos::Profiling::pushRegion("segforce::Engine::rebuild");
  sync_springs();  // the carry-over reads the old list's slots
  sort_by_cell(state_, scratch_, bins_, geom_, nsystems());
  std::swap(list_, old_list_);
  build_neighbor_list(state_, bins_, geom_, old_list_, list_);
  if (pair_rows()) {
    build_pair_links(state_, list_);
    pairs_.reserve((static_cast<slot_t>(list_.idx.extent(0)) + 1) / 2);  // a row per pair
    springs_to_rows(list_, pairs_);
  }
  if (sliced()) rows_.build(state_, geom_, list_);
  map_gids(state_.gid, index_of_gid_, state_.size());
  if (scatter()) map_gids(state_.okey, index_of_key_, state_.size());
  reset_frames();
  ++rebuilds_;
  Kokkos::Profiling::popRegion();
}

void Engine::reset_frames() {
  reset_drift_frames(frames_, index_of_gid_, bins_.x_build, nsystems());
  frame_read_ = 0;
}

void Engine::step() {
  const double worst = kick_drift(state_, geom_, control_, bins_.x_build, frames_, frame_read_, drift_scratch_);
  frame_read_ ^= 1;
  if (worst > 1.0) rebuild();  // some system has moved past its skin
  if (!compute_forces(state_, list_, bins_, geom_, control_, force_params_, /*advance_springs=*/true, pair_buffer(),
                      /*fuse_kick=*/true, v_next_, w_next_, sliced_rows())) {
    kick(state_, geom_);
  } else if (!pair_rows()) {  // the gather scheme kicked into the other velocity buffers
    std::swap(state_.v, v_next_);
    std::swap(state_.w, w_next_);
  }
  if (pair_rows() || sliced()) springs_in_slots_ = false;
  ++step_;
}

std::vector<Diagnostics> Engine::diagnostics() const {
  sync_springs();
  auto x = state_.x;
  auto v = state_.v;
  auto w = state_.w;
  auto radius = state_.radius;
  auto mass = state_.mass;
  auto inertia = state_.inertia;
  auto material = state_.material;
  auto mobility = state_.mobility;
  auto sys = state_.system;
  auto gid = state_.gid;
  auto offset = list_.offset;
  auto idx = list_.idx;
  auto hist = list_.xi;
  auto geom = geom_;
  const MaterialTable mats = force_params_.materials;
  constexpr int NV = 11;
  std::array<Op, NV> ops = {Op::Sum, Op::Sum, Op::Sum, Op::Sum, Op::Max, Op::Sum,
                            Op::Sum, Op::Sum, Op::Max, Op::Max, Op::Max};
  auto r = reduce_systems<NV>(all_plan_, index_of_gid_, ops, KOKKOS_LAMBDA(index_t i, double(&acc)[NV]) {
    const Vec3 xi_ = load(x, i);
    const Vec3 vi = load(v, i);
    const Vec3 wi = load(w, i);
    if (mobility(i) == MOBILE) {
      acc[0] += 0.5 * mass(i) * norm2(vi);
      acc[1] += 0.5 * inertia(i) * norm2(wi);
      acc[5] += mass(i) * vi.x;
      acc[6] += mass(i) * vi.y;
      acc[7] += mass(i) * vi.z;
      if (-xi_.z > acc[9]) acc[9] = -xi_.z;
      if (xi_.z > acc[10]) acc[10] = xi_.z;
    }
    const double sum = xi_.x + xi_.y + xi_.z + vi.x + vi.y + vi.z + wi.x + wi.y + wi.z;
    const bool finite = (sum - sum) == 0.0;  // false for inf and NaN
    if (!finite && static_cast<double>(gid(i)) > acc[8]) acc[8] = static_cast<double>(gid(i));
    const SystemGeometry& g = geom(sys(i));
    const double ri = radius(i);
    for (slot_t k = offset(i); k < offset(i + 1); ++k) {
      const index_t j = idx(k);
      if (mobility(i) != MOBILE && mobility(j) != MOBILE) continue;
      const double rj = radius(j);
      const double dist = norm(minimum_image(g, xi_ - load(x, j)));
      const double delta = ri + rj - dist;
      if (delta <= 0) continue;
      acc[2] += 0.5 * contact_elastic_energy(mats.pair[material(i)][material(j)], ri, rj, delta, load(hist, k));
      acc[3] += 0.5;
      const double ratio = delta / (ri < rj ? ri : rj);
      if (ratio > acc[4]) acc[4] = ratio;
    }
  });
  std::vector<Diagnostics> out(r.size());
  for (std::size_t s = 0; s < r.size(); ++s) {
    out[s].kinetic_translational = r[s][0];
    out[s].kinetic_rotational = r[s][1];
    out[s].elastic = r[s][2];
    out[s].contacts = r[s][3];
    out[s].max_overlap_ratio = r[s][4] < 0 ? 0 : r[s][4];
    for (int a = 0; a < 3; ++a) out[s].momentum[a] = r[s][5 + a];
    out[s].nonfinite_gid = r[s][8] < 0 ? -1 : r[s][8];
    out[s].z_min_mobile = -r[s][9];
    out[s].z_max_mobile = r[s][10];
  }
  return out;
}

std::string Engine::check(const std::vector<Diagnostics>& d) const {
  std::ostringstream warn;
  for (std::size_t s = 0; s < d.size(); ++s) {
    if (d[s].nonfinite_gid >= 0) {
      std::ostringstream m;
      m << "non-finite position or velocity at step " << step_ << " (t = " << time(static_cast<index_t>(s))
        << " s): system " << s
        << ", particle gid " << static_cast<long long>(d[s].nonfinite_gid)
        << "; the time step is probably too large for the contact stiffness";
      throw std::runtime_error(m.str());
    }
    if (d[s].z_min_mobile < geom_host_[s].lo[2]) {
      std::ostringstream m;
      m << "lost particle at step " << step_ << " in system " << s << ": a mobile sphere reached z = "
        << d[s].z_min_mobile << " m, below the bottom of the domain (" << geom_host_[s].lo[2]
        << " m); it passed through the floor (too coarse a wall, or too large a time step)";
      throw std::runtime_error(m.str());
    }
    if (d[s].max_overlap_ratio > config_.overlap_stop) {
      std::ostringstream m;
      m << "overlap of " << 100 * d[s].max_overlap_ratio << " % of a radius at step " << step_ << " in system " << s
        << " exceeds the stop limit of " << 100 * config_.overlap_stop
        << " % (numerics.overlap_stop): reduce dt or the loading, check for particles created overlapping, "
           "or, if the load makes such overlaps (soft spheres under a high pressure), raise numerics.overlap_stop";
      throw std::runtime_error(m.str());
    }
    if (d[s].max_overlap_ratio > config_.overlap_warn)
      warn << "system " << s << ": max overlap " << 100 * d[s].max_overlap_ratio << " % of a radius (warn above "
           << 100 * config_.overlap_warn << " %)\n";
  }
  return warn.str();
}

std::vector<Vec3> Engine::wall_force(Mobility which) const {
  auto f = state_.f;
  auto mobility = state_.mobility;
  const std::uint8_t want = which;
  // The plan covers the gid span of that mobility (contiguous when the builder made it so);
  // the mask keeps the sum right when it is not.
  const ReductionPlan& plan = which == RIGID ? rigid_plan_ : (which == FROZEN ? frozen_plan_ : all_plan_);
  auto r = reduce_systems<3>(plan, index_of_gid_, {Op::Sum, Op::Sum, Op::Sum},
                             KOKKOS_LAMBDA(index_t i, double(&acc)[3]) {
                               // Branch-free, so that the loads of several particles can be in
                               // flight (sum_chunk); a sum that starts at +0.0 never becomes
                               // -0.0, so adding +0.0 for another mobility leaves its bits.
                               const bool on = mobility(i) == want;
                               for (int a = 0; a < 3; ++a) {
                                 const double fa = f(i, a);
                                 acc[a] += on ? fa : 0.0;
                               }
                             });
  std::vector<Vec3> out;
  for (auto& v : r) out.emplace_back(v[0], v[1], v[2]);
  return out;
}

std::vector<Vec3> Engine::tethered_position() const {
  auto x = state_.x;
  auto flags = state_.flags;
  auto r = reduce_systems<4>(tether_plan_, index_of_gid_, {Op::Sum, Op::Sum, Op::Sum, Op::Sum},
                             KOKKOS_LAMBDA(index_t i, double(&acc)[4]) {
                               const bool on = (flags(i) & FLAG_TETHERED) != 0;  // branch-free: as wall_force
                               for (int a = 0; a < 3; ++a) {
                                 const double xa = x(i, a);
                                 acc[a] += on ? xa : 0.0;
                               }
                               acc[3] += on ? 1.0 : 0.0;
                             });
  std::vector<Vec3> out;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (auto& v : r) out.push_back(v[3] > 0 ? Vec3(v[0] / v[3], v[1] / v[3], v[2] / v[3]) : Vec3(nan, nan, nan));
  return out;
}

namespace {

template <class V>
auto to_host(const V& v) {
  return Kokkos::create_mirror_view_and_copy(HostSpace(), v);
}

// Host arrays in gid order from a device array in the current order (map: gid -> index).
template <class H, class M>
void gather3(const H& h, const M& map, std::vector<double>& out) {
  const index_t n = static_cast<index_t>(map.extent(0));
  out.resize(3 * static_cast<std::size_t>(n));
  for (index_t g = 0; g < n; ++g)
    for (int a = 0; a < 3; ++a) out[3 * g + a] = h(map(g), a);
}
template <class T, class H, class M>
void gather1(const H& h, const M& map, std::vector<T>& out) {
  const index_t n = static_cast<index_t>(map.extent(0));
  out.resize(n);
  for (index_t g = 0; g < n; ++g) out[g] = h(map(g));
}

template <class V, class T>
void upload1(const V& dst, const std::vector<T>& src) {
  auto h = Kokkos::create_mirror_view(dst);
  for (std::size_t i = 0; i < src.size(); ++i) h(i) = src[i];
  Kokkos::deep_copy(dst, h);
}
void upload3(const Vec3View& dst, const std::vector<double>& src) {
  auto h = Kokkos::create_mirror_view(dst);
  for (std::size_t i = 0; i < src.size() / 3; ++i)
    for (int a = 0; a < 3; ++a) h(i, a) = src[3 * i + a];
  Kokkos::deep_copy(dst, h);
}


}  // namespace

std::vector<ParticleSpec> particles_of(const EngineState& st, index_t s) {
  std::vector<ParticleSpec> out;
  for (std::size_t g = 0; g < st.particles(); ++g) {
    if (st.system[g] != s) continue;
    ParticleSpec p;
    p.x = Vec3(st.x[3 * g], st.x[3 * g + 1], st.x[3 * g + 2]);
    p.v = Vec3(st.v[3 * g], st.v[3 * g + 1], st.v[3 * g + 2]);
    p.w = Vec3(st.w[3 * g], st.w[3 * g + 1], st.w[3 * g + 2]);
    const double r = st.radius[g];
    p.radius = r;
    p.density = st.mass[g] / (4.0 / 3.0 * M_PI * r * r * r);
    p.material = st.material[g];
    p.mobility = static_cast<Mobility>(st.mobility[g]);
    p.flags = st.flags[g];
    out.push_back(p);
  }
  return out;
}

EngineState systems_of(const EngineState& st, const std::vector<index_t>& keep) {
  index_t nsys = 0;
  for (index_t s : st.system) nsys = std::max(nsys, s + 1);
  nsys = std::max(nsys, static_cast<index_t>(st.controls.size()));
  std::vector<index_t> new_system(static_cast<std::size_t>(nsys), -1);
  for (std::size_t k = 0; k < keep.size(); ++k) {
    if (keep[k] < 0 || keep[k] >= nsys || (k > 0 && keep[k] <= keep[k - 1]))
      throw std::invalid_argument("systems_of: systems to keep must be ascending indices below " +
                                  std::to_string(nsys));
    new_system[static_cast<std::size_t>(keep[k])] = static_cast<index_t>(k);
  }
  EngineState out;
  out.step = st.step;
  out.rebuilds = st.rebuilds;
  const std::size_t n = st.particles();
  std::vector<gid_t> new_gid(n, -1);
  gid_t next = 0;
  // Gids are contiguous per system in system order (the engine numbers them so), so taking the
  // kept ones in gid order keeps each system's particles in their order and the systems in theirs.
  for (std::size_t g = 0; g < n; ++g) {
    const index_t s = new_system[static_cast<std::size_t>(st.system[g])];
    if (s < 0) continue;
    new_gid[g] = next++;
    for (int a = 0; a < 3; ++a) {
      out.x.push_back(st.x[3 * g + a]);
      out.v.push_back(st.v[3 * g + a]);
      out.w.push_back(st.w[3 * g + a]);
      out.f.push_back(st.f[3 * g + a]);
      out.t.push_back(st.t[3 * g + a]);
      out.x_build.push_back(st.x_build[3 * g + a]);
    }
    out.radius.push_back(st.radius[g]);
    out.mass.push_back(st.mass[g]);
    out.inertia.push_back(st.inertia[g]);
    out.material.push_back(st.material[g]);
    out.mobility.push_back(st.mobility[g]);
    out.flags.push_back(st.flags[g]);
    out.system.push_back(s);
  }
  // The order keys are gids of the same system: renumbered as the gids are.
  if (!st.okey.empty() && st.okey.size() != n)
    throw std::invalid_argument("systems_of: " + std::to_string(st.okey.size()) + " order keys for " +
                                std::to_string(n) + " particles");
  if (st.okey.size() == n)
    for (std::size_t g = 0; g < n; ++g)
      if (new_gid[g] >= 0) out.okey.push_back(new_gid[static_cast<std::size_t>(st.okey[g])]);
  // Pairs never cross systems; ascending (i, j) stays ascending under a monotone renumbering.
  for (std::size_t p = 0; p < st.spring_pairs.size() / 2; ++p) {
    const gid_t i = new_gid[static_cast<std::size_t>(st.spring_pairs[2 * p])];
    const gid_t j = new_gid[static_cast<std::size_t>(st.spring_pairs[2 * p + 1])];
    if (i < 0 || j < 0) continue;
    out.spring_pairs.push_back(i);
    out.spring_pairs.push_back(j);
    for (int a = 0; a < 3; ++a) out.springs.push_back(st.springs[3 * p + a]);
  }
  for (index_t s : keep) {
    out.controls.push_back(st.controls[static_cast<std::size_t>(s)]);
    if (st.frame_shift.size() == 3 * st.controls.size())
      for (int a = 0; a < 3; ++a) out.frame_shift.push_back(st.frame_shift[3 * static_cast<std::size_t>(s) + a]);
  }
  return out;
}

void Engine::saved_springs(std::vector<gid_t>& pairs, std::vector<double>& springs) const {
  pairs.clear();
  springs.clear();
  const auto map = to_host(index_of_gid_);
  const auto gid = to_host(state_.gid);
  const auto offset = to_host(list_.offset);
  const auto idx = to_host(list_.idx);
  sync_springs();
  const auto xi = to_host(list_.xi);
  std::vector<std::pair<gid_t, slot_t>> row;  // (partner gid, slot): a row (in key order) sorted by gid
  for (index_t g = 0; g < state_.size(); ++g) {
    const index_t i = map(g);
    row.clear();
    for (slot_t k = offset(i); k < offset(i + 1); ++k)
      if (!is_positive_zero(load(xi, k))) row.emplace_back(gid(idx(k)), k);
    std::sort(row.begin(), row.end());  // the rows are in order-key order; the pairs go out by gid
    for (const auto& [partner, k] : row) {
      pairs.push_back(g);
      pairs.push_back(partner);
      for (int a = 0; a < 3; ++a) springs.push_back(xi(k, a));
    }
  }
}

EngineState Engine::save() const {
  EngineState st;
  st.step = step_;
  st.rebuilds = rebuilds_;
  const auto map = to_host(index_of_gid_);
  gather3(to_host(state_.x), map, st.x);
  gather3(to_host(state_.v), map, st.v);
  gather3(to_host(state_.w), map, st.w);
  gather3(to_host(state_.f), map, st.f);
  gather3(to_host(state_.t), map, st.t);
  gather3(to_host(bins_.x_build), map, st.x_build);
  gather1(to_host(state_.radius), map, st.radius);
  gather1(to_host(state_.mass), map, st.mass);
  gather1(to_host(state_.inertia), map, st.inertia);
  gather1(to_host(state_.material), map, st.material);
  gather1(to_host(state_.mobility), map, st.mobility);
  gather1(to_host(state_.flags), map, st.flags);
  gather1(to_host(state_.system), map, st.system);
  gather1(to_host(state_.okey), map, st.okey);
  saved_springs(st.spring_pairs, st.springs);
  st.controls = controls_host_;
  {
    const auto fr = to_host(frames_);
    for (index_t s = 0; s < nsystems(); ++s)
      for (int a = 0; a < 3; ++a) st.frame_shift.push_back(fr(s).shift[frame_read_][a]);
  }
  return st;
}

void Engine::restore(const EngineState& st) {
  const index_t n = state_.size();
  const std::size_t un = static_cast<std::size_t>(n);
  auto refuse = [&](const std::string& why) {
    throw std::invalid_argument("Engine::restore: the saved state does not fit this engine: " + why);
  };
  if (st.particles() != un) refuse(std::to_string(st.particles()) + " particles saved, " + std::to_string(n) + " here");
  for (const auto* v : {&st.x, &st.v, &st.w, &st.f, &st.t, &st.x_build})
    if (v->size() != 3 * un) refuse("a vector array does not hold 3 values per particle");
  if (st.mass.size() != un || st.inertia.size() != un || st.material.size() != un || st.mobility.size() != un ||
      st.flags.size() != un || st.system.size() != un)
    refuse("a particle array has the wrong length");
  if (st.spring_pairs.size() % 2 != 0 || st.springs.size() != 3 * (st.spring_pairs.size() / 2))
    refuse("spring pairs and springs differ in length");
  if (st.controls.size() != controls_host_.size())
    refuse(std::to_string(st.controls.size()) + " systems saved, " + std::to_string(nsystems()) + " here");
  if (!st.frame_shift.empty() && st.frame_shift.size() != 3 * controls_host_.size())
    refuse("the frame shifts do not hold 3 values per system");
  {
    const auto map = to_host(index_of_gid_);
    const auto sys = to_host(state_.system);
    const auto mob = to_host(state_.mobility);
    const auto rad = to_host(state_.radius);
    for (index_t g = 0; g < n; ++g) {
      const index_t i = map(g);
      if (sys(i) != st.system[g] || mob(i) != st.mobility[g] || rad(i) != st.radius[g])
        refuse("particle gid " + std::to_string(g) + " differs in system, mobility or radius");
    }
  }
  // The spring pairs, before anything of this engine changes (the last check below can only be
  // made on the rebuilt list; when it refuses, the engine goes back to `before`).
  const std::size_t pairs = st.spring_pairs.size() / 2;
  for (std::size_t p = 0; p < pairs; ++p) {
    const gid_t i = st.spring_pairs[2 * p], j = st.spring_pairs[2 * p + 1];
    if (i < 0 || i >= n || j < 0 || j >= n ||
        (p > 0 && (i < st.spring_pairs[2 * p - 2] || (i == st.spring_pairs[2 * p - 2] && j <= st.spring_pairs[2 * p - 1]))))
      refuse("spring pairs are not ascending gid pairs of this engine's particles");
  }
  // The order keys: a permutation of each system's gids (none saved: gid order, as before them).
  std::vector<gid_t> okey(st.okey);
  if (okey.empty()) {
    okey.resize(un);
    for (std::size_t g = 0; g < un; ++g) okey[g] = static_cast<gid_t>(g);
  }
  if (okey.size() != un) refuse("the order keys do not hold one value per particle");
  {
    std::vector<char> seen(un, 0);
    for (index_t g = 0; g < n; ++g) {
      const SystemGeometry& sg = geom_host_[st.system[g]];
      const gid_t k = okey[g];
      if (k < sg.begin || k >= sg.end || seen[k]) refuse("the order keys are not a permutation of each system's gids");
      seen[k] = 1;
    }
  }
  const EngineState before = save();
  // 1. Every array in gid order (index = gid), positions at the last rebuild for now.
  upload3(state_.x, st.x_build);
  upload3(state_.v, st.v);
  upload3(state_.w, st.w);
  upload3(state_.f, st.f);
  upload3(state_.t, st.t);
  upload1(state_.radius, st.radius);
  upload1(state_.mass, st.mass);
  upload1(state_.inertia, st.inertia);
  upload1(state_.material, st.material);
  upload1(state_.mobility, st.mobility);
  upload1(state_.flags, st.flags);
  upload1(state_.system, st.system);
  {
    std::vector<gid_t> identity(un);
    for (std::size_t g = 0; g < un; ++g) identity[g] = static_cast<gid_t>(g);
    upload1(state_.gid, identity);
  }
  upload1(state_.okey, okey);
  // 2. The saved springs as a neighbour list in this order (partner index = partner gid), each
  // row in the partners' order-key order, as the rebuild's carry-over walks it.
  NeighborList saved;
  saved.offset = SlotView("segforce::NeighborList::offset", n + 1);
  saved.idx = IndexView("segforce::NeighborList::idx", pairs);
  saved.key = IndexView("segforce::NeighborList::key", pairs);
  saved.xi = Vec3View("segforce::NeighborList::xi", pairs);
  saved.slots = static_cast<slot_t>(pairs);
  {
    auto off = Kokkos::create_mirror_view(saved.offset);
    auto idx = Kokkos::create_mirror_view(saved.idx);
    auto key = Kokkos::create_mirror_view(saved.key);
    auto xi = Kokkos::create_mirror_view(saved.xi);
    for (index_t g = 0; g <= n; ++g) off(g) = 0;
    for (std::size_t p = 0; p < pairs; ++p) ++off(st.spring_pairs[2 * p] + 1);
    for (index_t g = 0; g < n; ++g) off(g + 1) += off(g);
    std::vector<std::size_t> order(pairs);
    for (std::size_t p = 0; p < pairs; ++p) order[p] = p;
    for (index_t g = 0; g < n; ++g)  // the pairs of a row are contiguous (ascending gid pairs)
      std::sort(order.begin() + off(g), order.begin() + off(g + 1), [&](std::size_t a, std::size_t b) {
        return okey[st.spring_pairs[2 * a + 1]] < okey[st.spring_pairs[2 * b + 1]];
      });
    for (std::size_t q = 0; q < pairs; ++q) {
      const std::size_t p = order[q];
      idx(q) = static_cast<index_t>(st.spring_pairs[2 * p + 1]);
      key(q) = static_cast<index_t>(okey[st.spring_pairs[2 * p + 1]]);
      for (int a = 0; a < 3; ++a) xi(q, a) = st.springs[3 * p + a];
    }
    Kokkos::deep_copy(saved.offset, off);
    Kokkos::deep_copy(saved.idx, idx);
    Kokkos::deep_copy(saved.key, key);
    Kokkos::deep_copy(saved.xi, xi);
  }
  // 3. The rebuild of the interrupted run, redone: the sort by the cells of the rebuild positions
  // and the list built from them are those of that rebuild; the springs carry over from `saved`.
  list_ = saved;
  springs_in_slots_ = true;  // list_ holds the saved springs, and pairs_ belongs to another list
  rebuild();
  // 4. The current positions, in the new order.
  {
    const auto gid = to_host(state_.gid);
    auto x = Kokkos::create_mirror_view(state_.x);
    for (index_t i = 0; i < n; ++i)
      for (int a = 0; a < 3; ++a) x(i, a) = st.x[3 * gid(i) + a];
    Kokkos::deep_copy(state_.x, x);
  }
  step_ = st.step;
  rebuilds_ = st.rebuilds;
  controls_host_ = st.controls;
  push_controls();
  // The wall's displacement since that rebuild (rebuild() set it to zero).
  if (!st.frame_shift.empty()) {
    auto fr = Kokkos::create_mirror_view_and_copy(HostSpace(), frames_);
    for (index_t s = 0; s < nsystems(); ++s)
      for (int a = 0; a < 3; ++a) fr(s).shift[frame_read_][a] = st.frame_shift[3 * s + a];
    Kokkos::deep_copy(frames_, fr);
  }
  // Every saved spring must have found its slot again (it does when x_build is the state's own).
  std::vector<gid_t> check_pairs;
  std::vector<double> check_springs;
  saved_springs(check_pairs, check_springs);
  if (check_pairs != st.spring_pairs || check_springs.size() != st.springs.size() ||
      (!st.springs.empty() && std::memcmp(check_springs.data(), st.springs.data(), st.springs.size() * sizeof(double)) != 0)) {
    restore(before);  // this engine's own state: its springs match its list
    refuse("the saved springs do not match the neighbour list rebuilt from the saved rebuild positions");
  }
}

std::size_t Engine::device_bytes() const {
  auto bytes = [](const auto& view) { return view.span() * sizeof(typename std::decay_t<decltype(view)>::value_type); };
  auto state_bytes = [&](const ParticleState& p) {
    return bytes(p.x) + bytes(p.v) + bytes(p.w) + bytes(p.f) + bytes(p.t) + bytes(p.radius) + bytes(p.mass) +
           bytes(p.inertia) + bytes(p.material) + bytes(p.mobility) + bytes(p.flags) + bytes(p.system) + bytes(p.gid) +
           bytes(p.okey);
  };
  auto list_bytes = [&](const NeighborList& l) {
    return bytes(l.offset) + bytes(l.idx) + bytes(l.key) + bytes(l.xi) + bytes(l.link) + bytes(l.owned) + bytes(l.row_shift);
  };
  return state_bytes(state_) + state_bytes(scratch_) + list_bytes(list_) + list_bytes(old_list_) + pairs_.bytes() + rows_.bytes() +
         bytes(bins_.cell_start) + bytes(bins_.cell_of) + bytes(bins_.order) + bytes(bins_.large_prefix) +
         bytes(bins_.large_idx) + bytes(bins_.x_build) + bytes(bins_.cell_count) + bytes(bins_.rank) + bytes(bins_.rows) + bytes(bins_.row_keys) +
         bytes(index_of_gid_) + bytes(index_of_key_) + bytes(frames_) + bytes(v_next_) + bytes(w_next_) + bytes(drift_scratch_);
}

}  // namespace segforce
