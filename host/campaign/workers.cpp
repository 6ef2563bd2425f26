#include "host/campaign/workers.hpp"

#include "host/campaign/runner.hpp"
#include "host/io/h5.hpp"
#include "host/io/run_info.hpp"
#include "host/run/stop.hpp"

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <csignal>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <thread>

#include <fcntl.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

extern char** environ;

namespace segforce {

namespace {

namespace fs = std::filesystem;

constexpr const char* kWorkerEnv = "SEGFORCE_CAMPAIGN_WORKER";
constexpr int kExitMembersFailed = 4;  // `segforce campaign`: done, some members failed (in its table)

struct Worker {
  WorkerOutcome out;
  std::vector<std::string> args;  // argv, the executable first
  std::size_t members = 0;
  pid_t pid = -1;                 // running when > 0
  std::chrono::steady_clock::time_point started;
};

std::string wait_text(int status) {
  if (WIFEXITED(status)) return "exit " + std::to_string(WEXITSTATUS(status));
  if (WIFSIGNALED(status))
    return "killed by signal " + std::to_string(WTERMSIG(status)) + " (" + strsignal(WTERMSIG(status)) + ")";
  return "wait status " + std::to_string(status);
}

std::string command_text(const std::vector<std::string>& args) {
  std::string s;
  for (const std::string& a : args) {
    const bool plain = !a.empty() && a.find_first_of(" \t\"'$\\") == std::string::npos;
    s += (s.empty() ? "" : " ") + (plain ? a : "'" + a + "'");
  }
  return s;
}

std::string who(const Worker& w) {
  std::string s = "worker " + std::to_string(w.out.shard.k) + "/" + std::to_string(w.out.shard.n);
  if (w.out.device >= 0) s += " (device " + std::to_string(w.out.device) + ")";
  return s;
}

double seconds_since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

// fork + exec of the worker, its output appended to its log. Everything the child needs is built
// before the fork: between fork and exec it calls only async-signal-safe functions.
void start(Worker& w, bool unbind_threads) {
  ++w.out.attempts;
  const int fd = ::open(w.out.log.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (fd < 0) throw IoError(w.out.log + ": cannot open the worker's log: " + std::strerror(errno));
  const std::string id = std::to_string(w.out.shard.k) + "/" + std::to_string(w.out.shard.n);
  const std::string head = "=== segforce campaign worker " + id + ", attempt " + std::to_string(w.out.attempts) +
                           ", " + utc_now() + ": " + command_text(w.args) + "\n";
  if (::write(fd, head.data(), head.size()) < 0) {
    ::close(fd);
    throw IoError(w.out.log + ": cannot write the worker's log: " + std::strerror(errno));
  }
  std::vector<char*> argv;
  for (const std::string& a : w.args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  std::vector<std::string> env;
  const std::string prefix = std::string(kWorkerEnv) + "=";
  for (char** e = environ; *e; ++e)
    if (std::strncmp(*e, prefix.c_str(), prefix.size()) != 0) env.emplace_back(*e);
  env.push_back(prefix + id + "/" + std::to_string(w.out.attempts));
  if (unbind_threads) {  // workers share the cores: bound, each would pin its threads from core 0
    const auto bind = [](const std::string& e) { return e.rfind("OMP_PROC_BIND=", 0) == 0; };
    env.erase(std::remove_if(env.begin(), env.end(), bind), env.end());
    env.emplace_back("OMP_PROC_BIND=false");
  }
  std::vector<char*> envp;
  for (const std::string& e : env) envp.push_back(const_cast<char*>(e.c_str()));
  envp.push_back(nullptr);

  const pid_t parent = ::getpid();
  const pid_t pid = ::fork();
  if (pid < 0) {
    ::close(fd);
    throw IoError("cannot start " + who(w) + ": fork: " + std::strerror(errno));
  }
  if (pid == 0) {
    ::setpgid(0, 0);                    // Ctrl-C reaches the worker through the parent only
    ::prctl(PR_SET_PDEATHSIG, SIGTERM);  // the parent gone: stop cleanly
    if (::getppid() != parent) ::_exit(kExitInterrupted);
    ::dup2(fd, STDOUT_FILENO);
    ::dup2(fd, STDERR_FILENO);
    ::execve(argv[0], argv.data(), envp.data());
    static const char msg[] = "segforce campaign worker: exec failed\n";
    ssize_t ignored = ::write(STDERR_FILENO, msg, sizeof msg - 1);
    (void)ignored;
    ::_exit(127);
  }
  ::setpgid(pid, pid);  // also here, so that a signal forwarded at once finds the group
  ::close(fd);
  w.pid = pid;
  w.started = std::chrono::steady_clock::now();
}

}  // namespace

std::string worker_log_path(const std::string& table, const Shard& shard) {
  std::string p = shard_table_path(table, shard);
  if (p.size() > 3 && p.compare(p.size() - 3, 3, ".h5") == 0) p.resize(p.size() - 3);
  return p + ".log";
}

ResultsTable merge_shard_tables(const Campaign& c, const std::vector<std::string>& paths,
                                std::vector<std::string>* conflicts) {
  std::vector<ResultsTable> parts;
  for (const std::string& p : paths) {
    parts.push_back(read_results_table(p));
    if (parts.back().campaign_key != c.key)
      throw CaseError(p + " is a table of campaign " + parts.back().campaign_name + " with other members than " +
                      c.path + " (campaign keys differ)");
  }
  return merge_results_tables(parts, conflicts);
}

bool mps_daemon_visible(std::chrono::milliseconds grace) {
  const char* dir = std::getenv("CUDA_MPS_PIPE_DIRECTORY");
  const fs::path control = fs::path(dir && *dir ? dir : "/tmp/nvidia-mps") / "control";
  const auto until = std::chrono::steady_clock::now() + grace;
  for (;;) {
    std::error_code ec;
    const fs::file_status st = fs::status(control, ec);
    if (fs::is_socket(st) || fs::is_fifo(st)) return true;
    if (std::chrono::steady_clock::now() >= until) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
}

std::size_t test_worker_die_after() {
  const char* w = std::getenv(kWorkerEnv);
  const char* m = std::getenv("SEGFORCE_TEST_WORKER_DIE_AFTER");
  int k = 0, n = 0, attempt = 0;
  if (!w || !m || std::sscanf(w, "%d/%d/%d", &k, &n, &attempt) != 3 || k != 1 || attempt != 1) return 0;
  char* end = nullptr;
  const long v = std::strtol(m, &end, 10);
  return end != m && *end == '\0' && v > 0 ? static_cast<std::size_t>(v) : 0;
}

WorkerPoolRun run_campaign_workers(const Campaign& c, const WorkerPoolOptions& o) {
  const auto t0 = std::chrono::steady_clock::now();
  WorkerPoolRun run;
  run.table_path = o.table;
  std::vector<Worker> workers(static_cast<std::size_t>(o.workers));
  const int devices = o.devices > 0 ? std::min(o.devices, o.workers) : o.workers;
  const std::string placement =
      !o.device_ids ? "sharing the host's cores"
                    : (devices == o.workers ? "one device each"
                       : devices == 1           ? "all on device 0"
                                                : "on " + std::to_string(devices) + " devices, worker k on device (k - 1) % " +
                                                      std::to_string(devices));
  for (int k = 1; k <= o.workers; ++k) {
    Worker& w = workers[k - 1];
    w.out.shard = Shard{k, o.workers};
    w.out.device = o.device_ids ? (k - 1) % devices : -1;
    w.out.table = shard_table_path(o.table, w.out.shard);
    w.out.log = worker_log_path(o.table, w.out.shard);
    for (const CampaignMember& m : c.members) w.members += w.out.shard.holds(m.index) ? 1 : 0;
    w.args = {o.exe};
    if (o.device_ids) w.args.insert(w.args.end(), {"--device-id", std::to_string(w.out.device)});
    if (o.threads_per_worker > 0) w.args.insert(w.args.end(), {"--threads", std::to_string(o.threads_per_worker)});
    const std::string shard = std::to_string(k) + "/" + std::to_string(o.workers);
    w.args.insert(w.args.end(), {"campaign", o.campaign_file, "--shard", shard, "-o", w.out.table});
    if (o.quiet) w.args.emplace_back("-q");
    w.args.insert(w.args.end(), o.extra_args.begin(), o.extra_args.end());
  }
  std::fprintf(o.log, "campaign %s: %zu members on %d worker process%s (%s), %s, up to %d restart%s each\n",
               c.name.c_str(), c.members.size(), o.workers, o.workers == 1 ? "" : "es",
               placement.c_str(),
               o.threads_per_worker > 0 ? (std::to_string(o.threads_per_worker) + " threads each").c_str()
                                        : "default threads",
               o.retries, o.retries == 1 ? "" : "s");
  if (o.dry_run) {
    for (const Worker& w : workers)
      std::fprintf(o.log, "%s: %zu member%s, log %s\n  %s\n", who(w).c_str(), w.members, w.members == 1 ? "" : "s",
                   w.out.log.c_str(), command_text(w.args).c_str());
    std::fprintf(o.log, "then the shard tables are merged into %s\n", o.table.c_str());
    return run;
  }
  // Created once here, not by the workers racing each other.
  fs::create_directories(c.member_dir);
  if (fs::path(o.table).has_parent_path()) fs::create_directories(fs::path(o.table).parent_path());

  install_stop_handlers();
  for (Worker& w : workers) {
    start(w, !o.device_ids);
    std::fprintf(o.log, "%s: started, pid %d, %zu member%s, log %s\n", who(w).c_str(), static_cast<int>(w.pid),
                 w.members, w.members == 1 ? "" : "s", w.out.log.c_str());
  }
  std::fflush(o.log);
  std::size_t running = workers.size();
  while (running > 0) {
    if (stop_requested() && run.stop_signal == 0) {
      run.stop_signal = stop_signal() > 0 ? stop_signal() : SIGTERM;
      for (const Worker& w : workers)
        if (w.pid > 0) ::kill(w.pid, run.stop_signal);
      std::fprintf(o.log, "signal %d (%s): forwarded to %zu running worker%s, waiting for them to stop\n",
                   run.stop_signal, strsignal(run.stop_signal), running, running == 1 ? "" : "s");
    }
    for (Worker& w : workers) {
      if (w.pid <= 0) continue;
      int status = 0;
      const pid_t r = ::waitpid(w.pid, &status, WNOHANG);
      if (r == 0 || (r < 0 && errno == EINTR)) continue;
      w.pid = -1;
      w.out.last_exit = r < 0 ? std::string("lost (waitpid: ") + std::strerror(errno) + ")" : wait_text(status);
      const double s = seconds_since(w.started);
      const bool done = r > 0 && WIFEXITED(status) &&
                        (WEXITSTATUS(status) == 0 || WEXITSTATUS(status) == kExitMembersFailed) &&
                        fs::exists(w.out.table);
      if (done) {
        w.out.end = WorkerEnd::kDone;
        std::fprintf(o.log, "%s: done (%s%s) after %.1f s, attempt %d\n", who(w).c_str(), w.out.last_exit.c_str(),
                     WEXITSTATUS(status) == 0 ? "" : ": some members failed", s, w.out.attempts);
      } else if (run.stop_signal != 0) {
        w.out.end = WorkerEnd::kStopped;
        std::fprintf(o.log, "%s: stopped (%s) after %.1f s\n", who(w).c_str(), w.out.last_exit.c_str(), s);
      } else if (w.out.attempts <= o.retries) {
        std::fprintf(o.log, "%s: died (%s) after %.1f s; restart %d of %d: its shard resumes (log %s)\n",
                     who(w).c_str(), w.out.last_exit.c_str(), s, w.out.attempts, o.retries, w.out.log.c_str());
        std::fflush(o.log);
        start(w, !o.device_ids);
        continue;
      } else {
        w.out.end = WorkerEnd::kGaveUp;
        std::fprintf(o.log, "%s: died (%s) after %.1f s; %d attempts, no restart left (log %s)\n", who(w).c_str(),
                     w.out.last_exit.c_str(), s, w.out.attempts, w.out.log.c_str());
      }
      std::fflush(o.log);
      --running;
    }
    if (running > 0) std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }

  // A worker that did not finish left a table of its last finished batch, or none: its shard's
  // table is written again from the member files, so that the merged table shows every member
  // finished so far.
  std::vector<std::string> tables;
  for (const Worker& w : workers) {
    if (w.out.end != WorkerEnd::kDone) write_results_table(collect_campaign(c, w.out.shard), w.out.table);
    tables.push_back(w.out.table);
  }
  run.table = merge_shard_tables(c, tables, &run.conflicts);
  write_results_table(run.table, o.table);
  run.merged = true;
  for (Worker& w : workers) run.workers.push_back(std::move(w.out));
  run.wall_s = seconds_since(t0);
  return run;
}

}  // namespace segforce
