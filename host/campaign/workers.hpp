#pragma once
// `segforce campaign FILE --gpus all|N [--workers-per-gpu K]`: worker processes on the devices of
// one host, one per device or K (docs/campaigns.md, "Several GPUs of one host").
//
// Worker k (1..W) is this executable run again as
//   segforce [--device-id (k-1) % devices] [--threads T] campaign FILE --shard k/W -o TABLE.shard-k-of-W.h5 -q ...
// with its stdout and stderr appended to TABLE.shard-k-of-W.log. Shards are disjoint and cover
// the campaign, so no member runs twice. A worker that dies (a signal, or an exit status other
// than 0 and 4, "members failed") is started again on its shard, up to a retry limit; like any
// campaign run it resumes from the member files: finished members are read, the cut-off one is
// run again. When every worker is done the parent merges the shard tables into the campaign's
// own table, the one a one-process run writes.
//
// Static shards rather than members claimed at run time: nothing is shared between the workers
// but the member folder (each writes only its own members' files), a worker's restart needs no
// bookkeeping, and a resumed pool is the same command again. The price is balance: a shard whose
// members are slower ends later (round robin mixes the sizes).
//
// Signals: each worker runs in its own process group, so that a terminal's Ctrl-C reaches it once,
// forwarded by the parent; the parent forwards SIGINT and SIGTERM to every worker, waits for them
// to stop (they keep what they finished) and reports the stop. A worker whose parent dies gets
// SIGTERM (PR_SET_PDEATHSIG) and stops the same way.
//
// Without device ids (a host backend) the workers share the cores: each gets threads / N and
// OMP_PROC_BIND=false, since bound threads of every worker would be pinned from the same core.
#include "host/campaign/campaign.hpp"
#include "host/campaign/table.hpp"

#include <chrono>
#include <cstdio>
#include <string>
#include <vector>

namespace segforce {

struct WorkerPoolOptions {
  int workers = 1;               // processes
  int devices = 0;               // worker k runs on device (k - 1) % devices; 0: as many as workers
  int threads_per_worker = 0;    // each worker's --threads; 0: not passed (the backend's default)
  bool device_ids = true;        // pass --device-id (k-1) % devices to worker k
  int retries = 3;               // restarts of each worker after it dies
  std::string exe;               // the executable the workers run (this one: /proc/self/exe)
  std::string campaign_file;     // FILE as given on the command line
  std::vector<std::string> extra_args;  // appended to every worker's campaign command (--batch ...)
  std::string table;             // the campaign's table; the shard tables and logs go beside it
  bool dry_run = false;          // print the workers' commands, start nothing
  bool quiet = true;             // pass -q: no progress lines in the workers' logs (else one a minute)
  std::FILE* log = stdout;
};

enum class WorkerEnd {
  kDone,      // exited 0 (all its members finished) or 4 (some failed, recorded in its table)
  kGaveUp,    // died more than `retries` times
  kStopped,   // stopped by a forwarded SIGINT / SIGTERM
};

struct WorkerOutcome {
  Shard shard;
  int device = -1;
  int attempts = 0;     // starts, the first included
  WorkerEnd end = WorkerEnd::kGaveUp;
  std::string last_exit;  // "exit 0", "killed by signal 9 (Killed)", ...
  std::string table, log;
};

struct WorkerPoolRun {
  std::vector<WorkerOutcome> workers;
  bool merged = false;      // the shard tables found were merged into `table_path`
  ResultsTable table;       // the merged table
  std::string table_path;
  std::vector<std::string> conflicts;  // members finished in two shard tables with different results
  int stop_signal = 0;      // the signal that stopped the pool (0: not stopped)
  double wall_s = 0;
};

// Starts the workers, restarts those that die, merges their tables. Throws IoError when a log
// cannot be opened or a worker cannot be started at all.
WorkerPoolRun run_campaign_workers(const Campaign& c, const WorkerPoolOptions& o);

// Beside a campaign table: TABLE without .h5 + ".shard-K-of-N.log", a worker's log (its table
// is shard_table_path, host/campaign/runner.hpp).
std::string worker_log_path(const std::string& table, const Shard& shard);

// Merges shard tables of campaign c (their keys must be c's; throws CaseError naming the file).
ResultsTable merge_shard_tables(const Campaign& c, const std::vector<std::string>& paths,
                                std::vector<std::string>* conflicts);

// Whether an NVIDIA MPS control daemon is visible to this process: its `control` socket (a UNIX
// domain socket; a FIFO is taken too) in the folder its clients use, CUDA_MPS_PIPE_DIRECTORY when
// set and not empty, else /tmp/nvidia-mps (a folder left by a daemon that quit holds none).
// Without one, several workers on one device take turns on it (`--workers-per-gpu`, checked on
// CUDA builds only). A daemon started with `nvidia-cuda-mps-control -d` may make its socket a
// moment after that command returns, so one not there yet is looked for again every 50 ms for up
// to `grace` (0: one look).
bool mps_daemon_visible(std::chrono::milliseconds grace = std::chrono::milliseconds(0));

// Test only: SEGFORCE_TEST_WORKER_DIE_AFTER=M makes worker 1 of a pool, on its first attempt,
// kill itself after writing M finished member files (CampaignOptions::test_die_after); 0 in any
// other process. The pool tells each worker who it is in SEGFORCE_CAMPAIGN_WORKER=K/N/ATTEMPT.
std::size_t test_worker_die_after();

}  // namespace segforce
