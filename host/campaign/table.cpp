#include "host/campaign/table.hpp"

#include "host/io/h5.hpp"
#include "host/io/h5_read.hpp"
#include "kernels/types.hpp"
#include "segforce/version.hpp"

#include <cmath>
#include <limits>
#include <stdexcept>

namespace segforce {

const char* member_status_text(int status) {
  switch (status) {
    case kMemberFinished: return "finished";
    case kMemberFailed: return "failed";
    default: return "pending";
  }
}

const std::vector<std::pair<std::string, std::string>>& results_columns() {
  static const std::vector<std::pair<std::string, std::string>> c = {
      {"index", "member index in the campaign (0-based)"},
      {"group", "first [[sweep]] block (0-based)"},
      {"status", "0 finished, 1 failed, 2 pending"},
      {"tethered", "1 tethered, 0 untethered"},
      {"R", "d_i / d"},
      {"R_rho", "rho_i / rho"},
      {"rho", "kg/m^3"},
      {"rho_i", "kg/m^3"},
      {"P0", "Pa"},
      {"gammadot", "1/s"},
      {"g", "m/s^2"},
      {"mu_i", "intruder friction"},
      {"mu", "bed friction"},
      {"seed", ""},
      {"d", "m"},
      {"box_length", "d"},
      {"box_width", "d"},
      {"height", "d"},
      {"particles", "spheres in the measurement"},
      {"dt", "s"},
      {"spring_constant", "N/m"},
      {"z0", "m"},
      {"z_eq", "m"},
      {"z_eq_err", "m"},
      {"z_eq_err_blocking", "m"},
      {"force", "N"},
      {"force_err", "N"},
      {"intruder_mass", "kg"},
      {"f_over_mg", ""},
      {"f_over_mg_err", ""},
      {"f_over_buoyancy", "F / (phi rho g V_i)"},
      {"f_over_buoyancy_err", ""},
      {"phi", "bulk packing fraction"},
      {"phi_err", ""},
      {"contact_ratio", "<N_c / N_n>"},
      {"contact_ratio_err", ""},
      {"measured_time", "s"},
      {"target_reached", "1: stopped on the target uncertainty, 0: time limit"},
      {"mean_displacement", "m (untethered)"},
      {"classification", "untethered: 1 rise, 0 neutral, -1 sink"},
      {"I", "gammadot d sqrt(rho / (P0 + phi rho g z0)) at the intruder's height"},
      {"wall_time", "s, from the start of its batch to its end"},
      {"batch", "batch number within its campaign process"},
      {"batch_members", "members in its batch"},
      {"batch_particles", "spheres in its batch (measurement)"},
  };
  return c;
}

std::size_t ResultsTable::column(const std::string& c) const {
  for (std::size_t i = 0; i < columns.size(); ++i)
    if (columns[i] == c) return i;
  throw std::out_of_range("results table has no column " + c);
}

std::size_t ResultsTable::count(int status) const {
  std::size_t n = 0;
  const std::size_t k = column("status");
  for (const auto& r : rows) n += static_cast<int>(r[k]) == status ? 1 : 0;
  return n;
}

ResultsTable ResultsTable::pending(std::size_t n) {
  ResultsTable t;
  for (const auto& [c, u] : results_columns()) t.columns.push_back(c);
  t.rows.assign(n, std::vector<double>(t.columns.size(), std::numeric_limits<double>::quiet_NaN()));
  for (std::size_t i = 0; i < n; ++i) {
    t.at(i, "index") = static_cast<double>(i);
    t.at(i, "status") = kMemberPending;
  }
  t.name.assign(n, "");
  t.label = t.file = t.stop_reason = t.message = t.name;
  return t;
}

void write_results_table(const ResultsTable& t, const std::string& path) {
  H5Output out(path);
  out.attr("/", "segforce_version", kVersion);
  out.attr("/", "git_commit", kGitCommit);
  out.attr("/", "backend", ExecSpace::name());
  out.attr("/", "job", "campaign");
  const std::string g = "/campaign";
  std::vector<double> flat;
  for (const auto& r : t.rows) flat.insert(flat.end(), r.begin(), r.end());
  out.dataset(g + "/table", flat, t.columns.size(), "");
  std::string names, units;
  for (const auto& c : t.columns) {
    names += (names.empty() ? "" : ",") + c;
    std::string u;
    for (const auto& [n, un] : results_columns())
      if (n == c) u = un;
    units += (units.empty() ? "" : ",") + u;
  }
  out.attr(g, "columns", names);
  out.attr(g, "column_units", units);
  out.strings(g + "/name", t.name);
  out.strings(g + "/label", t.label);
  out.strings(g + "/file", t.file);
  out.strings(g + "/stop_reason", t.stop_reason);
  out.strings(g + "/message", t.message);
  out.attr(g, "name", t.campaign_name);
  out.attr(g, "key", t.campaign_key);
  out.attr(g, "file", t.campaign_file);
  out.attr(g, "shard", t.shard);
  out.attr(g, "description", t.description);
  out.attr(g, "figures", t.figures);
  out.attr(g, "members", static_cast<double>(t.rows.size()));
  out.attr(g, "finished", static_cast<double>(t.count(kMemberFinished)));
  out.attr(g, "failed", static_cast<double>(t.count(kMemberFailed)));
  out.attr(g, "pending", static_cast<double>(t.count(kMemberPending)));
  out.attr(g, "errors",
           "*_err: standard error (Zhang 2006 for z_eq and F, blocking for phi and N_c/N_n), "
           "f_over_buoyancy_err with the errors of F and phi in quadrature");
  out.attr("/", "status", "finished");
  out.commit();
}

ResultsTable read_results_table(const std::string& path) {
  H5TableReader in(path);
  if (!in.exists("/campaign/table")) throw IoError(path + ": not a campaign results table (no /campaign/table)");
  ResultsTable t;
  const std::string g = "/campaign";
  std::size_t cols = 0;
  const std::vector<double> flat = in.numbers(g + "/table", &cols);
  const std::string names = in.attr_string(g, "columns");
  for (std::size_t p = 0, q; p <= names.size(); p = q + 1) {
    q = names.find(',', p);
    if (q == std::string::npos) q = names.size();
    t.columns.push_back(names.substr(p, q - p));
  }
  if (t.columns.size() != cols) throw IoError(path + ": /campaign@columns names " + std::to_string(t.columns.size()) +
                                              " columns, the table has " + std::to_string(cols));
  for (std::size_t r = 0; cols && r < flat.size() / cols; ++r)
    t.rows.emplace_back(flat.begin() + r * cols, flat.begin() + (r + 1) * cols);
  t.name = in.strings(g + "/name");
  t.label = in.strings(g + "/label");
  t.file = in.strings(g + "/file");
  t.stop_reason = in.strings(g + "/stop_reason");
  t.message = in.strings(g + "/message");
  t.campaign_name = in.attr_string(g, "name");
  t.campaign_key = in.attr_string(g, "key");
  t.campaign_file = in.attr_string(g, "file");
  t.shard = in.attr_string(g, "shard");
  t.description = in.attr_string(g, "description");
  t.figures = in.attr_string(g, "figures");
  for (const auto* v : {&t.name, &t.label, &t.file, &t.stop_reason, &t.message})
    if (v->size() != t.rows.size()) throw IoError(path + ": string columns and table rows differ in number");
  return t;
}

ResultsTable merge_results_tables(const std::vector<ResultsTable>& parts, std::vector<std::string>* conflicts) {
  if (parts.empty()) throw std::invalid_argument("merge: no tables");
  ResultsTable m = parts.front();
  m.shard = "merged";
  const auto rank = [](double status) {  // lower wins
    return static_cast<int>(status) == kMemberFinished ? 0 : (static_cast<int>(status) == kMemberFailed ? 1 : 2);
  };
  for (std::size_t p = 1; p < parts.size(); ++p) {
    const ResultsTable& t = parts[p];
    if (t.campaign_key != m.campaign_key || t.rows.size() != m.rows.size() || t.columns != m.columns)
      throw std::invalid_argument("merge: table " + std::to_string(p + 1) + " (campaign " + t.campaign_name + ", " +
                                  std::to_string(t.rows.size()) + " members) is not of the same campaign as the first (" +
                                  m.campaign_name + ", " + std::to_string(m.rows.size()) + " members)");
    for (std::size_t r = 0; r < m.rows.size(); ++r) {
      const int a = rank(m.at(r, "status")), b = rank(t.at(r, "status"));
      if (a == 0 && b == 0) {
        bool same = true;
        for (std::size_t c = 0; c < m.columns.size(); ++c) {
          const double x = m.rows[r][c], y = t.rows[r][c];
          const std::string& name = m.columns[c];
          if (name == "wall_time" || name == "batch" || name == "batch_members" || name == "batch_particles") continue;
          same = same && (x == y || (std::isnan(x) && std::isnan(y)));
        }
        if (!same && conflicts) conflicts->push_back(m.name[r]);
        continue;
      }
      if (b < a) {
        m.rows[r] = t.rows[r];
        m.name[r] = t.name[r];
        m.label[r] = t.label[r];
        m.file[r] = t.file[r];
        m.stop_reason[r] = t.stop_reason[r];
        m.message[r] = t.message[r];
      }
    }
  }
  return m;
}

}  // namespace segforce
