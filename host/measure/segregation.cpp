#include "host/measure/segregation.hpp"

#include "host/io/format.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace segforce {

double f_of_R(double R, const Eigen::VectorXd& p, Eigen::VectorXd* grad) {
  const double c1 = p(0), c2 = p(1), R1 = p(2), R2 = p(3);
  const double e1 = std::exp(-R / R1), e2 = std::exp(-R / R2);
  const double A = 1 - c1 * e1, B = 1 + c2 * e2;
  if (grad) {
    grad->resize(4);
    (*grad)(0) = -e1 * B;
    (*grad)(1) = A * e2;
    (*grad)(2) = -c1 * e1 * (R / (R1 * R1)) * B;
    (*grad)(3) = A * c2 * e2 * (R / (R2 * R2));
  }
  return A * B;
}

Eigen::VectorXd paper_f_parameters() {
  Eigen::VectorXd p(4);
  p << 1.43, 3.55, 0.92, 2.94;
  return p;
}

namespace {
bool interior(const Eigen::VectorXd& p) {
  for (int k = 2; k < 4; ++k)
    if (p(k) > 0.99e3 || p(k) < 1.01e-3) return false;
  return true;
}
}  // namespace

FitResult fit_f_of_R(const std::vector<double>& R, const std::vector<double>& y, const std::vector<double>& sy,
                     const std::vector<double>& fixed) {
  // Free parameters q map into p = (c1, c2, R1, R2); fixed ones (finite entries of `fixed`) stay.
  std::vector<int> free;
  Eigen::VectorXd base = paper_f_parameters();
  for (int k = 0; k < 4; ++k) {
    if (k < static_cast<int>(fixed.size()) && std::isfinite(fixed[k])) base(k) = fixed[k];
    else free.push_back(k);
  }
  const int nf = static_cast<int>(free.size());
  const auto expand = [free, base](const Eigen::VectorXd& q) {
    Eigen::VectorXd p = base;
    for (std::size_t i = 0; i < free.size(); ++i) p(free[i]) = q(static_cast<Eigen::Index>(i));
    return p;
  };
  const FitModel model = [free, expand](double x, const Eigen::VectorXd& q, Eigen::VectorXd* dq, double* dx) {
    const Eigen::VectorXd p = expand(q);
    if (dx) {  // df/dR, for errors in R (not used: R is exact)
      const double e1 = std::exp(-x / p(2)), e2 = std::exp(-x / p(3));
      *dx = (p(0) * e1 / p(2)) * (1 + p(1) * e2) - (1 - p(0) * e1) * p(1) * e2 / p(3);
    }
    Eigen::VectorXd g;
    const double f = f_of_R(x, p, dq ? &g : nullptr);
    if (dq)
      for (std::size_t i = 0; i < free.size(); ++i) (*dq)(static_cast<Eigen::Index>(i)) = g(free[i]);
    return f;
  };
  FitOptions opt;
  opt.valid = [expand](const Eigen::VectorXd& q) {
    const Eigen::VectorXd p = expand(q);
    return p(2) > 1e-3 && p(3) > 1e-3 && p(2) < 1e3 && p(3) < 1e3;
  };
  std::vector<Eigen::VectorXd> starts;
  const auto add_start = [&](const Eigen::VectorXd& p) {
    Eigen::VectorXd q(nf);
    for (int i = 0; i < nf; ++i) q(i) = p(free[i]);
    starts.push_back(q);
  };
  add_start(paper_f_parameters());
  for (double c1 : {0.5, 1.5, 3.0})
    for (double c2 : {1.0, 3.5, 8.0})
      for (double R1 : {0.3, 0.9, 2.0})
        for (double R2 : {1.0, 3.0, 6.0}) {
          Eigen::VectorXd s(4);
          s << c1, c2, R1, R2;
          add_start(s);
        }
  FitResult best;
  best.points = static_cast<int>(R.size());
  best.dof = best.points - nf;
  best.chi2 = std::numeric_limits<double>::infinity();
  best.message = static_cast<int>(R.size()) <= nf ? "f(R) needs at least " + std::to_string(nf + 1) + " points (" +
                                                        std::to_string(nf) + " free parameters), got " +
                                                        std::to_string(R.size())
                                                  : "no start converged";
  if (nf == 0) best.message = "every parameter is fixed: nothing to fit";
  std::string last_failure;
  double flat_chi2 = std::numeric_limits<double>::infinity();  // the best start that failed
  Eigen::VectorXd flat_p;
  if (static_cast<int>(R.size()) > nf && nf > 0)
    for (const Eigen::VectorXd& s : starts) {
      FitResult r = fit_weighted(model, R, y, sy, {}, s, opt);
      if (!r.ok && r.message.find("point") != std::string::npos) {  // bad input: every start fails the same
        best.message = r.message;
        break;
      }
      if (!r.ok) {
        if (r.p.allFinite() && std::isfinite(r.chi2) && r.chi2 < flat_chi2) {
          flat_chi2 = r.chi2;
          flat_p = r.p;
          last_failure = r.message;
        }
        continue;
      }
      // Prefer minima with both length scales inside their range (see below).
      const bool in = interior(expand(r.p)), best_in = best.ok && interior(expand(best.p));
      if ((in && !best_in) || (in == best_in && r.chi2 < best.chi2 * (1 - 1e-12))) best = r;
    }
  if (!best.ok && best.message == "no start converged" && flat_p.size() == nf) {
    // Every start ended where the normal matrix is singular (or did not converge): name the
    // flattest direction of chi^2 at the best of them, so that the user knows what to fix.
    Eigen::MatrixXd JtJ = Eigen::MatrixXd::Zero(nf, nf);
    Eigen::VectorXd g(nf);
    for (std::size_t i = 0; i < R.size(); ++i) {
      model(R[i], flat_p, &g, nullptr);
      g /= sy[i];
      JtJ += g * g.transpose();
    }
    Eigen::VectorXd scale = JtJ.diagonal().cwiseSqrt();
    for (int i = 0; i < nf; ++i) scale(i) = scale(i) > 0 ? 1 / scale(i) : 1;
    const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(scale.asDiagonal() * JtJ * scale.asDiagonal());
    const Eigen::VectorXd dir = eig.eigenvectors().col(0);  // smallest eigenvalue first
    const char* names[4] = {"c1", "c2", "R1", "R2"};
    std::string along, fix;
    const Eigen::VectorXd paper = paper_f_parameters();
    for (int i = 0; i < nf; ++i)
      if (std::fabs(dir(i)) > 0.3) {
        along += format("%s%s %+.2f", along.empty() ? "" : ", ", names[free[i]], dir(i));
        if (fix.empty()) fix = format("%s=%g", names[free[i]], paper(free[i]));
      }
    best.message = format(
        "the data do not determine all %d parameters: the best of %zu starts (chi2 %.4g) ends where chi2 is flat "
        "along (%s) (%s); hold one of them, e.g. segforce fit --fix %s (the paper's value), or add points at the R "
        "where f(R) changes fastest",
        nf, starts.size(), flat_chi2, along.c_str(), last_failure.c_str(), fix.c_str());
  }
  // Back to all four parameters; fixed ones have zero error and covariance.
  FitResult out = best;
  out.p = Eigen::VectorXd::Constant(4, std::numeric_limits<double>::quiet_NaN());
  out.err = out.p;
  out.cov = Eigen::MatrixXd::Constant(4, 4, std::numeric_limits<double>::quiet_NaN());
  if (best.ok) {
    out.p = expand(best.p);
    out.cov = Eigen::MatrixXd::Zero(4, 4);
    for (int i = 0; i < nf; ++i)
      for (int j = 0; j < nf; ++j) out.cov(free[i], free[j]) = best.cov(i, j);
    out.err = out.cov.diagonal().cwiseSqrt();
  }
  out.model = "(1 - c1 exp(-R/R1)) (1 + c2 exp(-R/R2))";
  out.names = {"c1", "c2", "R1", "R2"};
  for (int k = 0; k < 4; ++k)
    if (std::find(free.begin(), free.end(), k) == free.end())
      out.message += (out.message.empty() ? "" : "; ") + out.names[k] + " fixed at " + std::to_string(base(k));
  // A length scale at the edge of the allowed range is not determined by the data (e.g. R2 when
  // every R is small): say so rather than report its meaningless error.
  for (int k = 2; out.ok && !interior(out.p) && k < 4; ++k)
    if (out.p(k) > 0.99e3 || out.p(k) < 1.01e-3) {
      out.ok = false;
      out.message = out.names[k] + " = " + std::to_string(out.p(k)) +
                    " at the edge of its range (1e-3, 1e3): not determined by these data (too narrow a range of R?"
                    " fix it: segforce fit --fix " + out.names[k] + "=VALUE)";
    }
  if (!out.ok && !std::isfinite(out.chi2)) out.chi2 = std::numeric_limits<double>::quiet_NaN();
  return out;
}

