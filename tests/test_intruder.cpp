// The intruder job (host/run/intruder.cpp): a sphere of R d and R_rho rho put at mid height of a
// sheared bed, held by a vertical spring (tethered: the bed force F = k_sp (z_eq - z0) + m_i g)
// or free (untethered: rise / sink / neutral). The case format is docs/case-format.md.
//
// Cost. ctest runs every TEST in its own process, twice (1 and 2 threads), so each intruder run
// belongs to one TEST. The fast runs use a 6 x 6 x 10 d cell (the smallest the box rule allows
// for R = 2: 3 R = 6 d; ~380 bed spheres) with 0.2 s loading, 0.3 s shear and 0.5 s of
// measurement: ~5 s of CPU each at 1 thread. (The 8 x 8 x 12 d cell with 1 s of measurement
// costs ~18 s of CPU, too much for two runs in the fast suite.)
//
// The slow physics checks (F = m g for a bed particle; F independent of k_sp and tau_s) need
// many seconds of simulated time per run and are named DISABLED_...: gtest skips them unless it
// is run with --gtest_also_run_disabled_tests, e.g.
//   OMP_NUM_THREADS=2 ./tests/segforce_tests --gtest_also_run_disabled_tests --gtest_filter='IntruderPhysics*'
#include "host/case/reader.hpp"
#include "host/control/controller.hpp"
#include "host/io/summary.hpp"
#include "host/run/intruder.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>
#include <hdf5.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

namespace {

namespace fs = std::filesystem;
using segforce::CaseError;
using segforce::CaseReader;
using segforce::IntruderCase;
using segforce::IntruderResult;

std::vector<double> read_dataset(const std::string& path, const char* name) {
  std::vector<double> v;
  const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f < 0) return v;
  const hid_t d = H5Dopen2(f, name, H5P_DEFAULT);
  if (d >= 0) {
    const hid_t s = H5Dget_space(d);
    if (H5Sget_simple_extent_ndims(s) == 1) {
      hsize_t n = 0;
      H5Sget_simple_extent_dims(s, &n, nullptr);
      v.resize(n);
      if (H5Dread(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()) < 0) v.clear();
    }
    H5Sclose(s);
    H5Dclose(d);
  }
  H5Fclose(f);
  return v;
}

double mean_of(const std::vector<double>& x) {
  double s = 0;
  for (double v : x) s += v;
  return x.empty() ? 0 : s / x.size();
}

// The tiny cell of the fast runs, with an [intruder] table.
std::string tiny_case(const std::string& intruder, const std::string& output) {
  return "[run]\nsettle_time = 0.2\nshear_time = 0.3\nprogress = false\noutput = \"" + output +
         "\"\n[bed]\nlength = 6\nwidth = 6\nheight = 10\nseed = 1\n[intruder]\nsettle_in_time = 0.1\n" + intruder;
}

struct IntruderRun {
  IntruderCase c;
  IntruderResult r;
  double wall = 0;
};

IntruderRun run_case(const std::string& text, const std::string& name) {
  IntruderRun run;
  CaseReader reader = CaseReader::from_string(text, name);
  run.c = segforce::read_intruder_case(reader);
  run.c.shear.progress = false;
  fs::remove(run.c.shear.output);
  const auto t0 = std::chrono::steady_clock::now();
  run.r = segforce::run_intruder(run.c, reader);
  run.wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const IntruderResult& r = run.r;
  const double d = run.c.shear.bed.d;
  std::printf("[intruder] %s: %s, %ld particles (%ld removed), %.2f s settle-in, %.2f s measured (%s), %ld samples, "
              "%.1f s wall; phi = %.4f +- %.4f, Nc/Nn = %.3f +- %.3f, slip %.4f +- %.4f m/s; ",
              name.c_str(), r.mode.c_str(), r.particles, r.removed_spheres, r.settle_in_time, r.measured_time,
              r.stop_reason.c_str(), r.samples, run.wall, r.phi, r.phi_err, r.contact_ratio, r.contact_ratio_err, r.slip,
              r.slip_err);
  if (run.c.tethered)
    std::printf("(z_eq - z0)/d = %.4f +- %.4f (blocking %.4f), F/(m_i g) = %.3f +- %.3f, F/(phi rho g V) = %.3f +- %.3f\n",
                (r.z_eq - r.z0) / d, r.z_eq_err / d, r.z_eq_err_blocking / d, r.f_over_mg, r.f_over_mg_err,
                r.f_over_buoyancy, r.f_over_buoyancy_err);
  else
    std::printf("displacement %.3f d, %s\n", r.mean_displacement / d, r.classification.c_str());
  return run;
}

