#include "host/cli/campaign_commands.hpp"

#include "host/campaign/analysis.hpp"
#include "host/campaign/runner.hpp"
#include "host/campaign/workers.hpp"
#include "host/io/format.hpp"
#include "host/io/h5.hpp"
#include "host/run/kokkos_init.hpp"
#include "host/run/stop.hpp"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <limits>
#include <stdexcept>
#include <string>
#include <thread>
#include <unistd.h>

namespace segforce {

namespace {

std::vector<ResultsTable> read_tables(const std::vector<std::string>& paths) {
  std::vector<ResultsTable> t;
  for (const auto& p : paths) t.push_back(read_results_table(p));
  return t;
}

std::string self_exe() {
  std::error_code ec;
  const auto p = std::filesystem::read_symlink("/proc/self/exe", ec);
  return ec ? std::string("segforce") : p.string();
}

std::string figure_command(const std::string& table, const std::vector<std::string>& figures, const std::string& fit) {
  std::string s = "python3 plots/paper_figures.py " + table;
  if (!fit.empty()) s += " --fit " + fit;
  if (!figures.empty()) {
    s += " --fig";
    for (const auto& f : figures) s += " " + f;
  }
  return s;
}

// Worker processes of one host backend: they share its cores, so more than a few are pointless;
// the bound only catches typos.
constexpr int kMaxHostWorkers = 64;
constexpr int kMaxWorkersPerDevice = 8;

// A command-line value that is not allowed (exit status 2, like a bad case file).
struct UsageError : std::invalid_argument {
  using std::invalid_argument::invalid_argument;
};

// A double in the fewest significant digits (15 to 17) that read back as the same number
// (std::to_string keeps 6 decimals).
std::string shortest_exact(double x) {
  char buf[40];
  for (int digits = 15; digits <= 17; ++digits) {
    std::snprintf(buf, sizeof buf, "%.*g", digits, x);
    if (std::strtod(buf, nullptr) == x) break;
  }
  return buf;
}

// --gpus all|N: the number of worker processes.
int parse_gpus(const std::string& text) {
  const bool host = host_backend();
  const int visible = host ? 1 : visible_device_count();
  const int most = host ? kMaxHostWorkers : visible;
  const std::string allowed =
      host ? "all or a whole number from 1 to " + std::to_string(most) +
                 " (worker processes; on this CPU backend they share the cores, and all means 1)"
           : "all or a whole number from 1 to " + std::to_string(most) + " (the devices visible here)";
  if (!host && visible < 1)
    throw UsageError("--gpus " + text + ": no device is visible (CUDA_VISIBLE_DEVICES / HIP_VISIBLE_DEVICES?)");
  if (text == "all") return host ? 1 : visible;
  const bool digits = !text.empty() && text.size() <= 6 && text.find_first_not_of("0123456789") == std::string::npos;
  const int n = digits ? std::stoi(text) : 0;
  if (n < 1 || n > most) throw UsageError("--gpus " + text + ": expected " + allowed);
  return n;
}

// The threads the process would have: --threads, else OMP_NUM_THREADS (its first level), else the cores.
int total_threads(int threads) {
  if (threads > 0) return threads;
  if (const char* e = std::getenv("OMP_NUM_THREADS")) {
    const int n = std::atoi(e);
    if (n > 0) return n;
  }
  return std::max(1u, std::thread::hardware_concurrency());
}

}  // namespace

CampaignCommands::CampaignCommands(CLI::App& app) {
  campaign_ = app.add_subcommand("campaign", "run a campaign file: every member, batched, resumable (docs/campaigns.md)");
  campaign_->add_option("file", file_, "campaign file (TOML: [campaign], [[sweep]] blocks, the base case)")
      ->required()
      ->check(CLI::ExistingFile);
  shard_opt_ = campaign_->add_option("--shard", shard_,
                                     "run the K-th of N disjoint parts (round robin over the members), e.g. 2/8");
  gpus_opt_ = campaign_->add_option("--gpus", gpus_,
                                    "run on N devices of this host, one worker process each (shards 1/N..N/N; K "
                                    "each with --workers-per-gpu K), then merge; all: every visible device (1 on a "
                                    "CPU backend)");
  campaign_->add_option("--worker-retries", worker_retries_,
                        "with --gpus: restarts of a worker that dies before its shard is given up (default 3)");
  campaign_->add_option("--workers-per-gpu", workers_per_device_,
                        "with --gpus: worker processes sharing each device (1-8, default 1); more than 1 pays "
                        "only under an NVIDIA MPS daemon (docs/campaigns.md)");
  campaign_->add_option("--batch", batch_, "at most this many members per batched engine (1: one by one)");
  campaign_->add_option("--batch-particles", batch_particles_, "at most this many spheres per batched engine");
  campaign_->add_option("--batch-speed-ratio", batch_speed_ratio_,
                        "per batch, the fastest lid (gammadot H) over the slowest is at most this (>= 1; default 4)")
      ->check(CLI::Validator(
          [](std::string& v) {
            double x = 0;
            try {
              std::size_t used = 0;
              x = std::stod(v, &used);
              if (used != v.size()) x = 0;
            } catch (const std::exception&) {
            }
            // CLI11 puts "--batch-speed-ratio: " in front of the message
            return x >= 1.0 && std::isfinite(x) ? std::string() : "expected a number >= 1, got " + v;
          },
          "RATIO>=1"));
  campaign_->add_option("-o,--output", output_, "results table (default: campaign.output, .shard-K-of-N for a shard)");
  campaign_->add_flag("--dry-run", dry_run_, "list the members and the batches, run nothing");
  campaign_->add_flag("--collect", collect_, "write the table from the member files only, run nothing");
  campaign_->add_option("--slurm", slurm_, "print a Slurm job-array script of N shards (one GPU each), run nothing");
  campaign_->add_option("--merge", merge_, "merge these shard tables into the campaign's table, run nothing");
  campaign_->add_flag("-q,--quiet", quiet_, "no progress line (on a terminal) or lines (to a log, every 60 s)");

  fit_ = app.add_subcommand("fit", "fit f(R) to F/(phi rho g V_i) of campaign results tables");
  fit_->add_option("tables", tables_, "results tables (segforce campaign)")->required()->check(CLI::ExistingFile);
  fit_->add_option("-o,--output", fit_output_, "fit file (default: the first table without .h5, plus _fit.h5)");
  fit_->add_flag("--all-friction", all_friction_, "include intruders whose friction differs from the bed's");
  fit_->add_option("--fix", fix_, "hold parameters at values, e.g. --fix R2=2.94 (names c1, c2, R1, R2)");
  fit_->add_flag("--json", json_, "print the result as one JSON object");

  predict_ = app.add_subcommand("predict", "rise or sink for a size ratio R and density ratio R_rho");
  predict_->add_option("R", R_, "size ratio d_i / d")->required()->check(CLI::PositiveNumber);
  predict_->add_option("R_rho", R_rho_, "density ratio rho_i / rho")->required()->check(CLI::PositiveNumber);
  predict_->add_option("--fit", fit_file_, "fit file of segforce fit (default: the paper's f(R) and phi = 0.55)")
      ->check(CLI::ExistingFile);
  predict_->add_option("--phi", phi_, "packing fraction (default: the fit file's, or 0.55)");

  phase_ = app.add_subcommand("phase", "phase diagram: untethered outcomes against the neutral curve R_rho = phi f(R)");
  phase_->add_option("tables", tables_, "results tables with untethered members")->required()->check(CLI::ExistingFile);
  phase_->add_option("--fit", fit_file_, "fit file (default: the paper's f(R) and phi = 0.55)")->check(CLI::ExistingFile);
  phase_->add_option("--phi", phi_, "packing fraction (default: the fit file's, or 0.55)");
}

int CampaignCommands::run_analysis() const {
  try {
    if (*fit_) {
      std::vector<double> fixed(4, std::numeric_limits<double>::quiet_NaN());
      for (const std::string& fx : fix_) {
        const auto eq = fx.find('=');
        const std::string name = fx.substr(0, eq);
        const char* names[] = {"c1", "c2", "R1", "R2"};
        int k = 0;
        while (k < 4 && name != names[k]) ++k;
        char* end = nullptr;
        const double v = eq == std::string::npos ? 0 : std::strtod(fx.c_str() + eq + 1, &end);
        if (k == 4 || eq == std::string::npos || end == fx.c_str() + eq + 1 || *end != '\0' || !std::isfinite(v))
          throw std::invalid_argument("--fix " + fx + ": expected NAME=VALUE with NAME one of c1, c2, R1, R2");
        fixed[k] = v;
      }
      const CampaignFit f = fit_campaign(read_tables(tables_), tables_, all_friction_, fixed);
      std::string out = fit_output_;
      if (out.empty()) {
        out = tables_.front();
        if (out.size() > 3 && out.compare(out.size() - 3, 3, ".h5") == 0) out.resize(out.size() - 3);
        out += "_fit.h5";
      }
      write_campaign_fit(f, out);
      if (json_) {
        nlohmann::json j;
        j["ok"] = f.fit.ok;
        j["message"] = f.fit.message;
        j["points"] = f.fit.points;
        j["chi2"] = f.fit.chi2;
        j["dof"] = f.fit.dof;
        for (int k = 0; k < 4; ++k) {
          j["parameters"][f.fit.names[k]] = f.fit.p(k);
          j["errors"][f.fit.names[k]] = f.fit.err(k);
          j["errors_scaled"][f.fit.names[k]] = f.fit.err_scaled()(k);
          for (int l = 0; l < 4; ++l) j["covariance"][k][l] = f.fit.cov(k, l);
        }
        j["f1"] = {f.shape.f1.value, f.shape.f1.error};
        j["inv_phi"] = {f.inv_phi.value, f.inv_phi.error};
        j["f_max"] = {f.shape.f_max.value, f.shape.f_max.error};
        j["R_max"] = {f.shape.R_max.value, f.shape.R_max.error};
        j["fit_file"] = out;
        std::printf("%s\n", j.dump(2).c_str());
      } else {
        std::printf("%s", campaign_fit_text(f).c_str());
        std::printf("fit written to %s\n", out.c_str());
        std::printf("figure (Fig. 3a): %s\n", figure_command(tables_.front(), {"3a"}, out).c_str());
      }
      return f.fit.ok ? 0 : 1;
    }
    if (*predict_ || *phase_) {
      ForceModel m;
      if (!fit_file_.empty()) m = read_force_model(fit_file_);
      if (phi_ > 0) {
        m.phi = phi_;
        m.phi_err = 0;
      }
      if (*predict_) {
        const Prediction p = predict(m, R_, R_rho_);
        const auto ve = [](const ValueError& v, const char* fmt) {
          return format(fmt, v.value) + (v.error > 0 ? format(" +- %.4f", v.error) : std::string());
        };
        std::printf("R = %g, R_rho = %g: %s\n", R_, R_rho_, p.verdict.c_str());
        std::printf("  neutral density ratio phi f(R) = %s  (f(R) from %s, phi = %.4f)\n",
                    ve(p.neutral, "%.4f").c_str(), m.source.c_str(), m.phi);
        std::printf("  margin phi f(R) - R_rho      = %s  (> 0 rises)\n", ve(p.margin, "%+.4f").c_str());
        std::printf("  predicted F / (m_i g)        = %s\n", ve(p.f_over_mg, "%.4f").c_str());
        if (p.margin.error == 0) std::printf("  (no errors: the model has no covariance; pass --fit FIT.h5 for them)\n");
        return 0;
      }
      const PhaseComparison c = compare_phase(m, phase_entries(read_tables(tables_)));
      std::printf("%s", phase_text(c, m).c_str());
      std::printf("figure (Fig. 4a): %s\n", figure_command(tables_.front(), {"4a"}, fit_file_).c_str());
      return 0;
    }
  } catch (const IoError& e) {
    std::fprintf(stderr, "segforce: %s\n", e.what());
    return 3;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "segforce: error: %s\n", e.what());
    return 1;
  }
  return -1;
}

