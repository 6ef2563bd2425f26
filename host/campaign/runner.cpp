#include "host/campaign/runner.hpp"

#include "host/io/summary.hpp"
#include "host/run/kokkos_init.hpp"
#include "host/run/stop.hpp"
#include "kernels/types.hpp"
#include "segforce/version.hpp"

#include <algorithm>
#include <chrono>
#include <csignal>
#include <cmath>
#include <filesystem>
#include <limits>
#include <map>
#include <set>

namespace segforce {

namespace {

namespace fs = std::filesystem;

// What makes two beds the same run of phase A (everything of the shear case but names).
std::string bed_key(const ShearCase& s) {
  char buf[1024];
  std::snprintf(buf, sizeof buf,
                "%a %a %a %a %a %a %a %a|%a %a %a|%ld %ld|%a %a %a %a|%a %a %a %a %a %d|%a %a %a|%a %a %a %a|%a",
                s.settle_time, s.pour_speed, s.shear_time, s.profile_interval, s.bed.d, s.bed.polydispersity,
                s.bed.density, s.bed.wall_hole,
                s.length_d, s.width_d, s.height_d, s.seed, s.particles, s.material.youngs_modulus,
                s.material.poisson_ratio, s.material.restitution, s.material.friction, s.g, s.pressure, s.gammadot,
                s.tau_s, s.ramp_time, s.stabilise ? 1 : 0, s.wall_mass_factor, s.wall_damping_time, s.wall_max_speed,
                s.dt_fraction, s.skin_d, s.slab_d, s.bulk_margin_d, s.dt);
  return buf;
}

double nan() { return std::numeric_limits<double>::quiet_NaN(); }

// Inputs of member m into row r (every row has them, whatever its status).
void fill_inputs(ResultsTable& t, std::size_t r, const CampaignMember& m, const IntruderCase& c) {
  t.at(r, "index") = static_cast<double>(m.index);
  t.at(r, "group") = static_cast<double>(m.groups.front());
  t.at(r, "status") = kMemberPending;
  t.at(r, "tethered") = c.tethered ? 1 : 0;
  for (const char* k : {"R", "R_rho", "rho", "rho_i", "P0", "gammadot", "g", "mu_i", "seed"}) t.at(r, k) = m.values.at(k);
  t.at(r, "mu") = c.shear.material.friction;
  t.at(r, "d") = c.shear.bed.d;
  t.at(r, "box_length") = c.length_d;
  t.at(r, "box_width") = c.width_d;
  t.at(r, "height") = c.shear.height_d;
  t.at(r, "dt") = c.shear.dt;
  t.name[r] = m.name;
  t.label[r] = m.label;
  t.file[r] = m.file;
}

// Results of member m from its file into row r; returns the member's status.
int fill_results(ResultsTable& t, std::size_t r, const CampaignMember& m, const IntruderCase& c) {
  if (!fs::exists(m.file)) return kMemberPending;
  nlohmann::json j;
  try {
    j = summarize(m.file);
  } catch (const std::exception&) {
    return kMemberPending;  // unreadable: run again
  }
  const nlohmann::json& run = j["run"];
  if (run.value("campaign_member_key", "") != m.key) return kMemberPending;  // another member's file: overwritten
  if (run.value("status", "") == "failed") {
    t.at(r, "status") = kMemberFailed;
    t.message[r] = run.value("error", "failed");
    return kMemberFailed;
  }
  if (j["status"] != "finished") return kMemberPending;
  const nlohmann::json& res = j["results"];
  for (const char* k : {"z0", "z_eq", "z_eq_err", "z_eq_err_blocking", "force", "force_err", "intruder_mass",
                        "f_over_mg", "f_over_mg_err", "f_over_buoyancy", "f_over_buoyancy_err", "phi", "phi_err",
                        "contact_ratio", "contact_ratio_err", "measured_time", "mean_displacement"})
    t.at(r, k) = res.contains(k) && res[k].is_number() ? res[k].get<double>() : nan();
  t.at(r, "particles") = j["case"].value("particles", nan());
  t.at(r, "spring_constant") = j["case"].value("spring_constant", nan());
  t.at(r, "wall_time") = run.value("wall_time", nan());
  t.at(r, "batch") = run.value("campaign_batch", nan());
  t.at(r, "batch_members") = run.value("campaign_batch_members", nan());
  t.at(r, "batch_particles") = run.value("campaign_batch_particles", nan());
  t.stop_reason[r] = res.value("stop_reason", "");
  t.at(r, "target_reached") = t.stop_reason[r] == "target uncertainty reached" ? 1 : 0;
  const std::string cls = res.value("classification", "");
  t.at(r, "classification") = cls == "rise" ? 1 : (cls == "sink" ? -1 : (cls == "neutral" ? 0 : nan()));
  const ShearCase& s = c.shear;
  const double sigma_zz = s.pressure + t.at(r, "phi") * s.bed.density * s.g * t.at(r, "z0");
  t.at(r, "I") = sigma_zz > 0 ? s.gammadot * s.bed.d * std::sqrt(s.bed.density / sigma_zz) : nan();
  t.at(r, "status") = kMemberFinished;
  t.message[r].clear();
  return kMemberFinished;
}

void write_failure(const CampaignMember& m, const std::string& error, const std::string& campaign) {
  H5Output out(m.file);
  out.attr("/", "segforce_version", kVersion);
  out.attr("/", "git_commit", kGitCommit);
  out.attr("/", "campaign", campaign);
  out.attr("/", "campaign_member", static_cast<double>(m.index));
  out.attr("/", "campaign_member_key", m.key);
  out.attr("/", "error", error);
  out.attr("/", "status", "failed");
  out.commit();
}

struct Plan {
  std::vector<std::vector<std::size_t>> batches;  // member indices
  std::vector<double> lid_lo, lid_hi;             // per batch: slowest and fastest lid, m/s
};

// Lid speeds (lid_speed, host/run/shear.hpp): the neighbour list of a batched engine is rebuilt for
// all its systems whenever one needs it, and the spheres' departures from the lid's affine field
// grow with gammadot; the systems of faster lids get larger skins so as not to set that pace
// (pace_skins, numerics.skin_speed_exponent), and members whose lid speeds differ by more than the
// speed ratio go to different batches, which bounds those skins (bench/RESULTS.md, "Batches by lid
// speed", and session 21).

Plan plan_batches(const std::vector<std::size_t>& todo, const std::vector<IntruderCase>& cases, std::size_t max_members,
                  long max_particles, double speed_ratio) {
  std::vector<std::size_t> order = todo;
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    return bed_key(cases[a].shear) < bed_key(cases[b].shear);
  });
  Plan p;
  std::vector<long> particles;
  std::vector<std::set<double>> frictions;
  for (std::size_t m : order) {
    const long n = cases[m].shear.particles;
    const double u = lid_speed(cases[m].shear);
    std::size_t b = 0;
    for (; b < p.batches.size(); ++b) {
      const IntruderCase& first = cases[p.batches[b].front()];
      std::set<double> f = frictions[b];
      f.insert(cases[m].friction);
      const double lo = std::min(p.lid_lo[b], u), hi = std::max(p.lid_hi[b], u);
      // The relative 1e-12 keeps speeds exactly speed_ratio apart (gammadot 10 and 15, say)
      // together whatever the rounding of gammadot H; lids at rest (0 <= 0) batch together.
      const bool speeds_fit = hi <= lo * speed_ratio * (1 + 1e-12);
      if (can_share_measurement(first.shear, cases[m].shear) && p.batches[b].size() < max_members &&
          particles[b] + n <= max_particles && f.size() <= static_cast<std::size_t>(kMaxMaterials - 1) && speeds_fit)
        break;
    }
    if (b == p.batches.size()) {
      p.batches.emplace_back();
      particles.push_back(0);
      frictions.emplace_back();
      p.lid_lo.push_back(u);
      p.lid_hi.push_back(u);
    }
    p.batches[b].push_back(m);
    particles[b] += n;
    frictions[b].insert(cases[m].friction);
    p.lid_lo[b] = std::min(p.lid_lo[b], u);
    p.lid_hi[b] = std::max(p.lid_hi[b], u);
  }
  return p;
}

