#pragma once
// Validated access to a TOML case file. Every read names the field, its unit and its allowed
// range; every table is checked for unknown keys once its known keys have been read. Errors are
// CaseError with one message a user can act on ("field bed.d = -0.005 m: must be > 0").
#include <toml.hpp>

#include <array>
#include <limits>
#include <map>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

namespace segforce {

struct CaseError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// Resolved case fields that say how a run reports or how fast it goes, never what it computes. A
// campaign member's key leaves them out (host/campaign/campaign.cpp), and a checkpoint may be
// continued with other values of them (host/run/run_files.cpp, which lets [output] change too).
// numerics.skin_follows_dt and numerics.skin_speed_exponent act only on batches of several time
// steps or lid speeds, whose skins a run with checkpoints never changes (measure_intruders,
// shear_beds), and are left out of the keys so that members finished before they existed still
// count. (numerics.sheared_frame and force_scheme change no result either, but stay in the keys
// that finished campaigns already carry.) numerics.overlap_stop decides only whether a run stops:
// a run that went on under one limit is the same bits under any larger one, so a member that
// finished before the field existed still counts, a failed one is run again, and a run stopped at
// the limit can be continued from its last checkpoint with a larger one.
inline constexpr std::array<const char*, 6> kRunSettingFields = {"run.output", "run.name", "run.progress",
                                                                 "numerics.skin_follows_dt",
                                                                 "numerics.skin_speed_exponent",
                                                                 "numerics.overlap_stop"};
inline bool is_run_setting(const std::string& field) {
  for (const char* f : kRunSettingFields)
    if (field == f) return true;
  return false;
}

// An allowed interval; open or closed at each end.
struct Range {
  double lo = -std::numeric_limits<double>::infinity();
  double hi = std::numeric_limits<double>::infinity();
  bool lo_open = false, hi_open = false;
  static Range positive() { return {0, std::numeric_limits<double>::infinity(), true, false}; }
  static Range nonnegative() { return {0, std::numeric_limits<double>::infinity(), false, false}; }
  static Range closed(double a, double b) { return {a, b, false, false}; }
  static Range open_closed(double a, double b) { return {a, b, true, false}; }
  bool contains(double x) const {
    if (!(x == x)) return false;
    if (lo_open ? !(x > lo) : !(x >= lo)) return false;
    if (hi_open ? !(x < hi) : !(x <= hi)) return false;
    return true;
  }
  std::string text() const;
};

class CaseReader {
 public:
  // Parses the file; syntax errors become CaseError naming the file and line.
  static CaseReader from_file(const std::string& path);
  static CaseReader from_string(const std::string& text, const std::string& name = "<string>");

  // Reads `table.key`: a number in `unit`, default used when absent, checked against `range`.
  double number(const std::string& table, const std::string& key, double fallback, const std::string& unit,
                const Range& range);
  long integer(const std::string& table, const std::string& key, long fallback, long lo, long hi);
  bool boolean(const std::string& table, const std::string& key, bool fallback);
  std::string string(const std::string& table, const std::string& key, const std::string& fallback,
                     const std::vector<std::string>& allowed = {});
  std::vector<double> numbers(const std::string& table, const std::string& key, const std::vector<double>& fallback,
                              std::size_t count, const std::string& unit, const Range& range);
  bool has(const std::string& table, const std::string& key) const;
  bool has_table(const std::string& table) const;

  // Throws for keys that no read asked for, and for tables that are not known.
  void reject_unknown(const std::set<std::string>& known_tables) const;
  [[noreturn]] void fail(const std::string& field, const std::string& message) const;

  // Every value as read or defaulted, for echoing the resolved case into the output.
  const std::map<std::string, std::string>& resolved() const { return resolved_; }
  const std::string& name() const { return name_; }

 private:
  const toml::value* find(const std::string& table, const std::string& key) const;
  toml::value root_;
  std::string name_;
  std::map<std::string, std::set<std::string>> seen_;
  std::map<std::string, std::string> resolved_;
};

}  // namespace segforce
