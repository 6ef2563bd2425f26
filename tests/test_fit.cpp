// Means of correlated series and rheology fits: their error bars must be honest, i.e. cover the
// true value at the nominal rate over many seeded synthetic draws.
//
// Acceptance band: with N independent draws and an exact error estimate the number of intervals
// that cover the truth is Binomial(N, p); we accept |k/N - p| <= 3.29 sqrt(p (1 - p) / N), which
// an exact estimator fails with probability 0.1 % per check (about 2 % for all the checks here
// together; the draws are seeded, so a pass is reproducible). N = 1000: 68.3 % +- 4.8 %,
// 95 % +- 2.3 %.
#include "host/measure/fit.hpp"
#include "host/measure/stats.hpp"
#include "host/run/rheology.hpp"

#include <gtest/gtest.h>
#include <hdf5.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <random>
#include <string>
#include <vector>

namespace {

using segforce::MeanError;

constexpr double kZ68 = 1.0;           // central 68.27 % of the normal distribution
constexpr double kZ95 = 1.959963985;  // central 95 %
constexpr double kP68 = 0.682689492;
constexpr double kP95 = 0.95;

double band(double p, int n) { return 3.29 * std::sqrt(p * (1 - p) / n); }

// Stationary AR(1): x_i = mu + phi (x_{i-1} - mu) + e_i, e ~ N(0, 1), x_0 from the stationary law.
std::vector<double> ar1(std::mt19937_64& rng, std::size_t n, double phi, double mu) {
  std::normal_distribution<double> e(0, 1);
  std::vector<double> x(n);
  double y = e(rng) / std::sqrt(1 - phi * phi);
  for (std::size_t i = 0; i < n; ++i) {
    if (i) y = phi * y + e(rng);
    x[i] = mu + y;
  }
  return x;
}

// Exact variance of the mean of n samples of that process.
double ar1_var_mean(std::size_t n, double phi) {
  double s = 1;
  double pk = 1;
  for (std::size_t k = 1; k < n; ++k) {
    pk *= phi;
    s += 2 * (1 - double(k) / n) * pk;
  }
  return s / (1 - phi * phi) / n;
}

TEST(Stats, StudentTQuantiles) {
  EXPECT_NEAR(segforce::student_t_quantile(0.975, 0), 1.959964, 1e-6);
  EXPECT_NEAR(segforce::student_t_quantile(0.975, 10), 2.228139, 1e-6);
  EXPECT_NEAR(segforce::student_t_quantile(0.975, 1), 12.706205, 1e-5);
  EXPECT_NEAR(segforce::student_t_quantile(0.5, 7), 0.0, 1e-12);
  EXPECT_NEAR(segforce::student_t_cdf(-1.0, 0), 0.158655, 1e-6);
}

TEST(Stats, ShortAndConstantSeries) {
  const MeanError c = segforce::zhang_mean(std::vector<double>(50, 0.4));
  EXPECT_DOUBLE_EQ(c.mean, 0.4);
  EXPECT_DOUBLE_EQ(c.error, 0);
  const MeanError s = segforce::zhang_mean({1, 2, 3});
  EXPECT_FALSE(s.reliable);
  EXPECT_NEAR(s.error, 1 / std::sqrt(3.0), 1e-12);
  EXPECT_FALSE(segforce::blocking_mean({1, 2}).reliable);
  EXPECT_TRUE(segforce::zhang_mean({}).n == 0);
}

// AR(1) with correlation times tau_int = (1 + phi) / (1 - phi) / 2 = 0.5, 1.5, 4.5 and 9.5
// samples, n = 8192 (n >> tau: Zhang's truncated autocorrelation sum is then low by < 8 %).
TEST(Stats, ErrorOfCorrelatedMeanCoversTheTruth) {
  const int draws = 1000;
  const std::size_t n = 8192;
  const double mu = 3.0;
  for (double phi : {0.0, 0.5, 0.8, 0.9}) {
    std::mt19937_64 rng(1234 + static_cast<unsigned>(phi * 100));
    int z68 = 0, z95 = 0, b68 = 0, b95 = 0, naive68 = 0;
    double z_var = 0, b_var = 0;
    const double var_true = ar1_var_mean(n, phi);
    for (int k = 0; k < draws; ++k) {
      const auto x = ar1(rng, n, phi, mu);
      const MeanError z = segforce::zhang_mean(x);
      const MeanError b = segforce::blocking_mean(x);
      const double dz = std::fabs(z.mean - mu), db = std::fabs(b.mean - mu);
      z68 += dz <= kZ68 * z.error;
      z95 += dz <= kZ95 * z.error;
      // Blocking: few blocks make the error itself uncertain, hence Student-t multipliers.
      b68 += db <= segforce::student_t_quantile(0.5 * (1 + kP68), b.dof) * b.error;
      b95 += db <= segforce::student_t_quantile(0.5 * (1 + kP95), b.dof) * b.error;
      naive68 += dz <= z.sd / std::sqrt(double(n));
      z_var += z.error * z.error / var_true / draws;
      b_var += b.error * b.error / var_true / draws;
    }
    std::printf("phi %.1f: coverage zhang %.3f / %.3f, blocking %.3f / %.3f, naive %.3f; <u^2>/var: %.3f, %.3f\n",
                phi, z68 / double(draws), z95 / double(draws), b68 / double(draws), b95 / double(draws),
                naive68 / double(draws), z_var, b_var);
    EXPECT_NEAR(z68 / double(draws), kP68, band(kP68, draws)) << "zhang, phi " << phi;
    EXPECT_NEAR(z95 / double(draws), kP95, band(kP95, draws)) << "zhang, phi " << phi;
    EXPECT_NEAR(b68 / double(draws), kP68, band(kP68, draws)) << "blocking, phi " << phi;
    EXPECT_NEAR(b95 / double(draws), kP95, band(kP95, draws)) << "blocking, phi " << phi;
    EXPECT_NEAR(z_var, 1.0, 0.1) << phi;
    EXPECT_NEAR(b_var, 1.0, 0.1) << phi;
    // The test has power: the naive s / sqrt(n) fails it for correlated series.
    if (phi >= 0.5) {
      EXPECT_LT(naive68 / double(draws), kP68 - band(kP68, draws));
    }
  }
}

// The intruder's regime: its height series, sampled every 1 ms, is correlated over ~0.3 s
// (Zhang's A ~ 200 .. 360 in tests/test_intruder.cpp's runs), with only n / A ~ 30 .. 100
// effective samples. AR(1) with phi = 0.99 (A = 199) at n = 8192 (n / A = 41) and 16384 (82).
// There the cut-off band 2 sqrt((1 + 2 sum rho^2) / n) is wide (0.22 at n = 8192) and the
// autocorrelation tail beyond it is dropped: for AR(1) the tail is rho_m / (1 - phi), so u^2 is
// low by ~22 % at n / A = 41 and ~15 % at 82 (measured: <u^2>/var = 0.77 and 0.84; 1-sigma
// coverage 0.58 and 0.62, 2-sigma 0.87 and 0.93 with these seeds). This pins that known
// shortfall: u is ~10 % low in the intruder's regime, which the intruder tests' 2-sigma
// intervals absorb. A worse estimator (coverage 10 points lower still, or u^2 low by more than
// 30 %) fails; so does one that stops truncating (u^2 above 1.15 var on average).
TEST(Stats, ErrorOfStronglyCorrelatedMeanCoversTheTruth) {
  const int draws = 400;
  const double mu = 3.0, phi = 0.99;
  for (std::size_t n : {8192u, 16384u}) {
    std::mt19937_64 rng(777 + n);
    int z68 = 0, z95 = 0;
    double z_var = 0;
    const double var_true = ar1_var_mean(n, phi);
    for (int k = 0; k < draws; ++k) {
      const auto x = ar1(rng, n, phi, mu);
      const MeanError z = segforce::zhang_mean(x);
      const double dz = std::fabs(z.mean - mu);
      z68 += dz <= kZ68 * z.error;
      z95 += dz <= kZ95 * z.error;
      z_var += z.error * z.error / var_true / draws;
    }
    std::printf("phi 0.99, n %zu: coverage zhang %.3f / %.3f; <u^2>/var %.3f\n", n, z68 / double(draws),
                z95 / double(draws), z_var);
    EXPECT_GT(z68 / double(draws), kP68 - 0.1 - band(kP68, draws)) << "n " << n;
    EXPECT_LT(z68 / double(draws), kP68 + band(kP68, draws)) << "n " << n;
    EXPECT_GT(z95 / double(draws), kP95 - 0.08 - band(kP95, draws)) << "n " << n;
    EXPECT_LT(z95 / double(draws), kP95 + band(kP95, draws)) << "n " << n;
    EXPECT_GT(z_var, 0.7) << "n " << n;
    EXPECT_LT(z_var, 1.15) << "n " << n;
  }
}

// mu(I) with glass-bead values of Jop et al. (2006), on a grid spanning the paper's I range.
TEST(Fit, MuOfIRecoversParametersWithHonestErrors) {
  const double mu_s = 0.38, mu_2 = 0.64, I0 = 0.279;
  std::vector<double> I;
  for (int k = 0; k < 15; ++k) I.push_back(0.004 * std::pow(0.5 / 0.004, k / 14.0));
  const int draws = 1000;
  std::mt19937_64 rng(77);
  std::normal_distribution<double> e(0, 1);
  int c68[3] = {0, 0, 0}, c95[3] = {0, 0, 0}, failed = 0;
  double chi2_mean = 0;
  for (int d = 0; d < draws; ++d) {
    std::vector<double> mu, s_mu, Iobs, s_I;
    for (double i : I) {
      const double sm = 0.004 + 0.01 * i, si = 0.02 * i;  // errors in both mu and I
      s_mu.push_back(sm);
      s_I.push_back(si);
      Iobs.push_back(i + si * e(rng));
      mu.push_back(segforce::mu_of_I(i, mu_s, mu_2, I0) + sm * e(rng));
    }
    const auto r = segforce::fit_mu_of_I(Iobs, mu, s_mu, s_I);
    if (!r.ok) {
      ++failed;
      continue;
    }
    const double truth[3] = {mu_s, mu_2, I0};
    for (int j = 0; j < 3; ++j) {
      c68[j] += std::fabs(r.p(j) - truth[j]) <= kZ68 * r.err(j);
      c95[j] += std::fabs(r.p(j) - truth[j]) <= kZ95 * r.err(j);
    }
    chi2_mean += r.reduced_chi2() / draws;
  }
  EXPECT_EQ(failed, 0);
  for (int j = 0; j < 3; ++j) {
    std::printf("mu(I) parameter %d: coverage %.3f / %.3f\n", j, c68[j] / double(draws), c95[j] / double(draws));
    EXPECT_NEAR(c68[j] / double(draws), kP68, band(kP68, draws)) << j;
    EXPECT_NEAR(c95[j] / double(draws), kP95, band(kP95, draws)) << j;
  }
  // chi2 / dof has mean 1 (sd sqrt(2/12) per draw: over 1000 draws the mean is 1 +- 0.013).
  EXPECT_NEAR(chi2_mean, 1.0, 0.05);
}

TEST(Fit, MuOfIExactDataAndErrors) {
  std::vector<double> I = {0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.4}, mu, s(7, 0.01);
  for (double i : I) mu.push_back(segforce::mu_of_I(i, 0.38, 0.64, 0.279));
  const auto r = segforce::fit_mu_of_I(I, mu, s);
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_NEAR(r.p(0), 0.38, 1e-8);
  EXPECT_NEAR(r.p(1), 0.64, 1e-7);
  EXPECT_NEAR(r.p(2), 0.279, 1e-7);
  EXPECT_NEAR(r.chi2, 0, 1e-12);
  EXPECT_EQ(r.dof, 4);
  EXPECT_TRUE(r.cov.isApprox(r.cov.transpose()));
  // Too few points, bad errors: a clear message, not a fit.
  const auto few = segforce::fit_mu_of_I({0.01, 0.1, 0.2}, {0.4, 0.45, 0.5}, {0.01, 0.01, 0.01});
  EXPECT_FALSE(few.ok);
  EXPECT_NE(few.message.find("at least 4 points"), std::string::npos) << few.message;
  EXPECT_FALSE(segforce::fit_mu_of_I(I, mu, std::vector<double>(7, 0.0)).ok);
}

TEST(Fit, PhiOfIRecoversParametersWithHonestErrors) {
  const double phi_max = 0.60, b = 0.3;
  std::vector<double> I;
  for (int k = 0; k < 15; ++k) I.push_back(0.004 * std::pow(0.5 / 0.004, k / 14.0));
  const int draws = 1000;
  std::mt19937_64 rng(99);
  std::normal_distribution<double> e(0, 1);
  int c68[2] = {0, 0}, c95[2] = {0, 0};
  double chi2_mean = 0, scaled68 = 0;
  for (int d = 0; d < draws; ++d) {
    std::vector<double> phi, s_phi;
    for (double i : I) {
      s_phi.push_back(0.003);
      phi.push_back(phi_max - b * i + 0.003 * e(rng));
    }
    const auto r = segforce::fit_phi_of_I(I, phi, s_phi);
    ASSERT_TRUE(r.ok) << r.message;
    const double truth[2] = {phi_max, b};
    for (int j = 0; j < 2; ++j) {
      c68[j] += std::fabs(r.p(j) - truth[j]) <= kZ68 * r.err(j);
      c95[j] += std::fabs(r.p(j) - truth[j]) <= kZ95 * r.err(j);
    }
    // Scaled errors follow Student's t with dof = 13.
    scaled68 += std::fabs(r.p(0) - phi_max) <= segforce::student_t_quantile(0.5 * (1 + kP68), 13) * r.err_scaled()(0);
    chi2_mean += r.reduced_chi2() / draws;
  }
  for (int j = 0; j < 2; ++j) {
    EXPECT_NEAR(c68[j] / double(draws), kP68, band(kP68, draws)) << j;
    EXPECT_NEAR(c95[j] / double(draws), kP95, band(kP95, draws)) << j;
  }
  EXPECT_NEAR(scaled68 / draws, kP68, band(kP68, draws));
  EXPECT_NEAR(chi2_mean, 1.0, 0.05);
}

// The [rheology] table: grid lists validated with messages that name the field.
std::string rheology_error(const std::string& text) {
  try {
    segforce::CaseReader r = segforce::CaseReader::from_string(text, "case.toml");
    segforce::read_rheology_case(r, text);
  } catch (const segforce::CaseError& e) {
    return e.what();
  }
  return "";
}

TEST(RheologyCase, DefaultGridAndValidation) {
  segforce::CaseReader r = segforce::CaseReader::from_string("[rheology]\n", "r.toml");
  const auto c = segforce::read_rheology_case(r, "[rheology]\n");
  EXPECT_EQ(c.pressures, (std::vector<double>{600, 1200, 3000}));
  EXPECT_EQ(c.shear_rates, (std::vector<double>{1, 5, 10, 20, 40}));
  EXPECT_EQ(r.resolved().at("rheology.pressures"), "[600, 1200, 3000] Pa");
  const std::string text = "[rheology]\npressures = [300, 5000.5]\nshear_rates = [0.5]\n";
  segforce::CaseReader r2 = segforce::CaseReader::from_string(text, "r.toml");
  const auto c2 = segforce::read_rheology_case(r2, text);
  EXPECT_EQ(c2.pressures, (std::vector<double>{300, 5000.5}));
  EXPECT_EQ(c2.shear_rates, (std::vector<double>{0.5}));
  EXPECT_EQ(segforce::rheology_point_file("out/x", 600, 0.5), "out/x/point-600-0.5.h5");

  auto has = [](const std::string& e, const std::string& what) { return e.find(what) != std::string::npos; };
  std::string e = rheology_error("[rheology]\npressures = [600, 0]\n");
  EXPECT_TRUE(has(e, "rheology.pressures: element 1 = 0 is out of range: allowed (0, 1000000] Pa")) << e;
  e = rheology_error("[rheology]\nshear_rates = [20000]\n");
  EXPECT_TRUE(has(e, "rheology.shear_rates: element 0 = 20000 is out of range: allowed (0, 10000] 1/s")) << e;
  e = rheology_error("[rheology]\nshear_rates = 10\n");
  EXPECT_TRUE(has(e, "rheology.shear_rates: must be a list")) << e;
  e = rheology_error("[rheology]\nshear_rates = []\n");
  EXPECT_TRUE(has(e, "must hold at least one value")) << e;
  e = rheology_error("[rheology]\npressures = [600, 1200, 600]\n");
  EXPECT_TRUE(has(e, "element 2 = 600 Pa repeats element 0")) << e;
  e = rheology_error("[rheology]\npressures = [600, \"x\"]\n");
  EXPECT_TRUE(has(e, "rheology.pressures")) << e;
  e = rheology_error("[shear]\ngammadot = 10\n[rheology]\n");
  EXPECT_TRUE(has(e, "shear.gammadot: is set per grid point by rheology.shear_rates")) << e;
  e = rheology_error("[rheology]\nrates = [1]\n");
  EXPECT_TRUE(has(e, "unknown field rheology.rates")) << e;
}

// The shipped cases parse: the paper's 3 x 5 grid and the small 2 x 3 one.
TEST(RheologyCase, ShippedCasesParse) {
  for (const auto& [name, points] : {std::pair<std::string, std::size_t>{"rheology.toml", 15},
                                     std::pair<std::string, std::size_t>{"rheology_small.toml", 6}}) {
    const std::string path = std::string(SEGFORCE_SOURCE_DIR) + "/cases/" + name;
    std::ifstream in(path);
    std::stringstream text;
    text << in.rdbuf();
    segforce::CaseReader r = segforce::CaseReader::from_string(text.str(), path);
    const auto c = segforce::read_rheology_case(r, text.str());
    EXPECT_EQ(c.pressures.size() * c.shear_rates.size(), points) << name;
  }
}

double read_attr(hid_t f, const char* group, const char* name) {
  double v = std::nan("");
  hid_t a = H5Aopen_by_name(f, group, name, H5P_DEFAULT, H5P_DEFAULT);
  if (a >= 0) {
    H5Aread(a, H5T_NATIVE_DOUBLE, &v);
    H5Aclose(a);
  }
  return v;
}

// Two tiny grid points end to end (about 3 s on an idle core; OpenMP threads on an overloaded
// machine slow it many times): per-point files, the table, sane bulk values,
// and the fit refused with a reason (2 points cannot fix 3 parameters).
TEST(RheologyJob, TwoTinyPointsEndToEnd) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / "segforce_rheology_test";
  fs::remove_all(dir);
  const std::string text =
      "[run]\nsettle_time = 0.1\nshear_time = 0.2\nprofile_interval = 0.005\nprogress = false\n"
      "output = \"" + (dir / "table.h5").string() + "\"\n"
      "[numerics]\ndt_fraction = 0.3\nbulk_margin = 2\n"
      "[bed]\nlength = 4\nwidth = 4\nheight = 8\nseed = 2\n"
      "[rheology]\npressures = [1000]\nshear_rates = [4, 16]\n";
  segforce::CaseReader r = segforce::CaseReader::from_string(text, "tiny.toml");
  const auto c = segforce::read_rheology_case(r, text);
  const auto t0 = std::chrono::steady_clock::now();
  const auto res = segforce::run_rheology(c, r);
  std::printf("two tiny points: %.1f s\n", std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  ASSERT_EQ(res.points.size(), 2u);
  for (const auto& p : res.points) {
    EXPECT_LE(p.status, segforce::kPointRough) << p.message;
    EXPECT_TRUE(fs::exists(p.file)) << p.file;
    // I from the local normal stress, which exceeds P0 by the weight of the bed above the bulk.
    const double I_lid = p.gammadot * 0.005 * std::sqrt(2500 / p.pressure);
    EXPECT_GT(p.I.mean, 0.5 * I_lid);
    EXPECT_LT(p.I.mean, 1.05 * I_lid);
    EXPECT_GT(p.mu.mean, 0.2);
    EXPECT_LT(p.mu.mean, 0.8);
    EXPECT_GT(p.phi.mean, 0.5);
    EXPECT_LT(p.phi.mean, 0.65);
    EXPECT_GT(p.mu.error, 0);
    EXPECT_GE(p.mu.n, 18u);  // 0.1 s of averaging / 0.005 s
    EXPECT_LE(p.mu.n, 22u);
  }
  EXPECT_FALSE(res.mu_fit.ok);
  EXPECT_NE(res.mu_fit.message.find("at least 4 points"), std::string::npos) << res.mu_fit.message;
  EXPECT_NE(segforce::rheology_report(res).find("plot_rheology.py"), std::string::npos);

  ASSERT_TRUE(fs::exists(dir / "table.h5"));
  hid_t f = H5Fopen((dir / "table.h5").c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  ASSERT_GE(f, 0);
  hid_t ds = H5Dopen2(f, "/rheology/table", H5P_DEFAULT);
  ASSERT_GE(ds, 0);
  hid_t sp = H5Dget_space(ds);
  hsize_t dims[2] = {0, 0};
  H5Sget_simple_extent_dims(sp, dims, nullptr);
  EXPECT_EQ(dims[0], 2u);
  EXPECT_EQ(dims[1], 22u);
  std::vector<double> t(dims[0] * dims[1]);
  H5Dread(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, t.data());
  EXPECT_DOUBLE_EQ(t[0], 1000);
  EXPECT_DOUBLE_EQ(t[1], 4);
  EXPECT_DOUBLE_EQ(t[22 + 1], 16);
  EXPECT_NEAR(t[4], res.points[0].mu.mean, 1e-15);
  EXPECT_DOUBLE_EQ(read_attr(f, "/fit/mu_of_I", "ok"), 0.0);
  H5Sclose(sp);
  H5Dclose(ds);
  H5Fclose(f);
  fs::remove_all(dir);
}

}  // namespace