std::string temp_output(const char* name) { return (fs::temp_directory_path() / name).string(); }

// 1. The tether alone. One FLAG_TETHERED sphere in an empty periodic box under gravity, the
// spring F_z = -k (z - z0) set through the Controller (GravityTerm + TetherTerm, no stabilising
// force). Without contacts the motion is m z'' = -m g - k (z - z0): an undamped oscillation about
// z_e = z0 - m g / k. Velocity Verlet with a constant force and a linear spring keeps the
// equilibrium exactly and gives z_n = z_e + A cos(w' n dt) with cos(w' dt) = 1 - (w dt)^2 / 2,
// so the mean of n samples taken every s steps (phase step th = w' s dt) is
//   z_e + A c,   |c| <= 1 / (n sin(th / 2))   (the sum of a cosine over a non-integer number
// of periods), and the estimated bed force F = k (<z> - z0) + m g, zero here since there is no
// bed, is bounded by |F| / (m g) <= (k A / (m g)) / (n sin(th / 2)) ~ (k A / (m g)) / (pi N)
// for N periods. With k = 20 m g / d, A = 0.01 d and ~100 periods the bound is 6.3e-4.
// The period is checked too: the spring constant must be k, not k scaled by anything.
TEST(IntruderTether, SpringCarriesExactlyTheWeight) {
  using namespace segforce;
  const double d = 0.005, r = 0.5 * d, rho = 2500, g = 9.81;
  const double m = rho * 4.0 / 3.0 * M_PI * r * r * r;
  const double k = 20 * m * g / d;
  const double z0 = 0.3 * d;
  const double z_e = z0 - m * g / k;
  const double A = 0.01 * d;
  SystemSpec s = test::open_box(10 * d, -5 * d, 10 * d);
  ParticleSpec p = test::sphere(Vec3(0, 0, z_e + A), Vec3(), r, rho);
  p.flags = FLAG_TETHERED;
  s.particles.push_back(p);
  EngineConfig cfg;
  cfg.dt = 2.5e-4;  // w dt = 0.0495: no contacts, so only the spring limits the step
  cfg.skin = 0.1 * d;
  Engine e(cfg, MaterialTable({Material{}}), {s});
  Controller ctl;
  ctl.add(0, std::make_unique<GravityTerm>(g));
  ctl.add(0, std::make_unique<TetherTerm>(k, z0));
  const long steps = 12800, every = 1;  // 3.2 s, 100.9 periods of 31.7 ms
  std::vector<double> z;
  double max_dev = 0;
  int crossings = 0;
  double t_first = -1, t_last = -1;
  double prev = A;
  for (long n = 0; n < steps; ++n) {
    ctl.update(e);
    e.step();
    if ((n + 1) % every == 0) {
      const double zi = e.tethered_position()[0].z;
      z.push_back(zi);
      const double dev = zi - z_e;
      max_dev = std::max(max_dev, std::fabs(dev));
      if (prev > 0 && dev <= 0) {  // downward crossing of the equilibrium, once per period
        const double t = e.time() - cfg.dt * every * dev / (dev - prev);  // linear interpolation
        if (t_first < 0) t_first = t;
        t_last = t;
        ++crossings;
      }
      prev = dev;
    }
  }
  const double w = std::sqrt(k / m);
  const double w_verlet = std::acos(1 - 0.5 * w * w * cfg.dt * cfg.dt) / cfg.dt;
  const double th = w_verlet * every * cfg.dt;
  const double n = static_cast<double>(z.size());
  const double F = k * (mean_of(z) - z0) + m * g;
  // The first half kick uses the forces of the constructor, computed before the controller set
  // gravity and the spring (zero here): the sphere stays at z_e + A for one step and then follows
  // the Verlet recurrence z_{n+1} - z_e = 2 cos(w' dt) (z_n - z_e) - (z_{n-1} - z_e) from
  // A, A (2 cos(w' dt) - 1), i.e. A cos(w' (n - 1) dt + w' dt / 2) / cos(w' dt / 2): an amplitude
  // A / cos(w' dt / 2) = 1.0003 A.
  const double amp = A / std::cos(0.5 * w_verlet * cfg.dt);
  const double bound = k * amp / (m * g) / (n * std::sin(0.5 * th));
  std::printf("[tether] %zu samples over %.1f periods: F/(m g) = %.3g (bound %.3g), amplitude %.6f A\n", z.size(),
              w_verlet * steps * cfg.dt / (2 * M_PI), F / (m * g), bound, max_dev / A);
  EXPECT_LE(std::fabs(F) / (m * g), bound);
  // Undamped: the amplitude stays amp (the sampled maximum of amp |cos| lies within the sampling
  // phase of it, a factor cos(th / 2) = 1 - 3.1e-4; round-off is far smaller).
  EXPECT_LE(max_dev, amp * (1 + 1e-9));
  EXPECT_GE(max_dev, amp * std::cos(0.5 * th) * (1 - 1e-9));
  // Period 2 pi / w': crossing times interpolated linearly between samples, error << 1 sample
  // interval per crossing, over (crossings - 1) periods.
  ASSERT_GE(crossings, 90);
  const double period = (t_last - t_first) / (crossings - 1);
  EXPECT_NEAR(period, 2 * M_PI / w_verlet, every * cfg.dt / (crossings - 1)) << "w = sqrt(k/m) = " << w;
}

