#include "host/campaign/campaign.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

namespace segforce {

const std::vector<SweepVariable>& sweep_variables() {
  static const std::vector<SweepVariable> v = {
      {"R", "intruder", "size_ratio", "d", false},
      {"R_rho", "intruder", "density_ratio", "rho", false},
      {"rho_i", "intruder", "", "kg/m^3", false},  // sets R_rho = rho_i / rho
      {"rho", "bed", "density", "kg/m^3", false},
      {"P0", "shear", "pressure", "Pa", false},
      {"gammadot", "shear", "gammadot", "1/s", false},
      {"g", "gravity", "g", "m/s^2", false},
      {"mu_i", "intruder", "friction", "", false},
      {"seed", "bed", "seed", "", true},
  };
  return v;
}

std::string text_hash(const std::string& text) {
  std::uint64_t h = 1469598103934665603ull;
  for (unsigned char ch : text) {
    h ^= ch;
    h *= 1099511628211ull;
  }
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(h));
  return buf;
}

Shard parse_shard(const std::string& text) {
  Shard s;
  char extra = 0;
  if (std::sscanf(text.c_str(), "%d/%d%c", &s.k, &s.n, &extra) != 2 || s.n < 1 || s.k < 1 || s.k > s.n)
    throw CaseError("--shard " + text + ": expected K/N with 1 <= K <= N, e.g. --shard 2/8");
  return s;
}

namespace {

std::string fmt(double x) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.10g", x);
  return buf;
}

[[noreturn]] void fail(const std::string& file, const std::string& field, const std::string& msg) {
  throw CaseError(file + ": field " + field + ": " + msg);
}

double as_number(const toml::value& v, const std::string& file, const std::string& field) {
  if (v.is_floating()) return v.as_floating();
  if (v.is_integer()) return static_cast<double>(v.as_integer());
  fail(file, field, "must be a number, got " + toml::format(v));
}

// One swept quantity: a number, a list, or a range {from, to, count[, spacing]} / {from, to, step}.
std::vector<double> sweep_values(const toml::value& v, const SweepVariable& var, const std::string& file,
                                 const std::string& field) {
  std::vector<double> out;
  if (v.is_array()) {
    for (const auto& e : v.as_array()) out.push_back(as_number(e, file, field));
    if (out.empty()) fail(file, field, "must hold at least one value");
  } else if (v.is_table()) {
    const auto& t = v.as_table();
    for (const auto& [k, val] : t) {
      (void)val;
      if (k != "from" && k != "to" && k != "count" && k != "step" && k != "spacing")
        fail(file, field, "unknown range key \"" + k + "\"; a range is {from, to, count[, spacing]} or {from, to, step}");
    }
    if (!t.count("from") || !t.count("to"))
      fail(file, field, "a range needs from and to, e.g. " + std::string(var.symbol) + " = {from = 0.5, to = 8, count = 9}");
    const double a = as_number(t.at("from"), file, field + ".from"), b = as_number(t.at("to"), file, field + ".to");
    if (t.count("count") == t.count("step")) fail(file, field, "a range needs exactly one of count and step");
    std::string spacing = "linear";
    if (t.count("spacing")) {
      if (!t.at("spacing").is_string()) fail(file, field + ".spacing", "must be \"linear\" or \"log\"");
      spacing = t.at("spacing").as_string().str;
      if (spacing != "linear" && spacing != "log") fail(file, field + ".spacing", "= \"" + spacing + "\": must be \"linear\" or \"log\"");
    }
    if (t.count("count")) {
      const double n = as_number(t.at("count"), file, field + ".count");
      if (n < 1 || n > 100000 || n != std::floor(n)) fail(file, field + ".count", "= " + fmt(n) + ": must be an integer in [1, 100000]");
      if (spacing == "log" && !(a > 0 && b > 0)) fail(file, field, "a log range needs from > 0 and to > 0");
      const int count = static_cast<int>(n);
      for (int i = 0; i < count; ++i) {
        const double u = count == 1 ? 0.0 : static_cast<double>(i) / (count - 1);
        out.push_back(spacing == "log" ? a * std::pow(b / a, u) : a + (b - a) * u);
      }
      if (count > 1) out.back() = b;  // exactly the stated end
    } else {
      if (spacing != "linear") fail(file, field, "a range with step is linear: give count for a log range");
      const double step = as_number(t.at("step"), file, field + ".step");
      if (!(step > 0)) fail(file, field + ".step", "= " + fmt(step) + ": must be > 0");
      if (b < a) fail(file, field, "to = " + fmt(b) + " is below from = " + fmt(a));
      const double n = std::floor((b - a) / step * (1 + 1e-12)) + 1;
      if (n > 100000) fail(file, field, "more than 100000 values");
      for (int i = 0; i < static_cast<int>(n); ++i) out.push_back(a + i * step);
    }
  } else {
    out.push_back(as_number(v, file, field));
  }
  for (std::size_t i = 0; i < out.size(); ++i) {
    if (!std::isfinite(out[i])) fail(file, field, "element " + std::to_string(i) + " is not finite");
    if (var.integer && (out[i] != std::floor(out[i]) || out[i] < 0))
      fail(file, field, "element " + std::to_string(i) + " = " + fmt(out[i]) + ": must be an integer >= 0");
    for (std::size_t j = 0; j < i; ++j)
      if (out[i] == out[j])
        fail(file, field, "element " + std::to_string(i) + " = " + fmt(out[i]) + " repeats element " + std::to_string(j));
  }
  return out;
}

