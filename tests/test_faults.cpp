// Output that survives faults (docs/output-format.md, "Safe writes").
//
//  - kill -9 while a checkpoint is being written: a child process writes checkpoints in a loop
//    and is killed at random moments; the checkpoint file left is always complete, readable and
//    self-consistent (every array holds the step it was written at), whatever the kill hit;
//  - a full disk (a 2 MB tmpfs): the failing write names the file and the system's reason, its
//    NAME.part is removed, the previous checkpoint stays readable; a run writing snapshots into it
//    stops with that message and says which checkpoint is kept;
//  - a read-only folder (a read-only tmpfs: root ignores file modes) stops the run before it
//    computes anything, naming the path;
//  - SIGTERM to `segforce run` (a shear run and an intruder run): exit code 5, a checkpoint, the
//    result marked interrupted, and the command line continues from that checkpoint.
// Mounting needs root (CAP_SYS_ADMIN); where it is refused the tmpfs tests are skipped, saying why.
#include "host/case/reader.hpp"
#include "host/io/checkpoint.hpp"
#include "host/io/summary.hpp"
#include "host/run/shear.hpp"
#include "host/run/stop.hpp"

#include <gtest/gtest.h>

#include <chrono>
#include <cerrno>
#include <csignal>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include <fcntl.h>
#include <spawn.h>
#include <sys/mount.h>
#include <sys/statvfs.h>
#include <sys/wait.h>
#include <unistd.h>

extern char** environ;