// 2. The tethered job end to end on the tiny cell (R = 2, R_rho = 1; 0.5 s measured, so F is
// only resolved to ~1-1.5 m_i g: checked for finiteness and a positive error, not for its value).
// References: the output is a committed file whose summary says "finished" and holds the
// results; the reported F/(m_i g) is k_sp (z_eq - z0) / (m_i g) + 1 with k_sp = spring m_i g / d
// (so F/(m_i g) = spring (z_eq - z0)/d + 1, and its error spring u(z_eq) / d) and z_eq is the
// mean of the stored z series; m_i = R_rho rho pi (R d)^3 / 6; the bulk packing fraction of a
// sheared dense bed lies between random loose packing (0.55) and the jamming value of frictional
// spheres (< 0.62 at I > 0); N_c / N_n is a fraction of the shell's spheres, in (0, 1).
TEST(IntruderJob, TetheredRunFinishesAndWritesResults) {
  const std::string out = temp_output("segforce_test_intruder_tethered.h5");
  IntruderRun run = run_case(tiny_case("size_ratio = 2\nmeasure_time = 0.5\ntarget_rel_error = 0\n", out),
                             "tethered_tiny.toml");
  const IntruderResult& r = run.r;
  const double d = run.c.shear.bed.d;
  ASSERT_TRUE(fs::exists(out));
  EXPECT_FALSE(fs::exists(out + ".part"));
  const nlohmann::json j = segforce::summarize(out);
  EXPECT_EQ(j["status"], "finished");
  const nlohmann::json& res = j["results"];
  for (const char* key : {"mode", "stop_reason", "z0", "z_eq", "z_eq_err", "z_eq_err_blocking", "force", "force_err",
                          "f_over_mg", "f_over_mg_err", "f_over_buoyancy", "f_over_buoyancy_err", "phi", "phi_err",
                          "contact_ratio", "contact_ratio_err", "measured_time", "intruder_mass"})
    EXPECT_TRUE(res.contains(key)) << "results." << key << " missing";
  for (const char* key : {"classification", "mean_displacement"})  // untethered only
    EXPECT_FALSE(res.contains(key)) << "results." << key << " written by a tethered run";
  EXPECT_DOUBLE_EQ(res.value("settle_in_time", 0.0), r.settle_in_time);
  // The settle-in (0.1 s here) runs before the first counted sample, a whole number of steps.
  EXPECT_NEAR(r.settle_in_time, 0.1, run.c.shear.dt);
  EXPECT_GE(r.removed_spheres, 1);
  EXPECT_DOUBLE_EQ(res.value("removed_spheres", 0.0), static_cast<double>(r.removed_spheres));
  // The lid height is recorded with every sample (the bed's drift against the fixed z0).
  const std::vector<double> wall = read_dataset(out, "/intruder/wall_height");
  ASSERT_EQ(static_cast<long>(wall.size()), r.samples);
  EXPECT_NEAR(mean_of(wall), 2 * r.z0, 0.5 * d);
  EXPECT_EQ(res.value("mode", ""), "tethered");
  EXPECT_EQ(res.value("stop_reason", ""), "time limit");
  EXPECT_DOUBLE_EQ(res.value("f_over_mg", 0.0), r.f_over_mg);
  EXPECT_DOUBLE_EQ(res.value("phi", 0.0), r.phi);
  EXPECT_DOUBLE_EQ(j["case"].value("box_length", 0.0), 6.0);
  EXPECT_DOUBLE_EQ(j["case"].value("spring_constant", 0.0), 20 * r.intruder_mass * run.c.shear.g / d);

  EXPECT_NEAR(r.intruder_mass, 2500 * M_PI / 6 * std::pow(2 * d, 3), 1e-12 * r.intruder_mass);
  EXPECT_NEAR(r.measured_time, 0.5, run.c.shear.dt);
  // One sample every lround(sample_interval / dt) steps of the lround(measure_time / dt) steps
  // (the interval is a whole number of steps: 56 dt = 0.995 ms here, so 502 samples, not 500).
  const long every = std::lround(0.001 / run.c.shear.dt);
  EXPECT_EQ(r.samples, std::lround(0.5 / run.c.shear.dt) / every);
  const std::vector<double> t = read_dataset(out, "/intruder/time");
  ASSERT_EQ(static_cast<long>(t.size()), r.samples);
  EXPECT_NEAR(t.front(), every * run.c.shear.dt, 1e-9);
  EXPECT_NEAR(t.back(), r.samples * every * run.c.shear.dt, 1e-9);
  EXPECT_TRUE(std::isfinite(r.f_over_mg));
  EXPECT_GT(r.f_over_mg_err, 0);
  EXPECT_TRUE(std::isfinite(r.f_over_mg_err));
  EXPECT_NEAR(r.f_over_mg, 20 * (r.z_eq - r.z0) / d + 1, 1e-9 * (1 + std::fabs(r.f_over_mg)));
  EXPECT_NEAR(r.f_over_mg_err, 20 * r.z_eq_err / d, 1e-9 * r.f_over_mg_err);
  EXPECT_GT(r.z_eq_err_blocking, 0);
  const std::vector<double> z = read_dataset(out, "/intruder/z");
  ASSERT_EQ(static_cast<long>(z.size()), r.samples);
  EXPECT_NEAR(r.z_eq, mean_of(z), 1e-12);
  // The intruder stays a diameter clear of the floor (centre plane z = 0).
  EXPECT_GT(r.z0, (0.5 * 2 + 1) * d);
  EXPECT_GE(r.phi, 0.55);
  EXPECT_LE(r.phi, 0.62);
  EXPECT_GT(r.phi_err, 0);
  EXPECT_GT(r.contact_ratio, 0);
  EXPECT_LT(r.contact_ratio, 1);
  EXPECT_NEAR(r.f_over_buoyancy, r.f_over_mg / r.phi, 1e-9 * (1 + std::fabs(r.f_over_buoyancy)));  // R_rho = 1
  fs::remove(out);
}

