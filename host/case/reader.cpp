#include "host/case/reader.hpp"

#include <cmath>
#include <cstring>
#include <fstream>
#include <sstream>

namespace segforce {

namespace {
std::string fmt_num(double x) {
  std::ostringstream s;
  s.precision(10);
  s << x;
  return s.str();
}
std::string field_name(const std::string& table, const std::string& key) {
  return table.empty() ? key : table + "." + key;
}

// Limits checked before the TOML parser sees a text: its recursive descent would overflow the
// stack on arrays or inline tables nested some thousands deep (found by the fuzz test), and a
// case file is a page of text, not megabytes.
constexpr std::size_t kMaxCaseBytes = 1 << 20;
constexpr int kMaxNesting = 32;

// Nesting depth of [ and { outside comments and strings; throws past kMaxNesting.
void check_nesting(const std::string& text, const std::string& name) {
  int depth = 0, line = 1;
  std::size_t i = 0;
  const std::size_t n = text.size();
  auto starts = [&](const char* q) { return text.compare(i, std::strlen(q), q) == 0; };
  while (i < n) {
    const char ch = text[i];
    if (ch == '\n') {
      ++line;
      ++i;
    } else if (ch == '#') {
      while (i < n && text[i] != '\n') ++i;
    } else if (starts("\"\"\"") || starts("\'\'\'")) {
      const std::string close = text.substr(i, 3);
      i += 3;
      while (i < n && !starts(close.c_str())) {
        if (text[i] == '\n') ++line;
        i += (text[i] == '\\' && close[0] == '"') ? 2 : 1;
      }
      i += 3;
    } else if (ch == '"' || ch == '\'') {
      ++i;
      while (i < n && text[i] != ch && text[i] != '\n') i += (text[i] == '\\' && ch == '"') ? 2 : 1;
      ++i;
    } else {
      if (ch == '[' || ch == '{') {
        if (++depth > kMaxNesting)
          throw CaseError(name + ": line " + std::to_string(line) + ": arrays or inline tables nested deeper than " +
                          std::to_string(kMaxNesting) + " levels: not a case file");
      } else if ((ch == ']' || ch == '}') && depth > 0) {
        --depth;
      }
      ++i;
    }
  }
}
}  // namespace

std::string Range::text() const {
  const bool no_lo = std::isinf(lo), no_hi = std::isinf(hi);
  if (no_lo && no_hi) return "any finite number";
  if (no_hi) return std::string(lo_open ? "> " : ">= ") + fmt_num(lo);
  if (no_lo) return std::string(hi_open ? "< " : "<= ") + fmt_num(hi);
  return std::string(lo_open ? "(" : "[") + fmt_num(lo) + ", " + fmt_num(hi) + (hi_open ? ")" : "]");
}

CaseReader CaseReader::from_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw CaseError(path + ": cannot open the case file");
  std::stringstream buf;
  buf << in.rdbuf();
  return from_string(buf.str(), path);
}

CaseReader CaseReader::from_string(const std::string& text, const std::string& name) {
  CaseReader r;
  r.name_ = name;
  if (text.size() > kMaxCaseBytes)
    throw CaseError(name + ": " + std::to_string(text.size()) + " bytes, more than a case file's limit of " +
                    std::to_string(kMaxCaseBytes) + ": not a case file");
  check_nesting(text, name);
  try {
    std::istringstream in(text);
    r.root_ = toml::parse(in, name);
  } catch (const std::exception& e) {
    throw CaseError(name + ": not a valid TOML file:\n" + e.what());
  }
  if (!r.root_.is_table()) throw CaseError(name + ": the top level must be a table");
  return r;
}

const toml::value* CaseReader::find(const std::string& table, const std::string& key) const {
  const toml::value* t = &root_;
  if (!table.empty()) {
    const auto& top = root_.as_table();
    auto it = top.find(table);
    if (it == top.end()) return nullptr;
    if (!it->second.is_table()) fail(table, "must be a table ([" + table + "])");
    t = &it->second;
  }
  const auto& tab = t->as_table();
  auto it = tab.find(key);
  return it == tab.end() ? nullptr : &it->second;
}

bool CaseReader::has_table(const std::string& table) const {
  const auto& top = root_.as_table();
  auto it = top.find(table);
  return it != top.end() && it->second.is_table();
}

bool CaseReader::has(const std::string& table, const std::string& key) const { return find(table, key) != nullptr; }

void CaseReader::fail(const std::string& field, const std::string& message) const {
  const bool value_first = !message.empty() && message[0] == '=';
  throw CaseError(name_ + ": field " + field + (value_first ? " " : ": ") + message);
}

