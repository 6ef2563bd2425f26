#include "host/run/intruder.hpp"

#include "host/io/h5.hpp"
#include "host/measure/stats.hpp"
#include "host/run/progress.hpp"
#include "kernels/intruder_stats.hpp"
#include "segforce/version.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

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
  c.settle_in_time = r.number("intruder", "settle_in_time", 0.5, "s", Range::nonnegative());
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
  if (s.height_d < 2 * c.size_ratio + 4) {
    // Name the field the case set: the height, or the particle count that gave it.
    const std::string need_h = std::to_string(2 * c.size_ratio + 4);
    const std::string what = "cannot hold an intruder of " + std::to_string(c.size_ratio) +
                             " d at mid height a diameter clear of both walls";
    if (r.has("bed", "particles"))
      r.fail("bed.particles", "= " + std::to_string(r.integer("bed", "particles", 0, 0, 100000000)) + " gives a bed " +
                                  std::to_string(s.height_d) + " d high, which " + what + ": it must give >= " + need_h +
                                  " d in this box");
    r.fail("bed.height", "= " + std::to_string(s.height_d) + " d " + what + ": allowed >= " + need_h + " d");
  }
  return c;
}

namespace {

// Host copy of the engine state as particle specs, in gid order.
std::vector<ParticleSpec> snapshot(const Engine& e) {
  const ParticleState& s = e.state();
  auto map = Kokkos::create_mirror_view_and_copy(HostSpace(), e.index_of_gid());
  auto x = Kokkos::create_mirror_view_and_copy(HostSpace(), s.x);
  auto v = Kokkos::create_mirror_view_and_copy(HostSpace(), s.v);
  auto w = Kokkos::create_mirror_view_and_copy(HostSpace(), s.w);
  auto r = Kokkos::create_mirror_view_and_copy(HostSpace(), s.radius);
  auto m = Kokkos::create_mirror_view_and_copy(HostSpace(), s.mass);
  auto mat = Kokkos::create_mirror_view_and_copy(HostSpace(), s.material);
  auto mob = Kokkos::create_mirror_view_and_copy(HostSpace(), s.mobility);
  auto fl = Kokkos::create_mirror_view_and_copy(HostSpace(), s.flags);
  std::vector<ParticleSpec> out(s.size());
  for (index_t g = 0; g < s.size(); ++g) {
    const index_t i = map(g);
    ParticleSpec& p = out[g];
    p.x = Vec3(x(i, 0), x(i, 1), x(i, 2));
    p.v = Vec3(v(i, 0), v(i, 1), v(i, 2));
    p.w = Vec3(w(i, 0), w(i, 1), w(i, 2));
    p.radius = r(i);
    p.density = m(i) / (4.0 / 3.0 * M_PI * r(i) * r(i) * r(i));
    p.material = mat(i);
    p.mobility = static_cast<Mobility>(mob(i));
    p.flags = fl(i);
  }
  return out;
}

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
  Progress progress(sc.settle_time + sc.shear_time + c.settle_in_time + c.measure_time, static_cast<long>(cell.spec.particles.size()),
                    sc.progress);

  // Slab profiles (phi before insertion; the bed's x lag during the measurement).
  const double dz = sc.slab_d * d;
  const int nslab = static_cast<int>(std::ceil((sc.height_d + 2) * d / dz));
  Kokkos::View<ProfileSpec*, MemSpace> pspec("segforce::intruder::pspec", 1);
  auto ph = Kokkos::create_mirror_view(pspec);
  ph(0).z0 = 0;
  ph(0).dz = dz;
  Kokkos::deep_copy(pspec, ph);
  ProfileView acc("segforce::intruder::acc", 1, nslab, profile::NCOL);
  auto acc_h = Kokkos::create_mirror_view(acc);

