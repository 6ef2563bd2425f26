#include "host/run/intruder.hpp"

#include "host/run/kernel_profile.hpp"

#include "host/io/run_info.hpp"
#include "host/run/stop.hpp"
#include "kernels/intruder_stats.hpp"
#include "segforce/version.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <map>
#include <memory>
#include <optional>
#include <random>
#include <stdexcept>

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
  c.repack_below = r.number("intruder", "repack_below", 0.9, "of the engine's spheres", Range::closed(0, 1));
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

// Bulk packing fraction of one profile sample of system s (slabs bulk_margin from both walls).
double bulk_phi(const ProfileHostView& h, index_t s, double dz, double area, double z_top, double margin) {
  double sum = 0;
  int n = 0;
  for (int k = 0; k < static_cast<int>(h.extent(1)); ++k) {
    const double a = k * dz, b = a + dz;
    if (a < margin || b > z_top - margin) continue;
    sum += h(s, k, profile::VOLUME) / (area * dz);
    ++n;
  }
  return n ? sum / n : 0;
}

// Engine checks (overlap, finiteness, lost particles) of system s alone, then the lid check
// (lid_crossing, z_lid the lid's height): the message of its failure, or empty. The other
// systems' diagnostics are replaced by harmless ones.
std::string check_system(const Engine& e, const std::vector<Diagnostics>& d, index_t s, double z_lid) {
  std::vector<Diagnostics> one(d.size());
  one[s] = d[s];
  try {
    e.check(one);
  } catch (const std::exception& ex) {
    return ex.what();
  }
  return lid_crossing(d[s].z_max_mobile, z_lid, e.step_count(), static_cast<long>(s));
}

// Phases without checkpoint hooks (a campaign's batches): a stop request (SIGINT, SIGTERM) ends
// the batch without a result; a campaign resumes from its finished member files.
void stop_if_requested(double t) {
  if (stop_requested())
    throw RunInterrupted("stopped by signal " + std::to_string(stop_signal()) + " at t = " + std::to_string(t) +
                             " s; a campaign batch keeps no checkpoint, so its unfinished members wrote no result "
                             "(the campaign continues from its finished members when run again)",
                         "", t);
}

// A bed's cell as phase A builds it (its own random stream from bed.seed).
ShearCell bed_cell(const ShearCase& sc) {
  std::mt19937_64 rng(static_cast<std::uint64_t>(sc.seed));
  return build_shear_cell(sc, rng);
}

bool same_material(const Material& a, const Material& b) {
  return a.youngs_modulus == b.youngs_modulus && a.poisson_ratio == b.poisson_ratio &&
         a.restitution == b.restitution && a.friction == b.friction;
}