// The phase-A groups of a batch: its beds (bed_key order of first appearance) split into the
// sets that can share one phase-A engine (the same dt and phase steps: can_share_engine). Phase B
// then measures every member of the batch in one engine, each system with its own dt.
std::vector<std::vector<std::size_t>> phase_a_groups(const std::vector<ShearCase>& beds) {
  std::vector<std::vector<std::size_t>> groups;
  for (std::size_t k = 0; k < beds.size(); ++k) {
    std::size_t g = 0;
    while (g < groups.size() && !can_share_engine(beds[groups[g].front()], beds[k])) ++g;
    if (g == groups.size()) groups.emplace_back();
    groups[g].push_back(k);
  }
  return groups;
}

// The beds of a batch's members: one per distinct bed_key, in order of first appearance, and each
// member's bed.
std::vector<ShearCase> batch_beds(const std::vector<std::size_t>& ms, const std::vector<IntruderCase>& cases,
                                  std::vector<std::size_t>* bed_of) {
  std::vector<ShearCase> beds;
  std::map<std::string, std::size_t> bed_of_key;
  if (bed_of) bed_of->assign(ms.size(), 0);
  for (std::size_t k = 0; k < ms.size(); ++k) {
    const ShearCase& sc = cases[ms[k]].shear;
    const auto [it, fresh] = bed_of_key.emplace(bed_key(sc), beds.size());
    if (fresh) beds.push_back(sc);
    if (bed_of) (*bed_of)[k] = it->second;
  }
  return beds;
}

