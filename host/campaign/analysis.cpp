#include "host/campaign/analysis.hpp"

#include "host/io/fit_output.hpp"
#include "host/io/format.hpp"
#include "host/io/h5.hpp"
#include "host/io/h5_read.hpp"
#include "segforce/version.hpp"

#include <cmath>
#include <cstdio>

namespace segforce {

FitData f_fit_data(const std::vector<ResultsTable>& tables, bool all_friction) {
  FitData d;
  for (const ResultsTable& t : tables)
    for (std::size_t r = 0; r < t.rows.size(); ++r) {
      if (static_cast<int>(t.at(r, "status")) != kMemberFinished || t.at(r, "tethered") != 1) continue;
      if (!all_friction && t.at(r, "mu_i") != t.at(r, "mu")) continue;
      const double y = t.at(r, "f_over_buoyancy"), sy = t.at(r, "f_over_buoyancy_err");
      if (!std::isfinite(y) || !(sy > 0) || !std::isfinite(sy)) continue;
      d.R.push_back(t.at(r, "R"));
      d.y.push_back(y);
      d.sy.push_back(sy);
      d.phi.push_back(t.at(r, "phi"));
      d.phi_err.push_back(t.at(r, "phi_err"));
      d.names.push_back(t.name[r]);
    }
  return d;
}

CampaignFit fit_campaign(const std::vector<ResultsTable>& tables, const std::vector<std::string>& paths,
                         bool all_friction, const std::vector<double>& fixed) {
  CampaignFit f;
  f.tables = paths;
  f.data = f_fit_data(tables, all_friction);
  f.fit = fit_f_of_R(f.data.R, f.data.y, f.data.sy, fixed);
  if (f.fit.ok) f.shape = f_shape(f.fit.p, f.fit.cov);
  f.paper_shape = f_shape(paper_f_parameters(), Eigen::MatrixXd());
  const std::size_t n = f.data.phi.size();
  if (n > 0) {
    double s = 0, ss = 0;
    for (double p : f.data.phi) s += p;
    const double mean = s / n;
    for (double p : f.data.phi) ss += (p - mean) * (p - mean);
    f.phi.value = mean;
    f.phi.error = n > 1 ? std::sqrt(ss / (n - 1) / n) : 0;
    f.inv_phi.value = 1 / mean;
    f.inv_phi.error = f.phi.error / (mean * mean);
  }
  return f;
}

void write_campaign_fit(const CampaignFit& f, const std::string& path) {
  H5Output out(path);
  out.attr("/", "segforce_version", kVersion);
  out.attr("/", "git_commit", kGitCommit);
  out.attr("/", "job", "fit");
  std::string tables;
  for (const auto& t : f.tables) tables += (tables.empty() ? "" : "\n") + t;
  out.attr("/", "tables", tables);
  const std::string g = "/fit/f_of_R";
  write_fit(out, g, f.fit);
  out.attr(g, "y", "F / (phi rho g V_i), weighted by its standard error");
  out.attr(g, "f1", f.shape.f1.value);
  out.attr(g, "f1_err", f.shape.f1.error);
  out.attr(g, "f_max", f.shape.f_max.value);
  out.attr(g, "f_max_err", f.shape.f_max.error);
  out.attr(g, "R_max", f.shape.R_max.value);
  out.attr(g, "R_max_err", f.shape.R_max.error);
  out.attr(g, "phi", f.phi.value);
  out.attr(g, "phi_err", f.phi.error);
  out.attr(g, "phi_note", "mean bulk packing fraction of the fitted members, standard error of that mean");
  out.attr(g, "inv_phi", f.inv_phi.value);
  out.attr(g, "inv_phi_err", f.inv_phi.error);
  const Eigen::VectorXd pp = paper_f_parameters();
  for (int k = 0; k < 4; ++k) out.attr("/fit/paper", f.fit.names[k], pp(k));
  out.attr("/fit/paper", "phi", kPaperPhi);
  out.attr("/fit/paper", "f1", f.paper_shape.f1.value);
  out.attr("/fit/paper", "f_max", f.paper_shape.f_max.value);
  out.attr("/fit/paper", "R_max", f.paper_shape.R_max.value);
  out.dataset("/fit/data/R", f.data.R, 1, "");
  out.dataset("/fit/data/y", f.data.y, 1, "");
  out.dataset("/fit/data/y_err", f.data.sy, 1, "");
  out.dataset("/fit/data/phi", f.data.phi, 1, "");
  out.strings("/fit/data/name", f.data.names);
  out.attr("/", "status", "finished");
  out.commit();
}

std::string campaign_fit_text(const CampaignFit& f) {
  std::string s = "f(R) = " + f.fit.model + ", fitted to F / (phi rho g V_i) of " + std::to_string(f.data.R.size()) +
                  " tethered members\n";
  if (!f.fit.ok) {
    s += "no fit: " + f.fit.message + "\n";
    if (f.fit.p.allFinite()) {  // where the minimiser ended, for the record
      s += "  (where it ended:";
      for (int k = 0; k < 4; ++k) s += " " + f.fit.names[k] + format(" = %.4g", f.fit.p(k));
      s += format(", chi2/dof = %.3g)\n", f.fit.reduced_chi2());
    }
    return s;
  }
  s += format("  chi2/dof = %.4g / %.0f = %.3g (errors below from the members' standard errors; x sqrt(chi2/dof) if "
            "that is far from 1)\n",
            f.fit.chi2, static_cast<double>(f.fit.dof), f.fit.reduced_chi2());
  const Eigen::VectorXd pp = paper_f_parameters();
  for (int k = 0; k < 4; ++k)
    s += "  " + f.fit.names[k] +
         (f.fit.err(k) > 0 ? format(" = %8.4f +- %.4f   (scaled %.4f)   paper %.2f\n", f.fit.p(k), f.fit.err(k),
                                    f.fit.err_scaled()(k), pp(k))
                           : format(" = %8.4f  fixed                paper %.2f\n", f.fit.p(k), pp(k)));
  if (!f.fit.message.empty()) s += "  note: " + f.fit.message + "\n";
  s += "  covariance:\n";
  for (int i = 0; i < 4; ++i)
    s += format("    %+.4e %+.4e %+.4e %+.4e\n", f.fit.cov(i, 0), f.fit.cov(i, 1), f.fit.cov(i, 2), f.fit.cov(i, 3));
  s += "  correlation:";
  for (int i = 0; i < 4; ++i)
    for (int j = i + 1; j < 4; ++j)
      if (f.fit.err(i) > 0 && f.fit.err(j) > 0)
        s += " " + f.fit.names[i] + "-" + f.fit.names[j] + format(" %+.3f", f.fit.correlation(i, j));
  s += "\n";
  const double diff = f.shape.f1.value - f.inv_phi.value;
  const double sig = std::hypot(f.shape.f1.error, f.inv_phi.error);
  s += format("  f(1) = %.4f +- %.4f;  1/phi = %.4f +- %.4f (phi = %.4f +- %.4f, mean of the members): ",
            f.shape.f1.value, f.shape.f1.error, f.inv_phi.value, f.inv_phi.error, f.phi.value, f.phi.error);
  s += sig > 0 ? format("differ by %.2f sigma\n", diff / sig) : "\n";
  s += format("  maximum f = %.4f +- %.4f at R = %.3f +- %.3f\n", f.shape.f_max.value, f.shape.f_max.error,
            f.shape.R_max.value, f.shape.R_max.error);
  s += format("  paper: f(1) = %.4f (1/phi = %.4f), maximum %.4f at R = %.3f\n", f.paper_shape.f1.value, 1 / kPaperPhi,
            f.paper_shape.f_max.value, f.paper_shape.R_max.value);
  return s;
}

ForceModel read_force_model(const std::string& fit_path) {
  H5TableReader in(fit_path);
  const std::string g = "/fit/f_of_R";
  if (!in.exists(g)) throw IoError(fit_path + ": not a segforce fit file (no /fit/f_of_R)");
  if (in.attr_number(g, "ok") != 1) throw IoError(fit_path + ": its fit did not succeed (" + in.attr_string(g, "message") + ")");
  ForceModel m;
  const char* names[] = {"c1", "c2", "R1", "R2"};
  for (int k = 0; k < 4; ++k) m.p(k) = in.attr_number(g, names[k]);
  std::size_t cols = 0;
  const std::vector<double> cov = in.numbers(g + "/covariance", &cols);
  if (cols != 4 || cov.size() != 16) throw IoError(fit_path + ": " + g + "/covariance is not 4 x 4");
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) m.cov(i, j) = cov[4 * i + j];
  m.phi = in.attr_number(g, "phi");
  m.phi_err = in.attr_number(g, "phi_err");
  m.source = fit_path;
  return m;
}