double CaseReader::number(const std::string& table, const std::string& key, double fallback, const std::string& unit,
                          const Range& range) {
  seen_[table].insert(key);
  const std::string f = field_name(table, key);
  double x = fallback;
  if (const toml::value* v = find(table, key)) {
    if (v->is_floating()) x = v->as_floating();
    else if (v->is_integer()) x = static_cast<double>(v->as_integer());
    else fail(f, "must be a number" + (unit.empty() ? std::string() : " in " + unit) + ", got " + toml::format(*v));
  }
  if (!range.contains(x))
    fail(f, "= " + fmt_num(x) + (unit.empty() ? "" : " " + unit) + " is out of range: allowed " + range.text() +
                (unit.empty() ? "" : " " + unit));
  resolved_[f] = fmt_num(x) + (unit.empty() ? "" : " " + unit);
  return x;
}

long CaseReader::integer(const std::string& table, const std::string& key, long fallback, long lo, long hi) {
  seen_[table].insert(key);
  const std::string f = field_name(table, key);
  long x = fallback;
  if (const toml::value* v = find(table, key)) {
    if (v->is_integer()) x = static_cast<long>(v->as_integer());
    else if (v->is_floating() && std::floor(v->as_floating()) == v->as_floating() && std::fabs(v->as_floating()) < 1e15)
      x = static_cast<long>(v->as_floating());
    else fail(f, "must be an integer, got " + toml::format(*v));
  }
  if (x < lo || x > hi)
    fail(f, "= " + std::to_string(x) + " is out of range: allowed [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
  resolved_[f] = std::to_string(x);
  return x;
}

bool CaseReader::boolean(const std::string& table, const std::string& key, bool fallback) {
  seen_[table].insert(key);
  const std::string f = field_name(table, key);
  bool x = fallback;
  if (const toml::value* v = find(table, key)) {
    if (!v->is_boolean()) fail(f, "must be true or false, got " + toml::format(*v));
    x = v->as_boolean();
  }
  resolved_[f] = x ? "true" : "false";
  return x;
}

std::string CaseReader::string(const std::string& table, const std::string& key, const std::string& fallback,
                               const std::vector<std::string>& allowed) {
  seen_[table].insert(key);
  const std::string f = field_name(table, key);
  std::string x = fallback;
  if (const toml::value* v = find(table, key)) {
    if (!v->is_string()) fail(f, "must be a string, got " + toml::format(*v));
    x = v->as_string().str;
  }
  if (!allowed.empty()) {
    bool ok = false;
    std::string list;
    for (const auto& a : allowed) {
      ok = ok || a == x;
      list += (list.empty() ? "" : ", ") + a;
    }
    if (!ok) fail(f, "= \"" + x + "\" is not one of: " + list);
  }
  resolved_[f] = x;
  return x;
}

std::vector<double> CaseReader::numbers(const std::string& table, const std::string& key,
                                        const std::vector<double>& fallback, std::size_t count,
                                        const std::string& unit, const Range& range) {
  seen_[table].insert(key);
  const std::string f = field_name(table, key);
  std::vector<double> x = fallback;
  if (const toml::value* v = find(table, key)) {
    if (!v->is_array()) fail(f, "must be an array of " + std::to_string(count) + " numbers");
    x.clear();
    for (const auto& e : v->as_array()) {
      if (e.is_floating()) x.push_back(e.as_floating());
      else if (e.is_integer()) x.push_back(static_cast<double>(e.as_integer()));
      else fail(f, "must hold numbers only, got " + toml::format(e));
    }
  }
  if (x.size() != count) fail(f, "must hold exactly " + std::to_string(count) + " numbers, got " + std::to_string(x.size()));
  std::string text = "[";
  for (std::size_t i = 0; i < x.size(); ++i) {
    if (!range.contains(x[i]))
      fail(f, "element " + std::to_string(i) + " = " + fmt_num(x[i]) + " is out of range: allowed " + range.text() +
                  (unit.empty() ? "" : " " + unit));
    text += (i ? ", " : "") + fmt_num(x[i]);
  }
  resolved_[f] = text + "]" + (unit.empty() ? "" : " " + unit);
  return x;
}

void CaseReader::reject_unknown(const std::set<std::string>& known_tables) const {
  for (const auto& [k, v] : root_.as_table()) {
    if (v.is_table()) {
      if (!known_tables.count(k)) {
        std::string list;
        for (const auto& t : known_tables) list += (list.empty() ? "" : ", ") + t;
        throw CaseError(name_ + ": unknown table [" + k + "]; known tables: " + list);
      }
      auto it = seen_.find(k);
      for (const auto& [key, val] : v.as_table()) {
        (void)val;
        if (it == seen_.end() || !it->second.count(key)) {
          std::string list;
          if (it != seen_.end())
            for (const auto& s : it->second) list += (list.empty() ? "" : ", ") + s;
          throw CaseError(name_ + ": unknown field " + k + "." + key + "; known fields of [" + k + "]: " + list);
        }
      }
    } else {
      auto it = seen_.find("");
      if (it == seen_.end() || !it->second.count(k)) throw CaseError(name_ + ": unknown top-level field " + k);
    }
  }
}

}  // namespace segforce
