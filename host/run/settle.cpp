#include "host/run/settle.hpp"

#include "host/io/h5.hpp"
#include "host/io/series.hpp"
#include "host/run/progress.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <optional>

namespace segforce {

double rayleigh_time(double radius, double density, const Material& m) {
  const double shear_modulus = m.youngs_modulus / (2 * (1 + m.poisson_ratio));
  return M_PI * radius * std::sqrt(density / shear_modulus) / (0.1631 * m.poisson_ratio + 0.8766);
}

double read_wall_hole(CaseReader& r, double polydispersity) {
  // Below 0.9 of the smallest bed radius, a bed sphere must overlap a wall sphere by at least
  // 10 % of its radius to pass through the wall (twice the engine's old 5 % stop limit; below
  // numerics.overlap_stop's default 15 %). The default 0.35 d (at 10 % polydispersity: 0.78 of
  // the smallest radius, 22 % overlap to pass, above the 15 %) leaves few holes to plug (about
  // 1 % of a wall's spheres are small plugs).
  const double hi = 0.9 * 0.5 * (1 - polydispersity);
  return r.number("bed", "wall_hole", std::min(0.35, hi), "d", Range::closed(0.1, hi));
}

SettleCase read_settle_case(CaseReader& r) {
  SettleCase c;
  c.name = r.string("run", "name", "settle");
  c.output = r.string("run", "output", "out/" + c.name + ".h5");
  c.duration = r.number("run", "duration", 1.0, "s", Range::open_closed(0, 1e5));
  c.sample_interval = r.number("run", "sample_interval", 0.01, "s", Range::open_closed(0, 1e5));
  c.ke_stop = r.number("run", "ke_stop", 1e-6, "m g d", Range::nonnegative());
  c.load_samples = r.integer("run", "load_samples", 10, 1, 100000);
  c.progress = r.boolean("run", "progress", true);
  c.bed.d = r.number("bed", "d", 0.005, "m", Range::open_closed(0, 10));
  c.bed.polydispersity = r.number("bed", "polydispersity", 0.1, "", {0, 0.5, false, true});
  c.bed.density = r.number("bed", "density", 2500, "kg/m^3", Range::open_closed(0, 1e5));
  c.bed.wall_hole = read_wall_hole(r, c.bed.polydispersity);
  c.length_d = r.number("bed", "length", 10, "d", Range::closed(3.5, 1000));
  c.width_d = r.number("bed", "width", 10, "d", Range::closed(3.5, 1000));
  c.height_d = r.number("bed", "height", 10, "d", Range::closed(1, 1000));
  c.seed = r.integer("bed", "seed", 1, 0, 1L << 62);
  c.material.youngs_modulus = r.number("material", "youngs_modulus", 5e7, "Pa", Range::positive());
  c.material.poisson_ratio = r.number("material", "poisson_ratio", 0.4, "", {-1, 0.5, true, true});
  c.material.restitution = r.number("material", "restitution", 0.8, "", Range::open_closed(0, 1));
  c.material.friction = r.number("material", "friction", 0.5, "", Range::closed(0, 10));
  c.g = r.number("gravity", "g", 9.81, "m/s^2", Range::open_closed(0, 1000));
  // 0.3 T_R is the usual upper bound for Hertzian DEM (Rayleigh-wave criterion); above it
  // the explicit scheme loses contacts between steps.
  c.dt_fraction = r.number("numerics", "dt_fraction", 0.2, "T_R", Range::open_closed(0, 0.3));
  c.skin_d = r.number("numerics", "skin", 0.1, "d", Range::closed(0.01, 1));
  c.overlap_stop = r.number("numerics", "overlap_stop", 0.15, "radius", Range::open_closed(0, 0.5));
  c.files = read_output_options(r);
  r.reject_unknown({"run", "bed", "material", "gravity", "numerics", "output"});
  c.bed.length = c.length_d * c.bed.d;
  c.bed.width = c.width_d * c.bed.d;
  const double r_min = 0.5 * c.bed.d * (1 - c.bed.polydispersity);
  c.dt = c.dt_fraction * rayleigh_time(r_min, c.bed.density, c.material);
  // A random close packing fills about 0.6 of the settled volume.
  const double v_mean = M_PI / 6 * std::pow(c.bed.d, 3) * mean_cube_diameter(c.bed.polydispersity);
  c.particles = std::lround(0.6 * c.bed.length * c.bed.width * c.height_d * c.bed.d / v_mean);
  if (c.particles < 1) r.fail("bed.height", "gives no particles; make the bed taller");
  return c;
}

namespace {

// What the settling run carries from step to step besides the engine (its checkpoint's driver part).
struct SettleProgress {
  long step = 0;
  bool settled = false;
  double kinetic_per_particle_mgd = 0, contacts_per_particle = 0;  // at the last sample
  std::string rng;  // (checkpoints before 2026-12-25 also hold last_warning, no longer read)
  double warned_overlap = 0;  // the largest overlap warned of (overlap_warning)
  SeriesSet series{{{"/timeseries/time", "s"},
                    {"/timeseries/kinetic_energy", "J"},
                    {"/timeseries/elastic_energy", "J"},
                    {"/timeseries/contacts", ""},
                    {"/timeseries/max_overlap_ratio", ""},
                    {"/timeseries/floor_load", "N"}}};

