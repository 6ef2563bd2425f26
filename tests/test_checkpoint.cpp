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
// run twice (once whole, once in pieces), about 2 s per TEST at 1 thread (the intruder run,
// R = 1.5 in 5 x 5 x 8 d over 0.35 s, about the same).
#include "host/case/reader.hpp"
#include "host/io/checkpoint.hpp"
#include "host/io/h5_read.hpp"
#include "host/io/series.hpp"
#include "host/io/summary.hpp"
#include "host/run/intruder.hpp"
#include "host/run/settle.hpp"
#include "host/run/shear.hpp"
#include "host/run/stop.hpp"
#include "tests/restart_support.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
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

// An intruder run (phase A: the bed loaded and sheared; phase B: a new engine with the intruder,
// its settle-in and the sampled measurement with its stopping rule) stopped once in each phase
// and continued: the result (the intruder's series, z_eq, F and their errors, the stop reason),
// the snapshots across both phases and the final checkpoint are bitwise those of the run that
// never stopped. The target error (2) is loose on purpose, so that the stopping rule surely ends
// the measurement at its first look (0.25 s in), after the second restart. ~0.35 s simulated per run.
const char* kIntruderCase =
    "[run]\nsettle_time = 0.03\nshear_time = 0.04\nprofile_interval = 0.002\nprogress = false\n"
    "[bed]\nlength = 5\nwidth = 5\nheight = 8\nseed = 1\n"
    "[intruder]\nsize_ratio = 1.5\nsettle_in_time = 0.02\nmeasure_time = 0.3\nmin_time = 0\ntarget_rel_error = 2\n"
    "[output]\nsnapshot_interval = 0.1\ncheckpoint_interval = 0.06\nkeep_checkpoint = true\n"
    "checkpoint_wall_interval = 0\n";

IntruderCase intruder_case(CaseReader& r, const std::string& output) {
  IntruderCase c = read_intruder_case(r);
  c.shear.output = output;
  c.shear.progress = false;
  return c;
}

TEST(CheckpointRestart, IntruderRunContinuedInBothPhasesIsBitwiseTheUninterruptedRun) {
  const RunPair run("intruder");
  const std::string &whole = run.whole, &pieces = run.pieces;
  CaseReader reader = CaseReader::from_string(kIntruderCase, "ckpt_intruder.toml");
  const IntruderCase base = intruder_case(reader, whole);
  const IntruderResult ra = run_intruder(base, reader);
  ASSERT_GT(ra.samples, 100);
  EXPECT_EQ(ra.stop_reason, "target uncertainty reached") << "the test would not see the stopping rule's state";

  IntruderCase c = base;
  c.shear.output = pieces;
  // 1. stop in phase A, inside the shear's phi-sampling window (from 0.05 s)
  c.shear.files.stop_at = 0.055;
  try {
    run_intruder(c, reader);
    FAIL() << "the run did not stop";
  } catch (const RunInterrupted& e) {
    EXPECT_EQ(e.checkpoint, default_checkpoint_path(pieces));
    EXPECT_NEAR(e.time, 0.055, c.shear.dt);
  }
  EXPECT_FALSE(fs::exists(pieces));
  const nlohmann::json j = summarize(pieces);
  EXPECT_EQ(j["status"], "unfinished");
  EXPECT_EQ(j["run"].value("interrupted_by", ""), "--stop-at");
  EXPECT_EQ(read_checkpoint(default_checkpoint_path(pieces)).driver.texts.at("phase"), "beds");
  // 2. continue, stop in phase B (0.07 s + 0.02 s settle-in + 0.15 s of samples)
  c.shear.files.restart = default_checkpoint_path(pieces);
  c.shear.files.stop_at = 0.24;
  EXPECT_THROW(run_intruder(c, reader), RunInterrupted);
  const Checkpoint in_b = read_checkpoint(default_checkpoint_path(pieces));
  EXPECT_EQ(in_b.driver.texts.at("phase"), "intruders");
  EXPECT_GT(in_b.driver.reals.at("intruders.0.series.z").size(), 100u);
  // 3. continue to the end
  c.shear.files.stop_at = -1;
  const IntruderResult rb = run_intruder(c, reader);
  ASSERT_TRUE(fs::exists(pieces));
  const nlohmann::json done = summarize(pieces);
  EXPECT_EQ(done["status"], "finished");
  EXPECT_DOUBLE_EQ(done["run"].value("restarts", 0.0), 2.0);

  EXPECT_EQ(ra.stop_reason, rb.stop_reason);
  EXPECT_EQ(ra.samples, rb.samples);
  for (auto [x, y] : {std::pair{ra.z_eq, rb.z_eq}, {ra.z_eq_err, rb.z_eq_err}, {ra.force, rb.force},
                      {ra.force_err, rb.force_err}, {ra.f_over_buoyancy_err, rb.f_over_buoyancy_err},
                      {ra.phi, rb.phi}, {ra.phi_err, rb.phi_err}, {ra.contact_ratio, rb.contact_ratio},
                      {ra.slip, rb.slip}, {ra.measured_time, rb.measured_time}})
    EXPECT_EQ(std::memcmp(&x, &y, sizeof x), 0) << x << " vs " << y;
  EXPECT_TRUE(test::same_results(whole, pieces, {"/intruder"}, {"/results", "/case"}));
  // Snapshots at 0 and 0.1 .. 0.3 s: phase A's bed, then the bed with the intruder.
  const std::string snap_a = default_snapshot_dir(whole), snap_b = default_snapshot_dir(pieces);
  int snapshots = 0;
  for (const auto& entry : fs::directory_iterator(snap_a)) {
    if (entry.path().extension() != ".h5") continue;
    ++snapshots;
    const std::string name = entry.path().filename().string();
    EXPECT_TRUE(test::same_results(entry.path().string(), snap_b + "/" + name, {"/particles", "/box"}, {"/particles"}))
        << name;
  }
  EXPECT_EQ(snapshots, 4);
  EXPECT_EQ(read_text(snap_a + "/segforce_ckpt_intruder_whole.xmf"),
            read_text(snap_b + "/segforce_ckpt_intruder_pieces.xmf"));
  // The final checkpoints (kept): engine state with contact history and every driver field.
  const Checkpoint ka = read_checkpoint(default_checkpoint_path(whole));
  const Checkpoint kb = read_checkpoint(default_checkpoint_path(pieces));
  EXPECT_EQ(ka.step, kb.step);
  EXPECT_GT(ka.engine.springs.size(), 300u) << "few contacts with history";
  EXPECT_TRUE(test::same_bits(ka.engine, kb.engine));
  for (const auto& [k, v] : ka.driver.reals) {
    if (k == "files.wall_s" || k == "intruders.0.result.wall_s") continue;
    EXPECT_EQ(test::first_difference(v, kb.driver.reals.at(k)), -1) << k;
  }
  for (const auto& [k, v] : ka.driver.integers)
    if (k != "files.restarts") {
      EXPECT_EQ(v, kb.driver.integers.at(k)) << k;
    }
  EXPECT_EQ(ka.driver.texts, kb.driver.texts);
}