std::string string_field(const toml::table& t, const std::string& key, const std::string& fallback,
                         const std::string& file, const std::string& field) {
  auto it = t.find(key);
  if (it == t.end()) return fallback;
  if (!it->second.is_string()) fail(file, field, "must be a string, got " + toml::format(it->second));
  return it->second.as_string().str;
}

// The case text of a TOML root: tables in name order, fields in name order (deterministic).
std::string case_text(const toml::value& root) {
  std::map<std::string, const toml::value*> tables;
  std::string s;
  for (const auto& [k, v] : root.as_table()) {
    if (v.is_table()) tables[k] = &v;
    else s += k + " = " + toml::format(v) + "\n";
  }
  for (const auto& [name, t] : tables) {
    s += "[" + name + "]\n";
    std::map<std::string, const toml::value*> fields;
    for (const auto& [k, v] : t->as_table()) fields[k] = &v;
    for (const auto& [k, v] : fields) s += k + " = " + toml::format(*v) + "\n";
  }
  return s;
}

void set_field(toml::value& root, const std::string& table, const std::string& key, const toml::value& v) {
  auto& top = root.as_table();
  if (!top.count(table)) top[table] = toml::table{};
  top[table].as_table()[key] = v;
}

std::string member_name(std::size_t index, const std::map<std::string, double>& v) {
  char buf[256];
  std::snprintf(buf, sizeof buf, "m%04zu-R%g-Rrho%g-rho%g-P%g-gd%g-g%g-mu%g-s%.0f", index, v.at("R"), v.at("R_rho"),
                v.at("rho"), v.at("P0"), v.at("gammadot"), v.at("g"), v.at("mu_i"), v.at("seed"));
  return buf;
}

// Hash of what makes a run: the resolved case without its run settings (is_run_setting: the output
// name, the progress switch, numerics.skin_follows_dt, skin_speed_exponent and overlap_stop).
std::string resolved_key(const CaseReader& r) {
  std::string s;
  for (const auto& [k, v] : r.resolved())
    if (!is_run_setting(k)) s += k + "=" + v + "\n";
  return text_hash(s);
}

}  // namespace

IntruderCase member_case(const CampaignMember& m, CaseReader& reader_out) {
  reader_out = CaseReader::from_string(m.case_text, m.name);
  return read_intruder_case(reader_out);
}

Campaign read_campaign(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw CaseError(path + ": cannot open the campaign file");
  std::stringstream buf;
  buf << in.rdbuf();
  return read_campaign_text(buf.str(), path);
}