  // --- Phase A: load and shear the bed without the intruder; measure its bulk phi. ---------
  double z_wall = 0, vz_wall = 0;
  std::vector<ParticleSpec> state;
  std::vector<double> phi_samples;
  {
    Engine a(cfg, MaterialTable({sc.material}), {cell.spec});
    Controller ctl;
    ctl.add(0, std::make_unique<GravityTerm>(sc.g));
    auto servo0 = std::make_unique<ServoWallTerm>(servo_params(sc, cell.wall_mass, false), cell.z_wall);
    ServoWallTerm* servo = servo0.get();
    ctl.add(0, std::move(servo0));
    const long n_settle = std::lround(sc.settle_time / sc.dt), n_shear = std::lround(sc.shear_time / sc.dt);
    const long prof_every = std::max(1L, std::lround(sc.profile_interval / sc.dt));
    for (long step = 0; step < n_settle + n_shear; ++step) {
      if (step == n_settle) {
        auto s2 = std::make_unique<ServoWallTerm>(servo_params(sc, cell.wall_mass, true), servo->height(),
                                                  servo->velocity());
        servo = s2.get();
        Controller next;
        next.add(0, std::make_unique<GravityTerm>(sc.g));
        next.add(0, std::move(s2));
        if (sc.stabilise) next.add(0, std::make_unique<StabilisingTerm>(sc.gammadot, sc.tau_s, 0.0));
        ctl = std::move(next);
      }
      ctl.update(a, sc.dt);
      a.step();
      if (step >= n_settle + n_shear / 2 && (step + 1) % prof_every == 0) {
        Kokkos::deep_copy(acc, 0.0);
        a.accumulate_profiles(pspec, acc);
        Kokkos::deep_copy(acc_h, acc);
        phi_samples.push_back(bulk_phi(acc_h, dz, area, servo->height(), sc.bulk_margin_d * d));
      }
      if ((step + 1) % 1000 == 0) {
        a.check(a.diagnostics());
        progress.update(a.time(), a.step_count());
      }
    }
    z_wall = servo->height();
    vz_wall = servo->velocity();
    state = snapshot(a);
  }
  const MeanError phi_me = blocking_mean(phi_samples);
  res.phi = phi_me.mean;
  res.phi_err = phi_me.error;

  // --- Phase B: insert the intruder at mid height, replacing the bed spheres it overlaps. ----
  const double r_i = 0.5 * c.size_ratio * d;
  const double rho_i = c.density_ratio * sc.bed.density;
  res.intruder_volume = 4.0 / 3.0 * M_PI * r_i * r_i * r_i;
  res.intruder_mass = rho_i * res.intruder_volume;
  res.z0 = 0.5 * z_wall;
  const Vec3 centre(0.5 * sc.bed.length, 0.5 * sc.bed.width, res.z0);
  SystemSpec spec = cell.spec;
  spec.particles.clear();
  for (const ParticleSpec& p : state) {
    if (p.mobility == MOBILE) {
      Vec3 dx = p.x - centre;
      dx.x -= sc.bed.length * std::nearbyint(dx.x / sc.bed.length);
      dx.y -= sc.bed.width * std::nearbyint(dx.y / sc.bed.width);
      if (norm(dx) < r_i + p.radius) {
        ++res.removed_spheres;
        continue;
      }
    }
    spec.particles.push_back(p);
  }
  ParticleSpec intr;
  intr.x = centre;
  intr.v = Vec3(sc.gammadot * res.z0, 0, 0);
  intr.radius = r_i;
  intr.density = rho_i;
  intr.material = 1;
  intr.flags = c.tethered ? FLAG_TETHERED : FLAG_NONE;
  const gid_t intruder_gid = static_cast<gid_t>(spec.particles.size());
  spec.particles.push_back(intr);
  res.particles = static_cast<long>(spec.particles.size());
  Material mat_i = sc.material;
  mat_i.friction = c.friction;
  Engine b(cfg, MaterialTable({sc.material, mat_i}), {spec});
  Controller ctl;
  ctl.add(0, std::make_unique<GravityTerm>(sc.g));
  auto servo_b = std::make_unique<ServoWallTerm>(servo_params(sc, cell.wall_mass, true), z_wall, vz_wall);
  const ServoWallTerm* servo = servo_b.get();
  ctl.add(0, std::move(servo_b));
  if (sc.stabilise) ctl.add(0, std::make_unique<StabilisingTerm>(sc.gammadot, sc.tau_s, 0.0));
  const double m_i_g = res.intruder_mass * sc.g;
  const double k_sp = c.spring * m_i_g / d;
  if (c.tethered) ctl.add(0, std::make_unique<TetherTerm>(k_sp, res.z0));