namespace segforce {
namespace {

namespace fs = std::filesystem;

// A checkpoint whose every number is `step`, so that a torn file could not pass for a whole one.
Checkpoint synthetic(long step, std::size_t n) {
  Checkpoint c;
  c.job = "shear";
  c.step = step;
  c.time = static_cast<double>(step);
  c.case_fields = {{"bed.seed", "1"}};
  EngineState& e = c.engine;
  e.step = step;
  const double v = static_cast<double>(step);
  for (auto* a : {&e.x, &e.v, &e.w, &e.f, &e.t, &e.x_build}) a->assign(3 * n, v);
  for (auto* a : {&e.radius, &e.mass, &e.inertia}) a->assign(n, v);
  for (auto* a : {&e.material, &e.mobility, &e.flags}) a->assign(n, 0);
  e.system.assign(n, 0);
  for (std::size_t p = 0; p + 1 < n && p < n / 2; p += 2) {
    e.spring_pairs.push_back(static_cast<gid_t>(p));
    e.spring_pairs.push_back(static_cast<gid_t>(p + 1));
    for (int a = 0; a < 3; ++a) e.springs.push_back(v);
  }
  e.controls.resize(1);
  c.driver.reals["marker"] = {v};
  c.driver.texts["rng"] = "text";
  return c;
}

// Whether every stored number of a checkpoint read back is its step.
bool consistent(const Checkpoint& c, std::size_t n) {
  const double v = static_cast<double>(c.step);
  if (c.engine.particles() != n || c.driver.reals.at("marker") != std::vector<double>{v}) return false;
  for (const auto* a : {&c.engine.x, &c.engine.v, &c.engine.x_build, &c.engine.springs, &c.engine.radius})
    for (double x : *a)
      if (x != v) return false;
  return true;
}

TEST(Faults, KillDuringCheckpointWriteLeavesThePreviousCheckpointUsable) {
  const std::string path = (fs::temp_directory_path() / "segforce_fault_kill.checkpoint.h5").string();
  fs::remove(path);
  fs::remove(path + ".part");
  constexpr std::size_t n = 20000;  // ~3.5 MB per checkpoint: a write takes long enough to be hit
  std::mt19937 rng(5);
  long last = 0;
  int torn = 0;
  for (int round = 0; round < 6; ++round) {
    const pid_t child = fork();
    ASSERT_GE(child, 0) << std::strerror(errno);
    if (child == 0) {  // host code only (HDF5, no Kokkos): safe after fork
      try {
        for (long k = last + 1;; ++k) write_checkpoint(path, synthetic(k, n));
      } catch (...) {
      }
      _exit(1);
    }
    // Let it write for a while (the first round: until a first checkpoint exists).
    const auto t0 = std::chrono::steady_clock::now();
    while (round == 0 && !fs::exists(path) && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(20))
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    std::this_thread::sleep_for(std::chrono::milliseconds(5 + rng() % 250));
    kill(child, SIGKILL);
    int status = 0;
    waitpid(child, &status, 0);
    ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL) << "the writer ended by itself: status " << status;
    if (fs::exists(path + ".part")) ++torn;
    ASSERT_TRUE(fs::exists(path)) << "no checkpoint after round " << round;
    const Checkpoint c = read_checkpoint(path);  // must not throw
    EXPECT_GE(c.step, std::max(1L, last)) << "round " << round;
    EXPECT_TRUE(consistent(c, n)) << "round " << round << ": checkpoint of step " << c.step << " is not whole";
    last = c.step;
  }
  std::printf("[faults] 6 kills, %d of them during a write (a NAME.part left behind); last whole checkpoint: step %ld\n",
              torn, last);
  EXPECT_GE(torn, 1) << "no kill hit a write: the test did not test anything";
  fs::remove(path);
  fs::remove(path + ".part");
}

// A small tmpfs mounted for one test and removed after it.
class Tmpfs {
 public:
  Tmpfs(const std::string& name, const char* size, bool read_only)
      : dir_((fs::temp_directory_path() / name).string()) {
    fs::create_directories(dir_);
    if (geteuid() != 0) {
      why_ = "not root: mounting a tmpfs needs CAP_SYS_ADMIN";
      return;
    }
    const std::string options = std::string("size=") + size;
    if (mount("tmpfs", dir_.c_str(), "tmpfs", read_only ? MS_RDONLY : 0, options.c_str()) != 0) {
      why_ = std::string("mount -t tmpfs refused: ") + std::strerror(errno);
      return;
    }
    mounted_ = true;
  }
  ~Tmpfs() {
    if (mounted_) umount2(dir_.c_str(), MNT_DETACH);
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  bool mounted() const { return mounted_; }
  const std::string& why() const { return why_; }
  std::string path(const std::string& name) const { return dir_ + "/" + name; }

 private:
  std::string dir_, why_;
  bool mounted_ = false;
};

// Fills a file system until `leave` bytes are free.
void fill(const std::string& file, std::size_t leave) {
  struct statvfs st;
  ASSERT_EQ(statvfs(fs::path(file).parent_path().c_str(), &st), 0);
  const std::size_t free_bytes = static_cast<std::size_t>(st.f_bavail) * st.f_frsize;
  std::ofstream out(file, std::ios::binary);
  const std::string block(4096, 'x');
  for (std::size_t k = 0; k + leave + block.size() <= free_bytes; k += block.size()) out << block;
}

TEST(Faults, FullDiskFailsTheWriteAndKeepsTheLastCheckpoint) {
  Tmpfs disk("segforce_fault_full", "2m", false);
  if (!disk.mounted()) GTEST_SKIP() << disk.why();
  const std::string path = disk.path("run.checkpoint.h5");
  write_checkpoint(path, synthetic(1, 2000));  // ~350 kB
  fill(disk.path("filler"), 100 * 1024);
  try {
    write_checkpoint(path, synthetic(2, 4000));  // ~700 kB: does not fit
    FAIL() << "a checkpoint was written to a full disk";
  } catch (const IoError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find(path + ".part"), std::string::npos) << msg;
    EXPECT_NE(msg.find("No space left on device"), std::string::npos) << msg;
  }
  EXPECT_FALSE(fs::exists(path + ".part"));
  const Checkpoint c = read_checkpoint(path);
  EXPECT_EQ(c.step, 1);
  EXPECT_TRUE(consistent(c, 2000));
}

const char* kTinyShear =
    "[run]\nsettle_time = 0.05\nshear_time = 0.2\nsample_interval = 0.005\nprogress = false\n"
    "[bed]\nlength = 7\nwidth = 6\nheight = 10\n[shear]\npressure = 600\n";

TEST(Faults, RunOnAFullDiskStopsNamingTheFileAndTheKeptCheckpoint) {
  Tmpfs disk("segforce_fault_run_full", "2m", false);
  if (!disk.mounted()) GTEST_SKIP() << disk.why();
  // Snapshots every 2 ms (~45 kB each) fill the 2 MB within the run; checkpoints every 10 ms.
  CaseReader reader = CaseReader::from_string(
      std::string(kTinyShear) + "[output]\nsnapshot_interval = 0.002\ncheckpoint_interval = 0.01\n", "full.toml");
  ShearCase c = read_shear_case(reader);
  c.output = disk.path("full.h5");
  try {
    run_shear(c, reader);
    FAIL() << "the run finished on a 2 MB disk";
  } catch (const IoError& e) {
    const std::string msg = e.what();
    std::printf("[faults] full disk: %s\n", msg.c_str());
    EXPECT_NE(msg.find(disk.path("")), std::string::npos) << msg;
    EXPECT_NE(msg.find("No space left on device"), std::string::npos) << msg;
    EXPECT_NE(msg.find("the last good checkpoint " + default_checkpoint_path(c.output)), std::string::npos) << msg;
  }
  const Checkpoint kept = read_checkpoint(default_checkpoint_path(c.output));
  EXPECT_GT(kept.time, 0);
  EXPECT_FALSE(fs::exists(c.output));
  EXPECT_EQ(summarize(c.output)["status"], "unfinished");
}

TEST(Faults, ReadOnlyFolderStopsTheRunBeforeItStarts) {
  Tmpfs ro("segforce_fault_readonly", "1m", true);
  if (!ro.mounted()) GTEST_SKIP() << ro.why();
  CaseReader reader = CaseReader::from_string(kTinyShear, "ro.toml");
  ShearCase c = read_shear_case(reader);
  c.output = ro.path("result.h5");
  const auto t0 = std::chrono::steady_clock::now();
  try {
    run_shear(c, reader);
    FAIL() << "the run wrote into a read-only folder";
  } catch (const IoError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find(ro.path("")), std::string::npos) << msg;
    EXPECT_NE(msg.find("Read-only file system"), std::string::npos) << msg;
    std::printf("[faults] read-only folder: %s\n", msg.c_str());
  }
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 5.0)
      << "the error came only after the run had computed";
  // Snapshots into a read-only folder, the result elsewhere: refused up front too, naming it.
  c.output = (fs::temp_directory_path() / "segforce_fault_ro_result.h5").string();
  c.files.snapshot_interval = 0.01;
  c.files.snapshot_dir = ro.path("snaps");
  try {
    run_shear(c, reader);
    FAIL() << "snapshots into a read-only folder were accepted";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find(ro.path("snaps")), std::string::npos) << e.what();
  }
  fs::remove(c.output + ".part");
  fs::remove(default_checkpoint_path(c.output));
}