// Phase B of one member: the bed with the intruder replacing the bed spheres it overlaps.
SystemSpec insert_intruder(const IntruderCase& c, const ShearedBed& bed, int material, IntruderResult& res) {
  const ShearCase& sc = c.shear;
  const double d = sc.bed.d;
  const double r_i = 0.5 * c.size_ratio * d;
  const double rho_i = c.density_ratio * sc.bed.density;
  res.intruder_volume = 4.0 / 3.0 * M_PI * r_i * r_i * r_i;
  res.intruder_mass = rho_i * res.intruder_volume;
  res.z0 = 0.5 * bed.z_wall;
  const Vec3 centre(0.5 * sc.bed.length, 0.5 * sc.bed.width, res.z0);
  SystemSpec spec = bed.cell.spec;
  spec.particles.clear();
  for (const ParticleSpec& p : bed.state) {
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
  intr.material = material;
  intr.flags = static_cast<std::uint8_t>(FLAG_INTRUDER | (c.tethered ? FLAG_TETHERED : FLAG_NONE));
  spec.particles.push_back(intr);  // last: its gid is the system's first gid + size - 1
  res.particles = static_cast<long>(spec.particles.size());
  return spec;
}

// Every field of a result, once, for the checkpoint of a measurement (`k` prefixes the names).
template <class A>
void result_fields(A& a, const std::string& k, IntruderResult& r) {
  a(k + "mode", r.mode);
  a(k + "stop_reason", r.stop_reason);
  a(k + "intruder_mass", r.intruder_mass);
  a(k + "intruder_volume", r.intruder_volume);
  a(k + "z0", r.z0);
  a(k + "settle_in_time", r.settle_in_time);
  a(k + "measured_time", r.measured_time);
  a(k + "removed_spheres", r.removed_spheres);
  a(k + "samples", r.samples);
  a(k + "z_eq", r.z_eq);
  a(k + "z_eq_err", r.z_eq_err);
  a(k + "z_eq_err_blocking", r.z_eq_err_blocking);
  a(k + "force", r.force);
  a(k + "force_err", r.force_err);
  a(k + "f_over_mg", r.f_over_mg);
  a(k + "f_over_mg_err", r.f_over_mg_err);
  a(k + "f_over_buoyancy", r.f_over_buoyancy);
  a(k + "f_over_buoyancy_err", r.f_over_buoyancy_err);
  a(k + "phi", r.phi);
  a(k + "phi_err", r.phi_err);
  a(k + "contact_ratio", r.contact_ratio);
  a(k + "contact_ratio_err", r.contact_ratio_err);
  a(k + "bed_lag", r.bed_lag);
  a(k + "slip", r.slip);
  a(k + "slip_err", r.slip_err);
  a(k + "mean_displacement", r.mean_displacement);
  a(k + "classification", r.classification);
  a(k + "wall_s", r.wall_s);
  a(k + "particles", r.particles);
  a(k + "error", r.error);
}

// What phase A carries between steps besides the engine and its step count: the driver fields of
// its checkpoint, each listed once in fields().
struct BedsProgress {
  explicit BedsProgress(std::size_t beds) : phi_samples(beds), errors(beds) {}
  std::vector<double> controller;                // Controller::state
  std::vector<std::vector<double>> phi_samples;  // per bed, bulk packing fraction per profile sample
  std::vector<std::string> errors;               // per bed: why its system failed (empty: it did not)

  template <class A>
  void fields(A& a) {
    a("beds.controller", controller);
    for (std::size_t s = 0; s < phi_samples.size(); ++s) {
      a("beds." + std::to_string(s) + ".phi_samples", phi_samples[s]);
      a("beds." + std::to_string(s) + ".error", errors[s]);
    }
  }
};

// One member's measurement state in phase B.
struct Measurement {
  const IntruderCase* c = nullptr;
  IntruderResult res;
  IntruderSeries series;
  gid_t gid = 0;  // the intruder
  double k_sp = 0, m_i_g = 0, r_i = 0;
  long sample_every = 1, max_steps = 0, check_every = 1;
  long settle_steps = 0;                 // settle-in after insertion, before samples count
  double t_start = 0;                    // s, engine time at the end of the settle-in
  const ServoWallTerm* servo = nullptr;  // the member's lid
  bool active = true;

  // Whether the member takes a sample after `step` (its height; every 10th also its shell counts
  // and the bed's lag); steps count from the start of phase B.
  bool samples_after(long step) const {
    const long local = step - settle_steps;  // steps since the settle-in ended
    return active && local >= 0 && (local + 1) % sample_every == 0;
  }
  bool next_sample_has_shells() const { return (series.z.size() + 1) % 10 == 0; }

  // What changes while the member is measured (the rest follows from its case): for checkpoints.
  template <class A>
  void fields(A& a, const std::string& k) {
    a(k + "active", active);
    a(k + "t_start", t_start);
    a(k + "series.time", series.time);
    a(k + "series.z", series.z);
    a(k + "series.contact_ratio", series.contact_ratio);
    a(k + "series.wall_height", series.wall_height);
    a(k + "series.lag_intruder", series.lag_intruder);
    a(k + "series.lag_bed", series.lag_bed);
    result_fields(a, k + "result.", res);
  }

  // z_eq, F and their errors from the height series so far.
  void evaluate() {
    const MeanError z = zhang_mean(series.z);
    const MeanError zb = blocking_mean(series.z);
    res.z_eq = z.mean;
    res.z_eq_err = z.error;
    res.z_eq_err_blocking = zb.error;
    res.force = k_sp * (res.z_eq - res.z0) + m_i_g;
    res.force_err = k_sp * res.z_eq_err;
  }

  // The results once the measurement has ended.
  void finish(double measured_time, double wall_s) {
    active = false;
    res.measured_time = measured_time;
    res.samples = static_cast<long>(series.z.size());
    res.wall_s = wall_s;
    if (c->tethered && series.z.size() > 4) evaluate();
    res.f_over_mg = res.force / m_i_g;
    res.f_over_mg_err = res.force_err / m_i_g;
    const ShearCase& sc = c->shear;
    const double buoyancy_scale = sc.bed.density * sc.g * res.intruder_volume;  // rho g V_i (phi applied here)
    if (!series.lag_intruder.empty()) {
      std::vector<double> slip(series.lag_intruder.size());
      for (std::size_t k = 0; k < slip.size(); ++k) slip[k] = series.lag_intruder[k] - series.lag_bed[k];
      const MeanError sm = zhang_mean(slip);
      res.slip = sm.mean;
      res.slip_err = sm.error;
      res.bed_lag = zhang_mean(series.lag_bed).mean;
    }
    if (c->tethered && res.phi > 0) {
      res.f_over_buoyancy = res.force / (res.phi * buoyancy_scale);
      // relative errors of F and phi add in quadrature (independent measurements)
      const double rf = res.force != 0 ? res.force_err / std::fabs(res.force) : 0;
      const double rp = res.phi_err / res.phi;
      res.f_over_buoyancy_err = std::fabs(res.f_over_buoyancy) * std::sqrt(rf * rf + rp * rp);
    }
    const MeanError cr = blocking_mean(series.contact_ratio);
    res.contact_ratio = cr.mean;
    res.contact_ratio_err = cr.error;
    if (!c->tethered) {
      double s = 0;
      for (double z : series.z) s += z - res.z0;
      res.mean_displacement = series.z.empty() ? 0 : s / series.z.size();
      const double thr = c->neutral_threshold * sc.bed.d;
      res.classification = res.mean_displacement > thr ? "rise" : (res.mean_displacement < -thr ? "sink" : "neutral");
      res.stop_reason = "time limit";
    }
  }
};

}  // namespace