std::vector<PhaseEntry> phase_entries(const std::vector<ResultsTable>& tables) {
  std::vector<PhaseEntry> e;
  for (const ResultsTable& t : tables)
    for (std::size_t r = 0; r < t.rows.size(); ++r) {
      if (static_cast<int>(t.at(r, "status")) != kMemberFinished || t.at(r, "tethered") != 0) continue;
      const double c = t.at(r, "classification");
      if (!std::isfinite(c)) continue;
      PhaseEntry p;
      p.R = t.at(r, "R");
      p.R_rho = t.at(r, "R_rho");
      p.observed = static_cast<int>(c);
      p.name = t.name[r];
      e.push_back(p);
    }
  return e;
}

std::string phase_text(const PhaseComparison& c, const ForceModel& m) {
  std::string s = "phase diagram: neutral curve R_rho = phi f(R), phi = " + format("%.4f", m.phi) + ", f(R) from " + m.source + "\n";
  s += "       R   R_rho  observed  predicted   margin phi f(R) - R_rho\n";
  const auto word = [](int v) { return v > 0 ? "rise" : (v < 0 ? "sink" : "neutral"); };
  for (const PhaseEntry& e : c.entries) {
    char buf[256];
    std::snprintf(buf, sizeof buf, "  %6.3g  %6.3g  %8s  %9s  %+8.3f%s\n", e.R, e.R_rho, word(e.observed),
                  word(e.predicted), e.margin,
                  e.observed == 0 ? "" : (e.observed == e.predicted ? "" : "   <- disagrees"));
    s += buf;
  }
  const int decided = c.agree + c.disagree;
  s += "agreement: " + std::to_string(c.agree) + " of " + std::to_string(decided) + " intruders that rose or sank";
  s += decided ? format(" (%.1f %%)", 100.0 * c.agree / decided) : std::string();
  s += "; " + std::to_string(c.neutral) + " neutral (mean displacement under the threshold)";
  s += format(", mean |margin| %.3f for neutral ones, %.3f for the others\n", c.neutral_mean_abs_margin,
            c.decided_mean_abs_margin);
  return s;
}

}  // namespace segforce