// The box rule (docs/case-format.md): length and width are raised to at least 3 R d, the bed
// count grows with the area (same height), and nothing changes when the box is already wide.
TEST(IntruderCase, BoxWidensToThreeIntruderDiameters) {
  const std::string cell = "[run]\nprogress = false\n[bed]\nlength = 8\nwidth = 8\nheight = 12\n";
  CaseReader plain = CaseReader::from_string(cell + "[shear]\n", "plain.toml");
  const long n8 = segforce::read_shear_case(plain).particles;
  CaseReader r4 = CaseReader::from_string(cell + "[intruder]\nsize_ratio = 4\n", "r4.toml");
  const IntruderCase c4 = segforce::read_intruder_case(r4);
  EXPECT_DOUBLE_EQ(c4.length_d, 12);
  EXPECT_DOUBLE_EQ(c4.width_d, 12);
  EXPECT_DOUBLE_EQ(c4.shear.bed.length, 12 * c4.shear.bed.d);
  EXPECT_DOUBLE_EQ(c4.shear.bed.width, 12 * c4.shear.bed.d);
  EXPECT_DOUBLE_EQ(c4.shear.height_d, 12);
  EXPECT_NEAR(static_cast<double>(c4.shear.particles), n8 * 144.0 / 64.0, 1.0);
  // R = 2: 3 R = 6 d < 8 d, unchanged; R = 2.2: ceil(6.6) = 7 d < 8 d, unchanged.
  for (const char* R : {"2", "2.2"}) {
    CaseReader rr = CaseReader::from_string(cell + "[intruder]\nsize_ratio = " + R + "\n", "r.toml");
    const IntruderCase c = segforce::read_intruder_case(rr);
    EXPECT_DOUBLE_EQ(c.length_d, 8) << "R = " << R;
    EXPECT_DOUBLE_EQ(c.width_d, 8) << "R = " << R;
    EXPECT_EQ(c.shear.particles, n8) << "R = " << R;
  }
  // Only the short side widens: 12 x 5 d with R = 2 -> 12 x 6 d.
  CaseReader rw = CaseReader::from_string(
      "[bed]\nlength = 12\nwidth = 5\nheight = 12\n[intruder]\nsize_ratio = 2\n", "narrow.toml");
  const IntruderCase cw = segforce::read_intruder_case(rw);
  EXPECT_DOUBLE_EQ(cw.length_d, 12);
  EXPECT_DOUBLE_EQ(cw.width_d, 6);
  // Intruder-bed friction defaults to the bed's.
  CaseReader rf = CaseReader::from_string("[material]\nfriction = 0.3\n[intruder]\n", "friction.toml");
  EXPECT_DOUBLE_EQ(segforce::read_intruder_case(rf).friction, 0.3);
}