// "1.776e-05 s", or "1.123e-05 to 2.512e-05 s" for a batch of several time steps.
std::string dt_range(const std::vector<ShearCase>& beds) {
  double lo = beds.front().dt, hi = lo;
  for (const ShearCase& b : beds) lo = std::min(lo, b.dt), hi = std::max(hi, b.dt);
  char buf[64];
  if (lo == hi) std::snprintf(buf, sizeof buf, "%.4g s", lo);
  else std::snprintf(buf, sizeof buf, "%.4g to %.4g s", lo, hi);
  return buf;
}

std::string describe(const CampaignMember& m, const IntruderCase& c) {
  char buf[256];
  std::snprintf(buf, sizeof buf, "%s R = %g, R_rho = %g, P0 = %g Pa, gammadot = %g 1/s, g = %g, rho = %g, mu_i = %g, seed %.0f",
                c.tethered ? "tethered" : "untethered", m.values.at("R"), m.values.at("R_rho"), m.values.at("P0"),
                m.values.at("gammadot"), m.values.at("g"), m.values.at("rho"), m.values.at("mu_i"), m.values.at("seed"));
  return buf;
}

}  // namespace

std::string shard_table_path(const std::string& table, const Shard& shard) {
  if (shard.whole()) return table;
  std::string stem = table;
  if (stem.size() > 3 && stem.compare(stem.size() - 3, 3, ".h5") == 0) stem.resize(stem.size() - 3);
  return stem + ".shard-" + std::to_string(shard.k) + "-of-" + std::to_string(shard.n) + ".h5";
}

std::string campaign_table_path(const Campaign& c, const Shard& shard, const std::string& override_path) {
  if (!override_path.empty()) return override_path;
  return shard_table_path(c.output, shard);
}

namespace {

ResultsTable table_of(const Campaign& c, const Shard& shard, std::vector<IntruderCase>& cases,
                      std::vector<CaseReader>& readers) {
  ResultsTable t = ResultsTable::pending(c.members.size());
  t.campaign_name = c.name;
  t.campaign_key = c.key;
  t.campaign_file = c.path;
  t.shard = std::to_string(shard.k) + "/" + std::to_string(shard.n);
  t.description = c.description;
  for (const auto& f : c.figures) t.figures += (t.figures.empty() ? "" : ",") + f;
  cases.clear();
  readers.clear();
  readers.reserve(c.members.size());
  for (const CampaignMember& m : c.members) {
    readers.emplace_back(CaseReader::from_string("", m.name));
    cases.push_back(member_case(m, readers.back()));
    fill_inputs(t, m.index, m, cases.back());
    if (shard.holds(m.index)) fill_results(t, m.index, m, cases.back());
  }
  return t;
}

}  // namespace

