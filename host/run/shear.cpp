#include "host/run/shear.hpp"

#include "host/control/controller.hpp"
#include "host/io/format.hpp"
#include "host/io/h5.hpp"
#include "host/io/series.hpp"
#include "host/run/progress.hpp"
#include "host/run/settle.hpp"

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <optional>

namespace segforce {

ForceScheme force_scheme_of(const std::string& name) {
  if (name == "gather") return ForceScheme::gather;
  if (name == "pair-once") return ForceScheme::pair_once;
  if (name == "sliced") return ForceScheme::sliced;
  if (name == "scatter") return ForceScheme::scatter;
  if (name == "automatic") return ForceScheme::automatic;
  throw std::invalid_argument("numerics.force_scheme: \"" + name + "\" is not one of automatic, gather, pair-once, sliced, scatter");
}

EngineConfig engine_config(const ShearCase& c) {
  EngineConfig cfg;
  cfg.dt = c.dt;
  cfg.skin = c.skin_d * c.bed.d;
  cfg.force_scheme = c.force_scheme;
  cfg.sheared_frame = c.sheared_frame;
  cfg.overlap_stop = c.overlap_stop;
  return cfg;
}

std::string lid_crossing(double z_max_mobile, double z_lid, long step, long system) {
  if (!(z_max_mobile > z_lid)) return {};
  char buf[512];
  std::snprintf(buf, sizeof buf,
                "lost particle at step %ld in system %ld: a mobile sphere's centre reached z = %.6g m, above the centre "
                "plane of the lid's first layer (%.6g m); it passed through the lid (a wall too coarse for the bed, "
                "bed.wall_hole, or too high a numerics.overlap_stop)",
                step, system, z_max_mobile, z_lid);
  return buf;
}

ShearCase read_shear_case(CaseReader& r) {
  ShearCase c;
  c.name = r.string("run", "name", "shear");
  c.output = r.string("run", "output", "out/" + c.name + ".h5");
  c.settle_time = r.number("run", "settle_time", 0.5, "s", Range::open_closed(0, 1e5));
  c.shear_time = r.number("run", "shear_time", 2.0, "s", Range::open_closed(0, 1e6));
  c.pour_speed = r.number("run", "pour_speed", 0.5, "m/s", Range::nonnegative());
  c.sample_interval = r.number("run", "sample_interval", 0.01, "s", Range::open_closed(0, 1e5));
  c.profile_interval = r.number("run", "profile_interval", 0.01, "s", Range::open_closed(0, 1e5));
  c.progress = r.boolean("run", "progress", true);
  c.bed.d = r.number("bed", "d", 0.005, "m", Range::open_closed(0, 10));
  c.bed.polydispersity = r.number("bed", "polydispersity", 0.1, "", {0, 0.5, false, true});
  c.bed.density = r.number("bed", "density", 2500, "kg/m^3", Range::open_closed(0, 1e5));
  c.bed.wall_hole = read_wall_hole(r, c.bed.polydispersity);
  c.length_d = r.number("bed", "length", 30, "d", Range::closed(3.5, 1000));
  c.width_d = r.number("bed", "width", 10, "d", Range::closed(3.5, 1000));
  c.height_d = r.number("bed", "height", 30, "d", Range::closed(4, 1000));
  const long particles = r.integer("bed", "particles", 0, 0, 100000000);
  c.seed = r.integer("bed", "seed", 1, 0, 1L << 62);
  c.material.youngs_modulus = r.number("material", "youngs_modulus", 5e7, "Pa", Range::positive());
  c.material.poisson_ratio = r.number("material", "poisson_ratio", 0.4, "", {-1, 0.5, true, true});
  c.material.restitution = r.number("material", "restitution", 0.8, "", Range::open_closed(0, 1));
  c.material.friction = r.number("material", "friction", 0.5, "", Range::closed(0, 10));
  c.g = r.number("gravity", "g", 9.81, "m/s^2", Range::closed(0, 1000));
  c.pressure = r.number("shear", "pressure", 600, "Pa", Range::open_closed(0, 1e7));
  c.gammadot = r.number("shear", "gammadot", 10, "1/s", Range::closed(0, 1e4));
  c.tau_s = r.number("shear", "tau_s", 0.02, "s", Range::open_closed(0, 1e3));
  // The ramp ends by the middle of the shear phase, where the averaging starts.
  const double half_shear = 0.5 * c.shear_time;
  c.ramp_time = r.number("shear", "ramp_time", std::min(0.1, half_shear), "s", Range::closed(0, half_shear));
  c.stabilise = r.boolean("shear", "stabilise", true);
  c.wall_mass_factor = r.number("shear", "wall_mass", 1.0, "wall sphere masses", Range::open_closed(0, 1e6));
  c.wall_damping_time = r.number("shear", "wall_damping_time", 0.005, "s", Range::nonnegative());
  c.wall_max_speed = r.number("shear", "wall_max_speed", 0.2, "m/s", Range::nonnegative());
  c.dt_fraction = r.number("numerics", "dt_fraction", 0.2, "T_R", Range::open_closed(0, 0.3));
  c.skin_d = r.number("numerics", "skin", 0.1, "d", Range::closed(0.01, 1));
  c.overlap_stop = r.number("numerics", "overlap_stop", 0.15, "radius", Range::open_closed(0, 0.5));
  c.force_scheme =
      force_scheme_of(r.string("numerics", "force_scheme", "automatic", {"automatic", "gather", "pair-once", "sliced", "scatter"}));
  c.sheared_frame = r.boolean("numerics", "sheared_frame", true);
  c.skin_follows_dt = r.boolean("numerics", "skin_follows_dt", true);
  c.skin_speed_exponent = r.number("numerics", "skin_speed_exponent", 2.0 / 3.0, "", Range::closed(0, 2));
  c.slab_d = r.number("numerics", "slab", 1.0, "d", Range::closed(0.05, 100));
  c.bulk_margin_d = r.number("numerics", "bulk_margin", 3.0, "d", Range::nonnegative());
  c.files = read_output_options(r);
  r.reject_unknown({"run", "bed", "material", "gravity", "shear", "numerics", "rheology", "intruder", "output"});
  c.bed.length = c.length_d * c.bed.d;
  c.bed.width = c.width_d * c.bed.d;
  const double r_min = 0.5 * c.bed.d * (1 - c.bed.polydispersity);
  c.dt = c.dt_fraction * rayleigh_time(r_min, c.bed.density, c.material);
  const double v_mean = M_PI / 6 * std::pow(c.bed.d, 3) * mean_cube_diameter(c.bed.polydispersity);
  // A sheared dense bed fills about 0.57 of the space between the walls' centre planes.
  // The bed is set by its height (bed.height) or by its particle count (bed.particles > 0, which
  // then sets the height).
  constexpr double kShearedPacking = 0.57;
  if (particles > 0) {
    if (r.has("bed", "height")) r.fail("bed.particles", "and bed.height both given: set one of them");
    c.height_d = particles * v_mean / (kShearedPacking * c.bed.length * c.bed.width * c.bed.d);
    if (c.height_d < 4 || c.height_d > 1000)
      r.fail("bed.particles", "= " + std::to_string(particles) + " gives a bed " + std::to_string(c.height_d) +
                                  " d high: allowed 4 .. 1000 d for this box");
    c.particles = particles;
  } else {
    c.particles = std::lround(kShearedPacking * c.bed.length * c.bed.width * c.height_d * c.bed.d / v_mean);
  }
  if (2 * c.bulk_margin_d >= c.height_d)
    r.fail("numerics.bulk_margin", "= " + std::to_string(c.bulk_margin_d) + " d leaves no bulk in a bed of height " +
                                       std::to_string(c.height_d) + " d: allowed < height / 2");
  return c;
}

namespace {

// Least-squares line y = a + b x; returns b and R^2.
std::pair<double, double> fit_line(const std::vector<double>& x, const std::vector<double>& y) {
  const std::size_t n = x.size();
  if (n < 3) return {0, 0};
  Eigen::MatrixXd A(n, 2);
  Eigen::VectorXd b(n);
  for (std::size_t i = 0; i < n; ++i) {
    A(i, 0) = 1;
    A(i, 1) = x[i];
    b(i) = y[i];
  }
  const Eigen::Vector2d coef = A.colPivHouseholderQr().solve(b);
  const double mean = b.mean();
  const double ss_tot = (b.array() - mean).square().sum();
  const double ss_res = (A * coef - b).squaredNorm();
  return {coef(1), ss_tot > 0 ? 1 - ss_res / ss_tot : 0};
}

// Steady-state detector on a time series sampled during the shear: block means over `block`
// samples; the reference is the spread of the block means in the last half. Returns the start
// time of the earliest block from which every later block mean stays within the reference
// mean +- max(3 sigma_blocks, 2 % of |mean|). The last half is steady by assumption, which is
// checked against the averaging window by the caller.
double steady_from(const std::vector<double>& t, const std::vector<double>& y, std::size_t block) {
  const std::size_t nb = y.size() / block;
  if (nb < 4) return t.empty() ? 0 : t.front();
  std::vector<double> m(nb);
  for (std::size_t b = 0; b < nb; ++b) {
    double s = 0;
    for (std::size_t k = b * block; k < (b + 1) * block; ++k) s += y[k];
    m[b] = s / block;
  }
  double mean = 0, var = 0;
  const std::size_t h = nb / 2;
  for (std::size_t b = h; b < nb; ++b) mean += m[b];
  mean /= (nb - h);
  for (std::size_t b = h; b < nb; ++b) var += (m[b] - mean) * (m[b] - mean);
  const double sigma = std::sqrt(var / std::max<std::size_t>(1, nb - h - 1));
  const double tol = std::max(3 * sigma, 0.02 * std::fabs(mean));
  std::size_t first = nb;
  for (std::size_t b = nb; b-- > 0;) {
    if (std::fabs(m[b] - mean) > tol) break;
    first = b;
  }
  return first < nb ? t[first * block] : t.back();
}

}  // namespace

ShearCell build_shear_cell(const ShearCase& c, std::mt19937_64& rng) {
  const double d = c.bed.d;
  const double H0 = c.height_d * d;
  ShearCell cell;
  SystemSpec& spec = cell.spec;
  spec.len[0] = c.bed.length;
  spec.len[1] = c.bed.width;
  // Bottom wall: centre plane z = 0, backed below. Top wall placed above a loose pour.
  spec.particles = rough_layer(c.bed, 0.0, -1.0, FROZEN, rng);
  const double z_pour_top = 0.6 * d + 1.9 * H0;
  auto bed = random_bed(c.bed, 0.6 * d, z_pour_top, static_cast<std::size_t>(c.particles), spec.particles, rng);
  spec.particles.insert(spec.particles.end(), bed.begin(), bed.end());
  // Lid spheres clear of the highest pour spheres: centres at least r_max + r_max apart.
  cell.z_wall = z_pour_top + (1 + c.bed.polydispersity) * d;
  auto top = rough_layer(c.bed, cell.z_wall, +1.0, RIGID, rng);
  for (const auto& p : top) cell.wall_mass += p.density * 4.0 / 3.0 * M_PI * std::pow(p.radius, 3);
  spec.particles.insert(spec.particles.end(), top.begin(), top.end());
  spec.lo[2] = -2.0 * d;
  spec.len[2] = cell.z_wall + 2.5 * d - spec.lo[2];
  return cell;
}

double lid_landing_time(const ShearCase& c, const ShearCell& cell) {
  const double mass = c.wall_mass_factor * cell.wall_mass;
  double speed = c.wall_damping_time > 0 && mass > 0
                     ? c.pressure * c.bed.length * c.bed.width * c.wall_damping_time / mass
                     : std::numeric_limits<double>::infinity();
  if (c.wall_max_speed > 0) speed = std::min(speed, c.wall_max_speed);
  return std::max(0.0, cell.z_wall - c.height_d * c.bed.d) / speed;
}

std::string short_loading_warning(const ShearCase& c, const ShearCell& cell) {
  const double t = lid_landing_time(c, cell);
  if (c.settle_time >= t) return {};
  return format(
      "warning: the lid reaches the bed only at about t = %.2f s (it starts %.1f d above its loaded height), "
      "after run.settle_time = %.2f s: the shear starts with the lid in the air, and it lands while moving "
      "at u_w; make run.settle_time longer\n",
      t, (cell.z_wall - c.height_d * c.bed.d) / c.bed.d, c.settle_time);
}

ShearRamp shear_ramp(const ShearCase& c) {
  ShearRamp r;
  r.start = static_cast<double>(std::lround(c.settle_time / c.dt)) * c.dt;  // the engine's time at the first shear step
  r.duration = c.ramp_time;
  return r;
}

ServoWallTerm::Params servo_params(const ShearCase& c, double wall_mass, bool shearing, ShearRamp ramp) {
  ServoWallTerm::Params sp;
  sp.pressure = c.pressure;
  sp.area = c.bed.length * c.bed.width;
  sp.gammadot = shearing ? c.gammadot : 0.0;
  sp.mass = c.wall_mass_factor * wall_mass;
  sp.damping_time = c.wall_damping_time;
  sp.max_speed = c.wall_max_speed;
  sp.ramp = ramp;
  return sp;
}

void add_cell_terms(Controller& ctl, index_t s, const ShearCase& c, bool shearing, std::unique_ptr<ServoWallTerm> lid,
                    ShearRamp ramp) {
  ctl.add(s, std::make_unique<GravityTerm>(c.g));
  ctl.add(s, std::move(lid));
  // The drag is set either way: a term writes its control until replaced, so the shear's turns it off.
  const bool drag = !shearing && c.pour_speed > 0 && c.g > 0;
  ctl.add(s, std::make_unique<DragTerm>(drag ? c.pour_speed / c.g : 0.0));
  if (shearing && c.stabilise) ctl.add(s, std::make_unique<StabilisingTerm>(c.gammadot, c.tau_s, 0.0, ramp));
}

Controller shear_controller(const ShearCase& c, double wall_mass, bool shearing, double z_wall, double vz,
                            ServoWallTerm*& servo) {
  Controller ctl;
  const ShearRamp ramp = shearing ? shear_ramp(c) : ShearRamp{};
  auto lid = std::make_unique<ServoWallTerm>(servo_params(c, wall_mass, shearing, ramp), z_wall, vz);
  servo = lid.get();
  add_cell_terms(ctl, 0, c, shearing, std::move(lid), ramp);
  return ctl;
}

namespace {

// What the shear run carries from step to step besides the engine: the driver part of its
// checkpoint. Every field is listed once in fields().
struct ShearProgress {
  explicit ShearProgress(int nslab)
      : sum_sxx(nslab), sum_syy(nslab), sum_szz(nslab), sum_sxz(nslab), sum_phi(nslab), sum_mom(nslab),
        sum_mass(nslab), sum_count(nslab) {}
  long step = 0;
  std::vector<double> controller;  // Controller::state
  std::string rng;  // (checkpoints before 2026-12-25 also hold last_warning, no longer read)
  double warned_overlap = 0;  // the largest overlap warned of (overlap_warning)
  // Accumulated (over profile samples) stresses, velocities and volumes per slab.
  std::vector<double> sum_sxx, sum_syy, sum_szz, sum_sxz, sum_phi, sum_mom, sum_mass, sum_count;
  long prof_samples = 0, force_steps = 0, stab_samples = 0;
  double force_sum = 0, gap_sum = 0, stab_sum = 0, stab_fx_sum = 0, top_fx_sum = 0, bottom_fx_sum = 0;
  std::vector<double> sample_mu, sample_phi, sample_i;  // bulk values per profile sample
  std::vector<double> ts_time, ts_ratio, ts_gap, ts_ke;  // shear phase, for the steady-state detector
  SeriesSet series{{{"/timeseries/time", "s"},
                    {"/timeseries/wall_height", "m"},
                    {"/timeseries/wall_force_ratio", ""},
                    {"/timeseries/kinetic_energy", "J"},
                    {"/timeseries/contacts", ""},
                    {"/timeseries/shearing", ""},
                    {"/timeseries/max_overlap_ratio", ""}},
                   {"/timeseries/max_overlap_ratio"}};  // 2026-12-25: NaN in a continued older run