// A bed lower than 2 R + 4 d cannot hold the intruder a diameter clear of both walls: the case is
// refused with a CaseError that names bed.height, before anything is written.
TEST(IntruderCase, IntruderTooBigForTheHeightIsRefused) {
  const std::string out = temp_output("segforce_test_intruder_refused.h5");
  fs::remove(out);
  fs::remove(out + ".part");
  // R = 4 needs 12 d; 11.5 d is refused, 12 d is accepted.
  const std::string text = "[run]\noutput = \"" + out + "\"\nprogress = false\n[bed]\nlength = 12\nwidth = 12\n";
  std::string msg;
  try {
    CaseReader r = CaseReader::from_string(text + "height = 11.5\n[intruder]\nsize_ratio = 4\n", "big.toml");
    IntruderCase c = segforce::read_intruder_case(r);
    segforce::run_intruder(c, r);  // not reached
  } catch (const CaseError& e) {
    msg = e.what();
  }
  EXPECT_NE(msg.find("bed.height"), std::string::npos) << msg;
  EXPECT_NE(msg.find("big.toml"), std::string::npos) << msg;
  EXPECT_FALSE(fs::exists(out));
  EXPECT_FALSE(fs::exists(out + ".part"));
  CaseReader ok = CaseReader::from_string(text + "height = 12\n[intruder]\nsize_ratio = 4\n", "fits.toml");
  EXPECT_NO_THROW(segforce::read_intruder_case(ok));
  // A bed set by its particle count: the message names bed.particles, the field the case set, not
  // bed.height, which the case never mentions. 1550 spheres in 12 x 12 d make a bed ~10 d high (R = 4 needs 12 d).
  std::string msg_n;
  try {
    CaseReader r = CaseReader::from_string(text + "particles = 1550\n[intruder]\nsize_ratio = 4\n", "count.toml");
    segforce::read_intruder_case(r);
  } catch (const CaseError& e) {
    msg_n = e.what();
  }
  EXPECT_NE(msg_n.find("bed.particles"), std::string::npos) << msg_n;
  EXPECT_EQ(msg_n.find("bed.height"), std::string::npos) << msg_n;
  EXPECT_NE(msg_n.find("count.toml"), std::string::npos) << msg_n;
}

