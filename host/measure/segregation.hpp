#pragma once
// The modified Archimedes' principle of Jing et al. (2020): the bed force on an intruder is
// F = f(R) phi rho g V_i with
//
//   f(R) = (1 - c1 exp(-R / R1)) (1 + c2 exp(-R / R2)),
//
// so that an intruder of density ratio R_rho rises when R_rho < phi f(R) and sinks above it
// (the neutral curve R_rho = phi f(R)). The paper's fit: c1 = 1.43, c2 = 3.55, R1 = 0.92,
// R2 = 2.94, phi = 0.55.
//
// Fit: weighted least squares of F / (phi rho g V_i) against R (host/measure/fit.hpp, Levenberg-
// Marquardt), errors from the points' standard errors (unscaled, with the chi^2 test; the scaled
// ones beside them). Derived quantities carry errors by linear propagation through the
// covariance (delta method).
#include "host/measure/fit.hpp"

#include <Eigen/Dense>

#include <string>
#include <vector>

namespace segforce {

// f(R; p), p = (c1, c2, R1, R2); `grad` (size 4) gets df/dp when non-null.
double f_of_R(double R, const Eigen::VectorXd& p, Eigen::VectorXd* grad = nullptr);

// The paper's parameters and packing fraction.
Eigen::VectorXd paper_f_parameters();
constexpr double kPaperPhi = 0.55;

// Weighted fit of y = f(R) to points with standard errors sy (> 0). Several starts (the paper's
// values and a grid); the lowest chi^2 with R1, R2 inside (1e-3, 1e3) wins (a length scale at
// that edge is not determined by the data: not ok). `fixed`: up to 4 values for (c1, c2, R1, R2),
// NaN = free; fixed ones keep their value with zero error. Needs more points than free parameters.
FitResult fit_f_of_R(const std::vector<double>& R, const std::vector<double>& y, const std::vector<double>& sy,
                     const std::vector<double>& fixed = {});

struct ValueError {
  double value = 0, error = 0;  // error 0: not known
};

// What the fit says about the curve: f(1) (to compare with 1/phi), the maximum and where it is.
struct FShape {
  ValueError f1, f_max, R_max;
};
// Maximum searched over [R_lo, R_hi]. With cov empty or zero the errors are 0.
FShape f_shape(const Eigen::VectorXd& p, const Eigen::MatrixXd& cov, double R_lo = 0.2, double R_hi = 20);

// A force model for predictions: parameters, their covariance (zero: no errors) and phi.
struct ForceModel {
  Eigen::VectorXd p = paper_f_parameters();
  Eigen::MatrixXd cov = Eigen::MatrixXd::Zero(4, 4);
  double phi = kPaperPhi, phi_err = 0;
  std::string source = "Jing et al. 2020 (c1 = 1.43, c2 = 3.55, R1 = 0.92, R2 = 2.94, phi = 0.55)";
};

struct Prediction {
  std::string verdict;    // "rise", "sink", or "neutral within error" (|margin| < 2 sigma)
  ValueError neutral;     // phi f(R): the neutral density ratio at this R
  ValueError margin;      // phi f(R) - R_rho: > 0 rises
  ValueError f_over_mg;   // predicted F / (m_i g) = phi f(R) / R_rho
};
Prediction predict(const ForceModel& m, double R, double R_rho);

// The phase diagram (Fig. 4a): untethered outcomes against the neutral curve.
struct PhaseEntry {
  double R = 0, R_rho = 0;
  int observed = 0;   // +1 rise, 0 neutral, -1 sink
  int predicted = 0;  // +1 rise, -1 sink (sign of the margin)
  double margin = 0;  // phi f(R) - R_rho
  std::string name;
};
struct PhaseComparison {
  std::vector<PhaseEntry> entries;
  int agree = 0, disagree = 0;  // over the members that rose or sank
  int neutral = 0;              // observed neutral (not counted either way)
  double neutral_mean_abs_margin = 0, decided_mean_abs_margin = 0;
};
PhaseComparison compare_phase(const ForceModel& m, const std::vector<PhaseEntry>& observed);

}  // namespace segforce