// Runs the segforce executable; returns the child's pid. Output goes to `log`.
pid_t spawn(const std::vector<std::string>& args, const std::string& log) {
  std::vector<char*> argv;
  for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_adddup2(&fa, 1, 2);
  // The child's environment: this process's, with one OpenMP thread. Only the child's: setting
  // them here would change what later tests of this process read (KokkosBackend compares the
  // thread count with OMP_NUM_THREADS).
  std::vector<std::string> env = {"OMP_NUM_THREADS=1", "OMP_PROC_BIND=false", "OMP_WAIT_POLICY=PASSIVE"};
  for (char** e = environ; *e != nullptr; ++e) {
    const std::string kv = *e;
    if (kv.rfind("OMP_NUM_THREADS=", 0) != 0 && kv.rfind("OMP_PROC_BIND=", 0) != 0 && kv.rfind("OMP_WAIT_POLICY=", 0) != 0)
      env.push_back(kv);
  }
  std::vector<char*> envp;
  for (auto& kv : env) envp.push_back(kv.data());
  envp.push_back(nullptr);
  pid_t pid = -1;
  const int rc = posix_spawn(&pid, argv[0], &fa, nullptr, argv.data(), envp.data());
  posix_spawn_file_actions_destroy(&fa);
  return rc == 0 ? pid : -1;
}