std::size_t halving_cut(const std::vector<std::size_t>& bed) {
  const std::size_t n = bed.size();
  if (n < 2) return n;
  const std::size_t mid = n / 2;
  std::size_t cut = mid, best = n;
  for (std::size_t q = 1; q < n; ++q) {
    if (bed[q] == bed[q - 1]) continue;
    if (4 * q < n || 4 * q > 3 * n) continue;  // too uneven: the middle instead
    const std::size_t off = q > mid ? q - mid : mid - q;
    if (off < best) {
      best = off;
      cut = q;
    }
  }
  return cut;
}

ResultsTable collect_campaign(const Campaign& c, const Shard& shard) {
  std::vector<IntruderCase> cases;
  std::vector<CaseReader> readers;
  return table_of(c, shard, cases, readers);
}

CampaignRun run_campaign(const Campaign& c, const CampaignOptions& o) {
  const auto t0 = std::chrono::steady_clock::now();
  CampaignRun run;
  run.table_path = campaign_table_path(c, o.shard, o.output);
  std::vector<IntruderCase> cases;
  std::vector<CaseReader> readers;
  run.table = table_of(c, o.shard, cases, readers);
  ResultsTable& t = run.table;
  std::vector<std::size_t> todo;
  for (const CampaignMember& m : c.members) {
    if (!o.shard.holds(m.index)) continue;
    ++run.in_shard;
    if (static_cast<int>(t.at(m.index, "status")) == kMemberFinished) ++run.already_done;
    else todo.push_back(m.index);
  }
  const std::size_t max_members = o.max_members ? o.max_members : (host_backend() ? 16 : 512);
  const long max_particles = o.max_particles ? o.max_particles : (host_backend() ? 400000L : 20000000L);
  if (!(o.speed_ratio >= 1.0))
    throw CaseError("--batch-speed-ratio " + std::to_string(o.speed_ratio) +
                    ": must be at least 1 (the fastest lid of a batch over its slowest)");
  const Plan plan = plan_batches(todo, cases, max_members, max_particles, o.speed_ratio);
  std::fprintf(o.log, "campaign %s: %zu members, %zu in shard %d/%d, %zu done already, %zu to run in %zu batch%s "
                      "(at most %zu members, %ld spheres each)\n",
               c.name.c_str(), c.members.size(), run.in_shard, o.shard.k, o.shard.n, run.already_done, todo.size(),
               plan.batches.size(), plan.batches.size() == 1 ? "" : "es", max_members, max_particles);
  if (o.dry_run) {
    for (std::size_t b = 0; b < plan.batches.size(); ++b) {
      const std::vector<ShearCase> beds = batch_beds(plan.batches[b], cases, nullptr);
      long n = 0;
      for (std::size_t m : plan.batches[b]) n += cases[m].shear.particles;
      const auto groups = phase_a_groups(beds);
      std::fprintf(o.log, "batch %zu: %zu members on %zu beds, ~%ld spheres, dt = %s, lid %.3g-%.3g m/s\n", b + 1,
                   plan.batches[b].size(), beds.size(), n, dt_range(beds).c_str(), plan.lid_lo[b], plan.lid_hi[b]);
      if (groups.size() > 1)
        for (std::size_t g = 0; g < groups.size(); ++g)
          std::fprintf(o.log, "  phase A group %zu: %zu beds, dt = %.4g s\n", g + 1, groups[g].size(),
                       beds[groups[g].front()].dt);
      for (std::size_t m : plan.batches[b])
        std::fprintf(o.log, "  %s  %s  [%s]  dt = %.4g s  %g x %g x %g d\n", c.members[m].name.c_str(),
                     describe(c.members[m], cases[m]).c_str(), c.members[m].label.c_str(), cases[m].shear.dt,
                     cases[m].length_d, cases[m].width_d, cases[m].shear.height_d);
    }
    run.batches = plan.batches.size();
    return run;
  }
  fs::create_directories(c.member_dir);

  std::vector<bool> finished(c.members.size(), false);
  // Runs the members of one batch; on an error of the batch as a whole (not of one system) the
  // unfinished members are run again as two batches of half the size, and so on: a batch too
  // large for the device, or one member that sinks any batch it is in, is found in log2(members)
  // rounds while the others stay batched. A member that fails alone is recorded as failed.
  std::function<void(const std::vector<std::size_t>&, std::size_t)> run_batch = [&](const std::vector<std::size_t>& ms,
                                                                                    std::size_t batch_no) {
    std::vector<std::size_t> bed_of;
    const std::vector<ShearCase> bed_cases = batch_beds(ms, cases, &bed_of);
    const auto groups = phase_a_groups(bed_cases);
    long particles = 0;
    double t_end = 0, t_a = 0;
    for (std::size_t k = 0; k < ms.size(); ++k) {
      const IntruderCase& ic = cases[ms[k]];
      particles += ic.shear.particles;
      t_a = std::max(t_a, ic.shear.settle_time + ic.shear.shear_time);
      t_end = std::max(t_end, ic.shear.settle_time + ic.shear.shear_time + ic.settle_in_time + ic.measure_time);
    }
    std::fprintf(o.log, "batch %zu: %zu member%s on %zu bed%s, ~%ld spheres, dt = %s\n", batch_no, ms.size(),
                 ms.size() == 1 ? "" : "s", bed_cases.size(), bed_cases.size() == 1 ? "" : "s", particles,
                 dt_range(bed_cases).c_str());
    std::fflush(o.log);
    // The progress line's clock runs through the phase-A groups end to end, then phase B.
    Progress progress(t_end + static_cast<double>(groups.size() - 1) * t_a, particles, o.progress);
    long batch_particles = 0;
    try {
      if (o.test_fail_batches_over > 0 && ms.size() > o.test_fail_batches_over)
        throw std::runtime_error("test: a batch of more than " + std::to_string(o.test_fail_batches_over) +
                                 " members (CampaignOptions::test_fail_batches_over)");
      if (o.test_sink_member > 0 && std::find(ms.begin(), ms.end(), o.test_sink_member - 1) != ms.end())
        throw std::runtime_error("test: member " + std::to_string(o.test_sink_member - 1) +
                                 " sinks its batch (CampaignOptions::test_sink_member)");
      std::vector<ShearedBed> beds(bed_cases.size());
      for (std::size_t g = 0; g < groups.size(); ++g) {
        const auto ta = std::chrono::steady_clock::now();
        std::vector<ShearCase> group_cases;
        for (std::size_t k : groups[g]) group_cases.push_back(bed_cases[k]);
        long rebuilds_a = 0;
        progress.set_offset(static_cast<double>(g) * t_a);
        std::vector<ShearedBed> sheared = shear_beds(group_cases, progress, {}, &rebuilds_a);
        long bed_spheres = 0;
        for (const ShearedBed& b : sheared) bed_spheres += static_cast<long>(b.cell.spec.particles.size());
        const long steps_a = std::lround(group_cases[0].settle_time / group_cases[0].dt) +
                             std::lround(group_cases[0].shear_time / group_cases[0].dt);
        const double wall_a = std::chrono::duration<double>(std::chrono::steady_clock::now() - ta).count();
        run.particle_steps += static_cast<long long>(bed_spheres) * steps_a;
        std::string group;
        if (groups.size() > 1) {
          char buf[64];
          std::snprintf(buf, sizeof buf, " group %zu/%zu, dt = %.4g s,", g + 1, groups.size(), group_cases[0].dt);
          group = buf;
        }
        std::fprintf(o.log,
                     "  phase A (beds, no intruder):%s %zu systems, %ld spheres, %ld steps, %ld rebuilds, %.1f s, "
                     "%.3g particle-steps/s\n",
                     group.c_str(), sheared.size(), bed_spheres, steps_a, rebuilds_a, wall_a,
                     wall_a > 0 ? bed_spheres * double(steps_a) / wall_a : 0.0);
        std::fflush(o.log);
        for (std::size_t j = 0; j < groups[g].size(); ++j) beds[groups[g][j]] = std::move(sheared[j]);
      }
      progress.set_offset(static_cast<double>(groups.size() - 1) * t_a);
      const auto tb = std::chrono::steady_clock::now();
      std::vector<const IntruderCase*> cp;
      std::vector<const ShearedBed*> bp;
      for (std::size_t k = 0; k < ms.size(); ++k) {
        cp.push_back(&cases[ms[k]]);
        bp.push_back(&beds[bed_of[k]]);
        batch_particles += static_cast<long>(beds[bed_of[k]].state.size()) + 1;
      }
      const auto done = [&](std::size_t k, const IntruderResult& res, const IntruderSeries& series) {
        const std::size_t mi = ms[k];
        const CampaignMember& m = c.members[mi];
        if (!res.error.empty()) {
          write_failure(m, res.error, c.name);
          ++run.failed;
          std::fprintf(o.log, "  %s failed: %s\n", m.name.c_str(), res.error.c_str());
        } else {
          write_intruder_output(cases[mi], res, series, readers[mi], [&](H5Output& out) {
            out.attr("/", "campaign", c.name);
            out.attr("/", "campaign_member", static_cast<double>(m.index));
            out.attr("/", "campaign_member_key", m.key);
            out.attr("/", "campaign_batch", static_cast<double>(batch_no));
            out.attr("/", "campaign_batch_members", static_cast<double>(ms.size()));
            out.attr("/", "campaign_batch_particles", static_cast<double>(batch_particles));
          });
          ++run.ran;
          if (res.mode == "tethered")
            std::fprintf(o.log, "  %s: F/(m_i g) = %.3f +- %.3f, F/(phi rho g V_i) = %.3f +- %.3f (%s, %.2f s)\n",
                         m.name.c_str(), res.f_over_mg, res.f_over_mg_err, res.f_over_buoyancy, res.f_over_buoyancy_err,
                         res.stop_reason.c_str(), res.measured_time);
          else
            std::fprintf(o.log, "  %s: mean displacement %.2f d -> %s (%.2f s)\n", m.name.c_str(),
                         res.mean_displacement / cases[mi].shear.bed.d, res.classification.c_str(), res.measured_time);
        }
        std::fflush(o.log);
        fill_results(t, mi, m, cases[mi]);
        // Only now: a member whose file or row was not written (an exception above) is unfinished,
        // and runs again with the rest of its batch.
        finished[mi] = true;
        if (o.test_die_after > 0 && run.ran == o.test_die_after) {
          std::fprintf(o.log, "  test: SEGFORCE_TEST_WORKER_DIE_AFTER=%zu reached, killing this process\n", run.ran);
          std::fflush(nullptr);
          std::raise(SIGKILL);
        }
      };
      PhaseBStats stats_b;
      const std::vector<IntruderResult> results = measure_intruders(cp, bp, progress, done, {}, &stats_b);
      (void)results;
      const double wall_b = std::chrono::duration<double>(std::chrono::steady_clock::now() - tb).count();
      run.particle_steps += static_cast<long long>(stats_b.particle_steps);
      progress.finish();
      std::fprintf(o.log,
                   "  phase B (intruders): %zu systems, %ld spheres, %ld steps, %ld rebuilds, %d repack%s, %.1f s, "
                   "%.3g particle-steps/s\n",
                   ms.size(), batch_particles, stats_b.steps, stats_b.rebuilds, stats_b.repacks,
                   stats_b.repacks == 1 ? "" : "s", wall_b,
                   wall_b > 0 ? stats_b.particle_steps / wall_b : 0.0);
      std::fflush(o.log);
    } catch (const IoError&) {
      throw;  // an unwritable folder or full disk stops the campaign
    } catch (const RunInterrupted&) {
      throw;  // SIGINT / SIGTERM: finished member files stay, the rest runs when the campaign is run again
    } catch (const std::exception& e) {
      progress.finish();
      // The unfinished members, those of one bed next to each other (in bed order, stable).
      std::vector<std::pair<std::size_t, std::size_t>> rest_beds;  // (bed, member)
      for (std::size_t k = 0; k < ms.size(); ++k)
        if (!finished[ms[k]]) rest_beds.emplace_back(bed_of[k], ms[k]);
      std::stable_sort(rest_beds.begin(), rest_beds.end(),
                       [](const auto& a, const auto& b) { return a.first < b.first; });
      std::vector<std::size_t> rest, rest_bed;
      for (const auto& [bed, mi] : rest_beds) {
        rest.push_back(mi);
        rest_bed.push_back(bed);
      }
      if (ms.size() > 1 && !rest.empty()) {
        const std::size_t cut = halving_cut(rest_bed);
        const std::vector<std::size_t> first(rest.begin(), rest.begin() + static_cast<std::ptrdiff_t>(cut));
        const std::vector<std::size_t> second(rest.begin() + static_cast<std::ptrdiff_t>(cut), rest.end());
        if (second.empty())
          std::fprintf(o.log, "  batch %zu stopped (%s): its 1 unfinished member runs again alone\n", batch_no, e.what());
        else
          std::fprintf(o.log, "  batch %zu stopped (%s): its %zu unfinished members run again as batches of %zu and %zu\n",
                       batch_no, e.what(), rest.size(), first.size(), second.size());
        std::fflush(o.log);
        run_batch(first, batch_no);
        if (!second.empty()) run_batch(second, batch_no);
      } else if (!rest.empty()) {
        const CampaignMember& m = c.members[rest.front()];
        write_failure(m, e.what(), c.name);
        fill_results(t, m.index, m, cases[m.index]);
        finished[m.index] = true;
        ++run.failed;
        std::fprintf(o.log, "  %s failed: %s\n", m.name.c_str(), e.what());
      }
    }
  };
  for (std::size_t b = 0; b < plan.batches.size(); ++b) {
    run_batch(plan.batches[b], b + 1);
    ++run.batches;
    write_results_table(t, run.table_path);  // after every batch: the table shows the progress
  }
  if (plan.batches.empty()) write_results_table(t, run.table_path);
  run.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return run;
}

