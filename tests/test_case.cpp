// Case files: every malformed input gives a CaseError that names the field and the allowed
// range, and no output file is created. The reference is the schema in host/run/settle.cpp.
#include "host/case/reader.hpp"
#include "host/io/h5.hpp"
#include "host/run/settle.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <string>

namespace {

using segforce::CaseError;
using segforce::CaseReader;

std::string error_of(const std::string& text) {
  try {
    CaseReader r = CaseReader::from_string(text, "case.toml");
    segforce::read_settle_case(r);
  } catch (const CaseError& e) {
    return e.what();
  }
  return "";
}

TEST(CaseFile, DefaultsResolveToThePaperMaterial) {
  CaseReader r = CaseReader::from_string("", "empty.toml");
  const auto c = segforce::read_settle_case(r);
  EXPECT_DOUBLE_EQ(c.bed.d, 0.005);
  EXPECT_DOUBLE_EQ(c.material.youngs_modulus, 5e7);
  // dt = 0.2 T_R of the smallest sphere (r = 0.9 d/2); T_R of the mean sphere is 9.87e-5 s.
  EXPECT_NEAR(segforce::rayleigh_time(0.0025, 2500, c.material), 9.87e-5, 0.01e-5);
  EXPECT_NEAR(c.dt, 0.2 * 0.9 * 9.87e-5, 0.01e-5);
  EXPECT_EQ(r.resolved().at("bed.d"), "0.005 m");
}

TEST(CaseFile, WrongTypeNamesField) {
  const std::string e = error_of("[bed]\nd = \"five\"\n");
  EXPECT_NE(e.find("bed.d"), std::string::npos) << e;
  EXPECT_NE(e.find("must be a number"), std::string::npos) << e;
}

TEST(CaseFile, UnknownKeyIsRejected) {
  const std::string e = error_of("[bed]\ndiameter = 0.005\n");
  EXPECT_NE(e.find("unknown field bed.diameter"), std::string::npos) << e;
  EXPECT_NE(e.find("known fields"), std::string::npos) << e;
  EXPECT_NE(error_of("[beds]\nd = 0.005\n").find("unknown table [beds]"), std::string::npos);
}

TEST(CaseFile, NegativeDiameterGivesRange) {
  const std::string e = error_of("[bed]\nd = -0.005\n");
  EXPECT_NE(e.find("bed.d = -0.005 m is out of range: allowed (0, 10] m"), std::string::npos) << e;
}

TEST(CaseFile, TimeStepAboveStableLimit) {
  const std::string e = error_of("[numerics]\ndt_fraction = 0.5\n");
  EXPECT_NE(e.find("numerics.dt_fraction"), std::string::npos) << e;
  EXPECT_NE(e.find("(0, 0.3]"), std::string::npos) << e;
}

// numerics.overlap_stop (a fraction of the smaller radius, docs/physics.md "The overlap stop"):
// 0.15 by default, (0, 0.5] allowed (the shear case and its engine: ShearCase.OverlapStopReachesTheEngine).
TEST(CaseFile, OverlapStopDefaultRangeAndUse) {
  segforce::CaseReader r = segforce::CaseReader::from_string("", "case.toml");
  EXPECT_DOUBLE_EQ(segforce::read_settle_case(r).overlap_stop, 0.15);
  segforce::CaseReader r2 = segforce::CaseReader::from_string("[numerics]\noverlap_stop = 0.25\n", "case.toml");
  EXPECT_DOUBLE_EQ(segforce::read_settle_case(r2).overlap_stop, 0.25);
  for (const char* v : {"0", "0.51", "-1"}) {
    const std::string e = error_of(std::string("[numerics]\noverlap_stop = ") + v + "\n");
    EXPECT_NE(e.find("numerics.overlap_stop"), std::string::npos) << e;
    EXPECT_NE(e.find("(0, 0.5]"), std::string::npos) << e;
  }
}

TEST(CaseFile, SyntaxErrorNamesFile) {
  const std::string e = error_of("[bed\nd = 1\n");
  EXPECT_NE(e.find("case.toml: not a valid TOML file"), std::string::npos) << e;
}

TEST(CaseFile, NonFiniteAndOutOfRangeValues) {
  EXPECT_NE(error_of("[bed]\nd = nan\n").find("bed.d"), std::string::npos);
  EXPECT_NE(error_of("[bed]\nd = inf\n").find("bed.d"), std::string::npos);
  EXPECT_NE(error_of("[material]\nrestitution = 0\n").find("material.restitution"), std::string::npos);
  EXPECT_NE(error_of("[bed]\nseed = 1.5\n").find("bed.seed"), std::string::npos);
  EXPECT_NE(error_of("[bed]\nlength = 2\n").find("bed.length"), std::string::npos);
  EXPECT_NE(error_of("[run]\nload_samples = 0\n").find("run.load_samples"), std::string::npos);
}

TEST(Output, UnwritableFolderGivesClearError) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / "segforce_readonly_test";
  fs::create_directories(dir);
  fs::permissions(dir, fs::perms::owner_read | fs::perms::owner_exec, fs::perm_options::replace);
  const bool root_can_write = access(dir.c_str(), W_OK) == 0;  // root ignores permissions
  if (root_can_write) {
    // Use a path below a regular file instead: no user can create that.
    fs::permissions(dir, fs::perms::owner_all, fs::perm_options::replace);
    const fs::path file = dir / "plain_file";
    { FILE* f = std::fopen(file.c_str(), "w"); std::fclose(f); }
    EXPECT_THROW(segforce::H5Output((file / "out.h5").string()), segforce::IoError);
  } else {
    EXPECT_THROW(segforce::H5Output((dir / "out.h5").string()), segforce::IoError);
  }
  fs::permissions(dir, fs::perms::owner_all, fs::perm_options::replace);
  fs::remove_all(dir);
}