// 3. The untethered job on the tiny cell: the intruder is free, and its classification is the
// rule of docs/case-format.md applied to the reported mean displacement <z - z0> (which must be
// the mean of the stored z series less z0): rise above +neutral_threshold d, sink below
// -neutral_threshold d, neutral in between.
TEST(IntruderJob, UntetheredClassificationFollowsMeanDisplacement) {
  const std::string out = temp_output("segforce_test_intruder_untethered.h5");
  IntruderRun run = run_case(
      tiny_case("size_ratio = 2\ntethered = false\nmeasure_time = 0.5\nneutral_threshold = 0.5\n", out),
      "untethered_tiny.toml");
  const IntruderResult& r = run.r;
  const double d = run.c.shear.bed.d;
  ASSERT_TRUE(fs::exists(out));
  const nlohmann::json j = segforce::summarize(out);
  EXPECT_EQ(j["status"], "finished");
  EXPECT_EQ(j["results"].value("mode", ""), "untethered");
  EXPECT_EQ(j["results"].value("classification", ""), r.classification);
  // No force results without a spring: they would be k_sp (z - z0) + m g of a spring that is not there.
  for (const char* key : {"z_eq", "z_eq_err", "z_eq_err_blocking", "force", "force_err", "f_over_mg", "f_over_mg_err",
                          "f_over_buoyancy", "f_over_buoyancy_err"})
    EXPECT_FALSE(j["results"].contains(key)) << "results." << key << " written by an untethered run";
  EXPECT_FALSE(j["case"].contains("spring_constant"));
  EXPECT_EQ(r.f_over_mg, 0);
  EXPECT_EQ(r.force, 0);
  EXPECT_DOUBLE_EQ(j["results"].value("mean_displacement", 1e9), r.mean_displacement);
  EXPECT_EQ(r.stop_reason, "time limit");
  EXPECT_NEAR(r.measured_time, 0.5, run.c.shear.dt);
  const std::vector<double> z = read_dataset(out, "/intruder/z");
  ASSERT_EQ(static_cast<long>(z.size()), r.samples);
  ASSERT_GT(z.size(), 100u);
  EXPECT_NEAR(r.mean_displacement, mean_of(z) - r.z0, 1e-12);
  EXPECT_TRUE(r.classification == "rise" || r.classification == "sink" || r.classification == "neutral")
      << r.classification;
  const double thr = 0.5 * d;
  const std::string expected =
      r.mean_displacement > thr ? "rise" : (r.mean_displacement < -thr ? "sink" : "neutral");
  EXPECT_EQ(r.classification, expected) << "mean displacement " << r.mean_displacement / d << " d";
  // The free intruder is not held: it moves (the z series is not constant).
  double lo = z.front(), hi = z.front();
  for (double v : z) lo = std::min(lo, v), hi = std::max(hi, v);
  EXPECT_GT(hi - lo, 0);
  EXPECT_GT(r.contact_ratio, 0);
  EXPECT_LT(r.contact_ratio, 1);
  fs::remove(out);
}