  template <class A>
  void fields(A& a) {
    a("step", step);
    a("settled", settled);
    a("kinetic_per_particle_mgd", kinetic_per_particle_mgd);
    a("contacts_per_particle", contacts_per_particle);
    a("rng", rng);
    if (a.has("warned_overlap")) a("warned_overlap", warned_overlap);  // not in checkpoints before 2026-12-25
    series.fields(a);
  }
};

}  // namespace

SettleResult run_settle(const SettleCase& c, const std::string& case_text, const CaseReader* resolved) {
  std::mt19937_64 rng(static_cast<std::uint64_t>(c.seed));
  const double d = c.bed.d;
  SystemSpec spec;
  spec.len[0] = c.bed.length;
  spec.len[1] = c.bed.width;
  spec.control.gravity[2] = -c.g;
  spec.particles = rough_layer(c.bed, 0.0, -1.0, FROZEN, rng);
  const std::size_t n_floor = spec.particles.size();
  // Pour from a loose region about twice the settled height (random insertion reaches ~0.3).
  const double z_top = 0.6 * d + 2.2 * c.height_d * d;
  auto bed = random_bed(c.bed, 0.6 * d, z_top, static_cast<std::size_t>(c.particles), spec.particles, rng);
  spec.particles.insert(spec.particles.end(), bed.begin(), bed.end());
  spec.lo[2] = -2.0 * d;
  spec.len[2] = z_top + 2 * d;

  const CaseReader plain = CaseReader::from_string("", "<none>");
  RunFiles files("settle", c.output, c.files, resolved ? *resolved : plain, c.dt);
  H5Output& out = files.result();
  out.attr("/case", "text", case_text);
  out.attr("/case", "dt", c.dt, "s");
  out.attr("/case", "particles", static_cast<double>(c.particles));
  out.attr("/case", "floor_particles", static_cast<double>(n_floor));
  out.attr("/case", "rayleigh_time", rayleigh_time(0.5 * d * (1 - c.bed.polydispersity), c.bed.density, c.material), "s");

  SettleProgress p;
  std::optional<Checkpoint> restart = files.take_restart();
  if (restart) spec.particles = particles_of(restart->engine, 0);
  EngineConfig cfg;
  cfg.dt = c.dt;
  cfg.skin = c.skin_d * d;
  cfg.overlap_stop = c.overlap_stop;
  Engine engine(cfg, MaterialTable({c.material}), {spec});
  if (restart) {
    StateReader read(restart->driver);
    p.fields(read);
    engine.restore(restart->engine);
    set_rng(rng, p.rng);
  } else {
    files.start(engine, 0, engine.time());
  }
  auto save = [&](DriverState& ds) {
    p.rng = rng_text(rng);
    StateWriter write(ds);
    p.fields(write);
  };

  const double m_mean = c.bed.density * M_PI / 6 * d * d * d;
  const double ke_scale = m_mean * c.g * d;
  const long steps_per_sample = std::max(1L, std::lround(c.sample_interval / c.dt));
  const long max_steps = std::lround(c.duration / c.dt);
  Progress progress(c.duration, static_cast<long>(engine.state().size()), c.progress);
  const long first_step = p.step;
  SettleResult res;
  res.particles = c.particles;
  while (!p.settled && engine.step_count() < max_steps) {
    engine.step();
    p.step = engine.step_count();
    if (p.step % steps_per_sample == 0 || p.step == max_steps) {
      const auto diag = engine.diagnostics();
      engine.check(diag);  // throws on a failed check; its warnings are overlap_warning's
      warn_overlap(progress, diag[0].max_overlap_ratio, engine.config().overlap_warn, engine.config().overlap_stop,
                   p.warned_overlap);
      const Diagnostics& g = diag[0];
      p.kinetic_per_particle_mgd = (g.kinetic_translational + g.kinetic_rotational) / c.particles / ke_scale;
      p.contacts_per_particle = 2 * g.contacts / static_cast<double>(engine.state().size());
      p.series.append("/timeseries/time", engine.time());
      p.series.append("/timeseries/kinetic_energy", g.kinetic_translational + g.kinetic_rotational);
      p.series.append("/timeseries/elastic_energy", g.elastic);
      p.series.append("/timeseries/contacts", g.contacts);
      p.series.append("/timeseries/max_overlap_ratio", g.max_overlap_ratio);
      p.series.append("/timeseries/floor_load", -engine.wall_force(FROZEN)[0].z);  // the bed pushes the floor down
      progress.update(engine.time(), engine.step_count() - first_step);
      if (engine.time() > 0.1 && p.kinetic_per_particle_mgd < c.ke_stop) {
        p.settled = true;
        break;
      }
    }
    files.after_step(engine, p.step, engine.time(), save);
  }
  progress.finish();
  res.settled = p.settled;
  res.kinetic_per_particle_mgd = p.kinetic_per_particle_mgd;
  res.contacts_per_particle = p.contacts_per_particle;
  res.time = engine.time();
  res.steps = engine.step_count();
  res.wall_s = files.wall_s();

  // Final state on the host: floor load, bed height and bulk packing fraction.
  auto h_x = Kokkos::create_mirror_view_and_copy(HostSpace(), engine.state().x);
  auto h_r = Kokkos::create_mirror_view_and_copy(HostSpace(), engine.state().radius);
  auto h_m = Kokkos::create_mirror_view_and_copy(HostSpace(), engine.state().mass);
  auto h_mob = Kokkos::create_mirror_view_and_copy(HostSpace(), engine.state().mobility);
  double weight = 0;
  std::vector<double> z_mobile;
  std::vector<double> snapshot;
  for (index_t i = 0; i < engine.state().size(); ++i) {
    if (h_mob(i) != FROZEN) {
      weight += h_m(i) * c.g;
      z_mobile.push_back(h_x(i, 2));
    }
    snapshot.insert(snapshot.end(), {h_x(i, 0), h_x(i, 1), h_x(i, 2), h_r(i)});
  }
  std::sort(z_mobile.begin(), z_mobile.end());
  const std::size_t top_layer = std::max<std::size_t>(1, static_cast<std::size_t>(c.length_d * c.width_d));
  double top = 0;
  for (std::size_t k = z_mobile.size() - std::min(top_layer, z_mobile.size()); k < z_mobile.size(); ++k) top += z_mobile[k];
  res.bed_height = top / std::min(top_layer, z_mobile.size());
  const double z0 = 2 * d, z1 = res.bed_height - 2 * d;
  double vol = 0;
  if (z1 > z0) {
    for (index_t i = 0; i < engine.state().size(); ++i)
      if (h_mob(i) == MOBILE && h_x(i, 2) > z0 && h_x(i, 2) < z1) vol += 4.0 / 3.0 * M_PI * std::pow(h_r(i), 3);
    res.packing_fraction = vol / (c.bed.length * c.bed.width * (z1 - z0));
  }
  // The floor's load averaged over the last samples: a bed that still vibrates a little loads the
  // floor by its weight on average (the bed's momentum changes by the integral of load - weight),
  // not at every instant.
  const std::vector<double>& load = p.series.values("/timeseries/floor_load");
  const std::size_t nload = std::min<std::size_t>(load.size(), static_cast<std::size_t>(c.load_samples));
  double load_sum = 0;
  for (std::size_t k = load.size() - nload; k < load.size(); ++k) load_sum += load[k];
  res.floor_load_samples = static_cast<long>(nload);
  res.floor_load_ratio = nload > 0 ? load_sum / static_cast<double>(nload) / weight : std::nan("");

  out.dataset("/particles/x_y_z_radius", snapshot, 4, "m");
  out.attr("/results", "settled", res.settled ? "yes" : "no (time limit)");
  out.attr("/results", "time", res.time, "s");
  out.attr("/results", "packing_fraction", res.packing_fraction);
  out.attr("/results", "packing_fraction_region", "centres 2 d above the floor to 2 d below the surface");
  out.attr("/results", "contacts_per_particle", res.contacts_per_particle);
  out.attr("/results", "floor_load_ratio", res.floor_load_ratio);
  out.attr("/results", "floor_load_samples", static_cast<double>(res.floor_load_samples));
  out.attr("/results", "bed_height", res.bed_height, "m");
  p.series.write(out);
  files.finish(engine, p.step, engine.time(), save);
  return res;
}

}  // namespace segforce
