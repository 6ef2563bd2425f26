// The f(R) model of Jing et al. (2020), its fit and what is derived from it (host/measure/
// segregation.hpp). References: the paper's numbers (f(1) = 1/0.55 = 1.82, a maximum of about 2.5
// near R = 2), finite differences for the gradient, and synthetic data drawn from a known curve:
// the fit must recover the parameters with honest standard errors, i.e. its 1-sigma intervals
// cover the truth at the nominal rate over many seeded draws (acceptance band as in test_fit.cpp:
// |k/N - p| <= 3.29 sqrt(p (1 - p) / N)), and propagated errors must match the spread of the
// derived quantities over those draws.
#include "host/measure/segregation.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <vector>

namespace {

using segforce::f_of_R;

constexpr double kP68 = 0.682689492;

double band(double p, int n) { return 3.29 * std::sqrt(p * (1 - p) / n); }

TEST(FOfR, PaperCurveHasThePaperShape) {
  const Eigen::VectorXd p = segforce::paper_f_parameters();
  // PHYSICS.md: the fitted curve gives f(1) = 1.826, i.e. phi = 1/f(1) = 0.55.
  EXPECT_NEAR(f_of_R(1.0, p), 1.826, 5e-4);
  EXPECT_NEAR(1 / f_of_R(1.0, p), segforce::kPaperPhi, 0.005);  // 0.5477: the paper rounds to 0.55
  // "reaches a maximum of about 2.5 at R ~ 2, and approaches one as R increases"; with the
  // parameters as printed (two digits) the maximum is 2.343 at R = 1.97.
  const segforce::FShape s = segforce::f_shape(p, Eigen::MatrixXd());
  EXPECT_NEAR(s.f_max.value, 2.343, 0.001);
  EXPECT_NEAR(s.R_max.value, 1.97, 0.01);
  EXPECT_NEAR(f_of_R(40.0, p), 1.0, 1e-5);
  EXPECT_LT(f_of_R(0.5, p), 1.0);  // small intruders: weaker than buoyancy
  EXPECT_EQ(s.f1.error, 0);        // no covariance, no errors
  // the maximum is a maximum
  EXPECT_GT(s.f_max.value, f_of_R(s.R_max.value * 1.01, p));
  EXPECT_GT(s.f_max.value, f_of_R(s.R_max.value * 0.99, p));
}

TEST(FOfR, GradientMatchesFiniteDifferences) {
  Eigen::VectorXd p = segforce::paper_f_parameters();
  for (double R : {0.3, 1.0, 2.5, 7.0}) {
    Eigen::VectorXd g;
    f_of_R(R, p, &g);
    for (int k = 0; k < 4; ++k) {
      const double h = 1e-6 * p(k);
      Eigen::VectorXd a = p, b = p;
      a(k) += h;
      b(k) -= h;
      const double fd = (f_of_R(R, a) - f_of_R(R, b)) / (2 * h);
      EXPECT_NEAR(g(k), fd, 1e-7 * (1 + std::fabs(fd))) << "R = " << R << ", parameter " << k;
    }
  }
}

// Synthetic campaigns: the paper's R range with points on a log grid, each with its own error
// (0.04 .. 0.12, like members of different lengths), drawn from the paper's curve.
struct Synthetic {
  std::vector<double> R, y, sy;
};
Synthetic draw(std::mt19937_64& rng, const Eigen::VectorXd& truth) {
  Synthetic s;
  std::normal_distribution<double> n(0, 1);
  const int m = 40;
  for (int i = 0; i < m; ++i) {
    const double R = 0.5 * std::pow(16.0, i / double(m - 1));
    const double sy = 0.04 + 0.08 * ((i * 7) % m) / double(m);
    s.R.push_back(R);
    s.sy.push_back(sy);
    s.y.push_back(f_of_R(R, truth) + sy * n(rng));
  }
  return s;
}

TEST(FOfRFit, RecoversParametersWithHonestErrors) {
  const Eigen::VectorXd truth = segforce::paper_f_parameters();
  std::mt19937_64 rng(20200622);
  const int draws = 400;
  int cover[4] = {0, 0, 0, 0}, cover_f1 = 0, cover_fmax = 0, cover_Rmax = 0, failed = 0;
  double chi2_sum = 0;
  double pull_sum[4] = {0, 0, 0, 0}, pull_sq[4] = {0, 0, 0, 0};
  const segforce::FShape true_shape = segforce::f_shape(truth, Eigen::MatrixXd());
  for (int d = 0; d < draws; ++d) {
    const Synthetic s = draw(rng, truth);
    const segforce::FitResult f = segforce::fit_f_of_R(s.R, s.y, s.sy);
    if (!f.ok) {
      ++failed;
      continue;
    }
    ASSERT_EQ(f.names.size(), 4u);
    chi2_sum += f.reduced_chi2();
    for (int k = 0; k < 4; ++k) {
      const double pull = (f.p(k) - truth(k)) / f.err(k);
      cover[k] += std::fabs(pull) <= 1 ? 1 : 0;
      pull_sum[k] += pull;
      pull_sq[k] += pull * pull;
    }
    const segforce::FShape sh = segforce::f_shape(f.p, f.cov);
    cover_f1 += std::fabs(sh.f1.value - true_shape.f1.value) <= sh.f1.error ? 1 : 0;
    cover_fmax += std::fabs(sh.f_max.value - true_shape.f_max.value) <= sh.f_max.error ? 1 : 0;
    cover_Rmax += std::fabs(sh.R_max.value - true_shape.R_max.value) <= sh.R_max.error ? 1 : 0;
  }
  EXPECT_EQ(failed, 0);
  const int n = draws - failed;
  const char* names[] = {"c1", "c2", "R1", "R2"};
  for (int k = 0; k < 4; ++k) {
    const double mean = pull_sum[k] / n, sd = std::sqrt(pull_sq[k] / n - mean * mean);
    std::printf("[f(R) fit] %s: 1-sigma coverage %.3f, pull mean %+.3f, pull sd %.3f\n", names[k], double(cover[k]) / n,
                mean, sd);
    EXPECT_NEAR(double(cover[k]) / n, kP68, band(kP68, n)) << names[k];
    EXPECT_NEAR(mean, 0, 0.25) << names[k] << ": biased";  // a nonlinear fit may be slightly biased
  }
  std::printf("[f(R) fit] coverage f(1) %.3f, f_max %.3f, R_max %.3f; mean chi2/dof %.3f\n", double(cover_f1) / n,
              double(cover_fmax) / n, double(cover_Rmax) / n, chi2_sum / n);
  EXPECT_NEAR(double(cover_f1) / n, kP68, band(kP68, n));
  EXPECT_NEAR(double(cover_fmax) / n, kP68, band(kP68, n));
  EXPECT_NEAR(double(cover_Rmax) / n, kP68, band(kP68, n));
  // chi2/dof of 36 dof: mean 1, sd sqrt(2/36) = 0.24 per draw, 0.012 for the mean of 400
  EXPECT_NEAR(chi2_sum / n, 1.0, 0.05);
}

// A parameter held fixed keeps its value with zero error and covariance; the others are fitted.
TEST(FOfRFit, FixedParameterStaysAndTheOthersAreFitted) {
  const Eigen::VectorXd truth = segforce::paper_f_parameters();
  std::mt19937_64 rng(7);
  const Synthetic s = draw(rng, truth);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const segforce::FitResult f = segforce::fit_f_of_R(s.R, s.y, s.sy, {nan, nan, nan, truth(3)});
  ASSERT_TRUE(f.ok) << f.message;
  EXPECT_EQ(f.p(3), truth(3));
  EXPECT_EQ(f.err(3), 0);
  for (int k = 0; k < 4; ++k) EXPECT_EQ(f.cov(3, k), 0);
  EXPECT_EQ(f.dof, static_cast<int>(s.R.size()) - 3);
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(f.p(k), truth(k), 4 * f.err(k)) << k;
  EXPECT_NE(f.message.find("R2 fixed"), std::string::npos) << f.message;
}

TEST(FOfRFit, RefusesTooFewPointsAndBadErrors) {
  const segforce::FitResult few = segforce::fit_f_of_R({1, 2, 3, 4}, {1, 2, 2, 1.5}, {0.1, 0.1, 0.1, 0.1});
  EXPECT_FALSE(few.ok);
  EXPECT_NE(few.message.find("at least 5"), std::string::npos) << few.message;
  const segforce::FitResult bad =
      segforce::fit_f_of_R({0.5, 1, 2, 3, 4, 6}, {0.8, 1.8, 2.4, 2.2, 1.9, 1.5}, {0.1, 0.1, 0, 0.1, 0.1, 0.1});
  EXPECT_FALSE(bad.ok);
  EXPECT_NE(bad.message.find("point 2"), std::string::npos) << bad.message;
}

// Data that carry no trace of the small-R drop (here y = 1 + 3.55 exp(-R / 2.94) exactly, i.e.
// c1 = 0: then R1 is arbitrary) cannot determine all four parameters: every start ends on the
// flat valley c1 -> 0 where the normal matrix is singular. The fit must say so, naming the
// parameters along the flat direction and the --fix that gets a result, not "no convergence";
// and with c1 held at 0 the other two come back.
TEST(FOfRFit, UndeterminedParametersAreNamedWithTheFixThatHelps) {
  std::vector<double> R, y, sy;
  for (double r : {2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0}) {
    R.push_back(r);
    y.push_back(1 + 3.55 * std::exp(-r / 2.94));
    sy.push_back(0.02);
  }
  const segforce::FitResult f = segforce::fit_f_of_R(R, y, sy);
  ASSERT_FALSE(f.ok) << "c1 and R1 cannot both be determined without points where the drop is";
  EXPECT_NE(f.message.find("do not determine all 4 parameters"), std::string::npos) << f.message;
  EXPECT_NE(f.message.find("--fix"), std::string::npos) << f.message;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const segforce::FitResult held = segforce::fit_f_of_R(R, y, sy, {0.0, nan, 1.0, nan});
  ASSERT_TRUE(held.ok) << held.message;
  EXPECT_NEAR(held.p(1), 3.55, 1e-6);
  EXPECT_NEAR(held.p(3), 2.94, 1e-6);
}

TEST(Predict, RiseSinkAndMarginFollowTheNeutralCurve) {
  segforce::ForceModel m;  // the paper's
  const double fn = m.phi * f_of_R(2.0, m.p);
  const segforce::Prediction light = segforce::predict(m, 2.0, 1.0);
  EXPECT_EQ(light.verdict, "rise");
  EXPECT_NEAR(light.margin.value, fn - 1.0, 1e-12);
  EXPECT_NEAR(light.f_over_mg.value, fn, 1e-12);
  EXPECT_EQ(light.margin.error, 0);
  const segforce::Prediction heavy = segforce::predict(m, 2.0, 3.0);
  EXPECT_EQ(heavy.verdict, "sink");
  EXPECT_NEAR(heavy.f_over_mg.value, fn / 3.0, 1e-12);
  // The paper: very large intruders of the bed's density sink (F / m_i g slightly below one).
  EXPECT_EQ(segforce::predict(m, 8.0, 1.0).verdict, "sink");
  EXPECT_EQ(segforce::predict(m, 0.5, 1.0).verdict, "sink");
  // With a covariance the margin carries an error, and close to the curve the verdict says so.
  m.cov = Eigen::MatrixXd::Identity(4, 4) * 1e-3;
  m.phi_err = 0.005;
  const segforce::Prediction near = segforce::predict(m, 2.0, fn - 0.001);
  EXPECT_GT(near.margin.error, 0);
  EXPECT_EQ(near.verdict, "neutral within error");
  Eigen::VectorXd g;
  const double f = f_of_R(2.0, m.p, &g);
  EXPECT_NEAR(near.neutral.error, std::sqrt(m.phi * m.phi * g.dot(m.cov * g) + f * f * m.phi_err * m.phi_err), 1e-12);
}

TEST(Phase, AgreementCountsOnlyRisersAndSinkers) {
  segforce::ForceModel m;
  std::vector<segforce::PhaseEntry> e(4);
  e[0] = {2.0, 0.8, +1, 0, 0, "a"};  // below the curve, rose: agrees
  e[1] = {2.0, 2.5, -1, 0, 0, "b"};  // above, sank: agrees
  e[2] = {2.0, 0.8, -1, 0, 0, "c"};  // below, sank: disagrees
  e[3] = {1.0, 1.0, 0, 0, 0, "d"};   // neutral: counted apart
  const segforce::PhaseComparison c = segforce::compare_phase(m, e);
  EXPECT_EQ(c.agree, 2);
  EXPECT_EQ(c.disagree, 1);
  EXPECT_EQ(c.neutral, 1);
  ASSERT_EQ(c.entries.size(), 4u);
  EXPECT_EQ(c.entries[0].predicted, 1);
  EXPECT_EQ(c.entries[1].predicted, -1);
  EXPECT_NEAR(c.entries[3].margin, m.phi * f_of_R(1.0, m.p) - 1.0, 1e-12);
  EXPECT_NEAR(c.neutral_mean_abs_margin, std::fabs(c.entries[3].margin), 1e-12);
}

}  // namespace