namespace {

toml::value parse_file_text(const std::string& text, const std::string& file) {
  toml::value root;
  try {
    std::istringstream in(text);
    root = toml::parse(in, file);
  } catch (const std::exception& e) {
    throw CaseError(file + ": not a valid TOML file:\n" + e.what());
  }
  if (!root.is_table()) throw CaseError(file + ": the top level must be a table");
  return root;
}

using Blocks = std::vector<std::pair<toml::value, std::string>>;  // block, where (for messages)

// The [[sweep]] blocks of a campaign file's root: those of its included files (recursively; their
// bases are not used), then its own.
Blocks sweep_blocks(const toml::value& root, const std::string& file, int depth) {
  Blocks blocks;
  const auto& top = root.as_table();
  if (top.count("campaign") && top.at("campaign").is_table() && top.at("campaign").as_table().count("include")) {
    const toml::value& inc = top.at("campaign").as_table().at("include");
    if (!inc.is_array()) fail(file, "campaign.include", "must be a list of campaign files, e.g. [\"fig2ab.toml\"]");
    if (depth >= 8) fail(file, "campaign.include", "includes nest deeper than 8 (a cycle?)");
    for (const auto& e : inc.as_array()) {
      if (!e.is_string()) fail(file, "campaign.include", "element " + toml::format(e) + " is not a file name");
      const std::string path = (std::filesystem::path(file).parent_path() / e.as_string().str).string();
      std::ifstream in(path, std::ios::binary);
      if (!in) fail(file, "campaign.include", "cannot open " + path);
      std::stringstream buf;
      buf << in.rdbuf();
      for (auto& b : sweep_blocks(parse_file_text(buf.str(), path), path, depth + 1)) blocks.push_back(std::move(b));
    }
  }
  if (top.count("sweep")) {
    const toml::value& sweeps = top.at("sweep");
    if (!sweeps.is_array() || sweeps.as_array().empty())
      fail(file, "sweep", "must be one or more [[sweep]] blocks (an array of tables)");
    for (std::size_t b = 0; b < sweeps.as_array().size(); ++b)
      blocks.emplace_back(sweeps.as_array()[b], file + " sweep[" + std::to_string(b) + "]");
  }
  return blocks;
}

}  // namespace