  const long sample_every = std::max(1L, std::lround(c.sample_interval / sc.dt));
  const long max_steps = std::lround(c.measure_time / sc.dt);
  const long check_every = std::max(sample_every, std::lround(0.25 / sc.dt));
  std::vector<double> t_series, z_series, ratio_series;
  const double buoyancy_scale = sc.bed.density * sc.g * res.intruder_volume;  // rho g V_i (phi applied later)
  res.stop_reason = "time limit";
  auto evaluate = [&]() {
    const MeanError z = zhang_mean(z_series);
    const MeanError zb = blocking_mean(z_series);
    res.z_eq = z.mean;
    res.z_eq_err = z.error;
    res.z_eq_err_blocking = zb.error;
    res.force = k_sp * (res.z_eq - res.z0) + m_i_g;
    res.force_err = k_sp * res.z_eq_err;
  };
  // Settle-in: the intruder, its spring and the bed around it relax (the spring-mass transient,
  // the collapse of the hole left by the removed spheres, the contact springs that the new
  // engine starts from zero) before any sample counts.
  const long settle_in_steps = std::lround(c.settle_in_time / sc.dt);
  std::vector<double> wall_series, lag_i_series, lag_bed_series;
  for (long step = 0; step < settle_in_steps; ++step) {
    ctl.update(b, sc.dt);
    b.step();
    if ((step + 1) % 1000 == 0) {
      b.check(b.diagnostics());
      progress.update(sc.settle_time + sc.shear_time + b.time(), b.step_count());
    }
  }
  res.settle_in_time = b.time();
  const double t_start = b.time();
  long step = 0;
  for (; step < max_steps; ++step) {
    ctl.update(b, sc.dt);
    b.step();
    if ((step + 1) % sample_every == 0) {
      Vec3 xi, vi;
      particle_of_gid(b.state(), b.index_of_gid(), intruder_gid, xi, vi);
      t_series.push_back(b.time() - t_start);
      z_series.push_back(xi.z);
      wall_series.push_back(servo->height());
      if (z_series.size() % 10 == 0) {
        const ShellCounts sh = shell_counts(b.state(), b.geometry(0), intruder_gid, xi, r_i, c.shell * d + r_i);
        if (sh.neighbours > 0) ratio_series.push_back(static_cast<double>(sh.contacts) / sh.neighbours);
        // x lag behind the stabilising target gammadot z: the intruder's, and the bed's (bulk
        // slabs, the intruder taken out). Their difference is the intruder's slip through the
        // bed, which the stabilising force sets (slip ~ tau_s times the x force mismatch).
        Kokkos::deep_copy(acc, 0.0);
        b.accumulate_profiles(pspec, acc);
        Kokkos::deep_copy(acc_h, acc);
        const double lag_i = sc.gammadot * xi.z - vi.x;
        double mom = 0, mass = 0;
        for (int k = 0; k < nslab; ++k) {
          if (k * dz < sc.bulk_margin_d * d || (k + 1) * dz > servo->height() - sc.bulk_margin_d * d) continue;
          mom += sc.gammadot * acc_h(0, k, profile::MASS_Z) - acc_h(0, k, profile::MOM_X);
          mass += acc_h(0, k, profile::MASS);
          if (static_cast<int>(std::floor(xi.z / dz)) == k) {
            mom -= res.intruder_mass * lag_i;
            mass -= res.intruder_mass;
          }
        }
        lag_i_series.push_back(lag_i);
        lag_bed_series.push_back(mass > 0 ? mom / mass : 0);
      }
    }
    if ((step + 1) % 1000 == 0) {
      b.check(b.diagnostics());
      progress.update(sc.settle_time + sc.shear_time + b.time(), b.step_count());
    }
    if (c.tethered && (step + 1) % check_every == 0 && b.time() - t_start >= c.min_time && z_series.size() > 20) {
      evaluate();
      if (std::fabs(res.force) > 0 && res.force_err / std::fabs(res.force) < c.target_rel_error) {
        res.stop_reason = "target uncertainty reached";
        ++step;
        break;
      }
    }
  }
  progress.finish();
  res.measured_time = b.time() - t_start;
  res.samples = static_cast<long>(z_series.size());
  res.wall_s = progress.elapsed_s();
  if (c.tethered && z_series.size() > 4) evaluate();
  res.f_over_mg = res.force / m_i_g;
  res.f_over_mg_err = res.force_err / m_i_g;
  if (c.tethered && res.phi > 0) {
    res.f_over_buoyancy = res.force / (res.phi * buoyancy_scale);
    // relative errors of F and phi add in quadrature (independent measurements)
    const double rf = res.force != 0 ? res.force_err / std::fabs(res.force) : 0;
    const double rp = res.phi_err / res.phi;
    res.f_over_buoyancy_err = std::fabs(res.f_over_buoyancy) * std::sqrt(rf * rf + rp * rp);
  }
  if (!lag_i_series.empty()) {
    std::vector<double> slip(lag_i_series.size());
    for (std::size_t k = 0; k < slip.size(); ++k) slip[k] = lag_i_series[k] - lag_bed_series[k];
    const MeanError sm = zhang_mean(slip);
    res.slip = sm.mean;
    res.slip_err = sm.error;
    res.bed_lag = zhang_mean(lag_bed_series).mean;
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

  H5Output out(sc.output);
  out.attr("/", "segforce_version", kVersion);
  out.attr("/", "git_commit", kGitCommit);
  out.attr("/", "backend", ExecSpace::name());
  out.attr("/", "threads", static_cast<double>(concurrency()));
  for (const auto& [k, v] : resolved.resolved()) out.attr("/case", k, v);
  out.attr("/case", "dt", sc.dt, "s");
  out.attr("/case", "particles", static_cast<double>(res.particles));
  out.attr("/case", "box_length", c.length_d, "d");
  out.attr("/case", "box_width", c.width_d, "d");
  out.attr("/case", "box_rule", "length and width at least 3 R d");
  if (c.tethered) out.attr("/case", "spring_constant", k_sp, "N/m");
  out.dataset("/intruder/time", t_series, 1, "s");
  out.dataset("/intruder/z", z_series, 1, "m");
  out.dataset("/intruder/wall_height", wall_series, 1, "m");
  out.dataset("/intruder/contact_ratio", ratio_series, 1, "");
  out.dataset("/intruder/lag_intruder", lag_i_series, 1, "m/s");
  out.dataset("/intruder/lag_bed", lag_bed_series, 1, "m/s");
  const std::string g = "/results";
  out.attr(g, "mode", res.mode);
  out.attr(g, "stop_reason", res.stop_reason);
  out.attr(g, "z0", res.z0, "m");
  if (c.tethered) {
    out.attr(g, "z_eq", res.z_eq, "m");
    out.attr(g, "z_eq_err", res.z_eq_err, "m");
    out.attr(g, "z_eq_err_blocking", res.z_eq_err_blocking, "m");
    out.attr(g, "force", res.force, "N");
    out.attr(g, "force_err", res.force_err, "N");
    out.attr(g, "f_over_mg", res.f_over_mg);
    out.attr(g, "f_over_mg_err", res.f_over_mg_err);
    out.attr(g, "f_over_buoyancy", res.f_over_buoyancy);
    out.attr(g, "f_over_buoyancy_err", res.f_over_buoyancy_err);
  } else {
    out.attr(g, "mean_displacement", res.mean_displacement, "m");
    out.attr(g, "classification", res.classification);
  }
  out.attr(g, "phi", res.phi);
  out.attr(g, "phi_err", res.phi_err);
  out.attr(g, "phi_region", "bulk slabs at least numerics.bulk_margin from both walls, sheared bed before insertion");
  out.attr(g, "contact_ratio", res.contact_ratio);
  out.attr(g, "contact_ratio_err", res.contact_ratio_err);
  out.attr(g, "bed_lag", res.bed_lag, "m/s");
  out.attr(g, "slip", res.slip, "m/s");
  out.attr(g, "slip_err", res.slip_err, "m/s");
  out.attr(g, "settle_in_time", res.settle_in_time, "s");
  out.attr(g, "measured_time", res.measured_time, "s");
  out.attr(g, "removed_spheres", static_cast<double>(res.removed_spheres));
  out.attr(g, "intruder_mass", res.intruder_mass, "kg");
  out.attr("/", "wall_time", res.wall_s, "s");
  out.attr("/", "status", "finished");
  out.commit();
  return res;
}

}  // namespace segforce
