// segforce command line: thin; each subcommand calls into host/.
#include "host/case/reader.hpp"
#include "host/cli/campaign_commands.hpp"
#include "host/io/h5.hpp"
#include "host/io/summary.hpp"
#include "host/run/kokkos_init.hpp"
#include "host/run/rheology.hpp"
#include "host/run/settle.hpp"
#include "host/run/intruder.hpp"
#include "host/run/kernel_profile.hpp"
#include "host/run/shear.hpp"
#include "host/run/stop.hpp"
#include "segforce/version.hpp"

#include <CLI/CLI.hpp>
#include <Kokkos_Core.hpp>

#include <cstdio>
#include <fstream>
#include <memory>
#include <sstream>

int main(int argc, char** argv) {
  CLI::App app{"segforce: DEM of sheared granular beds and the force on intruders"};
  app.require_subcommand(1);
  app.set_version_flag("--version", std::string(segforce::kVersion) + " (" + segforce::kGitCommit + ")");
  int threads = 0;
  app.add_option("--threads", threads, "CPU threads for the OpenMP backend (default: OMP_NUM_THREADS or all)");
  int device_id = -1;
  app.add_option("--device-id", device_id, "GPU to run on (Kokkos device id; one process per GPU)");
  bool profile = false;
  app.add_flag("--profile", profile,
               "print where the wall time went, per kernel (fenced: slower; not with campaign --gpus)");

  auto* run = app.add_subcommand("run", "run a case file (TOML)");
  std::string case_path, output;
  bool quiet = false;
  run->add_option("case", case_path, "case file")->required()->check(CLI::ExistingFile);
  run->add_option("-o,--output", output, "output HDF5 file (overrides run.output)");
  run->add_flag("-q,--quiet", quiet, "no progress line (on a terminal) or lines (to a log, every 60 s)");
  std::string restart;
  double stop_at = -1;
  run->add_option("--restart", restart, "continue from this checkpoint (same case; [output] may change)")
      ->check(CLI::ExistingFile);
  run->add_option("--stop-at", stop_at, "write a checkpoint at this simulated time (s) and stop, as on SIGTERM");
  // The command line's part of the [output] options.
  auto with_cli = [&](segforce::OutputOptions& o) {
    o.restart = restart;
    o.stop_at = stop_at;
  };

  auto* rheo = app.add_subcommand("rheology", "run a shear-cell case over a grid of P0 and gammadot; fit mu(I), phi(I)");
  std::string rheo_case, rheo_output;
  bool rheo_quiet = false;
  rheo->add_option("case", rheo_case, "case file with the shear-cell tables and [rheology]")
      ->required()
      ->check(CLI::ExistingFile);
  rheo->add_option("-o,--output", rheo_output, "output HDF5 table (overrides run.output)");
  rheo->add_flag("-q,--quiet", rheo_quiet, "no progress line (on a terminal) or lines (to a log, every 60 s)");

  auto* summary = app.add_subcommand("summary", "print the resolved case and the results of an output file");
  std::string summary_path;
  bool summary_json = false;
  summary->add_option("file", summary_path, "segforce HDF5 output (an unfinished NAME.part is found too)")->required();
  summary->add_flag("--json", summary_json, "one JSON object (keys: file, status, run, case, profiles, results)");

  segforce::CampaignCommands campaign(app);  // campaign, fit, predict, phase

  CLI11_PARSE(app, argc, argv);

  if (const int rc = campaign.run_analysis(); rc >= 0) return rc;  // no Kokkos needed
  // campaign --gpus: the parent only starts, watches and merges its workers, on no device.
  if (const int rc = campaign.run_workers(threads, device_id); rc >= 0) return rc;

  if (*summary) {  // no Kokkos needed
    try {
      const auto j = segforce::summarize(summary_path);
      if (summary_json) {
        std::printf("%s\n", j.dump(2).c_str());
      } else {
        std::printf("%s: %s\n", j["file"].get<std::string>().c_str(), j["status"].get<std::string>().c_str());
        for (const auto& [k, v] : j["results"].items()) std::printf("  %-32s %s\n", k.c_str(), v.dump().c_str());
      }
      return j["status"] == "finished" ? 0 : 4;
    } catch (const std::exception& e) {
      std::fprintf(stderr, "segforce: %s\n", e.what());
      return 3;
    }
  }

  Kokkos::ScopeGuard kokkos(segforce::kokkos_settings(threads, device_id));
  segforce::install_stop_handlers();
  // Declared after the guard: reported and removed before Kokkos finalises, on every return.
  struct ProfileReport {
    std::unique_ptr<segforce::KernelProfile> p;
    ~ProfileReport() {
      if (p) std::printf("%s", p->report().c_str());
    }
  } profile_report;
  if (profile) profile_report.p = std::make_unique<segforce::KernelProfile>();
  try {
    if (campaign.campaign_chosen()) {
      std::printf("segforce %s (%s), backend %s, %d threads\n", segforce::kVersion, segforce::kGitCommit,
                  segforce::ExecSpace::name(), segforce::concurrency());
      return campaign.run_campaign();
    }
    if (*rheo) {
      std::ifstream in(rheo_case);
      std::stringstream text;
      text << in.rdbuf();
      segforce::CaseReader reader = segforce::CaseReader::from_string(text.str(), rheo_case);
      std::printf("segforce %s (%s), backend %s, %d threads\n", segforce::kVersion, segforce::kGitCommit,
                  segforce::ExecSpace::name(), segforce::concurrency());
      segforce::RheologyCase c = segforce::read_rheology_case(reader, text.str());
      if (!rheo_output.empty()) c.output = rheo_output;
      if (rheo_quiet) c.base.progress = false;
      std::printf("case %s: rheology, %zu x %zu points, %ld spheres in %g x %g x %g d, dt = %.3g s\n",
                  rheo_case.c_str(), c.pressures.size(), c.shear_rates.size(), c.base.particles, c.base.length_d,
                  c.base.width_d, c.base.height_d, c.base.dt);
      const auto r = segforce::run_rheology(c, reader);
      std::printf("%s", segforce::rheology_report(r).c_str());
      return 0;
    }
    if (*run) {
      std::ifstream in(case_path);
      std::stringstream text;
      text << in.rdbuf();
      segforce::CaseReader reader = segforce::CaseReader::from_string(text.str(), case_path);
      std::printf("segforce %s (%s), backend %s, %d threads\n", segforce::kVersion, segforce::kGitCommit,
                  segforce::ExecSpace::name(), segforce::concurrency());
      if (reader.has_table("intruder")) {
        segforce::IntruderCase c = segforce::read_intruder_case(reader);
        if (!output.empty()) c.shear.output = output;
        if (quiet) c.shear.progress = false;
        with_cli(c.shear.files);
        std::printf("case %s: %s intruder R = %g, R_rho = %g in a %g x %g x %g d shear cell, P0 = %g Pa, "
                    "gammadot = %g 1/s\n", case_path.c_str(), c.tethered ? "tethered" : "untethered", c.size_ratio,
                    c.density_ratio, c.length_d, c.width_d, c.shear.height_d, c.shear.pressure, c.shear.gammadot);
        const auto r = segforce::run_intruder(c, reader);
        std::printf("done: %ld particles, %.2f s measured (%s), %.1f s wall\n", r.particles, r.measured_time,
                    r.stop_reason.c_str(), r.wall_s);
        if (c.tethered) {
          std::printf("  z_eq - z0                %.4f +- %.4f d (blocking: +- %.4f d)\n", (r.z_eq - r.z0) / c.shear.bed.d,
                      r.z_eq_err / c.shear.bed.d, r.z_eq_err_blocking / c.shear.bed.d);
          std::printf("  F / (m_i g)              %.3f +- %.3f\n", r.f_over_mg, r.f_over_mg_err);
          std::printf("  F / (phi rho g V_i)      %.3f +- %.3f   (phi = %.4f +- %.4f)\n", r.f_over_buoyancy,
                      r.f_over_buoyancy_err, r.phi, r.phi_err);
        } else {
          std::printf("  mean displacement        %.3f d -> %s\n", r.mean_displacement / c.shear.bed.d,
                      r.classification.c_str());
        }
        std::printf("  <N_c / N_n>              %.3f +- %.3f\n", r.contact_ratio, r.contact_ratio_err);
        std::printf("  x slip through the bed   %.4f +- %.4f m/s (bed lag behind gammadot z: %.4f m/s)\n", r.slip,
                    r.slip_err, r.bed_lag);
        std::printf("result written to %s\n", c.shear.output.c_str());
        return 0;
      }
      if (reader.has_table("shear")) {
        segforce::ShearCase c = segforce::read_shear_case(reader);
        if (!output.empty()) c.output = output;
        if (quiet) c.progress = false;
        with_cli(c.files);
        std::printf("case %s: shear cell, %ld spheres in %g x %g x %g d, P0 = %g Pa, gammadot = %g 1/s, dt = %.3g s\n",
                    case_path.c_str(), c.particles, c.length_d, c.width_d, c.height_d, c.pressure, c.gammadot, c.dt);
        const auto r = segforce::run_shear(c, reader);
        std::printf("done: %ld steps, %.1f s wall, %.3g particle-steps/s\n", r.steps, r.wall_s,
                    r.steps * static_cast<double>(r.particles) / r.wall_s);
        std::printf("  steady from              %.3f s (averages from %.3f s)\n", r.steady_from,
                    c.settle_time + 0.5 * c.shear_time);
        std::printf("  wall force / (P0 L W)    %.4f\n", r.mean_wall_force_ratio);
        std::printf("  gap between walls        %.2f d\n", r.mean_gap / c.bed.d);
        std::printf("  bulk du/dz / gammadot    %.4f (R^2 %.5f)\n", r.velocity_slope, r.velocity_r2);
        std::printf("  bulk packing fraction    %.4f\n", r.bulk_phi);
        std::printf("  bulk mu, I               %.4f, %.4f\n", r.bulk_mu, r.bulk_inertial);
        std::printf("  mean stabilising force   %.4f of the bed weight\n", r.stabilising_mean);
        std::printf("result written to %s\n", c.output.c_str());
        return 0;
      }
      segforce::SettleCase c = segforce::read_settle_case(reader);
      if (!output.empty()) c.output = output;
      if (quiet) c.progress = false;
      with_cli(c.files);
      std::printf("case %s: settling %ld spheres (d = %g m) in %g x %g d, dt = %.3g s\n", case_path.c_str(),
                  c.particles, c.bed.d, c.length_d, c.width_d, c.dt);
      const auto r = segforce::run_settle(c, text.str(), &reader);
      std::printf("%s after %.3f s simulated (%ld steps, %.1f s wall, %.3g particle-steps/s)\n",
                  r.settled ? "settled" : "time limit reached", r.time, r.steps, r.wall_s,
                  r.steps * static_cast<double>(r.particles) / r.wall_s);
      std::printf("  bulk packing fraction   %.4f\n", r.packing_fraction);
      std::printf("  contacts per particle   %.3f\n", r.contacts_per_particle);
      std::printf("  floor load / weight     %.4f (mean of the last %ld samples)\n", r.floor_load_ratio, r.floor_load_samples);
      std::printf("  bed height              %.2f d\n", r.bed_height / c.bed.d);
      std::printf("result written to %s\n", c.output.c_str());
    }
  } catch (const segforce::RunInterrupted& e) {
    std::fprintf(stderr, "segforce: %s\n", e.what());
    if (*run && !e.checkpoint.empty())
      std::fprintf(stderr, "continue with: segforce run %s --restart %s\n", case_path.c_str(), e.checkpoint.c_str());
    return segforce::kExitInterrupted;
  } catch (const segforce::CaseError& e) {
    std::fprintf(stderr, "segforce: case error: %s\n", e.what());
    return 2;
  } catch (const segforce::IoError& e) {
    std::fprintf(stderr, "segforce: output error: %s\n", e.what());
    return 3;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "segforce: error: %s\n", e.what());
    return 1;
  }
  return 0;
}
