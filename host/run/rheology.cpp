#include "host/run/rheology.hpp"

#include "host/io/fit_output.hpp"
#include "host/io/format.hpp"
#include "host/io/h5.hpp"
#include "host/io/run_info.hpp"
#include "host/run/stop.hpp"
#include "kernels/types.hpp"

#include <toml.hpp>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <sstream>

namespace segforce {

namespace {

// Length of the list `table.key` in the case text; 0 when absent. A value that is not a list is
// refused here with a message that says what is expected.
std::size_t list_length(const CaseReader& r, const toml::value& root, const std::string& table, const std::string& key,
                        const std::string& example) {
  if (!r.has(table, key)) return 0;
  const toml::value& v = root.as_table().at(table).as_table().at(key);
  if (!v.is_array()) r.fail(table + "." + key, "must be a list, e.g. " + key + " = " + example + ", got " + toml::format(v));
  if (v.as_array().empty()) r.fail(table + "." + key, "must hold at least one value, e.g. " + key + " = " + example);
  return v.as_array().size();
}

std::vector<double> read_grid(CaseReader& r, const toml::value& root, const std::string& key,
                              const std::vector<double>& fallback, const std::string& unit, double hi,
                              const std::string& example) {
  const std::size_t n = list_length(r, root, "rheology", key, example);
  const auto x = r.numbers("rheology", key, fallback, n ? n : fallback.size(), unit, Range::open_closed(0, hi));
  for (std::size_t i = 0; i < x.size(); ++i)
    for (std::size_t j = 0; j < i; ++j)
      if (x[i] == x[j])
        r.fail("rheology." + key, format("element %zu = %g %s repeats element %zu: each grid value once", i, x[i],
                                         unit.c_str(), j));
  return x;
}

std::string point_dir_of(const RheologyCase& c) {
  if (!c.point_dir.empty()) return c.point_dir;
  std::string stem = c.output;
  if (stem.size() > 3 && stem.compare(stem.size() - 3, 3, ".h5") == 0) stem.resize(stem.size() - 3);
  return stem + "_points";
}

double nan() { return std::numeric_limits<double>::quiet_NaN(); }

const std::vector<std::pair<std::string, std::string>> kColumns = {
    {"P0", "Pa"},
    {"gammadot", "1/s"},
    {"I", ""},
    {"I_err", ""},
    {"mu", ""},
    {"mu_err", ""},
    {"phi", ""},
    {"phi_err", ""},
    {"status", "0 ok, 1 rough (few independent samples or late steady state), 2 no bulk samples, 3 run failed"},
    {"samples", "profile samples in the time means"},
    {"I_sd", ""},
    {"mu_sd", ""},
    {"phi_sd", ""},
    {"I_err_blocking", ""},
    {"mu_err_blocking", ""},
    {"phi_err_blocking", ""},
    {"mu_inefficiency", "Zhang's A for mu (~ 2 tau_int / sample interval)"},
    {"wall_force_ratio", "bed force on the lid / (P0 L W)"},
    {"gap", "d"},
    {"velocity_slope", "bulk du/dz / gammadot"},
    {"wall_time", "s"},
    {"steady", "1: steady before the averaging window (shear job's detector), 0: not"},
};

}  // namespace

const char* rheology_status_text(int status) {
  switch (status) {
    case kPointOk: return "ok";
    case kPointRough: return "rough";
    case kPointNoBulk: return "no bulk";
    default: return "failed";
  }
}

std::string rheology_point_file(const std::string& dir, double pressure, double gammadot) {
  return dir + format("/point-%g-%g.h5", pressure, gammadot);
}

RheologyCase read_rheology_case(CaseReader& r, const std::string& case_text) {
  toml::value root;
  try {
    std::istringstream in(case_text);
    root = toml::parse(in, r.name());
  } catch (const std::exception& e) {
    throw CaseError(r.name() + ": not a valid TOML file:\n" + e.what());
  }
  RheologyCase c;
  // [rheology] first: its fields are then known when read_shear_case rejects unknown ones.
  c.pressures = read_grid(r, root, "pressures", {600, 1200, 3000}, "Pa", 1e6, "[600, 1200, 3000]");
  c.shear_rates = read_grid(r, root, "shear_rates", {1, 5, 10, 20, 40}, "1/s", 1e4, "[1, 5, 10, 20, 40]");
  c.point_dir = r.string("rheology", "point_dir", "");
  c.fit = r.boolean("rheology", "fit", true);
  c.min_independent = r.number("rheology", "min_independent", 10, "samples", Range::closed(1, 1e6));
  for (const char* key : {"pressure", "gammadot"})
    if (r.has("shear", key))
      r.fail(std::string("shear.") + key, "is set per grid point by rheology." +
                                              std::string(key[0] == 'p' ? "pressures" : "shear_rates") +
                                              " in a rheology case: remove it from [shear]");
  c.base = read_shear_case(r);
  c.output = c.base.output;
  return c;
}

RheologyResult run_rheology(const RheologyCase& c, const CaseReader& resolved) {
  const auto t0 = std::chrono::steady_clock::now();
  RheologyResult res;
  res.output = c.output;
  const std::string dir = point_dir_of(c);
  const std::size_t total = c.pressures.size() * c.shear_rates.size();
  std::size_t k = 0;
  for (double P : c.pressures)
    for (double G : c.shear_rates) {
      ++k;
      RheologyPoint pt;
      pt.pressure = P;
      pt.gammadot = G;
      pt.file = rheology_point_file(dir, P, G);
      ShearCase sc = c.base;
      sc.pressure = P;
      sc.gammadot = G;
      sc.output = pt.file;
      // The point's own load and rate in its file's /case (absent from the case file: defaults).
      CaseReader point_reader = resolved;
      point_reader.number("shear", "pressure", P, "Pa", Range::open_closed(0, 1e7));
      point_reader.number("shear", "gammadot", G, "1/s", Range::closed(0, 1e4));
      std::printf("[%zu/%zu] P0 = %g Pa, gammadot = %g 1/s -> %s\n", k, total, P, G, pt.file.c_str());
      std::fflush(stdout);
      try {
        pt.shear = run_shear(sc, point_reader);
      } catch (const IoError&) {
        throw;  // an unwritable folder or full disk stops every later point too
      } catch (const RunInterrupted&) {
        throw;  // SIGINT / SIGTERM: the point's checkpoint is written, the sweep stops
      } catch (const std::exception& e) {
        pt.status = kPointFailed;
        pt.message = e.what();
        std::printf("  failed: %s\n", e.what());
        res.points.push_back(pt);
        continue;
      }
      const ShearResult& s = pt.shear;
      pt.mu = zhang_mean(s.sample_bulk_mu);
      pt.phi = zhang_mean(s.sample_bulk_phi);
      pt.I = zhang_mean(s.sample_bulk_inertial);
      pt.mu_block = blocking_mean(s.sample_bulk_mu);
      pt.phi_block = blocking_mean(s.sample_bulk_phi);
      pt.I_block = blocking_mean(s.sample_bulk_inertial);
      if (s.sample_bulk_mu.empty()) {
        pt.status = kPointNoBulk;
        pt.message = "no bulk samples: no slab at least bulk_margin from both walls, or no compressive stress";
      } else {
        double n_indep = std::numeric_limits<double>::infinity();
        bool reliable = true;
        for (const MeanError* m : {&pt.mu, &pt.phi, &pt.I}) {
          n_indep = std::min(n_indep, static_cast<double>(m->n) / std::max(m->inefficiency, 1.0));
          reliable = reliable && m->reliable;
        }
        pt.status = kPointOk;
        if (n_indep < c.min_independent || !reliable) {
          pt.status = kPointRough;
          pt.message = format("%.1f independent samples (n / A) in the time means%s: error bars are rough", n_indep,
                              reliable ? "" : ", no autocorrelation cut-off found");
        }
        if (!s.steady_before_averaging) {
          pt.status = kPointRough;
          pt.message += format("%ssteady only from t = %.3f s, after the averaging window starts (%.3f s)",
                               pt.message.empty() ? "" : "; ", s.steady_from,
                               c.base.settle_time + 0.5 * c.base.shear_time);
        }
      }
      std::printf("  I = %.4g +- %.2g, mu = %.4f +- %.4f, phi = %.4f +- %.4f (%zu samples, %s), %.0f s\n",
                  pt.I.mean, pt.I.error, pt.mu.mean, pt.mu.error, pt.phi.mean, pt.phi.error, pt.mu.n,
                  rheology_status_text(pt.status), s.wall_s);
      res.points.push_back(pt);
    }

  // Fits over the points that have values and error bars.
  std::vector<double> I, sI, mu, smu, phi, sphi;
  for (const auto& p : res.points)
    if ((p.status == kPointOk || p.status == kPointRough) && p.mu.error > 0 && p.phi.error > 0 && p.I.mean > 0) {
      I.push_back(p.I.mean);
      sI.push_back(p.I.error);
      mu.push_back(p.mu.mean);
      smu.push_back(p.mu.error);
      phi.push_back(p.phi.mean);
      sphi.push_back(p.phi.error);
    }
  if (c.fit) {
    res.mu_fit = fit_mu_of_I(I, mu, smu, sI);
    res.phi_fit = fit_phi_of_I(I, phi, sphi, sI);
  } else {
    res.mu_fit = fit_mu_of_I({}, {}, {}, {});
    res.phi_fit = fit_phi_of_I({}, {}, {}, {});
    res.mu_fit.message = res.phi_fit.message = "rheology.fit = false";
  }

  H5Output out(c.output);
  write_run_info(out, "segforce-result", "rheology");
  for (const auto& [key, v] : resolved.resolved()) out.attr("/case", key, v);
  std::vector<double> table;
  std::string files, messages;
  const double d = c.base.bed.d;
  for (const auto& p : res.points) {
    const bool has = p.status == kPointOk || p.status == kPointRough;
    const auto v = [&](double x) { return has ? x : nan(); };
    const bool ran = p.status != kPointFailed;
    const auto w = [&](double x) { return ran ? x : nan(); };
    const double row[] = {p.pressure,
                          p.gammadot,
                          v(p.I.mean),
                          v(p.I.error),
                          v(p.mu.mean),
                          v(p.mu.error),
                          v(p.phi.mean),
                          v(p.phi.error),
                          static_cast<double>(p.status),
                          static_cast<double>(p.mu.n),
                          v(p.I.sd),
                          v(p.mu.sd),
                          v(p.phi.sd),
                          v(p.I_block.error),
                          v(p.mu_block.error),
                          v(p.phi_block.error),
                          v(p.mu.inefficiency),
                          w(p.shear.mean_wall_force_ratio),
                          w(p.shear.mean_gap / d),
                          w(p.shear.velocity_slope),
                          w(p.shear.wall_s),
                          w(p.shear.steady_before_averaging ? 1.0 : 0.0)};
    static_assert(sizeof row / sizeof row[0] == 22, "one value per column");
    table.insert(table.end(), std::begin(row), std::end(row));
    files += (files.empty() ? "" : "\n") + p.file;
    messages += (messages.empty() ? "" : "\n") + p.message;
  }
  std::string names, units;
  for (const auto& [n, u] : kColumns) {
    names += (names.empty() ? "" : ",") + n;
    units += (units.empty() ? "" : ",") + u;
  }
  out.dataset("/rheology/table", table, kColumns.size(), "");
  out.attr("/rheology", "columns", names);
  out.attr("/rheology", "column_notes", units);
  out.attr("/rheology", "point_files", files);
  out.attr("/rheology", "point_messages", messages);
  out.attr("/rheology", "errors",
           "*_err: standard error of the time mean (Zhang 2006, Metrologia 43 S276); *_err_blocking: "
           "Flyvbjerg-Petersen blocking; *_sd: standard deviation of the samples");
  out.attr("/rheology", "bulk", "per profile sample: mean over slabs at least bulk_margin from both walls");
  write_fit(out, "/fit/mu_of_I", res.mu_fit);
  write_fit(out, "/fit/phi_of_I", res.phi_fit);
  res.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  out.attr("/", "wall_time", res.wall_s, "s");
  out.attr("/", "finished", utc_now());
  out.attr("/", "status", "finished");
  out.commit();
  return res;
}

std::string rheology_report(const RheologyResult& r) {
  std::string s = "    P0  gammadot        I    I_err       mu   mu_err      phi  phi_err  samples      A  status\n";
  s += "  [Pa]     [1/s]\n";
  for (const auto& p : r.points) {
    const bool has = p.status == kPointOk || p.status == kPointRough;
    if (has)
      s += format("%6g  %8g  %7.4g  %7.2g  %7.4f  %7.4f  %7.4f  %7.4f  %7zu  %5.1f  %s\n", p.pressure, p.gammadot,
                  p.I.mean, p.I.error, p.mu.mean, p.mu.error, p.phi.mean, p.phi.error, p.mu.n, p.mu.inefficiency,
                  rheology_status_text(p.status));
    else
      s += format("%6g  %8g  %s: %s\n", p.pressure, p.gammadot, rheology_status_text(p.status), p.message.c_str());
  }
  for (const auto& p : r.points)
    if (p.status == kPointRough) s += format("  note P0 = %g Pa, gammadot = %g 1/s: %s\n", p.pressure, p.gammadot, p.message.c_str());
  s += "errors: standard errors of the time means (Zhang 2006); A: Zhang's inefficiency of mu\n";
  s += fit_text(r.mu_fit);
  s += fit_text(r.phi_fit);
  s += format("table written to %s (%.0f s)\n", r.output.c_str(), r.wall_s);
  s += "plot (Fig. 1b): python3 scripts/plot_rheology.py " + r.output + "\n";
  return s;
}

}  // namespace segforce