void pace_skins(std::vector<SystemSpec>& specs, const EngineConfig& config, const std::vector<double>& speeds,
                double speed_exponent) {
  if (!speeds.empty() && speeds.size() != specs.size())
    throw std::invalid_argument("pace_skins: " + std::to_string(speeds.size()) + " speeds for " +
                                std::to_string(specs.size()) + " systems");
  const auto dt_of = [&](std::size_t s) { return specs[s].dt > 0 ? specs[s].dt : config.dt; };
  const bool by_speed = !speeds.empty() && speed_exponent > 0 &&
                        std::all_of(speeds.begin(), speeds.end(), [](double u) { return u > 0; });
  const auto pace_of = [&](std::size_t s) { return by_speed ? dt_of(s) * std::pow(speeds[s], speed_exponent) : dt_of(s); };
  struct Pace {
    long spheres = 0;
    std::size_t first = 0;  // a system of this pace
  };
  std::map<double, Pace> paces;
  for (std::size_t s = 0; s < specs.size(); ++s)
    paces.try_emplace(pace_of(s), Pace{0, s}).first->second.spheres += static_cast<long>(specs[s].particles.size());
  if (paces.size() < 2) return;
  std::size_t ref = 0;
  long most = -1;
  for (const auto& [p, c] : paces)
    if (c.spheres > most) {  // ties: the smaller pace (std::map is ascending)
      most = c.spheres;
      ref = c.first;
    }
  for (std::size_t s = 0; s < specs.size(); ++s) {
    SystemSpec& sp = specs[s];
    // dt's ratio times the speeds' (exactly 1 for the reference's speed): the same bits as dt alone
    // wherever the speed is the reference's
    const double ratio = (dt_of(s) / dt_of(ref)) * (by_speed ? std::pow(speeds[s] / speeds[ref], speed_exponent) : 1.0);
    const double want = config.skin * ratio;  // exact for the reference pace
    // Larger only, and only as far as the engine's checks allow (a box that just holds an
    // intruder and its periodic image). A system of a smaller pace keeps the case's skin: a smaller
    // one would make it rebuild about as often as the reference, and its own pace with the case's
    // skin is slower (bench/RESULTS.md, "Skins that follow the time step", 2026-12-24).
    sp.skin = want <= config.skin ? config.skin
                                  : std::max(config.skin, std::min(want, largest_skin(sp, config.large_ratio)));
  }
}

bool can_share_measurement(const ShearCase& a, const ShearCase& b) {
  return a.skin_d * a.bed.d == b.skin_d * b.bed.d && a.force_scheme == b.force_scheme &&
         a.sheared_frame == b.sheared_frame && a.skin_follows_dt == b.skin_follows_dt &&
         a.skin_speed_exponent == b.skin_speed_exponent && a.overlap_stop == b.overlap_stop &&
         same_material(a.material, b.material);
}

bool can_share_engine(const ShearCase& a, const ShearCase& b) {
  const auto steps = [](double t, double dt) { return std::lround(t / dt); };
  return can_share_measurement(a, b) && a.dt == b.dt &&
         steps(a.settle_time, a.dt) == steps(b.settle_time, b.dt) &&
         steps(a.shear_time, a.dt) == steps(b.shear_time, b.dt) &&
         std::max(1L, steps(a.profile_interval, a.dt)) == std::max(1L, steps(b.profile_interval, b.dt));
}