Campaign read_campaign_text(const std::string& text, const std::string& file) {
  toml::value root = parse_file_text(text, file);
  Campaign c;
  c.path = file;
  auto& top = root.as_table();

  // [campaign]
  toml::table meta;
  if (top.count("campaign")) {
    if (!top.at("campaign").is_table()) fail(file, "campaign", "must be a table ([campaign])");
    meta = top.at("campaign").as_table();
  }
  for (const auto& [k, v] : meta) {
    (void)v;
    if (k != "name" && k != "output" && k != "member_dir" && k != "figures" && k != "description" && k != "include")
      throw CaseError(file + ": unknown field campaign." + k +
                      "; known fields of [campaign]: description, figures, include, member_dir, name, output");
  }
  const std::string stem = std::filesystem::path(file).stem().string();
  c.name = string_field(meta, "name", stem.empty() ? "campaign" : stem, file, "campaign.name");
  c.output = string_field(meta, "output", "out/" + c.name + ".h5", file, "campaign.output");
  std::string out_stem = c.output;
  if (out_stem.size() > 3 && out_stem.compare(out_stem.size() - 3, 3, ".h5") == 0) out_stem.resize(out_stem.size() - 3);
  c.member_dir = string_field(meta, "member_dir", out_stem + "_members", file, "campaign.member_dir");
  c.description = string_field(meta, "description", "", file, "campaign.description");
  if (meta.count("figures")) {
    const toml::value& f = meta.at("figures");
    if (!f.is_array()) fail(file, "campaign.figures", "must be a list of strings, e.g. [\"2a\", \"2b\"]");
    static const std::set<std::string> known = {"1b", "2a", "2b", "2c", "2d", "3a", "3b", "4a"};
    for (const auto& e : f.as_array()) {
      if (!e.is_string() || !known.count(e.as_string().str))
        fail(file, "campaign.figures", "element " + toml::format(e) + " is not one of 1b, 2a, 2b, 2c, 2d, 3a, 3b, 4a");
      c.figures.push_back(e.as_string().str);
    }
  }

  const Blocks blocks = sweep_blocks(root, file, 0);
  if (blocks.empty()) throw CaseError(file + ": no [[sweep]] block (nor campaign.include): a campaign needs at least one");
  std::string known_symbols = "label, tethered";
  for (const SweepVariable& v : sweep_variables()) known_symbols += std::string(", ") + v.symbol;

  // The base case: every other table. The campaign sets each member's output and name.
  toml::value base = root;
  base.as_table().erase("campaign");
  base.as_table().erase("sweep");
  for (const char* k : {"output", "name"})
    if (base.as_table().count("run") && base.as_table().at("run").is_table() && base.as_table().at("run").as_table().count(k))
      fail(file, std::string("run.") + k,
           "is set per member by the campaign: use campaign." + std::string(k[0] == 'o' ? "output" : "name") +
               " (and campaign.member_dir) instead");

  std::map<std::string, std::size_t> by_key;  // member key -> index
  for (std::size_t b = 0; b < blocks.size(); ++b) {
    const toml::value& block = blocks[b].first;
    const std::string where = blocks[b].second;
    if (!block.is_table()) throw CaseError(where + ": must be a table");
    const auto& bt = block.as_table();
    for (const auto& [k, v] : bt) {
      (void)v;
      bool ok = k == "label" || k == "tethered";
      for (const SweepVariable& var : sweep_variables()) ok = ok || k == var.symbol;
      if (!ok) throw CaseError(where + ": unknown field " + k + "; known fields of [[sweep]]: " + known_symbols);
    }
    if (bt.count("R_rho") && bt.count("rho_i"))
      throw CaseError(where + ": sets both R_rho and rho_i: give one (rho_i sets R_rho = rho_i / rho)");
    const std::string label = string_field(bt, "label", "block " + std::to_string(b), where, "label");
    if (bt.count("tethered") && !bt.at("tethered").is_boolean())
      fail(where, "tethered", "must be true or false, got " + toml::format(bt.at("tethered")));
    c.labels.push_back(label);
    std::vector<const SweepVariable*> vars;
    std::vector<std::vector<double>> lists;
    for (const SweepVariable& var : sweep_variables())
      if (bt.count(var.symbol)) {
        vars.push_back(&var);
        lists.push_back(sweep_values(bt.at(var.symbol), var, where, var.symbol));
      }
    // Cartesian product, the last quantity fastest.
    std::vector<std::size_t> pos(vars.size(), 0);
    for (bool more = true; more;) {
      toml::value mt = base;
      double rho_i = -1;
      std::string desc;
      for (std::size_t q = 0; q < vars.size(); ++q) {
        const SweepVariable& var = *vars[q];
        const double x = lists[q][pos[q]];
        desc += (desc.empty() ? "" : ", ") + std::string(var.symbol) + " = " + fmt(x);
        if (std::string(var.symbol) == "rho_i") rho_i = x;
        else if (var.integer) set_field(mt, var.table, var.key, toml::value(static_cast<std::int64_t>(x)));
        else set_field(mt, var.table, var.key, toml::value(x));
      }
      if (bt.count("tethered")) set_field(mt, "intruder", "tethered", bt.at("tethered"));
      set_field(mt, "run", "progress", toml::value(false));
      const std::string what = where + " (" + desc + ")";
      try {
        if (rho_i > 0) {  // R_rho from the member's own bed density (its default when not set)
          CaseReader probe = CaseReader::from_string(case_text(mt), what);
          const double rho = read_intruder_case(probe).shear.bed.density;
          set_field(mt, "intruder", "density_ratio", toml::value(rho_i / rho));
        }
        CampaignMember m;
        m.case_text = case_text(mt);
        CaseReader r = CaseReader::from_string(m.case_text, what);
        const IntruderCase ic = read_intruder_case(r);
        m.key = resolved_key(r);
        auto it = by_key.find(m.key);
        if (it != by_key.end()) {  // the same run in an earlier block: one member, both labels
          CampaignMember& prev = c.members[it->second];
          if (std::find(prev.groups.begin(), prev.groups.end(), b) == prev.groups.end()) {
            prev.groups.push_back(b);
            prev.label += " | " + label;
          }
        } else {
          m.index = c.members.size();
          m.groups = {b};
          m.label = label;
          m.values = {{"R", ic.size_ratio},       {"R_rho", ic.density_ratio},
                      {"rho", ic.shear.bed.density}, {"rho_i", ic.density_ratio * ic.shear.bed.density},
                      {"P0", ic.shear.pressure},  {"gammadot", ic.shear.gammadot},
                      {"g", ic.shear.g},          {"mu_i", ic.friction},
                      {"seed", static_cast<double>(ic.shear.seed)}};
          m.name = member_name(m.index, m.values);
          m.file = c.member_dir + "/" + m.name + ".h5";
          by_key[m.key] = m.index;
          c.members.push_back(std::move(m));
        }
      } catch (const CaseError& e) {
        throw CaseError(std::string("campaign member: ") + e.what());
      }
      // next combination
      more = false;
      for (std::size_t q = vars.size(); q-- > 0;) {
        if (++pos[q] < lists[q].size()) {
          more = true;
          break;
        }
        pos[q] = 0;
      }
    }
  }
  // Each member's text names its own output file (set after indexing, so it does not enter the key).
  std::string keys;
  for (CampaignMember& m : c.members) {
    toml::value mt;
    {
      std::istringstream in(m.case_text);
      mt = toml::parse(in, m.name);
    }
    set_field(mt, "run", "output", toml::value(m.file));
    set_field(mt, "run", "name", toml::value(m.name));
    m.case_text = case_text(mt);
    keys += m.key;
  }
  c.key = text_hash(keys);
  return c;
}

}  // namespace segforce