  template <class A>
  void fields(A& a) {
    a("step", step);
    a("controller", controller);
    a("rng", rng);
    if (a.has("warned_overlap")) a("warned_overlap", warned_overlap);  // not in checkpoints before 2026-12-25
    a("sum_sxx", sum_sxx);
    a("sum_syy", sum_syy);
    a("sum_szz", sum_szz);
    a("sum_sxz", sum_sxz);
    a("sum_phi", sum_phi);
    a("sum_mom", sum_mom);
    a("sum_mass", sum_mass);
    a("sum_count", sum_count);
    a("prof_samples", prof_samples);
    a("force_steps", force_steps);
    a("stab_samples", stab_samples);
    a("force_sum", force_sum);
    a("gap_sum", gap_sum);
    a("stab_sum", stab_sum);
    a("stab_fx_sum", stab_fx_sum);
    a("top_fx_sum", top_fx_sum);
    a("bottom_fx_sum", bottom_fx_sum);
    a("sample_mu", sample_mu);
    a("sample_phi", sample_phi);
    a("sample_i", sample_i);
    a("ts_time", ts_time);
    a("ts_ratio", ts_ratio);
    a("ts_gap", ts_gap);
    a("ts_ke", ts_ke);
    series.fields(a);
  }
};

}  // namespace

ShearResult run_shear(const ShearCase& c, const CaseReader& resolved) {
  std::mt19937_64 rng(static_cast<std::uint64_t>(c.seed));
  const double d = c.bed.d;
  const double H0 = c.height_d * d;
  const double area = c.bed.length * c.bed.width;
  ShearCell cell = build_shear_cell(c, rng);
  std::fputs(short_loading_warning(c, cell).c_str(), stderr);
  const ServoWallTerm::Params sp = servo_params(c, cell.wall_mass, false);

  RunFiles files("shear", c.output, c.files, resolved, c.dt);
  H5Output& out = files.result();
  out.attr("/case", "dt", c.dt, "s");
  out.attr("/case", "particles", static_cast<double>(c.particles));
  out.attr("/case", "wall_mass", sp.mass, "kg");

  const long n_settle = std::lround(c.settle_time / c.dt);
  const long n_shear = std::lround(c.shear_time / c.dt);
  const long ts_every = std::max(1L, std::lround(c.sample_interval / c.dt));
  const long prof_every = std::max(1L, std::lround(c.profile_interval / c.dt));
  const int nslab = std::max(1, static_cast<int>(std::ceil((H0 + 2 * d) / (c.slab_d * d))));
  const double dz = c.slab_d * d;
  ShearProgress p(nslab);

  // A restart continues with the checkpoint's particles (the pour above is then only the box).
  std::optional<Checkpoint> restart = files.take_restart();
  if (restart) cell.spec.particles = particles_of(restart->engine, 0);
  Engine engine(engine_config(c), MaterialTable({c.material}), {cell.spec});
  ServoWallTerm* servo = nullptr;
  Controller ctl;
  if (restart) {
    StateReader read(restart->driver);
    p.fields(read);
    engine.restore(restart->engine);
    set_rng(rng, p.rng);
    ctl = shear_controller(c, cell.wall_mass, p.step >= n_settle, 0, 0, servo);
    ctl.set_state(p.controller);
  } else {
    ctl = shear_controller(c, cell.wall_mass, false, cell.z_wall, 0, servo);
    files.start(engine, 0, engine.time());
  }
  auto save = [&](DriverState& ds) {
    p.controller = ctl.state();
    p.rng = rng_text(rng);
    StateWriter write(ds);
    p.fields(write);
  };

  Kokkos::View<ProfileSpec*, MemSpace> pspec("segforce::shear::profile_spec", 1);
  {
    auto h = Kokkos::create_mirror_view(pspec);
    h(0).z0 = 0;
    h(0).dz = dz;
    Kokkos::deep_copy(pspec, h);
  }
  ProfileView acc("segforce::shear::profile_acc", 1, nslab, profile::NCOL);
  auto acc_h = Kokkos::create_mirror_view(acc);
  ProfileView acc_scratch;  // accumulate_profiles' per-chunk rows, kept between samples

  Progress progress(c.settle_time + c.shear_time, static_cast<long>(engine.state().size()), c.progress);
  const long n_total = n_settle + n_shear;
  const long first_step = p.step;
  for (long step = p.step; step < n_total; ++step) {
    // Start the shear: the wall moves at gammadot H, the stabilising force switches on.
    if (step == n_settle) ctl = shear_controller(c, cell.wall_mass, true, servo->height(), servo->velocity(), servo);
    ctl.update(engine);
    engine.step();
    const bool shearing = step >= n_settle;
    // The servo reads the bed force every step; average all of them over the window (a sampled
    // average would add the force's large fluctuations as noise).
    if (step >= n_settle + n_shear / 2) {
      p.force_sum += servo->last_force();
      p.gap_sum += servo->height();
      ++p.force_steps;
    }
    if ((step + 1) % ts_every == 0) {
      const auto diag = engine.diagnostics();
      engine.check(diag);  // throws on a failed check; its warnings are overlap_warning's
      const std::string lost = lid_crossing(diag[0].z_max_mobile, servo->height(), engine.step_count(), 0);
      if (!lost.empty()) throw std::runtime_error(lost);
      warn_overlap(progress, diag[0].max_overlap_ratio, engine.config().overlap_warn, engine.config().overlap_stop,
                   p.warned_overlap);
      const double ratio = servo->last_force() / (c.pressure * area);
      p.series.append("/timeseries/time", engine.time());
      p.series.append("/timeseries/wall_height", servo->height());
      p.series.append("/timeseries/wall_force_ratio", ratio);
      p.series.append("/timeseries/kinetic_energy", diag[0].kinetic_translational + diag[0].kinetic_rotational);
      p.series.append("/timeseries/contacts", diag[0].contacts);
      p.series.append("/timeseries/shearing", shearing ? 1.0 : 0.0);
      p.series.append("/timeseries/max_overlap_ratio", diag[0].max_overlap_ratio);
      if (shearing) {
        p.ts_time.push_back(engine.time());
        p.ts_ratio.push_back(ratio);
        p.ts_gap.push_back(servo->height());
        p.ts_ke.push_back(diag[0].kinetic_translational);
      }
      progress.update(engine.time(), engine.step_count() - first_step);
    }
    // Profiles over the second half of the shear phase (see steady_from below).
    if (shearing && step >= n_settle + n_shear / 2 && (step + 1) % prof_every == 0) {
      Kokkos::deep_copy(acc, 0.0);
      engine.accumulate_profiles(pspec, acc, acc_scratch);
      Kokkos::deep_copy(acc_h, acc);
      using namespace profile;
      const double vol = area * dz;
      double mz = 0, mom = 0, mass = 0;
      for (int k = 0; k < nslab; ++k) {
        const double m = acc_h(0, k, MASS);
        const double ux = m > 0 ? acc_h(0, k, MOM_X) / m : 0;
        const double uy = m > 0 ? acc_h(0, k, MOM_Y) / m : 0;
        const double uz = m > 0 ? acc_h(0, k, MOM_Z) / m : 0;
        p.sum_sxx[k] += (acc_h(0, k, KIN_XX) - m * ux * ux + acc_h(0, k, VIR_XX)) / vol;
        p.sum_syy[k] += (acc_h(0, k, KIN_YY) - m * uy * uy + acc_h(0, k, VIR_YY)) / vol;
        p.sum_szz[k] += (acc_h(0, k, KIN_ZZ) - m * uz * uz + acc_h(0, k, VIR_ZZ)) / vol;
        p.sum_sxz[k] += (acc_h(0, k, KIN_XZ) - m * ux * uz + 0.5 * (acc_h(0, k, VIR_XZ) + acc_h(0, k, VIR_ZX))) / vol;
        p.sum_phi[k] += acc_h(0, k, VOLUME) / vol;
        p.sum_mom[k] += acc_h(0, k, MOM_X);
        p.sum_mass[k] += m;
        p.sum_count[k] += acc_h(0, k, COUNT);
        mz += acc_h(0, k, MASS_Z);
        mom += acc_h(0, k, MOM_X);
        mass += m;
      }
      if (c.stabilise) {
        p.stab_sum += (c.gammadot * mz - mom) / c.tau_s / (mass * c.g > 0 ? mass * c.g : 1);
        p.stab_fx_sum += (c.gammadot * mz - mom) / c.tau_s;
        ++p.stab_samples;
      }
      p.top_fx_sum += engine.wall_force(RIGID)[0].x;
      p.bottom_fx_sum += engine.wall_force(FROZEN)[0].x;
      // this sample's bulk averages (bulk judged against the current wall height)
      double smu = 0, sphi = 0, si = 0;
      int sn = 0;
      for (int k = 0; k < nslab; ++k) {
        const double zc = (k + 0.5) * dz;
        if (zc - 0.5 * dz < c.bulk_margin_d * d || zc + 0.5 * dz > servo->height() - c.bulk_margin_d * d) continue;
        const double m = acc_h(0, k, MASS);
        const double ux = m > 0 ? acc_h(0, k, MOM_X) / m : 0;
        const double uz = m > 0 ? acc_h(0, k, MOM_Z) / m : 0;
        const double szz = (acc_h(0, k, KIN_ZZ) - m * uz * uz + acc_h(0, k, VIR_ZZ)) / vol;
        const double sxz = (acc_h(0, k, KIN_XZ) - m * ux * uz + 0.5 * (acc_h(0, k, VIR_XZ) + acc_h(0, k, VIR_ZX))) / vol;
        if (szz <= 0) continue;
        smu += -sxz / szz;
        sphi += acc_h(0, k, VOLUME) / vol;
        si += c.gammadot * d * std::sqrt(c.bed.density / szz);
        ++sn;
      }
      if (sn > 0) {
        p.sample_mu.push_back(smu / sn);
        p.sample_phi.push_back(sphi / sn);
        p.sample_i.push_back(si / sn);
      }
      ++p.prof_samples;
    }
    p.step = step + 1;
    files.after_step(engine, p.step, engine.time(), save);
  }
  progress.finish();

  ShearResult res;
  res.wall_s = files.wall_s();
  res.steps = engine.step_count();
  res.particles = c.particles;
  // Averages over the second half of the shear phase.
  const double t_avg = c.settle_time + 0.5 * c.shear_time;
  {
    const std::size_t block = std::max<std::size_t>(1, static_cast<std::size_t>(std::lround(0.05 / c.sample_interval)));
    res.steady_from = std::max(steady_from(p.ts_time, p.ts_ke, block), steady_from(p.ts_time, p.ts_gap, block));
  }
  res.steady_before_averaging = res.steady_from <= t_avg;
  if (!res.steady_before_averaging)
    std::fprintf(stderr, "warning: the flow became steady only at t = %.3f s, after the averaging window starts "
                         "(%.3f s); run longer (run.shear_time)\n", res.steady_from, t_avg);
  res.mean_wall_force_ratio = p.force_steps ? p.force_sum / p.force_steps / (c.pressure * area) : 0;
  res.mean_gap = p.force_steps ? p.gap_sum / p.force_steps : 0;
  res.stabilising_mean = p.stab_samples ? p.stab_sum / p.stab_samples : 0;
  res.stabilising_fx = p.stab_samples ? p.stab_fx_sum / p.stab_samples : 0;
  res.top_wall_fx = p.prof_samples ? p.top_fx_sum / p.prof_samples : 0;
  res.bottom_wall_fx = p.prof_samples ? p.bottom_fx_sum / p.prof_samples : 0;
  res.sample_bulk_mu = p.sample_mu;
  res.sample_bulk_phi = p.sample_phi;
  res.sample_bulk_inertial = p.sample_i;

  ShearProfiles& P = res.profiles;
  std::vector<double> zb, ub;
  double phi_b = 0, mu_b = 0, i_b = 0;
  int nb = 0;
  for (int k = 0; k < nslab && p.prof_samples > 0; ++k) {
    const double zc = (k + 0.5) * dz;
    const double n = static_cast<double>(p.prof_samples);
    P.z.push_back(zc);
    P.phi.push_back(p.sum_phi[k] / n);
    P.ux.push_back(p.sum_mass[k] > 0 ? p.sum_mom[k] / p.sum_mass[k] : 0);
    P.sigma_xx.push_back(p.sum_sxx[k] / n);
    P.sigma_yy.push_back(p.sum_syy[k] / n);
    P.sigma_zz.push_back(p.sum_szz[k] / n);
    P.sigma_xz.push_back(p.sum_sxz[k] / n);
    const double szz = P.sigma_zz.back();
    P.inertial_number.push_back(szz > 0 ? c.gammadot * d * std::sqrt(c.bed.density / szz) : 0);
    P.mu.push_back(szz > 0 ? -P.sigma_xz.back() / szz : 0);
    P.count.push_back(p.sum_count[k] / n);
    const bool bulk = zc - 0.5 * dz >= c.bulk_margin_d * d && zc + 0.5 * dz <= res.mean_gap - c.bulk_margin_d * d;
    if (bulk) {
      zb.push_back(zc);
      ub.push_back(P.ux.back());
      phi_b += P.phi.back();
      mu_b += P.mu.back();
      i_b += P.inertial_number.back();
      ++nb;
    }
  }
  const auto [slope, r2] = fit_line(zb, ub);
  res.velocity_slope = c.gammadot > 0 ? slope / c.gammadot : 0;
  res.velocity_r2 = r2;
  res.bulk_phi = nb ? phi_b / nb : 0;
  res.bulk_mu = nb ? mu_b / nb : 0;
  res.bulk_inertial = nb ? i_b / nb : 0;

  out.dataset("/profiles/z", P.z, 1, "m");
  out.dataset("/profiles/packing_fraction", P.phi, 1, "");
  out.dataset("/profiles/velocity_x", P.ux, 1, "m/s");
  out.dataset("/profiles/sigma_xx", P.sigma_xx, 1, "Pa");
  out.dataset("/profiles/sigma_yy", P.sigma_yy, 1, "Pa");
  out.dataset("/profiles/sigma_zz", P.sigma_zz, 1, "Pa");
  out.dataset("/profiles/sigma_xz", P.sigma_xz, 1, "Pa");
  out.dataset("/profiles/inertial_number", P.inertial_number, 1, "");
  out.dataset("/profiles/mu", P.mu, 1, "");
  out.attr("/profiles", "samples", static_cast<double>(p.prof_samples));
  out.attr("/profiles", "averaged_from", t_avg, "s");
  out.attr("/results", "steady_from", res.steady_from, "s");
  out.attr("/results", "steady_before_averaging", res.steady_before_averaging ? "yes" : "no");
  out.attr("/results", "mean_wall_force_ratio", res.mean_wall_force_ratio);
  out.attr("/results", "mean_gap", res.mean_gap, "m");
  out.attr("/results", "velocity_slope_over_gammadot", res.velocity_slope);
  out.attr("/results", "velocity_r2", res.velocity_r2);
  out.attr("/results", "stabilising_force_mean_over_weight", res.stabilising_mean);
  out.attr("/results", "bulk_packing_fraction", res.bulk_phi);
  out.attr("/results", "bulk_mu", res.bulk_mu);
  out.attr("/results", "bulk_inertial_number", res.bulk_inertial);
  out.attr("/results", "bulk_region", "slabs at least bulk_margin from both walls");
  out.attr("/results", "top_wall_fx", res.top_wall_fx, "N");
  out.attr("/results", "bottom_wall_fx", res.bottom_wall_fx, "N");
  out.attr("/results", "stabilising_fx", res.stabilising_fx, "N");
  out.dataset("/samples/bulk_mu", p.sample_mu, 1, "");
  out.dataset("/samples/bulk_packing_fraction", p.sample_phi, 1, "");
  out.dataset("/samples/bulk_inertial_number", p.sample_i, 1, "");
  p.series.write(out);
  files.finish(engine, p.step, engine.time(), save);
  return res;
}

}  // namespace segforce