std::vector<ShearedBed> shear_beds(const std::vector<ShearCase>& beds, Progress& progress, const PhaseHooks& hooks,
                                   long* rebuilds) {
  if (beds.empty()) return {};
  const ProfileRegion region("segforce::shear_beds (phase A)");
  const ShearCase& s0 = beds.front();
  for (const ShearCase& sc : beds)
    if (!can_share_engine(s0, sc))
      throw std::invalid_argument("shear_beds: beds with different dt, skin, material or phase lengths in one engine");
  const index_t S = static_cast<index_t>(beds.size());
  const Checkpoint* restart = hooks.restart;
  std::vector<ShearedBed> out(S);
  std::vector<SystemSpec> specs;
  for (index_t s = 0; s < S; ++s) {
    out[s].cell = bed_cell(beds[s]);
    if (s == 0) std::fputs(short_loading_warning(beds[s], out[s].cell).c_str(), stderr);  // the beds share settle_time
    specs.push_back(out[s].cell.spec);
    // A restart continues with the checkpoint's particles (the pour is then only the box).
    if (restart) specs.back().particles = particles_of(restart->engine, s);
  }
  // Beds of several lid speeds (a campaign's phase-A group, --batch-speed-ratio): the engine's
  // skins follow them as phase B's do (pace_skins; the beds share dt). Not with hooks: a run that
  // checkpoints keeps the case's skin. The beds' own specs (out[s].cell) keep theirs.
  const bool has_hooks = restart || hooks.start || hooks.after_step || hooks.finish;
  if (s0.skin_follows_dt && !has_hooks) {
    std::vector<double> speeds;
    for (const ShearCase& sc : beds) speeds.push_back(lid_speed(sc));
    pace_skins(specs, engine_config(s0), speeds, s0.skin_speed_exponent);
  }
  Engine a(engine_config(s0), MaterialTable({s0.material}), specs);
  const double dt = s0.dt;
  const long n_settle = std::lround(s0.settle_time / dt), n_shear = std::lround(s0.shear_time / dt);
  // Loading: gravity and the servo lid; from step n_settle on the lid moves at gammadot H and the
  // stabilising force is on.
  std::vector<ServoWallTerm*> servo(S);
  const auto bed_controller = [&](bool shearing, const std::vector<double>& z, const std::vector<double>& vz) {
    Controller ctl;
    for (index_t s = 0; s < S; ++s) {
      const ShearRamp ramp = shearing ? shear_ramp(beds[s]) : ShearRamp{};
      auto term =
          std::make_unique<ServoWallTerm>(servo_params(beds[s], out[s].cell.wall_mass, shearing, ramp), z[s], vz[s]);
      servo[s] = term.get();
      add_cell_terms(ctl, s, beds[s], shearing, std::move(term), ramp);
    }
    return ctl;
  };
  const auto lid_state = [&](bool velocity) {
    std::vector<double> v(S);
    for (index_t s = 0; s < S; ++s) v[s] = velocity ? servo[s]->velocity() : servo[s]->height();
    return v;
  };
  BedsProgress p(S);
  Controller ctl;
  if (restart) {
    StateReader read(restart->driver);
    p.fields(read);
    a.restore(restart->engine);
    ctl = bed_controller(a.step_count() >= n_settle, std::vector<double>(S), std::vector<double>(S));
    ctl.set_state(p.controller);
  } else {
    std::vector<double> z(S);
    for (index_t s = 0; s < S; ++s) z[s] = out[s].cell.z_wall;
    ctl = bed_controller(false, z, std::vector<double>(S));
    if (hooks.start) hooks.start(a);
  }
  progress.begin_engine(static_cast<long>(a.state().size()), a.step_count());
  const auto save = [&](DriverState& ds) {
    p.controller = ctl.state();
    StateWriter write(ds);
    p.fields(write);
  };
  const long prof_every = std::max(1L, std::lround(s0.profile_interval / dt));
  int nslab = 1;
  Kokkos::View<ProfileSpec*, MemSpace> pspec("segforce::intruder::pspec", S);
  auto ph = Kokkos::create_mirror_view(pspec);
  for (index_t s = 0; s < S; ++s) {
    const double dz = beds[s].slab_d * beds[s].bed.d;
    nslab = std::max(nslab, static_cast<int>(std::ceil((beds[s].height_d + 2) * beds[s].bed.d / dz)));
    ph(s).z0 = 0;
    ph(s).dz = dz;
  }
  Kokkos::deep_copy(pspec, ph);
  ProfileView acc("segforce::intruder::acc", S, nslab, profile::NCOL);
  auto acc_h = Kokkos::create_mirror_view(acc);
  ProfileView acc_scratch;  // accumulate_profiles' per-chunk rows, kept between samples
  const long rebuilds_at_start = a.rebuild_count();  // the constructor's build, or the checkpoint's count
  for (long step = a.step_count(); step < n_settle + n_shear; ++step) {
    if (step == n_settle) ctl = bed_controller(true, lid_state(false), lid_state(true));  // the shear starts
    ctl.update(a);
    a.step();
    if (step >= n_settle + n_shear / 2 && (step + 1) % prof_every == 0) {
      Kokkos::deep_copy(acc, 0.0);
      a.accumulate_profiles(pspec, acc, acc_scratch);
      Kokkos::deep_copy(acc_h, acc);
      for (index_t s = 0; s < S; ++s) {
        const ShearCase& sc = beds[s];
        p.phi_samples[s].push_back(bulk_phi(acc_h, s, ph(s).dz, sc.bed.length * sc.bed.width, servo[s]->height(),
                                            sc.bulk_margin_d * sc.bed.d));
      }
    }
    if ((step + 1) % 1000 == 0) {
      const auto diag = a.diagnostics();
      for (index_t s = 0; s < S; ++s)
        if (p.errors[s].empty()) p.errors[s] = check_system(a, diag, s, servo[s]->height());
      progress.update(a.time(), a.step_count());
      if (!hooks.after_step) stop_if_requested(a.time());
    }
    if (hooks.after_step) hooks.after_step(a, a.step_count(), a.time(), save);
  }
  if (rebuilds) *rebuilds = a.rebuild_count() - rebuilds_at_start;  // steps that rebuilt, as phase B counts them
  const EngineState saved = a.save();  // host copy, gid order, for the beds' particle specs
  for (index_t s = 0; s < S; ++s) {
    out[s].error = p.errors[s];
    if (!out[s].error.empty()) continue;
    out[s].z_wall = servo[s]->height();
    out[s].vz_wall = servo[s]->velocity();
    out[s].state = particles_of(saved, s);
    out[s].phi = blocking_mean(p.phi_samples[s]);
  }
  return out;
}