namespace {

// Where f is largest on [lo, hi]: a log-spaced scan, then golden-section refinement.
double argmax_f(const Eigen::VectorXd& p, double lo, double hi) {
  const int n = 400;
  double best_R = lo, best = -std::numeric_limits<double>::infinity();
  int best_i = 0;
  for (int i = 0; i <= n; ++i) {
    const double R = lo * std::pow(hi / lo, static_cast<double>(i) / n);
    const double f = f_of_R(R, p);
    if (f > best) {
      best = f;
      best_R = R;
      best_i = i;
    }
  }
  double a = lo * std::pow(hi / lo, std::max(0, best_i - 1) / double(n));
  double b = lo * std::pow(hi / lo, std::min(n, best_i + 1) / double(n));
  const double gr = 0.5 * (std::sqrt(5.0) - 1);
  double x1 = b - gr * (b - a), x2 = a + gr * (b - a);
  double f1 = f_of_R(x1, p), f2 = f_of_R(x2, p);
  for (int it = 0; it < 100 && b - a > 1e-12 * best_R; ++it) {
    if (f1 < f2) {
      a = x1;
      x1 = x2;
      f1 = f2;
      x2 = a + gr * (b - a);
      f2 = f_of_R(x2, p);
    } else {
      b = x2;
      x2 = x1;
      f2 = f1;
      x1 = b - gr * (b - a);
      f1 = f_of_R(x1, p);
    }
  }
  return 0.5 * (a + b);
}

double propagated(const Eigen::VectorXd& grad, const Eigen::MatrixXd& cov) {
  if (cov.size() == 0 || !cov.allFinite()) return 0;
  const double v = grad.dot(cov * grad);
  return v > 0 ? std::sqrt(v) : 0;
}

}  // namespace