// A checkpoint of another intruder case (another seed) or of another job is refused, naming why.
TEST(CheckpointRestart, IntruderRunRefusesTheCheckpointOfAnotherCaseOrJob) {
  const RunPair run("intruder_other");
  CaseReader reader = CaseReader::from_string(kIntruderCase, "ckpt_intruder.toml");
  IntruderCase c = intruder_case(reader, run.whole);
  c.shear.files.stop_at = 0.001;
  EXPECT_THROW(run_intruder(c, reader), RunInterrupted);
  const std::string ckpt = default_checkpoint_path(run.whole);
  const std::string text(kIntruderCase);
  CaseReader seed2 = CaseReader::from_string(std::string(text).replace(text.find("seed = 1"), 8, "seed = 2"), "s2.toml");
  IntruderCase c2 = intruder_case(seed2, run.pieces);
  c2.shear.files.restart = ckpt;
  try {
    run_intruder(c2, seed2);
    FAIL() << "a checkpoint of another case was accepted";
  } catch (const CaseError& e) {
    EXPECT_NE(std::string(e.what()).find("bed.seed"), std::string::npos) << e.what();
  }
  CaseReader shear = CaseReader::from_string(kShearCase, "ckpt_shear.toml");
  ShearCase s = shear_case(shear, run.pieces);
  s.files.restart = ckpt;
  try {
    run_shear(s, shear);
    FAIL() << "the checkpoint of an intruder run was accepted by a shear run";
  } catch (const CaseError& e) {
    EXPECT_NE(std::string(e.what()).find("intruder run"), std::string::npos) << e.what();
  }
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

// A shear checkpoint written before /timeseries/max_overlap_ratio and the overlap warnings'
// record existed (made here by erasing both from a new one's driver state): the run goes on, and
// its file has the series at full length, NaN before the checkpoint and measured after it.
TEST(CheckpointRestart, AShearCheckpointOfBeforeTheOverlapSeriesGoesOn) {
  const std::string out = temp_path("segforce_ckpt_old_overlap.h5");
  remove_run(out);
  CaseReader reader = CaseReader::from_string(kShearCase, "ckpt_shear.toml");
  ShearCase c = shear_case(reader, out);
  c.files.snapshot_interval = 0;
  c.files.contacts = false;
  c.files.stop_at = 0.08;  // into the shear (settle_time 0.05 s)
  EXPECT_THROW(run_shear(c, reader), RunInterrupted);
  const std::string ckpt = default_checkpoint_path(out);
  Checkpoint old = read_checkpoint(ckpt);
  ASSERT_EQ(old.driver.reals.count("series/timeseries/max_overlap_ratio"), 1u);
  ASSERT_EQ(old.driver.reals.count("warned_overlap"), 1u);
  const std::size_t before = old.driver.reals.at("series/timeseries/time").size();
  ASSERT_GT(before, 0u);
  old.driver.reals.erase("series/timeseries/max_overlap_ratio");
  old.driver.reals.erase("warned_overlap");
  write_checkpoint(ckpt, old);
  c.files.restart = ckpt;
  c.files.stop_at = -1;
  run_shear(c, reader);
  {
    H5TableReader f(out);
    const std::vector<double> t = f.numbers("/timeseries/time"), ov = f.numbers("/timeseries/max_overlap_ratio");
    ASSERT_EQ(ov.size(), t.size());
    ASSERT_GT(t.size(), before);
    for (std::size_t k = 0; k < ov.size(); ++k) {
      if (k < before)
        EXPECT_TRUE(std::isnan(ov[k])) << "sample " << k;
      else
        EXPECT_GT(ov[k], 0) << "sample " << k << ": a loaded bed's contacts overlap";
    }
  }
  remove_run(out);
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
  // Continues the run from its checkpoint with `extra` added to the case and other output settings,
  // to simulated time `stop`: accepted, it stops there.
  const auto continue_with = [&](const std::string& extra, const std::string& name, double stop) {
    CaseReader r = CaseReader::from_string(std::string(kShearCase) + extra, name);
    ShearCase cc = shear_case(r, out);
    cc.files.restart = default_checkpoint_path(out);  // the last one's: its output settings
    cc.files.snapshot_interval = 0;
    cc.files.contacts = false;
    cc.files.stop_at = stop;
    EXPECT_THROW(run_shear(cc, r), RunInterrupted) << name;
  };
  // The [output] table may change: a continued run with other intervals is accepted.
  continue_with("", "ckpt_shear.toml", 0.002);
  // So may numerics.skin_follows_dt (it acts on batches of several time steps only): accepted.
  continue_with("[numerics]\nskin_follows_dt = false\n", "ckpt_shear_follow.toml", 0.003);
  // And numerics.skin_speed_exponent (a run with checkpoints keeps the case's skin): accepted.
  continue_with("[numerics]\nskin_speed_exponent = 0\n", "ckpt_shear_speed.toml", 0.004);
  // And numerics.overlap_stop (a run stopped at the limit goes on from its last checkpoint with a
  // larger one): accepted.
  continue_with("[numerics]\noverlap_stop = 0.3\n", "ckpt_shear_stop.toml", 0.005);
  remove_run(out);
}

// A series that a later version added (SeriesSet's added_later) is read from a checkpoint without
// it as NaN for the samples so far, so that the older run goes on; any other missing series still
// refuses the checkpoint, naming the field (StateReader).
TEST(Checkpoint, ASeriesAddedLaterReadsAsNaNFromAnOlderCheckpoint) {
  const auto make = [] { return SeriesSet({{"/t", "s"}, {"/a", ""}, {"/new", ""}}, {"/new"}); };
  SeriesSet before = make();
  for (double t : {0.1, 0.2, 0.3}) {
    before.append("/t", t);
    before.append("/a", 10 * t);
    before.append("/new", 100 * t);
  }
  DriverState saved;
  StateWriter write(saved);
  before.fields(write);
  ASSERT_EQ(saved.reals.count("series/new"), 1u);
  saved.reals.erase("series/new");  // as an older version wrote it
  SeriesSet after = make();
  StateReader read(saved);
  after.fields(read);
  EXPECT_EQ(after.values("/a"), before.values("/a"));
  ASSERT_EQ(after.values("/new").size(), 3u);
  for (double v : after.values("/new")) EXPECT_TRUE(std::isnan(v));
  after.append("/new", 4);  // the continued run records it from here on
  EXPECT_EQ(after.values("/new").back(), 4);

  saved.reals.erase("series/a");  // not added later: refused, naming the field
  SeriesSet again = make();
  try {
    again.fields(read);
    FAIL() << "a checkpoint without series/a was accepted";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("series/a"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace segforce