// 4. Slow physics checks (minutes each): DISABLED_ by default; run with
// --gtest_also_run_disabled_tests. The R = 2 checks use a 10 x 8 x 14 d cell (~1,400 spheres):
// in the 6 x 6 x 10 d cell of the fast runs R = 2 gave F/(m_i g) = 2.0 .. 2.9 with a tau_s
// dependence beyond error, against 1.5 .. 2.0 within error in the larger cell. R = 1 did not
// depend on the cell (2.16 +- 0.47 and 2.14 +- 0.51 in 6 x 6 x 10 d, 2.30 +- 0.60 in
// 10 x 8 x 14 d, all at k_sp = 20 m_i g / d), so its check uses the cheap cell. The pre-shear is
// 0.3 s loading + `shear` s of shear (steady for these cells); the settle-in is the default
// 0.5 s; target_rel_error = 0 so that every run measures for its whole measure_time (an
// error-based stop would bias the comparison). The code is deterministic, so `segforce run` of
// the same case text gives the same numbers.
struct Cell {
  double length, width, height, shear;
};
constexpr Cell kSmallCell{6, 6, 10, 0.5};
constexpr Cell kLargeCell{10, 8, 14, 0.6};

std::string physics_case(const Cell& cell, double R, double spring, double tau_s, long seed, double measure,
                         const std::string& out) {
  char buf[1024];
  std::snprintf(buf, sizeof buf,
                "[run]\nsettle_time = 0.3\nshear_time = %g\nprogress = false\noutput = \"%s\"\n"
                "[bed]\nlength = %g\nwidth = %g\nheight = %g\nseed = %ld\n[shear]\ntau_s = %g\n"
                "[intruder]\nsize_ratio = %g\nspring = %g\nmeasure_time = %g\ntarget_rel_error = 0\n",
                cell.shear, out.c_str(), cell.length, cell.width, cell.height, seed, tau_s, R, spring, measure);
  return buf;
}

// F/(m_i g) from the stored z series with the first `skip` seconds dropped (the settle-in
// check: a longer settle-in only delays the first counted sample, the dynamics are the same).
double force_after(const std::string& out, const IntruderRun& run, double skip) {
  const std::vector<double> t = read_dataset(out, "/intruder/time");
  const std::vector<double> z = read_dataset(out, "/intruder/z");
  double s = 0;
  long n = 0;
  for (std::size_t i = 0; i < z.size(); ++i)
    if (t[i] > skip) s += z[i], ++n;
  return run.c.spring * (s / n - run.r.z0) / run.c.shear.bed.d + 1;
}