std::vector<IntruderResult> measure_intruders(const std::vector<const IntruderCase*>& cases,
                                              const std::vector<const ShearedBed*>& beds, Progress& progress,
                                              const IntruderDone& done, const PhaseHooks& hooks,
                                              PhaseBStats* stats) {
  const ProfileRegion region("segforce::measure_intruders (phase B)");
  const std::size_t S = cases.size();
  const Checkpoint* restart = hooks.restart;
  const auto member_key = [](std::size_t k) { return "intruders." + std::to_string(k) + "."; };
  if (S == 0) return {};
  if (beds.size() != S) throw std::invalid_argument("measure_intruders: one bed per case");
  const ShearCase& s0 = cases.front()->shear;
  // Materials: the bed's, then one per distinct intruder friction.
  std::vector<Material> materials = {s0.material};
  std::vector<int> material_of(S);
  const bool has_hooks = restart || hooks.after_step || hooks.finish;
  for (std::size_t k = 0; k < S; ++k) {
    if (!can_share_measurement(s0, cases[k]->shear))
      throw std::invalid_argument(
          "measure_intruders: cases with different skin, force scheme, frame, skin rule (skin_follows_dt, "
          "skin_speed_exponent), overlap stop or bed material");
    // The run's clock (PhaseHooks) counts phase A's steps and phase B's of one time step.
    if (has_hooks && !can_share_engine(s0, cases[k]->shear))
      throw std::invalid_argument(
          "measure_intruders: a run with checkpoints needs one time step and the same phase-A steps for all its members");
    Material m = cases[k]->shear.material;
    m.friction = cases[k]->friction;
    std::size_t j = 1;
    while (j < materials.size() && !same_material(materials[j], m)) ++j;
    if (j == materials.size()) materials.push_back(m);
    material_of[k] = static_cast<int>(j);
  }
  if (materials.size() > static_cast<std::size_t>(kMaxMaterials))
    throw std::invalid_argument("measure_intruders: " + std::to_string(materials.size() - 1) +
                                " distinct intruder frictions in one engine: at most " +
                                std::to_string(kMaxMaterials - 1));

  std::vector<Measurement> m(S);
  std::vector<SystemSpec> specs;
  std::vector<index_t> system_of(S, -1);  // engine system of member k (-1: failed bed, or repacked away)
  std::vector<double> speeds;              // per system: its lid's speed (lid_speed), m/s
  Controller ctl;
  gid_t first_gid = 0;
  for (std::size_t k = 0; k < S; ++k) {
    Measurement& mk = m[k];
    const IntruderCase& c = *cases[k];
    const ShearCase& sc = c.shear;
    mk.c = &c;
    mk.res.mode = c.tethered ? "tethered" : "untethered";
    mk.res.stop_reason = "time limit";
    if (!beds[k]->error.empty()) {
      mk.res.error = beds[k]->error;
      mk.active = false;
      if (done) done(k, mk.res, mk.series);
      continue;
    }
    const index_t s = static_cast<index_t>(specs.size());
    if (restart) {  // the measurement so far (z0 and the masses included) and the particles
      StateReader read(restart->driver);
      mk.fields(read, member_key(k));
      specs.push_back(beds[k]->cell.spec);
      specs.back().particles = particles_of(restart->engine, s);
    } else {
      mk.res.phi = beds[k]->phi.mean;
      mk.res.phi_err = beds[k]->phi.error;
      specs.push_back(insert_intruder(c, *beds[k], material_of[k], mk.res));
    }
    specs.back().dt = sc.dt;  // each member steps with its own bed's time step
    speeds.push_back(lid_speed(sc));
    system_of[k] = s;
    mk.gid = first_gid + static_cast<gid_t>(specs.back().particles.size() - 1);
    first_gid += static_cast<gid_t>(specs.back().particles.size());
    mk.r_i = 0.5 * c.size_ratio * sc.bed.d;
    mk.m_i_g = mk.res.intruder_mass * sc.g;
    mk.k_sp = c.spring * mk.m_i_g / sc.bed.d;
    auto servo = std::make_unique<ServoWallTerm>(servo_params(sc, beds[k]->cell.wall_mass, true), beds[k]->z_wall,
                                                 beds[k]->vz_wall);
    mk.servo = servo.get();
    add_cell_terms(ctl, s, sc, true, std::move(servo));  // the bed is sheared already: no ramp
    if (c.tethered) ctl.add(s, std::make_unique<TetherTerm>(mk.k_sp, mk.res.z0));
    mk.sample_every = std::max(1L, std::lround(c.sample_interval / sc.dt));
    mk.max_steps = std::lround(c.measure_time / sc.dt);
    // Settle-in: the intruder, its spring and the bed around it relax (the spring-mass
    // transient, the collapse of the hole left by the removed spheres, the contact springs that
    // the new engine starts from zero) before any sample counts.
    mk.settle_steps = std::lround(c.settle_in_time / sc.dt);
    mk.res.settle_in_time = mk.settle_steps * sc.dt;
    mk.check_every = std::max(mk.sample_every, std::lround(0.25 / sc.dt));
  }
  std::vector<IntruderResult> results(S);
  if (specs.empty()) {
    for (std::size_t k = 0; k < S; ++k) results[k] = m[k].res;
    return results;
  }
  // The lids' speeds, with the cases' exponent; not with hooks: a run that checkpoints keeps the
  // case's skin (its restart could otherwise meet other skins, were the exponent changed).
  if (s0.skin_follows_dt) pace_skins(specs, engine_config(s0), has_hooks ? std::vector<double>() : speeds,
                                     s0.skin_speed_exponent);
  // The engine is a pointer: it is rebuilt without the finished members' systems (repack below).
  std::unique_ptr<Engine> engine = std::make_unique<Engine>(engine_config(s0), MaterialTable(materials), specs);
  Engine* b = engine.get();
  // The run's clock (PhaseHooks): phase A's steps and time, then phase B's.
  const double t_phase_a = s0.settle_time + s0.shear_time;
  const long n_phase_a = std::lround(s0.settle_time / s0.dt) + std::lround(s0.shear_time / s0.dt);
  // The progress line's clock: the time of the member that runs the most steps (members of
  // other time steps are at other times after the same steps), so that it ends with the run.
  double clock_dt = s0.dt;
  long most_steps = -1;
  for (const Measurement& mk : m)
    if (mk.active && mk.settle_steps + mk.max_steps > most_steps) {
      most_steps = mk.settle_steps + mk.max_steps;
      clock_dt = mk.c->shear.dt;
    }
  const auto clock = [&]() { return t_phase_a + b->step_count() * clock_dt; };
  if (restart) {
    StateReader read(restart->driver);
    std::vector<double> controller;
    read("intruders.controller", controller);
    b->restore(restart->engine);
    ctl.set_state(controller);
  } else {
    for (std::size_t k = 0; k < S; ++k)
      if (system_of[k] >= 0) m[k].t_start = b->time(system_of[k]) + m[k].settle_steps * cases[k]->shear.dt;
  }
  progress.begin_engine(static_cast<long>(b->state().size()), b->step_count());
  const auto save = [&](DriverState& ds) {
    StateWriter write(ds);
    write("intruders.controller", ctl.state());
    for (std::size_t k = 0; k < S; ++k)
      if (beds[k]->error.empty()) m[k].fields(write, member_key(k));
  };
  const auto end_member = [&](std::size_t k) {
    m[k].finish(std::max(0.0, b->time(system_of[k]) - m[k].t_start), progress.elapsed_s());
    if (done) done(k, m[k].res, m[k].series);
  };
  // Members that had finished (or failed) before the checkpoint get their results again.
  if (restart)
    for (std::size_t k = 0; k < S; ++k)
      if (beds[k]->error.empty() && !m[k].active && done) done(k, m[k].res, m[k].series);
  const auto has_system = [&](std::size_t k) { return beds[k]->error.empty() && system_of[k] >= 0; };
  // Slab profiles of every system, for the bed's x lag next to the intruder's.
  int nslab = 1;
  for (std::size_t k = 0; k < S; ++k) {
    if (!m[k].active) continue;
    const ShearCase& sc = cases[k]->shear;
    nslab = std::max(nslab, static_cast<int>(std::ceil((sc.height_d + 2) * sc.bed.d / (sc.slab_d * sc.bed.d))));
  }
  // The per-system reads (slab profiles; the intruders of all systems are read together: one
  // kernel and one copy per sample step, kernels/intruder_stats.hpp, whichever members sample).
  // Made once per engine: again after a repack.
  Kokkos::View<ProfileSpec*, MemSpace> pspec;
  decltype(Kokkos::create_mirror_view(pspec)) ph;
  ProfileView acc, acc_scratch;  // acc_scratch: accumulate_profiles' per-chunk rows, kept between samples
  decltype(Kokkos::create_mirror_view(acc)) acc_h;
  std::unique_ptr<IntruderProbes> probes;
  const auto make_reads = [&]() {
    const index_t nsys = b->nsystems();
    pspec = Kokkos::View<ProfileSpec*, MemSpace>("segforce::intruder::pspec_b", nsys);
    ph = Kokkos::create_mirror_view(pspec);
    std::vector<ProbeTarget> targets(nsys);
    for (std::size_t k = 0; k < S; ++k) {
      if (!has_system(k)) continue;
      const Measurement& mk = m[k];
      const index_t sys = system_of[k];
      targets[sys] = ProbeTarget{mk.gid, mk.r_i, mk.c->shell * mk.c->shear.bed.d + mk.r_i};
      if (!mk.active) continue;
      ph(sys).z0 = 0;
      ph(sys).dz = cases[k]->shear.slab_d * cases[k]->shear.bed.d;
    }
    Kokkos::deep_copy(pspec, ph);
    acc = ProfileView("segforce::intruder::acc_b", nsys, nslab, profile::NCOL);
    acc_h = Kokkos::create_mirror_view(acc);
    acc_scratch = ProfileView();
    probes = std::make_unique<IntruderProbes>(targets);
  };
  make_reads();
  long max_steps = 0;
  for (const Measurement& mk : m) max_steps = std::max(max_steps, mk.active ? mk.settle_steps + mk.max_steps : 0);
  std::size_t active = 0;
  for (const Measurement& mk : m) active += mk.active ? 1 : 0;

  // Repack: once the running members' systems hold fewer than repack_below of the engine's
  // spheres, the engine is rebuilt with those systems only (saved, cut to them by systems_of,
  // restored), so that finished members stop costing steps. No system's trajectory depends on
  // the others of its engine, so the results do not change by one bit (IntruderBatch tests).
  // Not on a run with checkpoints (hooks): a checkpoint holds the whole batch's engine.
  // specs[s] stays the engine's system s (its particles: the sizes and the gid ranges).
  const double repack_below = cases.front()->repack_below;
  const bool may_repack = repack_below > 0 && !restart && !hooks.after_step && !hooks.finish;
  const auto repack = [&]() {
    const EngineState saved = b->save();
    const index_t nsys = b->nsystems();
    std::vector<char> keep_flag(static_cast<std::size_t>(nsys), 0);
    for (std::size_t k = 0; k < S; ++k)
      if (has_system(k) && m[k].active) keep_flag[system_of[k]] = 1;
    std::vector<index_t> keep, new_index(static_cast<std::size_t>(nsys), -1);
    std::vector<gid_t> first_gid_old(static_cast<std::size_t>(nsys), 0), first_gid_new(static_cast<std::size_t>(nsys), 0);
    gid_t g_old = 0, g_new = 0;
    for (index_t s = 0; s < nsys; ++s) {
      first_gid_old[s] = g_old;
      g_old += static_cast<gid_t>(specs[s].particles.size());
      if (!keep_flag[s]) continue;
      new_index[s] = static_cast<index_t>(keep.size());
      keep.push_back(s);
      first_gid_new[s] = g_new;
      g_new += static_cast<gid_t>(specs[s].particles.size());
    }
    const EngineState cut = systems_of(saved, keep);
    std::vector<SystemSpec> kept_specs;
    for (std::size_t j = 0; j < keep.size(); ++j) {
      SystemSpec spec = std::move(specs[keep[j]]);
      spec.particles = particles_of(cut, static_cast<index_t>(j));
      spec.control = cut.controls[j];
      kept_specs.push_back(std::move(spec));
    }
    engine.reset();  // the old engine's device memory goes before the new one's is taken
    engine = std::make_unique<Engine>(engine_config(s0), MaterialTable(materials), kept_specs);
    engine->restore(cut);
    b = engine.get();
    progress.begin_engine(static_cast<long>(b->state().size()), b->step_count());
    ctl.renumber_systems(new_index);
    for (std::size_t k = 0; k < S; ++k) {
      if (!has_system(k)) continue;
      const index_t s = system_of[k];
      if (new_index[s] < 0) {
        system_of[k] = -1;
        m[k].servo = nullptr;  // its term went with its system
        continue;
      }
      m[k].gid = m[k].gid - first_gid_old[s] + first_gid_new[s];
      system_of[k] = new_index[s];
    }
    specs = std::move(kept_specs);
    make_reads();
    if (stats) ++stats->repacks;
  };
  for (long step = b->step_count(); step < max_steps && active > 0; ++step) {
    ctl.update(*b);
    const long rebuilds_before = b->rebuild_count();
    b->step();
    if (stats) {
      ++stats->steps;
      if (b->rebuild_count() != rebuilds_before) ++stats->rebuilds;
      stats->particle_steps += static_cast<double>(b->state().size());
    }
    bool sample_now = false, shells_now = false;
    for (const Measurement& mk : m) {
      if (!mk.samples_after(step)) continue;
      sample_now = true;
      shells_now = shells_now || mk.next_sample_has_shells();
    }
    if (sample_now) probes->read(b->state(), b->index_of_gid(), b->geometries(), shells_now);
    bool profiles_now = false;  // profiles of this step computed (once for all members)
    for (std::size_t k = 0; k < S; ++k) {
      Measurement& mk = m[k];
      if (!mk.samples_after(step)) continue;
      const index_t sys = static_cast<index_t>(system_of[k]);
      const Vec3 xi = probes->position(sys), vi = probes->velocity(sys);
      mk.series.time.push_back(b->time(sys) - mk.t_start);
      mk.series.z.push_back(xi.z);
      mk.series.wall_height.push_back(mk.servo->height());
      if (mk.series.z.size() % 10 == 0) {
        const ShearCase& sc = mk.c->shear;
        const double d = sc.bed.d;
        const ShellCounts sh = probes->shell(sys);
        if (sh.neighbours > 0) mk.series.contact_ratio.push_back(static_cast<double>(sh.contacts) / sh.neighbours);
        // x lag behind the stabilising target gammadot z: the intruder's, and the bed's (bulk
        // slabs, the intruder taken out). Their difference is the intruder's slip through the
        // bed, which the stabilising force sets (slip ~ tau_s times the x force mismatch).
        if (!profiles_now) {
          Kokkos::deep_copy(acc, 0.0);
          b->accumulate_profiles(pspec, acc, acc_scratch);
          Kokkos::deep_copy(acc_h, acc);
          profiles_now = true;
        }
        const double dz = ph(sys).dz;
        const double lag_i = sc.gammadot * xi.z - vi.x;
        double mom = 0, mass = 0;
        for (int j = 0; j < nslab; ++j) {
          if (j * dz < sc.bulk_margin_d * d || (j + 1) * dz > mk.servo->height() - sc.bulk_margin_d * d) continue;
          mom += sc.gammadot * acc_h(sys, j, profile::MASS_Z) - acc_h(sys, j, profile::MOM_X);
          mass += acc_h(sys, j, profile::MASS);
          if (static_cast<int>(std::floor(xi.z / dz)) == j) {
            mom -= mk.res.intruder_mass * lag_i;
            mass -= mk.res.intruder_mass;
          }
        }
        mk.series.lag_intruder.push_back(lag_i);
        mk.series.lag_bed.push_back(mass > 0 ? mom / mass : 0);
      }
    }
    if ((step + 1) % 1000 == 0) {
      const auto diag = b->diagnostics();
      for (std::size_t k = 0; k < S; ++k) {
        if (!m[k].active) continue;
        // an active member's system and lid are still in the engine (repack drops only ended ones)
        const std::string err = check_system(*b, diag, static_cast<index_t>(system_of[k]), m[k].servo->height());
        if (err.empty()) continue;
        m[k].res.error = err;
        end_member(k);
        --active;
      }
      progress.update(clock(), b->step_count());
      if (!hooks.after_step) stop_if_requested(clock());
    }
    for (std::size_t k = 0; k < S; ++k) {
      Measurement& mk = m[k];
      if (!mk.active) continue;
      const long local = step - mk.settle_steps;
      if (local < 0) continue;
      bool stop = local + 1 >= mk.max_steps;
      if (mk.c->tethered && (local + 1) % mk.check_every == 0 && b->time(system_of[k]) - mk.t_start >= mk.c->min_time &&
          mk.series.z.size() > 20) {
        mk.evaluate();
        if (std::fabs(mk.res.force) > 0 && mk.res.force_err / std::fabs(mk.res.force) < mk.c->target_rel_error) {
          mk.res.stop_reason = "target uncertainty reached";
          stop = true;
        }
      }
      if (stop) {
        end_member(k);
        --active;
      }
    }
    if (may_repack && active > 0) {
      long running = 0;
      for (std::size_t k = 0; k < S; ++k)
        if (has_system(k) && m[k].active) running += static_cast<long>(specs[system_of[k]].particles.size());
      if (running < repack_below * static_cast<double>(b->state().size())) repack();
    }
    if (hooks.after_step) hooks.after_step(*b, n_phase_a + b->step_count(), t_phase_a + b->time(), save);
  }
  if (hooks.finish) hooks.finish(*b, n_phase_a + b->step_count(), t_phase_a + b->time(), save);
  for (std::size_t k = 0; k < S; ++k) results[k] = m[k].res;
  return results;
}

