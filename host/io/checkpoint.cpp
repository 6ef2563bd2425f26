#include "host/io/checkpoint.hpp"

#include "host/io/h5.hpp"
#include "host/io/run_info.hpp"
#include "segforce/version.hpp"

#include <sstream>

namespace segforce {

namespace {

constexpr const char* kFormat = "segforce-checkpoint";

// SystemControl as a row of doubles; the names are the columns' attribute. A new field in
// SystemControl must be added here (the static_assert says so).
constexpr const char* kControlColumns =
    "gravity_x gravity_y gravity_z rigid_velocity_x rigid_velocity_y rigid_velocity_z stab_inv_tau stab_gammadot "
    "stab_z_ref tether_k tether_z0 drag_inv_tau";
constexpr std::size_t kControlValues = 12;
static_assert(sizeof(SystemControl) == kControlValues * sizeof(double),
              "SystemControl changed: update the checkpoint's control columns");

void control_to_row(const SystemControl& c, double* r) {
  for (int a = 0; a < 3; ++a) {
    r[a] = c.gravity[a];
    r[3 + a] = c.rigid_velocity[a];
  }
  r[6] = c.stab_inv_tau;
  r[7] = c.stab_gammadot;
  r[8] = c.stab_z_ref;
  r[9] = c.tether_k;
  r[10] = c.tether_z0;
  r[11] = c.drag_inv_tau;
}
SystemControl control_of_row(const double* r) {
  SystemControl c;
  for (int a = 0; a < 3; ++a) {
    c.gravity[a] = r[a];
    c.rigid_velocity[a] = r[3 + a];
  }
  c.stab_inv_tau = r[6];
  c.stab_gammadot = r[7];
  c.stab_z_ref = r[8];
  c.tether_k = r[9];
  c.tether_z0 = r[10];
  c.drag_inv_tau = r[11];
  return c;
}

// Driver field names become dataset names: '/' would open groups, so it is spelled '|'.
std::string encode(std::string s) {
  for (char& ch : s)
    if (ch == '/') ch = '|';
  return s;
}
std::string decode(std::string s) {
  for (char& ch : s)
    if (ch == '|') ch = '/';
  return s;
}

template <class T>
std::vector<T> as(const std::vector<index_t>& v) {
  return std::vector<T>(v.begin(), v.end());
}

void write_engine(H5Output& out, const EngineState& e) {
  const std::string g = "/engine";
  out.attr_int(g, "step", e.step);
  out.attr_int(g, "rebuilds", e.rebuilds);
  out.attr_int(g, "particles", static_cast<std::int64_t>(e.particles()));
  std::vector<std::int64_t> gid(e.particles());
  for (std::size_t i = 0; i < gid.size(); ++i) gid[i] = static_cast<std::int64_t>(i);
  out.dataset(g + "/gid", gid);
  out.dataset(g + "/position", e.x, 3, "m");
  out.dataset(g + "/velocity", e.v, 3, "m/s");
  out.dataset(g + "/angular_velocity", e.w, 3, "rad/s");
  out.dataset(g + "/force", e.f, 3, "N");
  out.dataset(g + "/torque", e.t, 3, "N m");
  out.dataset(g + "/rebuild_position", e.x_build, 3, "m");
  out.dataset(g + "/radius", e.radius, 1, "m");
  out.dataset(g + "/mass", e.mass, 1, "kg");
  out.dataset(g + "/inertia", e.inertia, 1, "kg m^2");
  out.dataset(g + "/material", e.material);
  out.dataset(g + "/mobility", e.mobility);
  out.dataset(g + "/flags", e.flags);
  out.dataset(g + "/system", as<std::int32_t>(e.system));
  out.dataset(g + "/spring_pairs", std::vector<std::int64_t>(e.spring_pairs.begin(), e.spring_pairs.end()), 2);
  out.dataset(g + "/springs", e.springs, 3, "m");
  out.dataset(g + "/order_key", std::vector<std::int64_t>(e.okey.begin(), e.okey.end()));
  std::vector<double> controls(kControlValues * e.controls.size());
  for (std::size_t s = 0; s < e.controls.size(); ++s) control_to_row(e.controls[s], &controls[kControlValues * s]);
  out.dataset(g + "/controls", controls, kControlValues);
  out.attr(g + "/controls", "columns", kControlColumns);
  if (!e.frame_shift.empty()) out.dataset(g + "/frame_shift", e.frame_shift, 3, "m");
}

EngineState read_engine(const H5Input& in) {
  const std::string g = "/engine";
  EngineState e;
  e.step = static_cast<long>(in.attr_int(g, "step"));
  e.rebuilds = static_cast<long>(in.attr_int(g, "rebuilds"));
  std::size_t cols = 0;
  auto vec3 = [&](const std::string& name) {
    auto v = in.doubles(g + "/" + name, &cols);
    if (cols != 3) throw IoError(in.path() + ": " + g + "/" + name + " must have 3 columns");
    return v;
  };
  e.x = vec3("position");
  e.v = vec3("velocity");
  e.w = vec3("angular_velocity");
  e.f = vec3("force");
  e.t = vec3("torque");
  e.x_build = vec3("rebuild_position");
  e.radius = in.doubles(g + "/radius");
  e.mass = in.doubles(g + "/mass");
  e.inertia = in.doubles(g + "/inertia");
  e.material = in.bytes(g + "/material");
  e.mobility = in.bytes(g + "/mobility");
  e.flags = in.bytes(g + "/flags");
  const auto sys = in.int32s(g + "/system");
  e.system.assign(sys.begin(), sys.end());
  const auto pairs = in.int64s(g + "/spring_pairs", &cols);
  if (!pairs.empty() && cols != 2) throw IoError(in.path() + ": " + g + "/spring_pairs must have 2 columns");
  e.spring_pairs.assign(pairs.begin(), pairs.end());
  e.springs = vec3("springs");
  const auto controls = in.doubles(g + "/controls", &cols);
  if (cols != kControlValues || controls.size() % kControlValues != 0)
    throw IoError(in.path() + ": " + g + "/controls must have " + std::to_string(kControlValues) + " columns");
  for (std::size_t s = 0; s < controls.size() / kControlValues; ++s)
    e.controls.push_back(control_of_row(&controls[kControlValues * s]));
  // Checkpoints written before the sheared frame (2026-12-22) have none: zero, which is safe (any
  // b is). Written under the rest frame's test, their displacements are below half the skin, so
  // the run goes on as in the rest frame until its next rebuild.
  if (in.exists(g + "/frame_shift")) {
    e.frame_shift = vec3("frame_shift");
    if (e.frame_shift.size() != 3 * e.controls.size())
      throw IoError(in.path() + ": " + g + "/frame_shift must have a row per system (damaged checkpoint)");
  }
  // Checkpoints written before the order keys (2026-12-23) have none: the engine then sums in gid
  // order, as those runs did.
  if (in.exists(g + "/order_key")) {
    const auto keys = in.int64s(g + "/order_key");
    e.okey.assign(keys.begin(), keys.end());
  }
  const std::size_t n = e.radius.size();
  const bool sizes_ok = e.x.size() == 3 * n && e.v.size() == 3 * n && e.w.size() == 3 * n && e.f.size() == 3 * n &&
                        e.t.size() == 3 * n && e.x_build.size() == 3 * n && e.mass.size() == n &&
                        e.inertia.size() == n && e.material.size() == n && e.mobility.size() == n &&
                        e.flags.size() == n && e.system.size() == n &&
                        e.springs.size() == 3 * (e.spring_pairs.size() / 2) && (e.okey.empty() || e.okey.size() == n) &&
                        static_cast<std::int64_t>(n) == in.attr_int(g, "particles");
  if (!sizes_ok) throw IoError(in.path() + ": the particle arrays of " + g + " differ in length (damaged checkpoint)");
  return e;
}

}  // namespace

void StateReader::operator()(const std::string& name, std::string& v) const {
  auto it = s_.texts.find(name);
  if (it == s_.texts.end()) throw IoError("the checkpoint has no driver field " + name);
  v = it->second;
}

std::string rng_text(const std::mt19937_64& rng) {
  std::ostringstream s;
  s << rng;
  return s.str();
}

void set_rng(std::mt19937_64& rng, const std::string& text) {
  std::istringstream s(text);
  s >> rng;
  if (!s) throw IoError("the checkpoint's random-number state cannot be read");
}

void write_checkpoint(const std::string& path, const Checkpoint& c) {
  H5Output out(path);
  try {
    write_run_info(out, kFormat, c.job);
    out.attr("/", "status", "complete");
    out.attr_int("/", "step", c.step);
    out.attr("/", "time", c.time, "s");
    for (const auto& [k, v] : c.case_fields) out.attr("/case", k, v);
    write_engine(out, c.engine);
    for (const auto& [k, v] : c.driver.reals) out.dataset("/driver/reals/" + encode(k), v);
    for (const auto& [k, v] : c.driver.integers) out.dataset("/driver/integers/" + encode(k), v);
    for (const auto& [k, v] : c.driver.texts) out.attr("/driver/texts", encode(k), v);
    out.commit();
  } catch (...) {
    out.abandon();
    throw;
  }
}

Checkpoint read_checkpoint(const std::string& path) {
  H5Input in(path);
  if (!in.exists("/") || in.attr_string("/", "format") != kFormat)
    throw IoError(path + ": not a segforce checkpoint (no root attribute format = \"" + kFormat + "\")");
  Checkpoint c;
  c.job = in.attr_string("/", "job");
  c.step = static_cast<long>(in.attr_int("/", "step"));
  c.time = in.attr_double("/", "time");
  c.backend = in.attr_string("/", "backend");
  c.written_by = "segforce " + in.attr_string("/", "segforce_version") + " (" + in.attr_string("/", "git_commit") +
                 "), " + c.backend;
  for (const auto& k : in.attr_names("/case")) c.case_fields[k] = in.attr_string("/case", k);
  c.engine = read_engine(in);
  for (const auto& k : in.members("/driver/reals")) c.driver.reals[decode(k)] = in.doubles("/driver/reals/" + k);
  for (const auto& k : in.members("/driver/integers"))
    c.driver.integers[decode(k)] = in.int64s("/driver/integers/" + k);
  for (const auto& k : in.attr_names("/driver/texts")) c.driver.texts[decode(k)] = in.attr_string("/driver/texts", k);
  return c;
}

}  // namespace segforce