TEST(Output, UncommittedFileIsNotLeftUnderTheFinalName) {
  namespace fs = std::filesystem;
  const fs::path p = fs::temp_directory_path() / "segforce_partial.h5";
  fs::remove(p);
  {
    segforce::H5Output out(p.string());
    out.append("/timeseries/time", 1.0, "s");
  }  // destroyed without commit(): an interrupted run
  EXPECT_FALSE(fs::exists(p));
  EXPECT_TRUE(fs::exists(p.string() + ".part"));
  fs::remove(p.string() + ".part");
}

// The whole settling job on a small bed: it must come to rest, the floor must carry the bed's
// weight (static equilibrium: the only other forces are gravity and contacts with the floor),
// and the bulk packing fraction must lie in the range of random packings of frictional spheres
// (0.55 random loose .. 0.64 random close; Onoda & Liniger 1990, Scott & Kilgour 1969).
// The floor's load is its mean over the last run.load_samples samples (default 10, 0.1 s): at
// the default run.ke_stop (1e-6 m g d per sphere) what is left of the bed's vibration moved the
// load read at one instant by 1.2 % in one realisation, which a 1 % check of one instant missed.
TEST(SettleJob, BedComesToRestOnTheFloor) {
  namespace fs = std::filesystem;
  CaseReader r = CaseReader::from_string(
      "[run]\nduration = 1.0\nprogress = false\n[bed]\nlength = 6\nwidth = 6\nheight = 6\nseed = 3\n", "small.toml");
  auto c = segforce::read_settle_case(r);
  c.output = (fs::temp_directory_path() / "segforce_settle_test.h5").string();
  fs::remove(c.output);
  const auto res = segforce::run_settle(c, "");
  EXPECT_TRUE(res.settled);
  EXPECT_NEAR(res.floor_load_ratio, 1.0, 0.01);
  EXPECT_EQ(res.floor_load_samples, 10);  // the default window, within the run
  EXPECT_GT(res.packing_fraction, 0.55);
  EXPECT_LT(res.packing_fraction, 0.64);
  EXPECT_GT(res.contacts_per_particle, 3.5);
  EXPECT_TRUE(fs::exists(c.output));
  EXPECT_FALSE(fs::exists(c.output + ".part"));
  fs::remove(c.output);
}

}  // namespace