int CampaignCommands::run_workers(int threads, int device_id) const {
  if (!campaign_->parsed()) return -1;
  if (gpus_opt_->count() == 0) {
    for (const char* own : {"--worker-retries", "--workers-per-gpu"})
      if (campaign_->count(own) > 0) {
        std::fprintf(stderr, "segforce: %s is an option of --gpus (its worker processes)\n", own);
        return 2;
      }
    return -1;
  }
  try {
    if (shard_opt_->count() > 0)
      throw UsageError("--gpus and --shard exclude each other: --gpus N runs the shards itself, one per worker "
                       "(for shards on several hosts use --shard K/N alone, or --slurm N)");
    for (const char* other : {"--merge", "--collect", "--slurm"})
      if (campaign_->count(other) > 0)
        throw UsageError(std::string("--gpus and ") + other + " exclude each other: " + other + " runs nothing");
    if (device_id >= 0)
      throw UsageError("--gpus and --device-id exclude each other: with --gpus N, worker k runs on device (k - 1) % N");
    if (worker_retries_ < 0 || worker_retries_ > 1000)
      throw UsageError("--worker-retries " + std::to_string(worker_retries_) + ": expected a whole number from 0 to 1000");
    if (workers_per_device_ < 1 || workers_per_device_ > kMaxWorkersPerDevice)
      throw UsageError("--workers-per-gpu " + std::to_string(workers_per_device_) + ": expected a whole number from 1 to " +
                       std::to_string(kMaxWorkersPerDevice) + " (worker processes sharing each device)");
    const int requested = parse_gpus(gpus_);
    const int wanted = requested * workers_per_device_;
    if (host_backend() && wanted > kMaxHostWorkers)
      throw UsageError("--gpus " + gpus_ + " --workers-per-gpu " + std::to_string(workers_per_device_) + ": " +
                       std::to_string(wanted) + " worker processes, more than the " + std::to_string(kMaxHostWorkers) +
                       " allowed on this CPU backend");
    const Campaign c = read_campaign(file_);
    WorkerPoolOptions o;
    // More workers than members would only idle.
    o.workers = std::min(wanted, static_cast<int>(c.members.size()));
    o.devices = requested;
    o.device_ids = !host_backend();
#if defined(KOKKOS_ENABLE_CUDA)
    if (workers_per_device_ > 1 && !mps_daemon_visible(std::chrono::seconds(2)))
      std::fprintf(stderr,
                   "segforce: warning: --workers-per-gpu %d without an MPS daemon (no control socket in "
                   "CUDA_MPS_PIPE_DIRECTORY, or /tmp/nvidia-mps when that is unset): the workers then take turns "
                   "on each device, which was slower than one worker per device (bench/RESULTS.md); start one "
                   "with nvidia-cuda-mps-control -d (docs/campaigns.md)\n",
                   workers_per_device_);
#endif
    o.threads_per_worker = std::max(1, total_threads(threads) / o.workers);
    o.retries = worker_retries_;
    o.exe = self_exe();
    o.campaign_file = file_;
    if (batch_ > 0) o.extra_args.insert(o.extra_args.end(), {"--batch", std::to_string(batch_)});
    if (batch_particles_ > 0)
      o.extra_args.insert(o.extra_args.end(), {"--batch-particles", std::to_string(batch_particles_)});
    if (batch_speed_ratio_ > 0)
      o.extra_args.insert(o.extra_args.end(), {"--batch-speed-ratio", shortest_exact(batch_speed_ratio_)});
    o.table = campaign_table_path(c, Shard{}, output_);
    o.dry_run = dry_run_;
    o.quiet = quiet_;  // a worker's log gets its progress lines unless -q
    if (o.workers < wanted)
      std::printf("--gpus %s: %d workers, one per member (the campaign has %zu)\n", gpus_.c_str(), o.workers,
                  c.members.size());
    const WorkerPoolRun r = run_campaign_workers(c, o);
    if (dry_run_) return 0;
    const ResultsTable& t = r.table;
    std::printf("merged %zu shard tables into %s: %zu finished, %zu failed, %zu pending of %zu members, %.0f s\n",
                r.workers.size(), r.table_path.c_str(), t.count(kMemberFinished), t.count(kMemberFailed),
                t.count(kMemberPending), t.rows.size(), r.wall_s);
    for (const auto& n : r.conflicts)
      std::printf("  warning: %s finished in two tables with different results\n", n.c_str());
    std::string again = "segforce campaign " + file_ + " --gpus " + gpus_ +
                        (workers_per_device_ > 1 ? " --workers-per-gpu " + std::to_string(workers_per_device_) : "") +
                        (output_.empty() ? "" : " -o " + output_);
    for (const std::string& a : o.extra_args) again += " " + a;  // the batch options, as the workers got them
    if (quiet_) again += " -q";
    if (r.stop_signal != 0) {
      std::fprintf(stderr, "segforce: campaign stopped by signal %d; finished members are kept; resume with: %s\n",
                   r.stop_signal, again.c_str());
      return kExitInterrupted;
    }
    std::size_t gave_up = 0;
    for (const WorkerOutcome& w : r.workers)
      if (w.end == WorkerEnd::kGaveUp) {
        ++gave_up;
        std::fprintf(stderr, "segforce: worker %d/%d gave up after %d attempts (%s), see %s\n", w.shard.k, w.shard.n,
                     w.attempts, w.last_exit.c_str(), w.log.c_str());
      }
    if (gave_up > 0) {
      std::fprintf(stderr, "segforce: %zu of %zu workers gave up; their finished members are kept; resume with: %s\n",
                   gave_up, r.workers.size(), again.c_str());
      return 4;
    }
    if (t.count(kMemberFinished) == t.rows.size()) {
      std::printf("fit f(R): segforce fit %s\n", r.table_path.c_str());
      std::printf("figures: %s\n", figure_command(r.table_path, c.figures, "").c_str());
      return 0;
    }
    std::printf("failed members (see /campaign/message in the table) run again with: %s\n", again.c_str());
    return 4;
  } catch (const UsageError& e) {
    std::fprintf(stderr, "segforce: %s\n", e.what());
    return 2;
  } catch (const CaseError& e) {
    std::fprintf(stderr, "segforce: case error: %s\n", e.what());
    return 2;
  } catch (const IoError& e) {
    std::fprintf(stderr, "segforce: output error: %s\n", e.what());
    return 3;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "segforce: error: %s\n", e.what());
    return 1;
  }
}