std::string slurm_script(const Campaign& c, int shards, const std::string& exe) {
  const std::string file = fs::absolute(c.path).string();
  const std::string n = std::to_string(shards);
  std::string parts;
  for (int k = 1; k <= shards; ++k) parts += " " + campaign_table_path(c, Shard{k, shards});
  std::string s;
  s += "#!/bin/bash\n";
  s += "# Campaign " + c.name + " (" + std::to_string(c.members.size()) + " members) as a Slurm job array of " + n +
       " tasks,\n";
  s += "# one GPU each; every task runs one disjoint shard (segforce campaign --shard K/" + n + ").\n";
  s += "# Submit from the folder the campaign's paths are relative to, then merge when all are done:\n";
  s += "#   jid=$(sbatch --parsable THIS_SCRIPT)\n";
  s += "#   sbatch --dependency=afterany:$jid --wrap \"" + exe + " campaign " + file + " --merge" + parts + "\"\n";
  s += "# A task that was cut off resumes where it stopped when resubmitted (finished members are kept).\n";
  s += "#SBATCH --job-name=segforce-" + c.name + "\n";
  s += "#SBATCH --array=1-" + n + "\n";
  s += "#SBATCH --ntasks=1\n";
  s += "#SBATCH --cpus-per-task=4\n";
  s += "#SBATCH --gpus-per-task=1\n";
  s += "#SBATCH --time=12:00:00\n";
  s += "#SBATCH --output=segforce-" + c.name + "-%A_%a.out\n";
  s += "set -euo pipefail\n";
  s += "SEGFORCE=${SEGFORCE:-" + exe + "}\n";
  s += "# Slurm exposes the task's GPU as device 0 (CUDA_VISIBLE_DEVICES).\n";
  s += "# Without -q each task's output file gets a progress line with its ETA every minute.\n";
  s += "\"$SEGFORCE\" --device-id 0 campaign " + file + " --shard \"${SLURM_ARRAY_TASK_ID}/" + n + "\"\n";
  return s;
}

}  // namespace segforce
