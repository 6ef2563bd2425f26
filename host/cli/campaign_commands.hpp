#pragma once
// Subcommands for campaigns and their analysis (docs/campaigns.md):
//   segforce campaign FILE [--shard K/N | --gpus all|N [--worker-retries R]] [--batch N]
//                          [--batch-particles N] [--dry-run] [--slurm N] [--merge TABLE...]
//                          [--collect] [-o OUT] [-q]
//   segforce fit TABLE... [-o FIT.h5] [--all-friction] [--fix NAME=VALUE ...] [--json]
//   segforce predict R R_rho [--fit FIT.h5] [--phi PHI]
//   segforce phase TABLE... [--fit FIT.h5] [--phi PHI]
// fit, predict and phase need no Kokkos; campaign runs members and does.
#include <CLI/CLI.hpp>

#include <string>
#include <vector>

namespace segforce {

class CampaignCommands {
 public:
  explicit CampaignCommands(CLI::App& app);
  // fit, predict or phase when one was chosen (exit status), else -1. Runs before Kokkos starts.
  int run_analysis() const;
  bool campaign_chosen() const { return campaign_->parsed(); }
  // campaign --gpus: the parent of the worker processes (host/campaign/workers.hpp), exit status;
  // else -1. Runs before Kokkos starts: the parent holds no device. `threads` and `device_id` are
  // the global --threads and --device-id (0 and -1 when not given).
  int run_workers(int threads, int device_id) const;
  // The campaign subcommand (Kokkos initialised). Exit status.
  int run_campaign() const;

 private:
  CLI::App *campaign_, *fit_, *predict_, *phase_;
  CLI::Option *shard_opt_ = nullptr, *gpus_opt_ = nullptr;
  std::string file_, shard_ = "1/1", gpus_, output_, fit_output_, fit_file_;
  int worker_retries_ = 3;
  int workers_per_device_ = 1;
  std::vector<std::string> merge_, tables_, fix_;
  std::size_t batch_ = 0;
  long batch_particles_ = 0;
  double batch_speed_ratio_ = 0;  // 0: CampaignOptions::speed_ratio
  int slurm_ = 0;
  bool dry_run_ = false, collect_ = false, quiet_ = false, all_friction_ = false, json_ = false;
  double R_ = 0, R_rho_ = 0, phi_ = 0;
};

}  // namespace segforce
