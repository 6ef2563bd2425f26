#include "host/run/intruder.hpp"

#include "host/io/h5.hpp"
#include "host/measure/stats.hpp"
#include "host/run/progress.hpp"
#include "kernels/intruder_stats.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <optional>

namespace segforce {

IntruderCase read_intruder_case(CaseReader& r) {
  IntruderCase c;
  c.size_ratio = r.number("intruder", "size_ratio", 2, "d", Range::closed(0.5, 8));
  c.density_ratio = r.number("intruder", "density_ratio", 1, "rho", Range::closed(0.5, 3));
  const bool own_friction = r.has("intruder", "friction");  // default: the bed's friction
  if (own_friction) c.friction = r.number("intruder", "friction", 0.5, "", Range::closed(0, 10));
  c.tethered = r.boolean("intruder", "tethered", true);
  c.spring = r.number("intruder", "spring", 20, "m_i g / d", Range::open_closed(0, 1e6));
  c.measure_time = r.number("intruder", "measure_time", 10, "s", Range::open_closed(0, 1e6));
  c.min_time = r.number("intruder", "min_time", 1, "s", Range::nonnegative());
  c.target_rel_error = r.number("intruder", "target_rel_error", 0.05, "", Range::nonnegative());
  c.sample_interval = r.number("intruder", "sample_interval", 0.001, "s", Range::open_closed(0, 10));
  c.neutral_threshold = r.number("intruder", "neutral_threshold", 3, "d", Range::nonnegative());
  c.shell = r.number("intruder", "shell", 1, "d", Range::open_closed(0, 10));
  c.shear = read_shear_case(r);
  if (!own_friction) c.friction = c.shear.material.friction;
  // Widening rule: the periodic box is at least 3 R d long and wide, so that the intruder's
  // contacts and wake never reach its own periodic image; the bed height follows (same count
  // per area). The height must keep the intruder a diameter clear of both walls.
  ShearCase& s = c.shear;
  const double need = std::ceil(3 * c.size_ratio);
  const double area0 = s.length_d * s.width_d;
  s.length_d = std::max(s.length_d, need);
  s.width_d = std::max(s.width_d, need);
  s.particles = std::lround(s.particles * (s.length_d * s.width_d) / area0);
  s.bed.length = s.length_d * s.bed.d;
  s.bed.width = s.width_d * s.bed.d;
  c.length_d = s.length_d;
  c.width_d = s.width_d;
  if (s.height_d < 2 * c.size_ratio + 4)
    r.fail("bed.height", "= " + std::to_string(s.height_d) + " d cannot hold an intruder of " +
                             std::to_string(c.size_ratio) + " d at mid height a diameter clear of both walls: allowed >= " +
                             std::to_string(2 * c.size_ratio + 4) + " d");
  return c;
}

namespace {

// Bulk packing fraction of one profile sample (slabs bulk_margin from both walls).
double bulk_phi(const ProfileHostView& h, double dz, double area, double z_top, double margin) {
  double sum = 0;
  int n = 0;
  for (int k = 0; k < static_cast<int>(h.extent(1)); ++k) {
    const double a = k * dz, b = a + dz;
    if (a < margin || b > z_top - margin) continue;
    sum += h(0, k, profile::VOLUME) / (area * dz);
    ++n;
  }
  return n ? sum / n : 0;
}

}  // namespace

namespace {

// What the intruder run carries from step to step besides its engine: the driver part of its
// checkpoint. Phase 0 shears the bed alone, phase 1 measures with the intruder in.
struct IntruderProgress {
  long phase = 0;
  long step = 0;                   // steps done in the current phase
  std::vector<double> controller;  // Controller::state
  std::string rng;
  std::vector<double> phi_samples;  // phase 0: bulk phi per profile sample
  // phase 1
  double z_wall = 0, vz_wall = 0;  // the lid when the intruder went in
  long intruder_gid = -1;
  std::vector<double> t_series, z_series, ratio_series;
  bool target_reached = false;

