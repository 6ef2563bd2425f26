// Campaigns (host/campaign/): campaign files expand into validated members; shards are disjoint
// and cover the campaign; a batched campaign gives every member the same results as running the
// members one by one (the engine's systems are independent: kernels/engine.hpp), so the union of
// shards run one by one equals the full campaign run batched; an interrupted campaign resumes,
// keeping what was finished and redoing what was cut off; the command line runs a reduced
// campaign end to end (table, fit, phase diagram, figure script); `--gpus N` worker processes
// give the one-process table, survive a worker's death, pass a stop on and refuse bad values.
//
// Cost: the runs use a 6 x 6 x 8 d cell (~310 spheres, the smallest that holds R = 2) with 0.1 s
// of loading, 0.1 s of shear and at most 0.3 s of measurement, about 2 s of CPU per member; members
// that share a bed share its phase A when batched.
#include "host/campaign/analysis.hpp"
#include "host/campaign/campaign.hpp"
#include "host/campaign/runner.hpp"
#include "host/campaign/workers.hpp"
#include "host/io/summary.hpp"
#include "host/run/kokkos_init.hpp"

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <future>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <thread>
#include <unistd.h>
#include <vector>

namespace {

namespace fs = std::filesystem;
using segforce::Campaign;
using segforce::CaseError;
using segforce::ResultsTable;

fs::path fresh_dir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("segforce_campaign_" + name + "_" + std::to_string(getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

std::string expect_case_error(const std::string& text, const std::string& name = "bad.toml") {
  try {
    segforce::read_campaign_text(text, name);
  } catch (const CaseError& e) {
    return e.what();
  }
  ADD_FAILURE() << "no CaseError for:\n" << text;
  return "";
}

const char* kTinyBase =
    "[run]\nsettle_time = 0.1\nshear_time = 0.1\n"
    "[bed]\nlength = 6\nwidth = 6\nheight = 8\nseed = 1\n"
    "[intruder]\nmeasure_time = 0.3\nmin_time = 0.1\ntarget_rel_error = 10\n";

// Three members on one bed: two tethered (they stop at the first check, 0.25 s, on the loose
// target, an input that only has to let both stop: with the walls and loading of 2026-12 the
// relative error of F of the R_rho = 2 member was still above 1.5 there, 0.95 at 0.3 s) and one
// frictionless untethered
// intruder (runs to the 0.3 s limit).
std::string tiny_campaign(const fs::path& dir) {
  return "[campaign]\nname = \"tiny\"\noutput = \"" + (dir / "table.h5").string() +
         "\"\n"
         "[[sweep]]\nlabel = \"tethered\"\nR = [2]\nR_rho = [1, 2]\n"
         "[[sweep]]\nlabel = \"free\"\ntethered = false\nR = [1.5]\nmu_i = [0]\n" +
         std::string(kTinyBase);
}

Campaign write_and_read(const fs::path& dir, const std::string& text) {
  const fs::path file = dir / "campaign.toml";
  std::ofstream(file) << text;
  return segforce::read_campaign(file.string());
}

segforce::CampaignRun run(const Campaign& c, std::size_t batch, const std::string& shard = "1/1") {
  segforce::CampaignOptions o;
  o.shard = segforce::parse_shard(shard);
  o.max_members = batch;
  o.progress = false;
  return segforce::run_campaign(c, o);
}

// Columns that depend on the batch or on the profile sums (atomics: last bits may differ between
// thread schedules, kernels/profiles.hpp), not on the trajectory.
bool loose_column(const std::string& c) {
  return c == "phi" || c == "phi_err" || c == "f_over_buoyancy" || c == "f_over_buoyancy_err" || c == "I";
}
bool batch_column(const std::string& c) {
  return c == "wall_time" || c == "batch" || c == "batch_members" || c == "batch_particles";
}

void expect_same_results(const ResultsTable& a, const ResultsTable& b, const std::string& what) {
  ASSERT_EQ(a.rows.size(), b.rows.size()) << what;
  ASSERT_EQ(a.columns, b.columns) << what;
  for (std::size_t r = 0; r < a.rows.size(); ++r) {
    EXPECT_EQ(a.name[r], b.name[r]) << what;
    EXPECT_EQ(a.stop_reason[r], b.stop_reason[r]) << what << " " << a.name[r];
    for (std::size_t k = 0; k < a.columns.size(); ++k) {
      const std::string& c = a.columns[k];
      const double x = a.rows[r][k], y = b.rows[r][k];
      if (batch_column(c)) continue;
      if (std::isnan(x) || std::isnan(y)) {
        EXPECT_TRUE(std::isnan(x) && std::isnan(y)) << what << " " << a.name[r] << " " << c << ": " << x << " vs " << y;
      } else if (loose_column(c)) {
        EXPECT_NEAR(x, y, 1e-12 * std::fabs(x)) << what << " " << a.name[r] << " " << c;
      } else {
        EXPECT_EQ(x, y) << what << " " << a.name[r] << " " << c;  // bit for bit
      }
    }
  }
}

// Runs a shell command; its exit status (-1: it did not exit), stdout and stderr into *out.
int shell(const std::string& cmd, std::string* out = nullptr) {
  FILE* p = popen((cmd + " 2>&1").c_str(), "r");
  std::string o;
  char buf[512];
  while (p && std::fgets(buf, sizeof buf, p)) o += buf;
  const int rc = p ? pclose(p) : -1;
  if (out) *out = o;
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

std::string read_text(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

std::size_t occurrences(const std::string& text, const std::string& what) {
  std::size_t n = 0;
  for (auto p = text.find(what); p != std::string::npos; p = text.find(what, p + what.size())) ++n;
  return n;
}

// run_campaign with its log captured (the options' own log is replaced).
segforce::CampaignRun run_logged(const Campaign& c, segforce::CampaignOptions o, std::string& log) {
  std::FILE* f = std::tmpfile();
  o.log = f;
  const segforce::CampaignRun r = segforce::run_campaign(c, o);
  std::rewind(f);
  char buf[512];
  log.clear();
  while (std::fgets(buf, sizeof buf, f)) log += buf;
  std::fclose(f);
  return r;
}

// --- The campaign file ---------------------------------------------------------------------

TEST(CampaignFile, ExpandsBlocksRangesAndSharedMembers) {
  const fs::path dir = fresh_dir("expand");
  const std::string text =
      "[campaign]\nname = \"x\"\noutput = \"" + (dir / "x.h5").string() +
      "\"\nfigures = [\"2b\"]\n"
      "[[sweep]]\nlabel = \"A\"\nR = {from = 1, to = 2, count = 3}\nR_rho = [1, 2]\n"
      "[[sweep]]\nlabel = \"B\"\nR = {from = 0.5, to = 2, count = 3, spacing = \"log\"}\n"
      "[[sweep]]\nlabel = \"C\"\nrho = [1250]\nrho_i = [2500]\nR = [2]\nseed = {from = 3, to = 5, step = 1}\n"
      "[[sweep]]\nlabel = \"D\"\ntethered = false\nP0 = [1200]\ngammadot = [5]\ng = [5]\nR = [2]\n" +
      std::string(kTinyBase);
  const Campaign c = write_and_read(dir, text);
  // A: 3 x 2 = 6; B: R = 0.5, 1, 2 with R_rho = 1 (its default): R = 1 and 2 are members of A
  // already (one member, both labels); C: 3 seeds; D: 1.
  ASSERT_EQ(c.members.size(), 6u + 1u + 3u + 1u);
  EXPECT_EQ(c.figures, std::vector<std::string>({"2b"}));
  EXPECT_EQ(c.member_dir, (dir / "x_members").string());
  const auto& m0 = c.members[0];
  EXPECT_DOUBLE_EQ(m0.values.at("R"), 1);
  EXPECT_DOUBLE_EQ(m0.values.at("R_rho"), 1);
  EXPECT_DOUBLE_EQ(c.members[2].values.at("R"), 1.5);  // linear range, last quantity fastest
  EXPECT_DOUBLE_EQ(c.members[2].values.at("R_rho"), 1);
  EXPECT_EQ(c.members[0].label, "A | B");  // R = 1, R_rho = 1 is in both
  EXPECT_EQ(c.members[0].groups, std::vector<std::size_t>({0, 1}));
  EXPECT_EQ(c.members[4].label, "A | B");  // R = 2, R_rho = 1
  EXPECT_EQ(c.members[6].label, "B");
  EXPECT_DOUBLE_EQ(c.members[6].values.at("R"), 0.5);
  for (int k = 0; k < 3; ++k) {
    const auto& m = c.members[7 + k];
    EXPECT_DOUBLE_EQ(m.values.at("rho"), 1250);
    EXPECT_DOUBLE_EQ(m.values.at("R_rho"), 2);  // rho_i / rho
    EXPECT_DOUBLE_EQ(m.values.at("rho_i"), 2500);
    EXPECT_DOUBLE_EQ(m.values.at("seed"), 3 + k);
  }
  const auto& d = c.members[10];
  segforce::CaseReader r;
  const segforce::IntruderCase ic = segforce::member_case(d, r);
  EXPECT_FALSE(ic.tethered);
  EXPECT_DOUBLE_EQ(ic.shear.pressure, 1200);
  EXPECT_DOUBLE_EQ(ic.shear.gammadot, 5);
  EXPECT_DOUBLE_EQ(ic.shear.g, 5);
  EXPECT_EQ(ic.shear.output, d.file);  // the member's case writes its own file
  EXPECT_DOUBLE_EQ(ic.measure_time, 0.3);  // the base applies
  std::set<std::string> names, keys;
  for (const auto& m : c.members) {
    names.insert(m.name);
    keys.insert(m.key);
    EXPECT_EQ(m.file, c.member_dir + "/" + m.name + ".h5");
  }
  EXPECT_EQ(names.size(), c.members.size());
  EXPECT_EQ(keys.size(), c.members.size());
  // Same campaign, another output folder: the same members (keys do not depend on paths).
  const Campaign c2 = segforce::read_campaign_text(
      "[campaign]\nname = \"x\"\noutput = \"elsewhere/x.h5\"\n" + text.substr(text.find("figures")), "other.toml");
  EXPECT_EQ(c2.key, c.key);
  // numerics.skin_follows_dt changes a batch's rebuilds, not its results: not part of the keys;
  // numerics.skin_follows_dt = 3 names the field.
  const Campaign c3 = segforce::read_campaign_text(
      text + "[numerics]\nskin_follows_dt = false\n", "no_follow.toml");
  ASSERT_EQ(c3.members.size(), c.members.size());
  for (std::size_t k = 0; k < c.members.size(); ++k) EXPECT_EQ(c3.members[k].key, c.members[k].key);
  const std::string bad = expect_case_error(text + "[numerics]\nskin_follows_dt = 3\n");
  EXPECT_NE(bad.find("numerics.skin_follows_dt"), std::string::npos) << bad;
  EXPECT_NE(bad.find("must be true or false"), std::string::npos) << bad;
  // numerics.skin_speed_exponent likewise: no key changes; out of [0, 2] names the field and range.
  const Campaign c4 = segforce::read_campaign_text(text + "[numerics]\nskin_speed_exponent = 1\n", "speed1.toml");
  ASSERT_EQ(c4.members.size(), c.members.size());
  for (std::size_t k = 0; k < c.members.size(); ++k) EXPECT_EQ(c4.members[k].key, c.members[k].key);
  const std::string steep = expect_case_error(text + "[numerics]\nskin_speed_exponent = 2.5\n");
  EXPECT_NE(steep.find("numerics.skin_speed_exponent"), std::string::npos) << steep;
  EXPECT_NE(steep.find("[0, 2]"), std::string::npos) << steep;
  // numerics.overlap_stop decides only whether a run stops (a run that went on under one limit is
  // the same bits under a larger one): not part of the keys; out of (0, 0.5] names field and range.
  const Campaign c5 = segforce::read_campaign_text(text + "[numerics]\noverlap_stop = 0.3\n", "stop3.toml");
  ASSERT_EQ(c5.members.size(), c.members.size());
  for (std::size_t k = 0; k < c.members.size(); ++k) EXPECT_EQ(c5.members[k].key, c.members[k].key);
  for (const char* v : {"0", "0.6", "-0.1"}) {
    const std::string stop = expect_case_error(text + "[numerics]\noverlap_stop = " + v + "\n");
    EXPECT_NE(stop.find("numerics.overlap_stop"), std::string::npos) << stop;
    EXPECT_NE(stop.find("(0, 0.5]"), std::string::npos) << stop;
  }
}

TEST(CampaignFile, IncludeTakesTheBlocksOfOtherFiles) {
  const fs::path dir = fresh_dir("include");
  std::ofstream(dir / "a.toml") << "[[sweep]]\nlabel = \"a\"\nR = [1, 2]\n" << kTinyBase;
  std::ofstream(dir / "b.toml") << "[campaign]\ninclude = [\"a.toml\"]\n[[sweep]]\nlabel = \"b\"\nR = [1.5]\n"
                                << "[intruder]\nmeasure_time = 9\n";  // b's base is not used by c
  const Campaign c = write_and_read(dir, "[campaign]\ninclude = [\"b.toml\"]\n[[sweep]]\nlabel = \"c\"\nR_rho = [2]\n" +
                                             std::string(kTinyBase));
  ASSERT_EQ(c.members.size(), 4u);
  EXPECT_EQ(c.labels, std::vector<std::string>({"a", "b", "c"}));
  EXPECT_EQ(c.members[0].label, "a");
  EXPECT_EQ(c.members[2].label, "b");
  EXPECT_EQ(c.members[3].label, "c");
  segforce::CaseReader r;
  EXPECT_DOUBLE_EQ(segforce::member_case(c.members[2], r).measure_time, 0.3);
  // a cycle is refused
  std::ofstream(dir / "loop.toml") << "[campaign]\ninclude = [\"loop.toml\"]\n" << kTinyBase;
  const std::string msg = expect_case_error("[campaign]\ninclude = [\"loop.toml\"]\n" + std::string(kTinyBase),
                                            (dir / "main.toml").string());
  EXPECT_NE(msg.find("campaign.include"), std::string::npos) << msg;
}

TEST(CampaignFile, RefusesBadInputNamingTheField) {
  const std::string base = kTinyBase;
  struct Bad {
    std::string text, expect;
  };
  const std::vector<Bad> bad = {
      {"[[sweep]]\nR = [2]\nradius = [1]\n" + base, "sweep[0]: unknown field radius"},
      {"[[sweep]]\nR = [9]\n" + base, "intruder.size_ratio = 9"},
      {"[[sweep]]\nR = [2]\nR_rho = [1]\nrho_i = [2500]\n" + base, "both R_rho and rho_i"},
      {"[[sweep]]\nR = {from = 1, to = 2}\n" + base, "exactly one of count and step"},
      {"[[sweep]]\nR = {from = 1, to = 2, count = 2, spacing = \"cubic\"}\n" + base, "R.spacing"},
      {"[[sweep]]\nR = []\n" + base, "at least one value"},
      {"[[sweep]]\nR = [1, 2, 1]\n" + base, "repeats element 0"},
      {"[[sweep]]\nR = [\"two\"]\n" + base, "must be a number"},
      {"[[sweep]]\nseed = [1.5]\n" + base, "must be an integer"},
      {"[[sweep]]\ntethered = 1\n" + base, "tethered"},
      {"[campaign]\noutputs = \"x.h5\"\n[[sweep]]\nR = [2]\n" + base, "unknown field campaign.outputs"},
      {"[campaign]\nfigures = [\"5\"]\n[[sweep]]\nR = [2]\n" + base, "campaign.figures"},
      {base, "no [[sweep]] block"},
      {"[[sweep]]\nR = [2]\n[run]\noutput = \"x.h5\"\n", "run.output"},
      {"[[sweep]]\nR = [2]\n[bed]\nwidht = 6\n", "bed.widht"},
      {"[[sweep]]\nR = [4]\n" + base, "bed.height"},  // 2 R + 4 d > 8 d
  };
  for (const Bad& b : bad) {
    const std::string msg = expect_case_error(b.text);
    EXPECT_NE(msg.find(b.expect), std::string::npos) << "expected \"" << b.expect << "\" in: " << msg;
    EXPECT_NE(msg.find("bad.toml"), std::string::npos) << msg;
  }
}

TEST(CampaignFile, ShippedPaperCampaignsExpand) {
  struct Expect {
    const char* file;
    std::size_t members;
  };
  const std::vector<Expect> files = {
      {"fig2ab.toml", 60},         {"fig2c.toml", 40},         {"fig2d.toml", 56},
      {"fig3a.toml", 204},         {"fig3a_inset.toml", 16},   {"fig3b.toml", 9},
      {"fig4a.toml", 88},          {"reduced/fig2ab.toml", 20}, {"reduced/fig2c.toml", 16},
      {"reduced/fig2d.toml", 20},  {"reduced/fig3a.toml", 56}, {"reduced/fig3a_inset.toml", 8},
      {"reduced/fig3b.toml", 5},   {"reduced/fig4a.toml", 25},
  };
  for (const Expect& e : files) {
    const std::string path = std::string(SEGFORCE_SOURCE_DIR) + "/cases/paper/" + e.file;
    const Campaign c = segforce::read_campaign(path);
    EXPECT_EQ(c.members.size(), e.members) << e.file;
    EXPECT_FALSE(c.figures.empty()) << e.file;
  }
  // Fig. 4a is the untethered grid; the inset's frictionless block really is frictionless.
  const Campaign f4 = segforce::read_campaign(std::string(SEGFORCE_SOURCE_DIR) + "/cases/paper/fig4a.toml");
  segforce::CaseReader r;
  EXPECT_FALSE(segforce::member_case(f4.members[0], r).tethered);
  EXPECT_DOUBLE_EQ(segforce::member_case(f4.members[0], r).measure_time, 500);
  const Campaign in = segforce::read_campaign(std::string(SEGFORCE_SOURCE_DIR) + "/cases/paper/fig3a_inset.toml");
  EXPECT_DOUBLE_EQ(in.members.back().values.at("mu_i"), 0);
  EXPECT_DOUBLE_EQ(in.members.front().values.at("gammadot"), 1);
}

TEST(CampaignShard, ShardsAreDisjointAndCoverTheCampaign) {
  const Campaign c = segforce::read_campaign_text(
      "[[sweep]]\nR = {from = 0.5, to = 2, count = 11}\nR_rho = [0.5, 1, 2]\n" + std::string(kTinyBase), "s.toml");
  ASSERT_EQ(c.members.size(), 33u);
  for (int n = 1; n <= 7; ++n) {
    std::vector<int> owner(c.members.size(), 0);
    for (int k = 1; k <= n; ++k)
      for (const auto& m : c.members) owner[m.index] += segforce::Shard{k, n}.holds(m.index) ? 1 : 0;
    for (std::size_t i = 0; i < owner.size(); ++i) EXPECT_EQ(owner[i], 1) << "member " << i << " of " << n << " shards";
  }
  EXPECT_THROW(segforce::parse_shard("0/3"), CaseError);
  EXPECT_THROW(segforce::parse_shard("4/3"), CaseError);
  EXPECT_THROW(segforce::parse_shard("2of3"), CaseError);
  const segforce::Shard s = segforce::parse_shard("2/3");
  EXPECT_EQ(s.k, 2);
  EXPECT_EQ(s.n, 3);
  EXPECT_EQ(segforce::campaign_table_path(c, s), "out/s.shard-2-of-3.h5");
  const std::string slurm = segforce::slurm_script(c, 4, "/opt/segforce");
  EXPECT_NE(slurm.find("#SBATCH --array=1-4"), std::string::npos) << slurm;
  EXPECT_NE(slurm.find("--shard \"${SLURM_ARRAY_TASK_ID}/4\""), std::string::npos) << slurm;
  // not -q: the task's output file is a log, and its progress lines are what a user watches
  EXPECT_NE(slurm.find("--shard \"${SLURM_ARRAY_TASK_ID}/4\"\n"), std::string::npos) << slurm;
  EXPECT_NE(slurm.find("out/s.shard-4-of-4.h5"), std::string::npos) << slurm;  // the merge line
}

// Batches by lid speed: a batched engine rebuilds its neighbour list for all systems whenever one
// needs it; a faster lid's system gets a larger skin (pace_skins), and members whose lid speeds
// (u_w = gammadot H) differ by more than --batch-speed-ratio (default 4, which bounds those skins)
// are planned into different batches. Reference: the ratios of the members' gammadot in one cell
// (same H and d).
TEST(CampaignBatches, MembersWhoseLidSpeedsDifferGoToDifferentBatches) {
  const fs::path dir = fresh_dir("speeds");
  const auto text = [&](const std::string& gammadots, const std::string& Rs = "2") {
    return "[campaign]\nname = \"speeds\"\noutput = \"" + (dir / "table.h5").string() +
           "\"\n[[sweep]]\nR = [" + Rs + "]\ngammadot = [" + gammadots + "]\n" + std::string(kTinyBase);
  };
  const auto batches = [&](const std::string& gammadots, double ratio, std::string* log = nullptr,
                           const std::string& Rs = "2") {
    const Campaign c = segforce::read_campaign_text(text(gammadots, Rs), (dir / "speeds.toml").string());
    segforce::CampaignOptions o;
    o.max_members = 16;
    o.progress = false;
    o.dry_run = true;
    o.speed_ratio = ratio;
    std::string text_log;
    const segforce::CampaignRun r = run_logged(c, o, text_log);
    if (log) *log += text_log;
    EXPECT_FALSE(fs::exists(c.member_dir)) << "a dry run ran something";
    return r.batches;
  };
  std::string log;
  EXPECT_EQ(batches("10, 40, 12", 1.5, &log), 2u) << log;  // {10, 12} and {40}
  EXPECT_EQ(occurrences(log, "batch 1: 2 members"), 1u) << log;
  EXPECT_EQ(occurrences(log, "batch 2: 1 member"), 1u) << log;
  EXPECT_EQ(batches("10, 40, 12", 1.1), 3u);   // 12 / 10 = 1.2 > 1.1
  EXPECT_EQ(batches("10, 40, 12", 4.0), 1u);   // 40 / 10 = 4
  EXPECT_EQ(batches("10, 40, 12", 1e300), 1u);
  EXPECT_EQ(batches("12, 40", 3.3), 2u);       // 40 / 12 = 3.33
  EXPECT_EQ(batches("12, 40", 3.34), 1u);
  EXPECT_EQ(batches("10, 15", 1.5), 1u);       // exactly the ratio: together
  EXPECT_EQ(batches("60, 90", 1.5), 1u);       // the same, where gammadot H rounds up
  EXPECT_EQ(batches("10, 15", 1.49), 2u);
  EXPECT_EQ(batches("0", 1.5, nullptr, "1.5, 2"), 1u);  // resting lids together,
  EXPECT_EQ(batches("0, 10", 1e300), 2u);      // and never with moving ones (docs/campaigns.md)
  EXPECT_THROW(batches("10", 0.5), CaseError);
  EXPECT_THROW(batches("10", std::nan("")), CaseError);
  // The command line refuses a ratio below 1 or not a number, naming the option; nothing runs.
  std::ofstream(dir / "campaign.toml") << text("10, 40, 12");
  const std::string base = std::string(SEGFORCE_EXE) + " campaign " + (dir / "campaign.toml").string() + " --dry-run";
  for (const char* bad : {"0.5", "abc", "1.5x", "inf"}) {
    std::string out;
    EXPECT_NE(shell(base + " --batch-speed-ratio " + bad, &out), 0) << bad;
    EXPECT_NE(out.find("--batch-speed-ratio: expected a number >= 1, got " + std::string(bad)), std::string::npos)
        << bad << ":\n" << out;
  }
  std::string out;
  ASSERT_EQ(shell(base + " --batch-speed-ratio 4", &out), 0) << out;
  EXPECT_NE(out.find("to run in 1 batch "), std::string::npos) << out;
  // The default is 4 (docs/campaigns.md): 40 / 10 together, as above; 1.5 (the old default) splits them.
  EXPECT_EQ(segforce::CampaignOptions{}.speed_ratio, 4.0);
  ASSERT_EQ(shell(base, &out), 0) << out;
  EXPECT_NE(out.find("to run in 1 batch "), std::string::npos) << out;
  ASSERT_EQ(shell(base + " --batch-speed-ratio 1.5", &out), 0) << out;
  EXPECT_NE(out.find("to run in 2 batches "), std::string::npos) << out;
  // --gpus passes the ratio on to its workers as given (not rounded to 6 decimals)
  if (segforce::host_backend() || segforce::visible_device_count() >= 2) {
    ASSERT_EQ(shell(base + " --gpus 2 --batch-speed-ratio 1.23456789", &out), 0) << out;
    EXPECT_EQ(occurrences(out, "--batch-speed-ratio 1.23456789"), 2u) << out;  // both workers
  }
  EXPECT_FALSE(fs::exists(dir / "table_members")) << "a dry run ran something";
}

// --- Runs ----------------------------------------------------------------------------------

// The full campaign batched (all three members in one engine, one shared phase A) against its
// two shards run member by member in other folders and merged: the same table, bit for bit but
// for the batch bookkeeping and the profile-derived phi (atomics).
TEST(CampaignRun, ShardUnionRunOneByOneEqualsBatchedCampaign) {
  const fs::path full = fresh_dir("full"), parts = fresh_dir("parts");
  const Campaign cf = write_and_read(full, tiny_campaign(full));
  const Campaign cp = write_and_read(parts, tiny_campaign(parts));
  ASSERT_EQ(cf.key, cp.key);
  ASSERT_EQ(cf.members.size(), 3u);
  const auto t0 = std::chrono::steady_clock::now();
  const segforce::CampaignRun a = run(cf, 16);
  EXPECT_EQ(a.batches, 1u);
  EXPECT_EQ(a.ran, 3u);
  EXPECT_EQ(a.failed, 0u);
  const auto t1 = std::chrono::steady_clock::now();
  const segforce::CampaignRun s1 = run(cp, 1, "1/2"), s2 = run(cp, 1, "2/2");
  const auto t2 = std::chrono::steady_clock::now();
  EXPECT_EQ(s1.in_shard + s2.in_shard, 3u);
  EXPECT_EQ(s1.batches + s2.batches, 3u);  // one member per batch
  std::printf("[campaign] batched %.1f s, one by one %.1f s\n", std::chrono::duration<double>(t1 - t0).count(),
              std::chrono::duration<double>(t2 - t1).count());
  // tables as written
  const ResultsTable tf = segforce::read_results_table(a.table_path);
  const ResultsTable t1s = segforce::read_results_table(s1.table_path);
  const ResultsTable t2s = segforce::read_results_table(s2.table_path);
  EXPECT_EQ(s1.table_path, (parts / "table.shard-1-of-2.h5").string());
  EXPECT_EQ(tf.count(segforce::kMemberFinished), 3u);
  EXPECT_EQ(t1s.count(segforce::kMemberFinished) + t2s.count(segforce::kMemberFinished), 3u);
  EXPECT_EQ(t1s.count(segforce::kMemberPending), s2.in_shard);  // the other shard's rows
  std::vector<std::string> conflicts;
  const ResultsTable merged = segforce::merge_results_tables({t1s, t2s}, &conflicts);
  EXPECT_TRUE(conflicts.empty());
  EXPECT_EQ(merged.count(segforce::kMemberFinished), 3u);
  expect_same_results(tf, merged, "batched vs merged shards");
  // the members' own files hold the same height series, bit for bit
  for (std::size_t k = 0; k < 3; ++k) {
    EXPECT_EQ(tf.stop_reason[k], k < 2 ? "target uncertainty reached" : "time limit") << tf.name[k];
    EXPECT_EQ(tf.at(k, "batch_members"), 3);
    EXPECT_EQ(merged.at(k, "batch_members"), 1);
  }
  EXPECT_EQ(tf.at(2, "tethered"), 0);
  EXPECT_EQ(tf.at(2, "mu_i"), 0);
  EXPECT_TRUE(std::isfinite(tf.at(2, "classification")));
  EXPECT_TRUE(std::isnan(tf.at(0, "classification")));
  EXPECT_LT(tf.at(0, "measured_time"), tf.at(2, "measured_time"));  // finished early, not held back
  EXPECT_GT(tf.at(0, "phi"), 0.5);
  // a table of another campaign is not merged
  ResultsTable other = t2s;
  other.campaign_key = "0000";
  EXPECT_THROW(segforce::merge_results_tables({t1s, other}), std::invalid_argument);
}

// Members on beds of other densities have other time steps (dt is a fraction of the Rayleigh
// time, which grows with sqrt(rho)). They share one batch: phase A shears their beds in one engine
// per time step, phase B measures them all in one engine, each system with its own dt.
// Reference: the same members run one by one (a batch each, whose one engine has that member's
// dt): the same table bit for bit (but for the batch bookkeeping and the profile-derived phi).
TEST(CampaignRun, MembersOfOtherBedDensitiesShareOneBatchAndGiveTheirOwnResults) {
  const auto text = [](const fs::path& dir) {
    return "[campaign]\nname = \"rho\"\noutput = \"" + (dir / "table.h5").string() +
           "\"\n[[sweep]]\nR = [2]\nrho = [1250, 5000]\n[[sweep]]\nR = [2]\nrho = [1250]\nseed = [2]\n" +
           std::string(kTinyBase);
  };
  const fs::path together = fresh_dir("rho_together"), apart = fresh_dir("rho_apart");
  const Campaign ct = write_and_read(together, text(together));
  const Campaign ca = write_and_read(apart, text(apart));
  // Three beds, two of one density (seeds 1 and 2): phase-A groups of two beds and of one.
  ASSERT_EQ(ct.members.size(), 3u);
  segforce::CampaignOptions o;
  o.max_members = 16;
  o.progress = false;
  std::string log;
  {
    o.dry_run = true;
    EXPECT_EQ(run_logged(ct, o, log).batches, 1u);
    EXPECT_EQ(occurrences(log, "batch 1: 3 members on 3 beds"), 1u) << log;
    const std::size_t at = log.find("batch 1:");
    ASSERT_NE(at, std::string::npos) << log;
    const std::string line = log.substr(at, log.find('\n', at) - at);
    EXPECT_NE(line.find(" to "), std::string::npos) << line;  // dt = lo to hi s
    EXPECT_EQ(occurrences(log, "phase A group 1: 2 beds"), 1u) << log;
    EXPECT_EQ(occurrences(log, "phase A group 2: 1 beds"), 1u) << log;
    o.dry_run = false;
  }
  const segforce::CampaignRun a = run_logged(ct, o, log);
  EXPECT_EQ(a.batches, 1u) << log;
  EXPECT_EQ(a.ran, 3u) << log;
  EXPECT_EQ(a.failed, 0u) << log;
  EXPECT_EQ(occurrences(log, "phase A (beds, no intruder): group "), 2u) << log;
  EXPECT_EQ(occurrences(log, "phase B (intruders): 3 systems"), 1u) << log;
  // The rho = 5000 member (the largest dt) needs the fewest steps and ends first: a repack.
  EXPECT_EQ(occurrences(log, " 0 repacks"), 0u) << log;
  const segforce::CampaignRun b = run(ca, 1);
  EXPECT_EQ(b.batches, 3u);
  const ResultsTable ta = segforce::read_results_table(a.table_path);
  const ResultsTable tb = segforce::read_results_table(b.table_path);
  ASSERT_EQ(ta.count(segforce::kMemberFinished), 3u);
  EXPECT_NE(ta.at(0, "dt"), ta.at(1, "dt"));
  EXPECT_EQ(ta.at(0, "dt"), ta.at(2, "dt"));
  EXPECT_EQ(ta.at(0, "batch_members"), 3);
  expect_same_results(ta, tb, "one batch vs one by one");
}

// A batch that fails as a whole (here: CampaignOptions::test_fail_batches_over, as a batch too large
// for the device would) is run again as two halves, cut between beds, and so on until the parts
// run. Reference: the same campaign run as one batch, the same table bit for bit (but for the
// batch bookkeeping); every member finished, none recorded as failed.
// Four tethered members on two beds (seeds), two intruders each, the table in dir.
std::string two_bed_campaign(const std::string& name, const fs::path& dir) {
  return "[campaign]\nname = \"" + name + "\"\noutput = \"" + (dir / "table.h5").string() +
         "\"\n[[sweep]]\nR = [2]\nR_rho = [1, 2]\nseed = [1, 2]\n" + std::string(kTinyBase);
}

TEST(CampaignRun, AFailingBatchIsHalvedUntilItsMembersRun) {
  const auto text = [](const fs::path& dir) { return two_bed_campaign("halves", dir); };
  const fs::path whole = fresh_dir("halves_whole"), parts = fresh_dir("halves_parts"), pairs = fresh_dir("halves_pairs");
  const Campaign cw = write_and_read(whole, text(whole));
  const Campaign cp = write_and_read(parts, text(parts));
  const Campaign cq = write_and_read(pairs, text(pairs));
  ASSERT_EQ(cw.members.size(), 4u);  // 2 beds (seeds) x 2 intruders
  segforce::CampaignOptions o;
  o.max_members = 16;
  o.progress = false;
  std::string log;
  const segforce::CampaignRun w = run_logged(cw, o, log);
  EXPECT_EQ(occurrences(log, "batch 1: 4 members on 2 beds"), 1u) << log;
  EXPECT_EQ(occurrences(log, "stopped"), 0u) << log;
  // Batches of more than one member fail: 4 -> 2 + 2 (one bed each) -> 1 + 1, twice.
  o.test_fail_batches_over = 1;
  const segforce::CampaignRun p = run_logged(cp, o, log);
  EXPECT_EQ(p.ran, 4u) << log;
  EXPECT_EQ(p.failed, 0u) << log;
  EXPECT_EQ(occurrences(log, "its 4 unfinished members run again as batches of 2 and 2"), 1u) << log;
  EXPECT_EQ(occurrences(log, "its 2 unfinished members run again as batches of 1 and 1"), 2u) << log;
  EXPECT_EQ(occurrences(log, "phase B (intruders): 1 systems"), 4u) << log;
  // Batches of more than three fail: 4 -> 2 + 2, which run.
  o.test_fail_batches_over = 3;
  const segforce::CampaignRun q = run_logged(cq, o, log);
  EXPECT_EQ(q.ran, 4u) << log;
  EXPECT_EQ(occurrences(log, "batch 1: 2 members on 1 bed"), 2u) << log;
  EXPECT_EQ(occurrences(log, "phase B (intruders): 2 systems"), 2u) << log;
  const ResultsTable tw = segforce::read_results_table(w.table_path);
  ASSERT_EQ(tw.count(segforce::kMemberFinished), 4u);
  expect_same_results(tw, segforce::read_results_table(p.table_path), "one batch vs halved to single members");
  expect_same_results(tw, segforce::read_results_table(q.table_path), "one batch vs halved once");
}

// A member that sinks every batch it is in (CampaignOptions::test_sink_member, as one whose
// systems the engine refuses would) is cut out by the halving: 4 -> 2 + 2, the part without it
// runs, its part -> 1 + 1, the other member runs and it fails alone and is recorded as failed
// (status, message, its own file), the others finished. Run again without the fault, the
// campaign runs only that member (the finished files are read, not rewritten) and its table is
// the one-batch run's. Reference: the same campaign run as one batch without the fault.
TEST(CampaignRun, AMemberThatSinksEveryBatchIsRecordedFailedAlone) {
  const auto text = [](const fs::path& dir) { return two_bed_campaign("sink", dir); };
  const fs::path whole = fresh_dir("sink_whole"), faulty = fresh_dir("sink_faulty");
  const Campaign cw = write_and_read(whole, text(whole));
  const Campaign cf = write_and_read(faulty, text(faulty));
  ASSERT_EQ(cf.members.size(), 4u);
  segforce::CampaignOptions o;
  o.max_members = 16;
  o.progress = false;
  std::string log;
  const segforce::CampaignRun w = run_logged(cw, o, log);
  const ResultsTable tw = segforce::read_results_table(w.table_path);
  ASSERT_EQ(tw.count(segforce::kMemberFinished), 4u) << log;

  const std::size_t sunk = 1;
  o.test_sink_member = sunk + 1;
  const segforce::CampaignRun f = run_logged(cf, o, log);
  EXPECT_EQ(f.ran, 3u) << log;
  EXPECT_EQ(f.failed, 1u) << log;
  EXPECT_EQ(occurrences(log, "its 4 unfinished members run again as batches of 2 and 2"), 1u) << log;
  EXPECT_EQ(occurrences(log, "its 2 unfinished members run again as batches of 1 and 1"), 1u) << log;
  EXPECT_EQ(occurrences(log, cf.members[sunk].name + " failed: test: member 1 sinks its batch"), 1u) << log;
  const ResultsTable tf = segforce::read_results_table(f.table_path);
  EXPECT_EQ(tf.count(segforce::kMemberFinished), 3u);
  EXPECT_EQ(tf.count(segforce::kMemberFailed), 1u);
  EXPECT_EQ(static_cast<int>(tf.at(sunk, "status")), segforce::kMemberFailed);
  EXPECT_NE(tf.message[sunk].find("sinks its batch"), std::string::npos) << tf.message[sunk];
  ASSERT_TRUE(fs::exists(cf.members[sunk].file));
  std::vector<fs::file_time_type> written;
  for (const segforce::CampaignMember& m : cf.members) written.push_back(fs::last_write_time(m.file));

  o.test_sink_member = 0;
  const segforce::CampaignRun again = run_logged(cf, o, log);
  EXPECT_EQ(again.already_done, 3u) << log;
  EXPECT_EQ(again.ran, 1u) << log;
  EXPECT_EQ(again.failed, 0u) << log;
  EXPECT_EQ(occurrences(log, "batch 1: 1 member on 1 bed"), 1u) << log;
  for (std::size_t k = 0; k < cf.members.size(); ++k)
    if (k != sunk) {
      EXPECT_EQ(fs::last_write_time(cf.members[k].file), written[k]) << cf.members[k].name;
    }
  expect_same_results(tw, segforce::read_results_table(again.table_path), "one batch vs a sunk member run again");
}

// Where a failed batch is cut (reference: the rule of halving_cut, worked by hand): at the bed
// boundary nearest the middle when it lies within the middle half of the members, else in the
// middle; a lone member is not cut.
TEST(CampaignRun, HalvingCutsAtABedNearTheMiddle) {
  using segforce::halving_cut;
  using V = std::vector<std::size_t>;
  EXPECT_EQ(halving_cut(V{0, 0, 1, 1}), 2u);   // the boundary is the middle
  EXPECT_EQ(halving_cut(V{0, 1, 1, 2}), 1u);   // boundaries 1 and 3, one off the middle each: the first
  EXPECT_EQ(halving_cut(V{0, 1, 1, 1, 1, 1, 2, 2}), 6u);  // 1 is too uneven (< 8 / 4), 6 is not
  EXPECT_EQ(halving_cut(V{3, 3, 3, 3, 3}), 2u);  // one bed: the middle
  V many(101, 1);
  many[0] = 0;
  EXPECT_EQ(halving_cut(many), 50u);  // the only boundary (1) is too uneven: the middle
  EXPECT_EQ(halving_cut(V{0, 1}), 1u);
  EXPECT_EQ(halving_cut(V{7}), 1u);
}

// Interrupted with SIGKILL after its first member is written, a campaign run member by member
// resumes: the finished member is read, not run again (its file is untouched), the others are run,
// and a stale .part left by the interruption is replaced.
TEST(CampaignRun, ResumeSkipsFinishedAndRedoesCutOff) {
  const fs::path dir = fresh_dir("resume");
  const Campaign c = write_and_read(dir, tiny_campaign(dir));
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    const std::string file = (dir / "campaign.toml").string();
    std::freopen("/dev/null", "w", stdout);
    std::freopen("/dev/null", "w", stderr);
    execl(SEGFORCE_EXE, SEGFORCE_EXE, "campaign", file.c_str(), "--batch", "1", "-q", static_cast<char*>(nullptr));
    _exit(127);
  }
  // wait for the first finished member file, then kill
  std::string first;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(300);
  while (first.empty() && std::chrono::steady_clock::now() < deadline) {
    for (const auto& m : c.members)
      if (fs::exists(m.file)) first = m.file;
    int status = 0;
    if (waitpid(pid, &status, WNOHANG) == pid) FAIL() << "campaign ended before it could be interrupted";
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ASSERT_FALSE(first.empty()) << "no member finished in time";
  kill(pid, SIGKILL);
  int status = 0;
  waitpid(pid, &status, 0);
  std::size_t done = 0;
  for (const auto& m : c.members) done += fs::exists(m.file) ? 1 : 0;
  ASSERT_GE(done, 1u);
  ASSERT_LT(done, c.members.size()) << "everything finished before the kill: the test did not interrupt";
  const auto stamp = fs::last_write_time(first);
  // a member cut off while writing leaves NAME.h5.part
  std::string cut;
  for (const auto& m : c.members)
    if (!fs::exists(m.file) && cut.empty()) {
      cut = m.file;
      std::ofstream(cut + ".part") << "half a file";
    }
  const segforce::CampaignRun r = run(c, 1);
  EXPECT_EQ(r.already_done, done);
  EXPECT_EQ(r.ran, c.members.size() - done);
  EXPECT_EQ(r.failed, 0u);
  EXPECT_EQ(fs::last_write_time(first), stamp) << "a finished member was run again";
  EXPECT_TRUE(fs::exists(cut));
  EXPECT_FALSE(fs::exists(cut + ".part"));
  EXPECT_EQ(r.table.count(segforce::kMemberFinished), c.members.size());
  // and once more: nothing left to do
  const segforce::CampaignRun again = run(c, 1);
  EXPECT_EQ(again.already_done, c.members.size());
  EXPECT_EQ(again.ran, 0u);
  // A member file of another case (the campaign was edited) is not taken for the member's.
  const auto j = segforce::summarize(c.members[0].file);
  EXPECT_EQ(j["run"].value("campaign_member_key", ""), c.members[0].key);
}

// `segforce --profile campaign ...`: the per-kernel table comes after the campaign's own output,
// with the contact-force kernels and the two phases' regions, each entered once for a one-member
// campaign. Reference: the program's structure (one batch: phase A once, phase B once).
TEST(CampaignEndToEnd, ProfileFlagReportsKernelsAndBothPhases) {
  const fs::path dir = fresh_dir("cli_profile");
  const std::string text = "[campaign]\nname = \"prof\"\noutput = \"" + (dir / "prof.h5").string() +
                           "\"\n[[sweep]]\nlabel = \"one\"\nR = [2]\n" + std::string(kTinyBase);
  const fs::path file = dir / "prof.toml";
  std::ofstream(file) << text;
  std::string out;
  ASSERT_EQ(shell(std::string(SEGFORCE_EXE) + " --profile campaign " + file.string() + " -q", &out), 0) << out;
  const std::size_t table = out.find("profile (fenced; ");
  ASSERT_NE(table, std::string::npos) << out;
  EXPECT_LT(out.find("phase B (intruders): 1 systems"), table) << out;
  EXPECT_NE(out.find("segforce::compute_forces", table), std::string::npos) << out;
  for (const char* region : {"region segforce::shear_beds (phase A)", "region segforce::measure_intruders (phase B)"}) {
    const std::size_t at = out.find(region, table);
    ASSERT_NE(at, std::string::npos) << region << "\n" << out;
    std::istringstream row(out.substr(at + std::string(region).size()));
    long count = 0;
    row >> count;
    EXPECT_EQ(count, 1) << region << "\n" << out;
  }
  EXPECT_EQ(segforce::read_results_table((dir / "prof.h5").string()).count(segforce::kMemberFinished), 1u);
}

// The command line on a reduced campaign: campaign -> table -> fit (runs; six noisy points fit or
// say why not), phase, predict, and the figure script when python3 with h5py and matplotlib is there.
TEST(CampaignEndToEnd, CommandLineCampaignFitPhaseAndFigures) {
  const fs::path dir = fresh_dir("cli");
  const std::string text = "[campaign]\nname = \"e2e\"\noutput = \"" + (dir / "e2e.h5").string() +
                           "\"\nfigures = [\"2b\", \"3a\", \"3b\", \"4a\"]\n"
                           "[[sweep]]\nlabel = \"tethered\"\nR = [1, 1.5, 2]\nR_rho = [1, 2]\n"
                           "[[sweep]]\nlabel = \"free\"\ntethered = false\nR = [2]\nR_rho = [0.5, 3]\n" +
                           std::string(kTinyBase);
  const fs::path file = dir / "e2e.toml";
  std::ofstream(file) << text;
  const std::string exe = SEGFORCE_EXE;
  std::string out;
  ASSERT_EQ(shell(exe + " campaign " + file.string() + " -q", &out), 0) << out;
  EXPECT_NE(out.find("results table written to"), std::string::npos) << out;
  EXPECT_NE(out.find("plots/paper_figures.py"), std::string::npos) << out;
  const ResultsTable t = segforce::read_results_table((dir / "e2e.h5").string());
  ASSERT_EQ(t.rows.size(), 8u);
  EXPECT_EQ(t.count(segforce::kMemberFinished), 8u);
  for (std::size_t r = 0; r < 6; ++r) EXPECT_GT(t.at(r, "f_over_buoyancy_err"), 0) << t.name[r];
  // fit: six points for four parameters; it must run and write its file whatever the noise does
  const int rc = shell(exe + " fit " + (dir / "e2e.h5").string() + " -o " + (dir / "fit.h5").string(), &out);
  EXPECT_TRUE(rc == 0 || rc == 1) << out;
  EXPECT_NE(out.find("f(R) = "), std::string::npos) << out;
  EXPECT_TRUE(fs::exists(dir / "fit.h5")) << out;
  EXPECT_EQ(shell(exe + " phase " + (dir / "e2e.h5").string(), &out), 0) << out;
  EXPECT_NE(out.find("agreement:"), std::string::npos) << out;
  EXPECT_EQ(shell(exe + " predict 2 1", &out), 0) << out;
  EXPECT_NE(out.find("rise"), std::string::npos) << out;
  // resume: a second call runs nothing
  ASSERT_EQ(shell(exe + " campaign " + file.string() + " -q", &out), 0) << out;
  EXPECT_NE(out.find("8 done before, 0 run now"), std::string::npos) << out;
  // the figures, if the Python side is there
  const std::string python = "'" + std::string(SEGFORCE_PYTHON3_EXE) + "'";  // tests/CMakeLists.txt
  if (shell(python + " -c 'import h5py, matplotlib, numpy'") != 0) {
    GTEST_SKIP() << "no python3 with h5py, matplotlib and numpy: figure script not run";
  }
  const std::string script = std::string(SEGFORCE_SOURCE_DIR) + "/plots/paper_figures.py";
  ASSERT_EQ(shell(python + " " + script + " " + (dir / "e2e.h5").string() + " --fig 2a 2b 2c 2d 3a 3b 4a -o " +
                   (dir / "fig").string(), &out), 0) << out;
  for (const char* f : {"fig2a", "fig2b", "fig2c", "fig2d", "fig3a", "fig3b", "fig4a"}) {
    EXPECT_TRUE(fs::exists(dir / "fig" / (std::string(f) + ".png"))) << f << "\n" << out;
    EXPECT_TRUE(fs::exists(dir / "fig" / (std::string(f) + ".pdf"))) << f << "\n" << out;
  }
}

// --- Several devices of one host: worker processes (host/campaign/workers.hpp) ---------------
//
// On the OpenMP backend `--gpus N` starts N workers sharing the cores (threads / N each), which
// exercises the same processes, shards, restarts and merge as N GPUs would.

// The tiny campaign with 0.15 s of measurement (every member runs to that limit): half the cost.
std::string worker_campaign(const fs::path& dir) {
  std::string text = tiny_campaign(dir);
  const std::string from = "measure_time = 0.3\n";
  text.replace(text.find(from), from.size(), "measure_time = 0.15\n");
  return text;
}

// The one-process table of that campaign: run by the command line in its own folder, on one
// thread as each of the two workers below (OMP_NUM_THREADS is 2 or 1 under ctest), so that even
// the packing fraction, summed with atomics, is summed in the same order. Started beside the
// workers (std::async), so that the test costs one campaign's time on two cores, not two.
std::future<ResultsTable> one_process_table() {
  return std::async(std::launch::async, [] {
    const fs::path dir = fresh_dir("one_process");
    write_and_read(dir, worker_campaign(dir));
    std::string out;
    const int rc = shell(std::string(SEGFORCE_EXE) + " --threads 1 campaign " + (dir / "campaign.toml").string() + " -q",
                         &out);
    if (rc != 0) throw std::runtime_error("one-process campaign failed:\n" + out);
    return segforce::read_results_table((dir / "table.h5").string());
  });
}

// Every member once in the merged table, finished, and once in the member folder (no .part left).
void expect_every_member_once(const Campaign& c, const ResultsTable& t) {
  ASSERT_EQ(t.rows.size(), c.members.size());
  EXPECT_EQ(t.count(segforce::kMemberFinished), c.members.size());
  for (const auto& m : c.members) {
    EXPECT_EQ(t.name[m.index], m.name);
    EXPECT_EQ(t.at(m.index, "index"), static_cast<double>(m.index));
  }
  std::size_t files = 0;
  for (const auto& e : fs::directory_iterator(c.member_dir)) {
    EXPECT_EQ(e.path().extension(), ".h5") << e.path();
    ++files;
  }
  EXPECT_EQ(files, c.members.size());
}

// The worker tests start two worker processes (--gpus 2) and name the CPU backend's limits (up to
// 64 workers sharing the cores, `all` = 1). A device build gives each worker its own device, so
// there they need two visible devices (on the one-GPU test machine --gpus 2 is refused, as it
// should be) and are skipped otherwise.
#define SKIP_WITHOUT_TWO_WORKERS()                                                                    \
  do {                                                                                                \
    if (!segforce::host_backend() && segforce::visible_device_count() < 2)                            \
      GTEST_SKIP() << "--gpus 2 needs two visible devices on a device build (or the CPU backend)";    \
  } while (0)

// The table of `--gpus 2` equals the one-process table, every value bit for bit but the batch
// bookkeeping (the workers batch their shards: 2 + 1 members instead of 3); run again, it resumes
// with nothing to do.
TEST(CampaignWorkers, TwoWorkersGiveTheOneProcessTable) {
  SKIP_WITHOUT_TWO_WORKERS();
  auto one_process = one_process_table();
  const fs::path dir = fresh_dir("gpus2");
  const Campaign c = write_and_read(dir, worker_campaign(dir));
  const std::string cmd = std::string(SEGFORCE_EXE) + " campaign " + (dir / "campaign.toml").string() + " --gpus 2";
  std::string out;
  ASSERT_EQ(shell(cmd, &out), 0) << out;
  const ResultsTable ref = one_process.get();
  EXPECT_NE(out.find("worker 1/2: started"), std::string::npos) << out;
  EXPECT_NE(out.find("worker 2/2: done (exit 0)"), std::string::npos) << out;
  EXPECT_NE(out.find("merged 2 shard tables into " + (dir / "table.h5").string()), std::string::npos) << out;
  const ResultsTable t = segforce::read_results_table((dir / "table.h5").string());
  expect_every_member_once(c, t);
  ASSERT_EQ(t.columns, ref.columns);
  for (std::size_t r = 0; r < t.rows.size(); ++r) {
    EXPECT_EQ(t.stop_reason[r], ref.stop_reason[r]) << t.name[r];
    for (std::size_t k = 0; k < t.columns.size(); ++k) {
      const double x = t.rows[r][k], y = ref.rows[r][k];
      if (batch_column(t.columns[k])) continue;
      if (std::isnan(x) || std::isnan(y)) EXPECT_TRUE(std::isnan(x) && std::isnan(y)) << t.name[r] << " " << t.columns[k];
      else EXPECT_EQ(x, y) << t.name[r] << " " << t.columns[k];  // bit for bit
    }
  }
  EXPECT_EQ(t.at(0, "batch_members"), 2);  // shard 1/2: members 0 and 2
  EXPECT_EQ(t.at(1, "batch_members"), 1);  // shard 2/2: member 1
  EXPECT_EQ(ref.at(1, "batch_members"), 3);
  // each worker: its own shard, device-less on the CPU, threads / 2 (at least 1), its own log
  for (int k = 1; k <= 2; ++k) {
    const std::string log = read_text(dir / ("table.shard-" + std::to_string(k) + "-of-2.log"));
    EXPECT_NE(log.find("--shard " + std::to_string(k) + "/2"), std::string::npos) << log;
    EXPECT_NE(log.find("--threads 1 campaign"), std::string::npos) << log;
    EXPECT_NE(log.find("backend OpenMP, 1 threads"), std::string::npos) << log;
    EXPECT_EQ(occurrences(log, "=== segforce campaign worker"), 1u) << log;
  }
  // resume: nothing left to run, the same table
  const auto stamp = fs::last_write_time(c.members[0].file);
  ASSERT_EQ(shell(cmd, &out), 0) << out;
  const std::string log1 = read_text(dir / "table.shard-1-of-2.log");
  EXPECT_NE(log1.find("2 in shard 1/2, 2 done already, 0 to run"), std::string::npos) << log1;
  EXPECT_EQ(fs::last_write_time(c.members[0].file), stamp);
  expect_same_results(t, segforce::read_results_table((dir / "table.h5").string()), "resumed");
}

// Worker 1 kills itself (SIGKILL) after its first finished member, leaving its second cut off in
// mid-batch: the parent restarts it, the restart reads the finished member and runs the other,
// and the merged table has every member once and equals the one-process table.
TEST(CampaignWorkers, AWorkerThatDiesIsRestartedAndItsShardResumes) {
  SKIP_WITHOUT_TWO_WORKERS();
  auto one_process = one_process_table();
  const fs::path dir = fresh_dir("die");
  const Campaign c = write_and_read(dir, worker_campaign(dir));
  std::string out;
  ASSERT_EQ(shell("SEGFORCE_TEST_WORKER_DIE_AFTER=1 " + std::string(SEGFORCE_EXE) + " campaign " +
                      (dir / "campaign.toml").string() + " --gpus 2 --worker-retries 1", &out),
            0) << out;
  const ResultsTable ref = one_process.get();
  EXPECT_NE(out.find("worker 1/2: died (killed by signal 9 (Killed))"), std::string::npos) << out;
  EXPECT_NE(out.find("restart 1 of 1"), std::string::npos) << out;
  EXPECT_NE(out.find("worker 1/2: done (exit 0)"), std::string::npos) << out;
  EXPECT_NE(out.find("worker 2/2: done (exit 0)"), std::string::npos) << out;
  const std::string log1 = read_text(dir / "table.shard-1-of-2.log");
  EXPECT_EQ(occurrences(log1, "=== segforce campaign worker 1/2, attempt"), 2u) << log1;
  EXPECT_NE(log1.find("SEGFORCE_TEST_WORKER_DIE_AFTER=1 reached"), std::string::npos) << log1;
  EXPECT_NE(log1.find("2 in shard 1/2, 1 done already, 1 to run"), std::string::npos) << log1;
  EXPECT_EQ(occurrences(read_text(dir / "table.shard-2-of-2.log"), "attempt"), 1u);  // only worker 1 dies
  const ResultsTable t = segforce::read_results_table((dir / "table.h5").string());
  expect_every_member_once(c, t);
  expect_same_results(ref, t, "one process vs two workers, one restarted");
  EXPECT_EQ(t.at(2, "batch_members"), 1);  // the cut-off member, rerun alone
}

// With no restart left the dead worker is given up: the others finish, its finished member is in
// the merged table (written from the member files), its cut-off one is pending, the exit status
// is 4 and the parent names the worker's log.
TEST(CampaignWorkers, AWorkerOutOfRestartsIsGivenUpKeepingItsFinishedMembers) {
  SKIP_WITHOUT_TWO_WORKERS();
  const fs::path dir = fresh_dir("give_up");
  const Campaign c = write_and_read(dir, worker_campaign(dir));
  std::string out;
  EXPECT_EQ(shell("SEGFORCE_TEST_WORKER_DIE_AFTER=1 " + std::string(SEGFORCE_EXE) + " campaign " +
                      (dir / "campaign.toml").string() + " --gpus 2 --worker-retries 0", &out),
            4) << out;
  EXPECT_NE(out.find("worker 1/2: died (killed by signal 9 (Killed)) after"), std::string::npos) << out;
  EXPECT_NE(out.find("1 attempts, no restart left"), std::string::npos) << out;
  EXPECT_NE(out.find("worker 1/2 gave up after 1 attempts"), std::string::npos) << out;
  EXPECT_NE(out.find((dir / "table.shard-1-of-2.log").string()), std::string::npos) << out;
  EXPECT_NE(out.find("resume with: segforce campaign"), std::string::npos) << out;
  const ResultsTable t = segforce::read_results_table((dir / "table.h5").string());
  EXPECT_EQ(t.at(0, "status"), segforce::kMemberFinished);  // worker 1's, before it died
  EXPECT_EQ(t.at(1, "status"), segforce::kMemberFinished);  // worker 2's
  EXPECT_EQ(t.at(2, "status"), segforce::kMemberPending);   // cut off
  EXPECT_FALSE(fs::exists(c.members[2].file));
}

// SIGTERM to the parent reaches the workers; the parent says how to resume (with the worker
// options it was given), and that resumes. `args`: the worker options, each worker a shard of 2.
void stop_forward_and_resume(const std::string& name, const std::vector<std::string>& args) {
  const fs::path dir = fresh_dir(name);
  const Campaign c = write_and_read(dir, worker_campaign(dir));
  const std::string file = (dir / "campaign.toml").string(), log = (dir / "parent.log").string();
  std::string joined;
  for (const std::string& a : args) joined += " " + a;
  std::vector<char*> argv{const_cast<char*>(SEGFORCE_EXE), const_cast<char*>("campaign"), const_cast<char*>(file.c_str())};
  for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    std::freopen(log.c_str(), "w", stdout);
    dup2(fileno(stdout), fileno(stderr));
    execv(SEGFORCE_EXE, argv.data());
    _exit(127);
  }
  // stop once the workers run their members (both logs show their batch)
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
  while (std::chrono::steady_clock::now() < deadline &&
         (read_text(dir / "table.shard-1-of-2.log").find("batch 1:") == std::string::npos ||
          read_text(dir / "table.shard-2-of-2.log").find("batch 1:") == std::string::npos))
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  kill(pid, SIGTERM);
  int status = 0;
  waitpid(pid, &status, 0);
  const std::string out = read_text(log);
  ASSERT_TRUE(WIFEXITED(status)) << out;
  EXPECT_EQ(WEXITSTATUS(status), 5) << out;  // kExitInterrupted
  EXPECT_NE(out.find("forwarded to 2 running workers"), std::string::npos) << out;
  // A device build names each worker's device (worker 1 is on device 0); the CPU backend has none.
  const std::string worker1 = segforce::host_backend() ? "worker 1/2" : "worker 1/2 (device 0)";
  EXPECT_NE(out.find(worker1 + ": stopped (exit 5)"), std::string::npos) << out;
  EXPECT_NE(out.find("resume with: segforce campaign " + file + joined + "\n"), std::string::npos) << out;
  EXPECT_NE(read_text(dir / "table.shard-2-of-2.log").find("stopped by signal 15"), std::string::npos);
  std::string again;
  ASSERT_EQ(shell(std::string(SEGFORCE_EXE) + " campaign " + file + joined, &again), 0) << again;
  expect_every_member_once(c, segforce::read_results_table((dir / "table.h5").string()));
}

TEST(CampaignWorkers, StopIsForwardedAndTheSameCommandResumes) {
  SKIP_WITHOUT_TWO_WORKERS();
  stop_forward_and_resume("stop", {"--gpus", "2"});
}

// Two workers sharing one device (--workers-per-gpu, for a GPU under MPS; on the CPU backend they
// share the cores): the resume command keeps the option, and -q (last, where the parent puts it),
// and resumes.
TEST(CampaignWorkers, TwoWorkersOnOneDeviceStopAndResume) {
  stop_forward_and_resume("stop-per-gpu", {"--gpus", "1", "--workers-per-gpu", "2", "-q"});
}

// Bad --gpus values and combinations: refused before anything runs, naming the option and what
// is allowed.
TEST(CampaignWorkers, RefusesBadGpusNamingTheAllowedRange) {
  if (!segforce::host_backend()) GTEST_SKIP() << "the messages checked name the CPU backend's range (1 to 64)";
  const fs::path dir = fresh_dir("gpus_bad");
  const Campaign c = write_and_read(dir, worker_campaign(dir));
  const std::string base = std::string(SEGFORCE_EXE) + " campaign " + (dir / "campaign.toml").string();
  struct Bad {
    std::string args, expect;
  };
  const std::vector<Bad> bad = {
      {"--gpus 0", "--gpus 0: expected all or a whole number from 1 to 64"},
      {"--gpus=-1", "--gpus -1: expected all or a whole number from 1 to 64"},
      {"--gpus -1", "--gpus"},  // CLI11 may read -1 as an option: refused either way
      {"--gpus abc", "--gpus abc: expected all or a whole number from 1 to 64"},
      {"--gpus 2.5", "--gpus 2.5: expected all"},
      {"--gpus 65", "--gpus 65: expected all or a whole number from 1 to 64"},
      {"--gpus 2 --shard 1/2", "--gpus and --shard exclude each other"},
      {"--gpus 2 --collect", "--gpus and --collect exclude each other"},
      {"--device-id 1 --gpus 2", "--gpus and --device-id exclude each other"},
      {"--gpus 2 --worker-retries -3", "--worker-retries -3: expected a whole number from 0 to 1000"},
      {"--worker-retries 2", "--worker-retries is an option of --gpus"},
      {"--workers-per-gpu 2", "--workers-per-gpu is an option of --gpus"},
      {"--gpus 2 --workers-per-gpu 0", "--workers-per-gpu 0: expected a whole number from 1 to 8"},
      {"--gpus 2 --workers-per-gpu 9", "--workers-per-gpu 9: expected a whole number from 1 to 8"},
      {"--gpus 40 --workers-per-gpu 2", "80 worker processes, more than the 64 allowed"},
  };
  for (const Bad& b : bad) {
    std::string args = b.args, out;
    if (args.rfind("--device-id", 0) == 0) {  // a global option: before the subcommand
      const std::string cmd = std::string(SEGFORCE_EXE) + " --device-id 1 campaign " +
                              (dir / "campaign.toml").string() + " --gpus 2";
      EXPECT_NE(shell(cmd, &out), 0) << cmd;
    } else {
      EXPECT_NE(shell(base + " " + args, &out), 0) << args;
    }
    EXPECT_NE(out.find(b.expect), std::string::npos) << b.args << ": expected \"" << b.expect << "\" in:\n" << out;
  }
  EXPECT_FALSE(fs::exists(c.member_dir)) << "a refused command ran something";
  // --dry-run lists the workers' commands; more workers than members are not started
  std::string out;
  ASSERT_EQ(shell(base + " --gpus 5 --dry-run --batch 2 -q", &out), 0) << out;
  EXPECT_NE(out.find("3 workers, one per member"), std::string::npos) << out;
  EXPECT_NE(out.find("campaign " + (dir / "campaign.toml").string() + " --shard 3/3 -o " +
                     (dir / "table.shard-3-of-3.h5").string() + " -q --batch 2"),
            std::string::npos) << out;
  // without -q the workers are not quiet: their logs get the progress lines (a line a minute)
  ASSERT_EQ(shell(base + " --gpus 5 --dry-run --batch 2", &out), 0) << out;
  EXPECT_NE(out.find("--shard 3/3 -o " + (dir / "table.shard-3-of-3.h5").string() + " --batch 2"),
            std::string::npos) << out;
  EXPECT_EQ(out.find(" -q"), std::string::npos) << out;
  ASSERT_EQ(shell(base + " --gpus all --dry-run", &out), 0) << out;
  EXPECT_NE(out.find("on 1 worker process"), std::string::npos) << out;  // all = 1 on the CPU
  // K per device: N x K shards (on the CPU, K more workers sharing the cores)
  ASSERT_EQ(shell(base + " --gpus 1 --workers-per-gpu 2 --dry-run", &out), 0) << out;
  EXPECT_NE(out.find("on 2 worker processes"), std::string::npos) << out;
  EXPECT_NE(out.find("--shard 2/2 -o " + (dir / "table.shard-2-of-2.h5").string()), std::string::npos) << out;
  EXPECT_FALSE(fs::exists(c.member_dir)) << "a dry run ran something";
}

// --workers-per-gpu K on a device build: worker k on device (k - 1) % N, so that consecutive
// shards (round robin over the members) land on different devices. Reference: that rule, for
// N = 2 devices and K = 2 (the workers' commands of a dry run; the pool itself, not the CLI,
// which needs the devices to be visible).
TEST(CampaignWorkers, SeveralPerDeviceGoRoundTheDevices) {
  const fs::path dir = fresh_dir("per_device");
  const Campaign c = write_and_read(dir, worker_campaign(dir));
  segforce::WorkerPoolOptions o;
  o.workers = 3;  // the campaign's three members: 2 devices x 2 would idle one
  o.device_ids = true;
  o.exe = "segforce";
  o.campaign_file = "campaign.toml";
  o.table = (dir / "table.h5").string();
  o.dry_run = true;
  const fs::path log = dir / "dry.txt";
  const auto dry_run_on = [&](int devices) {  // the pool's dry-run log
    o.devices = devices;
    o.log = std::fopen(log.string().c_str(), "w");
    EXPECT_NE(o.log, nullptr);
    segforce::run_campaign_workers(c, o);
    std::fclose(o.log);
    return read_text(log);
  };
  const std::string out = dry_run_on(2);
  EXPECT_NE(out.find("on 2 devices, worker k on device (k - 1) % 2"), std::string::npos) << out;
  EXPECT_NE(out.find("worker 1/3 (device 0)"), std::string::npos) << out;
  EXPECT_NE(out.find("worker 2/3 (device 1)"), std::string::npos) << out;
  EXPECT_NE(out.find("worker 3/3 (device 0)"), std::string::npos) << out;
  EXPECT_NE(out.find("segforce --device-id 0 campaign campaign.toml --shard 3/3"), std::string::npos) << out;
  // one device per worker when there are as many (the --gpus N default)
  const std::string one_each = dry_run_on(3);
  EXPECT_NE(one_each.find("(one device each)"), std::string::npos) << one_each;
  EXPECT_NE(one_each.find("worker 3/3 (device 2)"), std::string::npos) << one_each;
  const std::string one_device = dry_run_on(1);  // --gpus 1 --workers-per-gpu 3
  EXPECT_NE(one_device.find("(all on device 0)"), std::string::npos) << one_device;
  EXPECT_NE(one_device.find("worker 3/3 (device 0)"), std::string::npos) << one_device;
  EXPECT_FALSE(fs::exists(c.member_dir)) << "a dry run ran something";
}

// A listening UNIX domain socket at `path`, as an MPS control daemon makes (-1 on failure).
int unix_socket_at(const fs::path& path) {
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  if (path.native().size() >= sizeof(addr.sun_path)) return -1;
  std::strcpy(addr.sun_path, path.c_str());
  const int fd = socket(AF_UNIX, SOCK_STREAM, 0);
  if (fd < 0) return -1;
  if (bind(fd, reinterpret_cast<const sockaddr*>(&addr), sizeof(addr)) != 0 || listen(fd, 1) != 0) {
    close(fd);
    return -1;
  }
  return fd;
}

// The MPS check behind --workers-per-gpu's warning (a CUDA build's; the check itself is
// backend-free). Reference: an MPS control daemon listens on a UNIX domain socket named `control`
// in CUDA_MPS_PIPE_DIRECTORY (its log: "Starting control daemon using socket DIR/control"; the
// check looked for a FIFO until 2026-12-25 and so missed every real daemon); a FIFO of that name
// is taken too, a regular file or an empty folder is no daemon.
TEST(CampaignWorkers, AnMpsDaemonIsSeenByItsControlSocket) {
  const char* before = std::getenv("CUDA_MPS_PIPE_DIRECTORY");
  const std::string saved = before ? before : "";
  const fs::path dir = fresh_dir("mps");
  const fs::path control = dir / "control";
  ASSERT_EQ(setenv("CUDA_MPS_PIPE_DIRECTORY", dir.c_str(), 1), 0);
  EXPECT_FALSE(segforce::mps_daemon_visible()) << "an empty folder";
  std::ofstream(control) << "not a socket\n";
  EXPECT_FALSE(segforce::mps_daemon_visible()) << "a regular file named control";
  fs::remove(control);
  int fd = unix_socket_at(control);
  ASSERT_GE(fd, 0) << "could not make a UNIX socket at " << control;
  EXPECT_TRUE(segforce::mps_daemon_visible()) << "a control socket, as the daemon makes";
  close(fd);
  fs::remove(control);
  ASSERT_EQ(mkfifo(control.c_str(), 0600), 0);
  EXPECT_TRUE(segforce::mps_daemon_visible()) << "a control FIFO";
  fs::remove(control);
  ASSERT_EQ(setenv("CUDA_MPS_PIPE_DIRECTORY", (dir / "absent").c_str(), 1), 0);
  EXPECT_FALSE(segforce::mps_daemon_visible()) << "a folder that does not exist";
  // A daemon's socket that appears a moment later (nvidia-cuda-mps-control -d may return before
  // it makes it) is seen within the grace; none is given up on when the grace ends.
  ASSERT_EQ(setenv("CUDA_MPS_PIPE_DIRECTORY", dir.c_str(), 1), 0);
  std::thread late([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    fd = unix_socket_at(control);
  });
  EXPECT_FALSE(segforce::mps_daemon_visible()) << "no grace: the socket is not there yet";
  EXPECT_TRUE(segforce::mps_daemon_visible(std::chrono::seconds(10))) << "the socket made 0.3 s later";
  late.join();
  EXPECT_GE(fd, 0) << "could not make the late socket";
  if (fd >= 0) close(fd);
  fs::remove(control);
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_FALSE(segforce::mps_daemon_visible(std::chrono::milliseconds(200))) << "no socket within the grace";
  EXPECT_GE(std::chrono::steady_clock::now() - t0, std::chrono::milliseconds(200)) << "gave up before the grace ended";
  if (before) setenv("CUDA_MPS_PIPE_DIRECTORY", saved.c_str(), 1);
  else unsetenv("CUDA_MPS_PIPE_DIRECTORY");
  fs::remove_all(dir);
}

}  // namespace
