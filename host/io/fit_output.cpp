#include "host/io/fit_output.hpp"
#include "host/io/format.hpp"

namespace segforce {

void write_fit(H5Output& out, const std::string& group, const FitResult& f) {
  out.attr(group, "model", f.model);
  out.attr(group, "ok", f.ok ? 1.0 : 0.0);
  out.attr(group, "message", f.message);
  out.attr(group, "points", static_cast<double>(f.points));
  out.attr(group, "dof", static_cast<double>(f.dof));
  out.attr(group, "chi2", f.chi2);
  out.attr(group, "reduced_chi2", f.reduced_chi2());
  out.attr(group, "errors",
           "NAME_err and cov_*: from the points' standard errors (Zhang), not scaled by chi2/dof; "
           "NAME_err_scaled = NAME_err sqrt(chi2/dof)");
  const auto np = static_cast<int>(f.names.size());
  std::vector<double> cov;
  for (int i = 0; i < np; ++i) {
    out.attr(group, f.names[i], f.p(i));
    out.attr(group, f.names[i] + "_err", f.err(i));
    out.attr(group, f.names[i] + "_err_scaled", f.err_scaled()(i));
    for (int j = 0; j < np; ++j) {
      cov.push_back(f.cov(i, j));
      if (j >= i) out.attr(group, "cov_" + f.names[i] + "_" + f.names[j], f.cov(i, j));
    }
  }
  out.dataset(group + "/covariance", cov, static_cast<std::size_t>(np), "");
  std::string names;
  for (const auto& n : f.names) names += (names.empty() ? "" : ",") + n;
  out.attr(group, "covariance_parameters", names);
}

std::string fit_text(const FitResult& f) {
  std::string s = f.model + ": ";
  if (!f.ok) return s + "no fit (" + f.message + ")\n";
  s += format("%d points, chi2/dof = %.3g / %d = %.3g\n", f.points, f.chi2, f.dof, f.reduced_chi2());
  for (std::size_t i = 0; i < f.names.size(); ++i)
    s += format("  %-8s = %.5g +- %.2g  (scaled by sqrt(chi2/dof): +- %.2g)\n", f.names[i].c_str(), f.p(i), f.err(i),
                f.err_scaled()(i));
  s += "  correlation:";
  for (std::size_t i = 0; i < f.names.size(); ++i)
    for (std::size_t j = i + 1; j < f.names.size(); ++j)
      s += format("  %s-%s %+.3f", f.names[i].c_str(), f.names[j].c_str(), f.correlation(int(i), int(j)));
  return s + "\n";
}

}  // namespace segforce
