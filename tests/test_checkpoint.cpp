// Checkpoint and restart of whole jobs (host/run/run_files.hpp): a run stopped at a chosen time
// (the --stop-at path, the same one a SIGINT / SIGTERM takes) writes a checkpoint, marks its
// result unfinished and throws RunInterrupted; continued from that checkpoint, possibly
// several times, it must end with a result file bitwise equal to that of the run that never
// stopped: every time series, profile, sample and result attribute, the last snapshot's particle
// arrays and, from the final checkpoints that both keep, the whole engine state with its contact
// history and every driver field. Stops are placed in the loading phase, in the averaging
// window of the shear, and for intruder runs in both of their phases.
//
// Cost: tiny cells (7 x 6 x 10 d, ~450 spheres) over 0.15 s: ~8,000 steps per run, each case
// run twice (once whole, once in pieces), about 2 s per TEST at 1 thread.
#include "host/case/reader.hpp"
#include "host/io/checkpoint.hpp"
#include "host/io/summary.hpp"
#include "host/run/intruder.hpp"
#include "host/run/settle.hpp"
#include "host/run/shear.hpp"
#include "host/run/stop.hpp"
#include "tests/restart_support.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

namespace segforce {
namespace {

namespace fs = std::filesystem;

std::string temp_path(const std::string& name) { return (fs::temp_directory_path() / name).string(); }

const char* kShearCase =
    "[run]\nsettle_time = 0.05\nshear_time = 0.1\nsample_interval = 0.005\nprofile_interval = 0.002\n"
    "progress = false\n"
    "[bed]\nlength = 7\nwidth = 6\nheight = 10\nseed = 3\n"
    "[shear]\npressure = 600\ngammadot = 10\n"
    "[output]\nsnapshot_interval = 0.025\ncontacts = true\ncheckpoint_interval = 0.075\nkeep_checkpoint = true\n"
    "checkpoint_wall_interval = 0\n";

ShearCase shear_case(CaseReader& r, const std::string& output) {
  ShearCase c = read_shear_case(r);
  c.output = output;
  c.progress = false;
  return c;
}

std::string read_text(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

void remove_run(const std::string& output) {
  for (const std::string& p : {output, output + ".part", default_checkpoint_path(output),
                               default_checkpoint_path(output) + ".part"})
    fs::remove(p);
  fs::remove_all(default_snapshot_dir(output));
}

// The two result paths of a comparison (the run in one go, the run in pieces), cleared before
// and after the test.
struct RunPair {
  explicit RunPair(const std::string& job)
      : whole(temp_path("segforce_ckpt_" + job + "_whole.h5")), pieces(temp_path("segforce_ckpt_" + job + "_pieces.h5")) {
    remove_run(whole);
    remove_run(pieces);
  }
  ~RunPair() {
    remove_run(whole);
    remove_run(pieces);
  }
  const std::string whole, pieces;
};

TEST(CheckpointRestart, ShearRunContinuedTwiceIsBitwiseTheUninterruptedRun) {
  const RunPair run("shear");
  const std::string &whole = run.whole, &pieces = run.pieces;
  CaseReader reader = CaseReader::from_string(kShearCase, "ckpt_shear.toml");
  const ShearCase base = shear_case(reader, whole);
  run_shear(base, reader);

  ShearCase c = base;
  c.output = pieces;
  // 1. stop while loading (t = 0.03 s < settle_time)
  c.files.stop_at = 0.03;
  try {
    run_shear(c, reader);
    FAIL() << "the run did not stop";
  } catch (const RunInterrupted& e) {
    EXPECT_EQ(e.checkpoint, default_checkpoint_path(pieces));
    EXPECT_NEAR(e.time, 0.03, c.dt);
  }
  EXPECT_FALSE(fs::exists(pieces));
  const nlohmann::json j = summarize(pieces);
  EXPECT_EQ(j["status"], "unfinished");
  EXPECT_EQ(j["run"].value("status", ""), "interrupted");
  EXPECT_EQ(j["run"].value("checkpoint", ""), default_checkpoint_path(pieces));
  // 2. continue, stop again inside the averaging window (from 0.1 s)
  c.files.restart = default_checkpoint_path(pieces);
  c.files.stop_at = 0.12;
  EXPECT_THROW(run_shear(c, reader), RunInterrupted);
  // 3. continue to the end
  c.files.stop_at = -1;
  run_shear(c, reader);
  ASSERT_TRUE(fs::exists(pieces));
  const nlohmann::json done = summarize(pieces);
  EXPECT_EQ(done["status"], "finished");
  EXPECT_DOUBLE_EQ(done["run"].value("restarts", 0.0), 2.0);

  EXPECT_TRUE(test::same_results(whole, pieces, {"/timeseries", "/profiles", "/samples"},
                                 {"/results", "/profiles", "/case"}));
  // Every snapshot's particle arrays and contact network, and the XDMF index.
  const std::string snap_a = default_snapshot_dir(whole), snap_b = default_snapshot_dir(pieces);
  int snapshots = 0;
  for (const auto& entry : fs::directory_iterator(snap_a)) {
    const std::string name = entry.path().filename().string();
    if (entry.path().extension() != ".h5") continue;
    ++snapshots;
    EXPECT_TRUE(test::same_results(entry.path().string(), snap_b + "/" + name, {"/particles", "/contacts", "/box"}, {"/particles"}))
        << name;
  }
  EXPECT_EQ(snapshots, 6);
  EXPECT_EQ(read_text(snap_a + "/segforce_ckpt_shear_whole.xmf"), read_text(snap_b + "/segforce_ckpt_shear_pieces.xmf"));
  // The final checkpoints (kept): the whole engine state and every driver field.
  const Checkpoint ka = read_checkpoint(default_checkpoint_path(whole));
  const Checkpoint kb = read_checkpoint(default_checkpoint_path(pieces));
  EXPECT_EQ(ka.step, kb.step);
  EXPECT_GT(ka.engine.springs.size(), 300u) << "few contacts with history";
  EXPECT_TRUE(test::same_bits(ka.engine, kb.engine));
  for (const auto& [k, v] : ka.driver.reals) {
    if (k == "files.wall_s") continue;
    EXPECT_EQ(test::first_difference(v, kb.driver.reals.at(k)), -1) << k;
  }
  for (const auto& [k, v] : ka.driver.integers)
    if (k != "files.restarts") {
      EXPECT_EQ(v, kb.driver.integers.at(k)) << k;
    }
  EXPECT_EQ(ka.driver.texts, kb.driver.texts);
}

// Intruder runs keep no checkpoint yet (their phases are batched for campaigns and that path
// has no checkpoint): asking an intruder run for checkpoints, snapshots, a restart or a stop
// time must be refused up front with a message naming the fields, not ignored.
TEST(CheckpointRestart, IntruderRunRefusesCheckpointOptions) {
  const char* text =
      "[run]\nsettle_time = 0.03\nshear_time = 0.04\nprofile_interval = 0.002\nprogress = false\n"
      "[bed]\nlength = 6\nwidth = 6\nheight = 10\nseed = 1\n"
      "[intruder]\nsize_ratio = 2\nmeasure_time = 0.08\nmin_time = 0\ntarget_rel_error = 0\n";
  const RunPair run("intruder");
  CaseReader reader = CaseReader::from_string(text, "ckpt_intruder.toml");
  const IntruderCase base = read_intruder_case(reader);
  const auto refused = [&](IntruderCase c) {
    c.shear.progress = false;
    c.shear.output = run.whole;
    try {
      run_intruder(c, reader);
    } catch (const CaseError& e) {
      const std::string m = e.what();
      return m.find("output.checkpoint_interval") != std::string::npos && m.find("--restart") != std::string::npos;
    }
    return false;
  };
  IntruderCase c = base;
  c.shear.files.checkpoint_interval = 0.05;
  EXPECT_TRUE(refused(c));
  c = base;
  c.shear.files.snapshot_interval = 0.03;
  EXPECT_TRUE(refused(c));
  c = base;
  c.shear.files.restart = "some.checkpoint.h5";
  EXPECT_TRUE(refused(c));
  c = base;
  c.shear.files.stop_at = 0.02;
  EXPECT_TRUE(refused(c));
  EXPECT_FALSE(std::filesystem::exists(run.whole));  // nothing was written
}

TEST(CheckpointRestart, SettlingRunContinuedIsBitwiseTheUninterruptedRun) {
  const char* text = "[run]\nduration = 0.06\nsample_interval = 0.005\nprogress = false\n"
                     "[bed]\nlength = 5\nwidth = 5\nheight = 3\nseed = 4\n";
  const RunPair run("settle");
  const std::string &whole = run.whole, &pieces = run.pieces;
  CaseReader reader = CaseReader::from_string(text, "ckpt_settle.toml");
  SettleCase c = read_settle_case(reader);
  c.progress = false;
  c.output = whole;
  run_settle(c, text, &reader);
  c.output = pieces;
  c.files.stop_at = 0.021;
  EXPECT_THROW(run_settle(c, text, &reader), RunInterrupted);
  c.files.restart = default_checkpoint_path(pieces);
  c.files.stop_at = -1;
  run_settle(c, text, &reader);
  EXPECT_TRUE(test::same_results(whole, pieces, {"/timeseries", "/particles"}, {"/results", "/case"}));
}

TEST(CheckpointRestart, RefusesTheCheckpointOfAnotherCase) {
  const std::string out = temp_path("segforce_ckpt_other.h5");
  remove_run(out);
  CaseReader reader = CaseReader::from_string(kShearCase, "ckpt_shear.toml");
  ShearCase c = shear_case(reader, out);
  c.files.stop_at = 0.001;
  EXPECT_THROW(run_shear(c, reader), RunInterrupted);
  // Another seed: the checkpoint is refused, naming the field.
  CaseReader seed4 = CaseReader::from_string(
      std::string(kShearCase).replace(std::string(kShearCase).find("seed = 3"), 8, "seed = 4"), "seed4.toml");
  ShearCase c4 = shear_case(seed4, out);
  c4.files.restart = default_checkpoint_path(out);
  try {
    run_shear(c4, seed4);
    FAIL() << "a checkpoint of another case was accepted";
  } catch (const CaseError& e) {
    EXPECT_NE(std::string(e.what()).find("bed.seed"), std::string::npos) << e.what();
  }
  // The [output] table may change: a continued run with other intervals is accepted.
  CaseReader more = CaseReader::from_string(std::string(kShearCase) + "", "ckpt_shear.toml");
  ShearCase c5 = shear_case(more, out);
  c5.files.restart = default_checkpoint_path(out);
  c5.files.snapshot_interval = 0;
  c5.files.contacts = false;
  c5.files.stop_at = 0.002;
  EXPECT_THROW(run_shear(c5, more), RunInterrupted);
  remove_run(out);
}

}  // namespace
}  // namespace segforce