  template <class A>
  void fields(A& a) {
    a("phase", phase);
    a("step", step);
    a("controller", controller);
    a("rng", rng);
    a("phi_samples", phi_samples);
    a("z_wall", z_wall);
    a("vz_wall", vz_wall);
    a("intruder_gid", intruder_gid);
    a("t_series", t_series);
    a("z_series", z_series);
    a("ratio_series", ratio_series);
    a("target_reached", target_reached);
  }
};

}  // namespace

IntruderResult run_intruder(const IntruderCase& c, const CaseReader& resolved) {
  const ShearCase& sc = c.shear;
  const double d = sc.bed.d;
  const double area = sc.bed.length * sc.bed.width;
  std::mt19937_64 rng(static_cast<std::uint64_t>(sc.seed));
  ShearCell cell = build_shear_cell(sc, rng);
  EngineConfig cfg;
  cfg.dt = sc.dt;
  cfg.skin = sc.skin_d * d;
  IntruderResult res;
  res.mode = c.tethered ? "tethered" : "untethered";
  // The intruder's mass and the spring are known before the run (they go into /case).
  const double r_i = 0.5 * c.size_ratio * d;
  const double rho_i = c.density_ratio * sc.bed.density;
  res.intruder_volume = 4.0 / 3.0 * M_PI * r_i * r_i * r_i;
  res.intruder_mass = rho_i * res.intruder_volume;
  const double m_i_g = res.intruder_mass * sc.g;
  const double k_sp = c.spring * m_i_g / d;

  RunFiles files("intruder", sc.output, sc.files, resolved, sc.dt);
  H5Output& out = files.result();
  out.attr("/case", "dt", sc.dt, "s");
  out.attr("/case", "box_length", c.length_d, "d");
  out.attr("/case", "box_width", c.width_d, "d");
  out.attr("/case", "box_rule", "length and width at least 3 R d");
  out.attr("/case", "spring_constant", k_sp, "N/m");

  IntruderProgress p;
  std::optional<Checkpoint> restart = files.take_restart();
  if (restart) {
    StateReader read(restart->driver);
    p.fields(read);
    set_rng(rng, p.rng);
  }
  Progress progress(sc.settle_time + sc.shear_time + c.measure_time, static_cast<long>(cell.spec.particles.size()),
                    sc.progress);
  const long n_settle = std::lround(sc.settle_time / sc.dt), n_shear = std::lround(sc.shear_time / sc.dt);
  const long n_pre = n_settle + n_shear;  // steps of phase 0; the run's clock goes on through phase 1
  const long first_step = (p.phase == 0 ? 0 : n_pre) + p.step;
  auto save = [&p, &rng](const Controller& ctl) {
    return [&p, &rng, ctl_ptr = &ctl](DriverState& ds) {
      p.controller = ctl_ptr->state();
      p.rng = rng_text(rng);
      StateWriter write(ds);
      p.fields(write);
    };
  };

  // --- Phase 0: load and shear the bed without the intruder; measure its bulk phi. ---------
  EngineState sheared;
  if (p.phase == 0) {
    if (restart) cell.spec.particles = particles_of(restart->engine, 0);
    Engine a(cfg, MaterialTable({sc.material}), {cell.spec});
    ServoWallTerm* servo = nullptr;
    Controller ctl = shear_controller(sc, cell.wall_mass, p.step >= n_settle, cell.z_wall, 0, servo);
    if (restart) {
      a.restore(restart->engine);
      ctl.set_state(p.controller);
    } else {
      files.start(a, 0, a.time());
    }
    const long prof_every = std::max(1L, std::lround(sc.profile_interval / sc.dt));
    const double dz = sc.slab_d * d;
    const int nslab = static_cast<int>(std::ceil((sc.height_d + 2) * d / dz));
    Kokkos::View<ProfileSpec*, MemSpace> pspec("segforce::intruder::pspec", 1);
    auto ph = Kokkos::create_mirror_view(pspec);
    ph(0).z0 = 0;
    ph(0).dz = dz;
    Kokkos::deep_copy(pspec, ph);
    ProfileView acc("segforce::intruder::acc", 1, nslab, profile::NCOL);
    auto acc_h = Kokkos::create_mirror_view(acc);
    const auto save_a = save(ctl);
    for (long step = p.step; step < n_pre; ++step) {
      if (step == n_settle) ctl = shear_controller(sc, cell.wall_mass, true, servo->height(), servo->velocity(), servo);
      ctl.update(a, sc.dt);
      a.step();
      if (step >= n_settle + n_shear / 2 && (step + 1) % prof_every == 0) {
        Kokkos::deep_copy(acc, 0.0);
        a.accumulate_profiles(pspec, acc);
        Kokkos::deep_copy(acc_h, acc);
        p.phi_samples.push_back(bulk_phi(acc_h, dz, area, servo->height(), sc.bulk_margin_d * d));
      }
      if ((step + 1) % 1000 == 0) {
        a.check(a.diagnostics());
        progress.update(a.time(), a.step_count() - first_step);
      }
      p.step = step + 1;
      files.after_step(a, p.step, a.time(), save_a);
    }
    p.z_wall = servo->height();
    p.vz_wall = servo->velocity();
    sheared = a.save();
  }
  const MeanError phi_me = blocking_mean(p.phi_samples);
  res.phi = phi_me.mean;
  res.phi_err = phi_me.error;

  // --- Phase 1: insert the intruder at mid height, replacing the bed spheres it overlaps. ----
  res.z0 = 0.5 * p.z_wall;
  const Vec3 centre(0.5 * sc.bed.length, 0.5 * sc.bed.width, res.z0);
  SystemSpec spec = cell.spec;
  spec.particles.clear();
  if (p.phase == 0) {
    for (const ParticleSpec& q : particles_of(sheared, 0)) {
      if (q.mobility == MOBILE) {
        Vec3 dx = q.x - centre;
        dx.x -= sc.bed.length * std::nearbyint(dx.x / sc.bed.length);
        dx.y -= sc.bed.width * std::nearbyint(dx.y / sc.bed.width);
        if (norm(dx) < r_i + q.radius) continue;
      }
      spec.particles.push_back(q);
    }
    ParticleSpec intr;
    intr.x = centre;
    intr.v = Vec3(sc.gammadot * res.z0, 0, 0);
    intr.radius = r_i;
    intr.density = rho_i;
    intr.material = 1;
    intr.flags = static_cast<std::uint8_t>((c.tethered ? FLAG_TETHERED : FLAG_NONE) | FLAG_INTRUDER);
    p.intruder_gid = static_cast<long>(spec.particles.size());
    spec.particles.push_back(intr);
    p.phase = 1;
    p.step = 0;
  } else {
    spec.particles = particles_of(restart->engine, 0);
  }
  const gid_t intruder_gid = p.intruder_gid;
  res.particles = static_cast<long>(spec.particles.size());
  Material mat_i = sc.material;
  mat_i.friction = c.friction;
  Engine b(cfg, MaterialTable({sc.material, mat_i}), {spec});
  ServoWallTerm* servo = nullptr;
  Controller ctl = shear_controller(sc, cell.wall_mass, true, p.z_wall, p.vz_wall, servo);
  if (c.tethered) ctl.add(0, std::make_unique<TetherTerm>(k_sp, res.z0));
  if (restart && p.step > 0) {
    b.restore(restart->engine);
    ctl.set_state(p.controller);
  }
  restart.reset();

  const long sample_every = std::max(1L, std::lround(c.sample_interval / sc.dt));
  const long max_steps = std::lround(c.measure_time / sc.dt);
  const long check_every = std::max(sample_every, std::lround(0.25 / sc.dt));
  const double buoyancy_scale = sc.bed.density * sc.g * res.intruder_volume;  // rho g V_i (phi applied later)
  res.stop_reason = "time limit";
  auto evaluate = [&]() {
    const MeanError z = zhang_mean(p.z_series);
    const MeanError zb = blocking_mean(p.z_series);
    res.z_eq = z.mean;
    res.z_eq_err = z.error;
    res.z_eq_err_blocking = zb.error;
    res.force = k_sp * (res.z_eq - res.z0) + m_i_g;
    res.force_err = k_sp * res.z_eq_err;
  };
  const double t_pre = n_pre * sc.dt;  // s, the run's clock when the intruder went in
  const auto save_b = save(ctl);
  for (long step = p.step; step < max_steps && !p.target_reached; ++step) {
    ctl.update(b, sc.dt);
    b.step();
    if ((step + 1) % sample_every == 0) {
      Vec3 xi, vi;
      particle_of_gid(b.state(), b.index_of_gid(), intruder_gid, xi, vi);
      p.t_series.push_back(b.time());
      p.z_series.push_back(xi.z);
      if (p.z_series.size() % 10 == 0) {
        const ShellCounts sh = shell_counts(b.state(), b.geometry(0), intruder_gid, xi, r_i, c.shell * d + r_i);
        if (sh.neighbours > 0) p.ratio_series.push_back(static_cast<double>(sh.contacts) / sh.neighbours);
      }
    }
    if ((step + 1) % 1000 == 0) {
      b.check(b.diagnostics());
      progress.update(t_pre + b.time(), n_pre + b.step_count() - first_step);
    }
    if (c.tethered && (step + 1) % check_every == 0 && b.time() >= c.min_time && p.z_series.size() > 20) {
      evaluate();
      if (std::fabs(res.force) > 0 && res.force_err / std::fabs(res.force) < c.target_rel_error)
        p.target_reached = true;
    }
    p.step = step + 1;
    files.after_step(b, n_pre + p.step, t_pre + b.time(), save_b);
  }
  if (p.target_reached) res.stop_reason = "target uncertainty reached";
  const std::vector<double>&t_series = p.t_series, &z_series = p.z_series, &ratio_series = p.ratio_series;
  progress.finish();
  res.measured_time = b.time();
  res.samples = static_cast<long>(z_series.size());
  res.wall_s = files.wall_s();
  if (z_series.size() > 4) evaluate();
  res.f_over_mg = res.force / m_i_g;
  res.f_over_mg_err = res.force_err / m_i_g;
  if (res.phi > 0) {
    res.f_over_buoyancy = res.force / (res.phi * buoyancy_scale);
    // relative errors of F and phi add in quadrature (independent measurements)
    const double rf = res.force != 0 ? res.force_err / std::fabs(res.force) : 0;
    const double rp = res.phi_err / res.phi;
    res.f_over_buoyancy_err = std::fabs(res.f_over_buoyancy) * std::sqrt(rf * rf + rp * rp);
  }
  const MeanError cr = blocking_mean(ratio_series);
  res.contact_ratio = cr.mean;
  res.contact_ratio_err = cr.error;
  if (!c.tethered) {
    double s = 0;
    for (double z : z_series) s += z - res.z0;
    res.mean_displacement = z_series.empty() ? 0 : s / z_series.size();
    const double thr = c.neutral_threshold * d;
    res.classification = res.mean_displacement > thr ? "rise" : (res.mean_displacement < -thr ? "sink" : "neutral");
    res.stop_reason = "time limit";
  }

  out.attr("/case", "particles", static_cast<double>(res.particles));
  out.dataset("/intruder/time", t_series, 1, "s");
  out.dataset("/intruder/z", z_series, 1, "m");
  out.dataset("/intruder/contact_ratio", ratio_series, 1, "");
  const std::string g = "/results";
  out.attr(g, "mode", res.mode);
  out.attr(g, "stop_reason", res.stop_reason);
  out.attr(g, "z0", res.z0, "m");
  out.attr(g, "z_eq", res.z_eq, "m");
  out.attr(g, "z_eq_err", res.z_eq_err, "m");
  out.attr(g, "z_eq_err_blocking", res.z_eq_err_blocking, "m");
  out.attr(g, "force", res.force, "N");
  out.attr(g, "force_err", res.force_err, "N");
  out.attr(g, "f_over_mg", res.f_over_mg);
  out.attr(g, "f_over_mg_err", res.f_over_mg_err);
  out.attr(g, "f_over_buoyancy", res.f_over_buoyancy);
  out.attr(g, "f_over_buoyancy_err", res.f_over_buoyancy_err);
  out.attr(g, "phi", res.phi);
  out.attr(g, "phi_err", res.phi_err);
  out.attr(g, "phi_region", "bulk slabs at least numerics.bulk_margin from both walls, sheared bed before insertion");
  out.attr(g, "contact_ratio", res.contact_ratio);
  out.attr(g, "contact_ratio_err", res.contact_ratio_err);
  out.attr(g, "measured_time", res.measured_time, "s");
  out.attr(g, "intruder_mass", res.intruder_mass, "kg");
  if (!c.tethered) {
    out.attr(g, "mean_displacement", res.mean_displacement, "m");
    out.attr(g, "classification", res.classification);
  }
  files.finish(b, n_pre + p.step, t_pre + b.time(), save_b);
  return res;
}

}  // namespace segforce