// (a) R = 1, R_rho = 1: the intruder is a bed particle, whose time-averaged bed force is its
// weight (stationary state: <dv_z/dt> = 0 for a bed sphere), so F / (m_i g) = 1 within 2
// standard errors (a 95 % interval) of the inverse-variance mean of two independent runs
// (seeds 3 and 11, 20 s each). The bed force on a d sphere fluctuates by many times its weight
// (the z series is correlated over ~0.3 s, Zhang's A ~ 300 at 1 ms samples), so its mean
// converges slowly: 20 s give u ~ 0.5 .. 0.65 each; the test requires u < 0.5 for the
// combination so that 1 +- 2 u excludes no support (F = 0) and twice the weight. The settle-in
// must not matter: dropping another 1 s of samples moves each F by less than its standard error.
// Status (see docs/physics.md): this test fails at present, F / (m_i g) = 1.96 +- 0.40.
TEST(IntruderPhysics, DISABLED_BedParticleFeelsItsWeight) {
  double sum_w = 0, sum_wf = 0;
  for (long seed : {3L, 11L}) {
    const std::string out = temp_output(("segforce_test_intruder_r1_" + std::to_string(seed) + ".h5").c_str());
    IntruderRun run = run_case(physics_case(kSmallCell, 1, 20, 0.02, seed, 20, out), "r1.toml");
    const double later = force_after(out, run, 1.0);
    std::printf("[intruder] r1 seed %ld: F/(m_i g) = %.3f +- %.3f; without the first 1 s of samples %.3f\n", seed,
                run.r.f_over_mg, run.r.f_over_mg_err, later);
    EXPECT_NEAR(later, run.r.f_over_mg, run.r.f_over_mg_err) << "seed " << seed;
    const double w = 1 / (run.r.f_over_mg_err * run.r.f_over_mg_err);
    sum_w += w;
    sum_wf += w * run.r.f_over_mg;
    fs::remove(out);
  }
  const double f = sum_wf / sum_w, u = 1 / std::sqrt(sum_w);
  std::printf("[intruder] r1 combined: F/(m_i g) = %.3f +- %.3f\n", f, u);
  EXPECT_NEAR(f, 1.0, 2 * u);
  EXPECT_LT(u, 0.5) << "too short to resolve F = m_i g";
}

// (b) The measured force is a property of the bed, not of the probe or the stabilisation: with
// k_sp 10 vs 40 m_i g / d, and with tau_s 0.01 vs 0.04 s, F / (m_i g) of R = 2 agrees within 2
// combined standard errors, 2 sqrt(u1^2 + u2^2) (independent runs: different trajectories).
// Measured (8 s each, ~6 min of one core per run): k_sp 1.457 +- 0.413 vs 2.341 +- 0.329
// (1.7 combined errors); tau_s 1.490 +- 0.278 vs 1.995 +- 0.442 (1.0).
void expect_same_force(const IntruderRun& a, const IntruderRun& b, const char* what) {
  const double u = std::hypot(a.r.f_over_mg_err, b.r.f_over_mg_err);
  EXPECT_NEAR(a.r.f_over_mg, b.r.f_over_mg, 2 * u) << what;
  std::printf("[intruder] %s: %.3f +- %.3f vs %.3f +- %.3f (difference %.2f combined errors)\n", what, a.r.f_over_mg,
              a.r.f_over_mg_err, b.r.f_over_mg, b.r.f_over_mg_err, std::fabs(a.r.f_over_mg - b.r.f_over_mg) / u);
}

TEST(IntruderPhysics, DISABLED_ForceIndependentOfSpring) {
  const std::string o1 = temp_output("segforce_test_intruder_k10.h5");
  const std::string o2 = temp_output("segforce_test_intruder_k40.h5");
  const IntruderRun a = run_case(physics_case(kLargeCell, 2, 10, 0.02, 5, 8, o1), "k10.toml");
  const IntruderRun b = run_case(physics_case(kLargeCell, 2, 40, 0.02, 5, 8, o2), "k40.toml");
  expect_same_force(a, b, "k_sp = 10 vs 40 m_i g/d");
  fs::remove(o1);
  fs::remove(o2);
}

TEST(IntruderPhysics, DISABLED_ForceIndependentOfStabilisingTime) {
  const std::string o1 = temp_output("segforce_test_intruder_tau1.h5");
  const std::string o2 = temp_output("segforce_test_intruder_tau4.h5");
  const IntruderRun a = run_case(physics_case(kLargeCell, 2, 20, 0.01, 5, 8, o1), "tau01.toml");
  const IntruderRun b = run_case(physics_case(kLargeCell, 2, 20, 0.04, 5, 8, o2), "tau04.toml");
  expect_same_force(a, b, "tau_s = 0.01 vs 0.04 s");
  fs::remove(o1);
  fs::remove(o2);
}

}  // namespace