int wait_exit(pid_t pid) {
  int status = 0;
  waitpid(pid, &status, 0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

std::string text_of(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// Starts `segforce run` of the case `case_text(out)` in a fresh folder `name`, stops it with
// SIGTERM once it is computing, checks the exit status, the message (`message`, with CASE and
// CKPT replaced by the paths), the summary and the checkpoint (of job `job` unless empty), then
// continues it from the checkpoint for 5 ms of simulated time and stops it again with --stop-at.
void sigterm_and_continue(const char* name, const std::function<std::string(const std::string&)>& case_text,
                          std::string message, const std::string& job) {
  const fs::path dir = fs::temp_directory_path() / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string out = (dir / "run.h5").string(), ckpt = default_checkpoint_path(out);
  const std::string case_file = (dir / "case.toml").string(), log = (dir / "log.txt").string();
  std::ofstream(case_file) << case_text(out);
  for (const auto& [key, value] : {std::pair<std::string, std::string>{"CASE", case_file}, {"CKPT", ckpt}})
    for (std::size_t at; (at = message.find(key)) != std::string::npos;) message.replace(at, key.size(), value);
  const pid_t pid = spawn({SEGFORCE_EXE, "run", case_file, "-q"}, log);
  ASSERT_GT(pid, 0);
  const auto t0 = std::chrono::steady_clock::now();
  while (!fs::exists(out + ".part") && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(60))
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  kill(pid, SIGTERM);
  EXPECT_EQ(wait_exit(pid), kExitInterrupted) << text_of(log);
  const std::string said = text_of(log);
  EXPECT_NE(said.find("stopped by SIGTERM"), std::string::npos) << said;
  EXPECT_NE(said.find(message), std::string::npos) << said;
  const nlohmann::json j = summarize(out);
  EXPECT_EQ(j["status"], "unfinished");
  EXPECT_EQ(j["run"].value("interrupted_by", ""), "SIGTERM");
  const Checkpoint c = read_checkpoint(ckpt);
  if (!job.empty()) {
    EXPECT_EQ(c.job, job);
  }
  EXPECT_GT(c.step, 0);

  char stop_at[32];
  std::snprintf(stop_at, sizeof stop_at, "%.6f", c.time + 0.005);
  const pid_t again = spawn({SEGFORCE_EXE, "run", case_file, "-q", "--restart", ckpt, "--stop-at", stop_at}, log);
  EXPECT_EQ(wait_exit(again), kExitInterrupted) << text_of(log);
  const nlohmann::json j2 = summarize(out);
  EXPECT_EQ(j2["run"].value("interrupted_by", ""), "--stop-at");
  EXPECT_DOUBLE_EQ(j2["run"].value("restarts", 0.0), 1.0);
  EXPECT_GT(read_checkpoint(ckpt).step, c.step);
  fs::remove_all(dir);
}

TEST(Faults, SigtermWritesACheckpointAndTheCommandLineContinuesFromIt) {
  // shear_time = 1000 s: the run is sure to be inside its time loop when the signal comes.
  sigterm_and_continue(
      "segforce_fault_sigterm",
      [](const std::string& out) {
        return "[run]\nsettle_time = 0.05\nshear_time = 1000\nprogress = false\noutput = \"" + out +
               "\"\n[bed]\nlength = 7\nwidth = 6\nheight = 10\n[shear]\npressure = 600\n";
      },
      "--restart CKPT", "");
}

// The same for an intruder run, whichever of its phases the signal meets.
TEST(Faults, SigtermStopsAnIntruderRunWithACheckpointAndTheCommandLineContinuesIt) {
  // measure_time = 1000 s: the run is sure to be inside one of its phases when the signal comes.
  sigterm_and_continue(
      "segforce_fault_sigterm_intruder",
      [](const std::string& out) {
        return "[run]\nsettle_time = 0.02\nshear_time = 0.02\nprogress = false\noutput = \"" + out +
               "\"\n[bed]\nlength = 5\nwidth = 5\nheight = 8\n[intruder]\nsize_ratio = 1.5\n"
               "settle_in_time = 0.01\nmeasure_time = 1000\ntarget_rel_error = 0\n";
      },
      "continue with: segforce run CASE --restart CKPT", "intruder");
}

// The fixed temporary names above are safe under `ctest -j` only because every test process has
// a folder of its own (reference: the contract of tests/main.cpp): TMPDIR, and so
// temp_directory_path(), is segforce_tests_<pid>, an existing folder.
TEST(TestHarness, EachTestProcessHasItsOwnTemporaryFolder) {
  const fs::path tmp = fs::temp_directory_path();
  EXPECT_EQ(tmp.filename().string(), "segforce_tests_" + std::to_string(getpid()));
  EXPECT_TRUE(fs::is_directory(tmp));
  const char* env = std::getenv("TMPDIR");
  ASSERT_NE(env, nullptr);
  EXPECT_EQ(fs::path(env), tmp);
}

}  // namespace
}  // namespace segforce