int CampaignCommands::run_campaign() const {
  const Campaign c = read_campaign(file_);
  CampaignOptions o;
  o.shard = parse_shard(shard_);
  o.max_members = batch_;
  o.max_particles = batch_particles_;
  if (batch_speed_ratio_ > 0) o.speed_ratio = batch_speed_ratio_;
  o.progress = !quiet_;
  o.dry_run = dry_run_;
  o.output = output_;
  o.test_die_after = test_worker_die_after();
  if (slurm_ > 0) {
    std::printf("%s", slurm_script(c, slurm_, self_exe()).c_str());
    return 0;
  }
  if (!merge_.empty()) {
    std::vector<std::string> conflicts;
    const ResultsTable m = merge_shard_tables(c, merge_, &conflicts);
    const std::string out = campaign_table_path(c, Shard{}, output_);
    write_results_table(m, out);
    std::printf("merged %zu tables into %s: %zu finished, %zu failed, %zu pending of %zu members\n", merge_.size(),
                out.c_str(), m.count(kMemberFinished), m.count(kMemberFailed), m.count(kMemberPending), m.rows.size());
    for (const auto& n : conflicts) std::printf("  warning: %s finished in two tables with different results\n", n.c_str());
    return m.count(kMemberPending) + m.count(kMemberFailed) == 0 ? 0 : 4;
  }
  if (collect_) {
    const ResultsTable t = collect_campaign(c, o.shard);
    const std::string out = campaign_table_path(c, o.shard, output_);
    write_results_table(t, out);
    std::printf("table of %s from its member files: %zu finished, %zu failed, %zu pending -> %s\n", c.name.c_str(),
                t.count(kMemberFinished), t.count(kMemberFailed), t.count(kMemberPending), out.c_str());
    return 0;
  }
  const CampaignRun r = segforce::run_campaign(c, o);
  if (dry_run_) return 0;
  std::printf("campaign %s: %zu members in this shard, %zu done before, %zu run now (%zu failed) in %zu batches, "
              "%.0f s, %.3g particle-steps/s\n",
              c.name.c_str(), r.in_shard, r.already_done, r.ran + r.failed, r.failed, r.batches, r.wall_s,
              r.wall_s > 0 ? r.particle_steps / r.wall_s : 0.0);
  std::printf("results table written to %s\n", r.table_path.c_str());
  if (o.shard.whole()) {
    std::printf("fit f(R): segforce fit %s\n", r.table_path.c_str());
    std::printf("figures: %s\n", figure_command(r.table_path, c.figures, "").c_str());
  } else {
    std::printf("when every shard is done: segforce campaign %s --merge <the %d shard tables>\n", file_.c_str(),
                o.shard.n);
  }
  return r.failed ? 4 : 0;
}

}  // namespace segforce