namespace {

// The intruder's part of a result file: derived case values, the series and the results.
void write_intruder_results(H5Output& out, const IntruderCase& c, const IntruderResult& res,
                            const IntruderSeries& series) {
  const ShearCase& sc = c.shear;
  const double k_sp = c.spring * (res.intruder_mass * sc.g) / sc.bed.d;  // as in measure_intruders
  out.attr("/case", "dt", sc.dt, "s");
  out.attr("/case", "particles", static_cast<double>(res.particles));
  out.attr("/case", "box_length", c.length_d, "d");
  out.attr("/case", "box_width", c.width_d, "d");
  out.attr("/case", "box_rule", "length and width at least 3 R d");
  if (c.tethered) out.attr("/case", "spring_constant", k_sp, "N/m");
  out.dataset("/intruder/time", series.time, 1, "s");
  out.dataset("/intruder/z", series.z, 1, "m");
  out.dataset("/intruder/wall_height", series.wall_height, 1, "m");
  out.dataset("/intruder/contact_ratio", series.contact_ratio, 1, "");
  out.dataset("/intruder/lag_intruder", series.lag_intruder, 1, "m/s");
  out.dataset("/intruder/lag_bed", series.lag_bed, 1, "m/s");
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
}

}  // namespace

IntruderResult run_intruder(const IntruderCase& c, const CaseReader& resolved) {
  const ShearCase& sc = c.shear;
  RunFiles files("intruder", sc.output, sc.files, resolved, sc.dt);
  const std::optional<Checkpoint> restart = files.take_restart();
  // The phase the run is in: "beds" (A: loading and shearing the bed) or "intruders" (B).
  std::string phase = "beds";
  if (restart) {
    StateReader read(restart->driver);
    read("phase", phase);
    if (phase != "beds" && phase != "intruders")
      throw IoError(sc.files.restart + ": unknown intruder phase \"" + phase + "\" (damaged checkpoint)");
  }
  const auto with_phase = [&phase](const PhaseHooks::Save& save) {
    return [&phase, save](DriverState& ds) {
      StateWriter write(ds);
      write("phase", phase);
      save(ds);
    };
  };
  PhaseHooks hooks;
  hooks.start = [&](const Engine& e) { files.start(e, 0, e.time()); };
  hooks.after_step = [&](const Engine& e, long step, double time, const PhaseHooks::Save& save) {
    files.after_step(e, step, time, with_phase(save));
  };
  Progress progress(sc.settle_time + sc.shear_time + c.settle_in_time + c.measure_time, sc.particles, sc.progress);
  std::vector<ShearedBed> beds(1);
  if (phase == "beds") {
    PhaseHooks a = hooks;
    a.restart = restart ? &*restart : nullptr;
    beds = shear_beds({sc}, progress, a);
    if (!beds[0].error.empty()) throw std::runtime_error(beds[0].error);
  } else {
    beds[0].cell = bed_cell(sc);  // the box and walls; the rest comes from the checkpoint
  }
  PhaseHooks b = hooks;
  b.restart = restart && phase == "intruders" ? &*restart : nullptr;
  phase = "intruders";
  IntruderResult res;
  IntruderSeries series;
  b.finish = [&](const Engine& e, long step, double time, const PhaseHooks::Save& save) {
    progress.finish();
    if (!res.error.empty()) throw std::runtime_error(res.error);
    res.wall_s = files.wall_s();
    write_intruder_results(files.result(), c, res, series);
    files.finish(e, step, time, with_phase(save));
  };
  measure_intruders(
      {&c}, {&beds[0]}, progress,
      [&](std::size_t, const IntruderResult& r, const IntruderSeries& s) {
        res = r;
        series = s;
      },
      b);
  return res;
}

void write_intruder_output(const IntruderCase& c, const IntruderResult& res, const IntruderSeries& series,
                           const CaseReader& resolved, const std::function<void(H5Output&)>& extra) {
  H5Output out(c.shear.output);
  // Run metadata of docs/output-format.md. The file is written at the end, so "started" is the
  // end less the run's wall time; campaign members keep no checkpoint (and so never restart).
  write_run_info(out, "segforce-result", "intruder");
  out.attr("/", "started", utc_text(std::time(nullptr) - static_cast<std::time_t>(std::lround(res.wall_s))));
  out.attr("/", "checkpoint", "");
  out.attr("/", "restarts", 0.0);
  for (const auto& [k, v] : resolved.resolved()) out.attr("/case", k, v);
  write_intruder_results(out, c, res, series);
  if (extra) extra(out);
  out.attr("/", "wall_time", res.wall_s, "s");
  out.attr("/", "finished", utc_now());
  out.attr("/", "status", "finished");
  out.commit();
}

}  // namespace segforce