FShape f_shape(const Eigen::VectorXd& p, const Eigen::MatrixXd& cov, double R_lo, double R_hi) {
  FShape s;
  Eigen::VectorXd g(4);
  s.f1.value = f_of_R(1.0, p, &g);
  s.f1.error = propagated(g, cov);
  s.R_max.value = argmax_f(p, R_lo, R_hi);
  s.f_max.value = f_of_R(s.R_max.value, p, &g);
  s.f_max.error = propagated(g, cov);  // envelope theorem: d f_max / dp = df/dp at R_max
  // d R_max / dp by central differences of the maximiser itself.
  Eigen::VectorXd gR(4);
  for (int k = 0; k < 4; ++k) {
    const double h = 1e-5 * std::max(1.0, std::fabs(p(k)));
    Eigen::VectorXd a = p, b = p;
    a(k) += h;
    b(k) -= h;
    gR(k) = (argmax_f(a, R_lo, R_hi) - argmax_f(b, R_lo, R_hi)) / (2 * h);
  }
  s.R_max.error = propagated(gR, cov);
  return s;
}

Prediction predict(const ForceModel& m, double R, double R_rho) {
  Prediction out;
  Eigen::VectorXd g(4);
  const double f = f_of_R(R, m.p, &g);
  out.neutral.value = m.phi * f;
  const double ef = propagated(g, m.cov);
  out.neutral.error = std::sqrt(m.phi * m.phi * ef * ef + f * f * m.phi_err * m.phi_err);
  out.margin.value = out.neutral.value - R_rho;
  out.margin.error = out.neutral.error;
  out.f_over_mg.value = out.neutral.value / R_rho;
  out.f_over_mg.error = out.neutral.error / R_rho;
  if (out.margin.error > 0 && std::fabs(out.margin.value) < 2 * out.margin.error) out.verdict = "neutral within error";
  else out.verdict = out.margin.value > 0 ? "rise" : "sink";
  return out;
}

PhaseComparison compare_phase(const ForceModel& m, const std::vector<PhaseEntry>& observed) {
  PhaseComparison c;
  double sum_n = 0, sum_d = 0;
  for (PhaseEntry e : observed) {
    e.margin = m.phi * f_of_R(e.R, m.p) - e.R_rho;
    e.predicted = e.margin > 0 ? 1 : -1;
    if (e.observed == 0) {
      ++c.neutral;
      sum_n += std::fabs(e.margin);
    } else {
      (e.observed == e.predicted ? c.agree : c.disagree) += 1;
      sum_d += std::fabs(e.margin);
    }
    c.entries.push_back(e);
  }
  c.neutral_mean_abs_margin = c.neutral ? sum_n / c.neutral : 0;
  const int decided = c.agree + c.disagree;
  c.decided_mean_abs_margin = decided ? sum_d / decided : 0;
  return c;
}

}  // namespace segforce
