// segforce_bench: throughput of the engine on a dense random packing at rest under gravity.
//
// Set-up (per system, each with its own seed): a frozen floor of spheres (d/2, square grid of
// spacing <= d) and N mobile spheres of the paper material (d = 5 mm, radii uniform in
// [0.9, 1.1] d/2, rho 2500, Y 5e7, nu 0.4, e 0.8, mu 0.5) on a jittered FCC lattice whose
// nearest-neighbour spacing is 2 r_max (1 + gap), periodic in x and y. The lattice collapses
// under boosted gravity in a settling engine with a frictionless, strongly damped material,
// comes to rest at 1 g under a global drag, and moves into the benchmark engine (the paper
// material), which relaxes it at 1 g. The packing diagnostics (volume fraction, contacts per
// particle) are printed before anything is timed. --write-data / --read-data exchange the
// prepared state with LIGGGHTS (bench/liggghts/in.packing, bench/compare_liggghts.sh).
//
// Timing: `warmup` steps, then `steps` steps of Engine::step() with a diagnostics reduction
// every `diag-every` steps (as a production run does); wall clock over the whole loop.
// A second pass of the same length times the phases: Kokkos Tools callbacks registered in
// this process (the tool interface fences around every kernel and region) add the time of
// each kernel label to neighbour build (the Engine::rebuild region; the rebuild test is in kick_drift),
// contact forces, integration, and the diagnostics calls are timed on the host.
#include "host/run/shear.hpp"  // force_scheme_of
#include "kernels/engine.hpp"
#include "segforce/version.hpp"

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <sys/resource.h>
#include <unistd.h>

namespace {

using namespace segforce;
using Clock = std::chrono::steady_clock;

constexpr double kD = 0.005;      // m, mean diameter
constexpr double kRho = 2500;     // kg/m^3
constexpr double kG = 9.81;       // m/s^2

// CPU time of the process (all threads), s.
double cpu_seconds() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_utime.tv_sec + u.ru_stime.tv_sec + 1e-6 * (u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

// ---------------------------------------------------------------------------------------------
// Phase timer through the Kokkos Tools callbacks.

enum Phase { PH_NEIGHBOR = 0, PH_FORCES, PH_INTEGRATE, PH_DIAG, PH_OTHER, PH_COUNT };
const char* const kPhaseName[PH_COUNT] = {"neighbour build", "contact forces", "integration", "diagnostics",
                                          "other kernels"};

struct PhaseTimer {
  double t[PH_COUNT] = {0, 0, 0, 0, 0};
  std::map<std::string, double> by_label;  // per kernel label, outside regions
  int region_depth = 0;
  int rebuild_depth = -1;
  Clock::time_point region_t0, kernel_t0;
  std::string kernel_label;
  bool in_diagnostics = false;
  long rebuilds = 0;
};
PhaseTimer* g_timer = nullptr;

Phase classify(const std::string& label) {
  if (label.find("sort_by_cell") != std::string::npos ||
      label.find("build_neighbor_list") != std::string::npos || label.find("index_of_gid") != std::string::npos)
    return PH_NEIGHBOR;
  if (label.find("compute_forces") != std::string::npos) return PH_FORCES;
  if (label.find("kick") != std::string::npos) return PH_INTEGRATE;
  if (label.find("reduce_systems") != std::string::npos) return PH_DIAG;
  return PH_OTHER;
}

// Kernels on a GPU run asynchronously: each callback fences, so that a kernel's time is its own
// and not that of the queue in front of it (the phase pass is slower than the first for that).
void cb_begin(const char* name, const std::uint32_t, std::uint64_t*) {
  if (!g_timer) return;
  Kokkos::fence();
  g_timer->kernel_label = name;
  g_timer->kernel_t0 = Clock::now();
}
void cb_end(std::uint64_t) {
  if (!g_timer) return;
  Kokkos::fence();
  const double dt = seconds_since(g_timer->kernel_t0);
  // Kernels inside the rebuild region are counted with the region; diagnostics on the host.
  if (g_timer->rebuild_depth >= 0 || g_timer->in_diagnostics) return;
  g_timer->by_label[g_timer->kernel_label] += dt;
  g_timer->t[classify(g_timer->kernel_label)] += dt;
}
void cb_push(const char* name) {
  if (!g_timer) return;
  if (g_timer->rebuild_depth < 0 && std::strstr(name, "Engine::rebuild")) {
    Kokkos::fence();
    g_timer->rebuild_depth = g_timer->region_depth;
    g_timer->region_t0 = Clock::now();
  }
  ++g_timer->region_depth;
}
void cb_pop() {
  if (!g_timer) return;
  --g_timer->region_depth;
  if (g_timer->region_depth == g_timer->rebuild_depth) {
    Kokkos::fence();
    const double dt = seconds_since(g_timer->region_t0);
    g_timer->rebuild_depth = -1;
    if (!g_timer->in_diagnostics) {
      g_timer->t[PH_NEIGHBOR] += dt;
      g_timer->by_label["segforce::Engine::rebuild (region)"] += dt;
      ++g_timer->rebuilds;
    }
  }
}

void install_phase_callbacks() {
  namespace T = Kokkos::Tools::Experimental;
  T::set_begin_parallel_for_callback(cb_begin);
  T::set_end_parallel_for_callback(cb_end);
  T::set_begin_parallel_reduce_callback(cb_begin);
  T::set_end_parallel_reduce_callback(cb_end);
  T::set_begin_parallel_scan_callback(cb_begin);
  T::set_end_parallel_scan_callback(cb_end);
  T::set_push_region_callback(cb_push);
  T::set_pop_region_callback(cb_pop);
}
void remove_phase_callbacks() {
  namespace T = Kokkos::Tools::Experimental;
  T::set_begin_parallel_for_callback(nullptr);
  T::set_end_parallel_for_callback(nullptr);
  T::set_begin_parallel_reduce_callback(nullptr);
  T::set_end_parallel_reduce_callback(nullptr);
  T::set_begin_parallel_scan_callback(nullptr);
  T::set_end_parallel_scan_callback(nullptr);
  T::set_push_region_callback(nullptr);
  T::set_pop_region_callback(nullptr);
}

// ---------------------------------------------------------------------------------------------
// Packing.

struct PackingInfo {
  double L = 0;          // periodic length (x and y), m
  double lattice = 0;    // FCC nearest-neighbour spacing, m
  int cells = 0;         // FCC cubic cells per periodic side
  int layers = 0;        // (001) layers
  index_t floor = 0;     // frozen floor spheres
  double top = 0;        // highest initial centre, m
};

// FCC (001) layers of 2 cells^2 sites; the top layer is a random subset so that exactly
// n_mobile spheres are placed. cells is chosen for about `layers_target` layers (the settled
// bed is then about 0.75 layers_target d high), at least 3 cells across.
SystemSpec make_system(index_t n_mobile, double gap, int layers_target, std::uint64_t seed, PackingInfo& info) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  const double r_max = 0.55 * kD;
  const double a = 2 * r_max * (1 + gap);     // nearest-neighbour spacing
  const double ac = std::sqrt(2.0) * a;       // cubic cell
  int cells = static_cast<int>(std::lround(std::sqrt(n_mobile / (2.0 * layers_target))));
  cells = std::max(cells, 3);
  const double L = cells * ac;
  const index_t per_layer = 2 * cells * cells;
  const int layers = static_cast<int>((n_mobile + per_layer - 1) / per_layer);

  SystemSpec s;
  s.control.gravity[2] = -kG;
  // floor: frozen spheres of radius d/2 on a square grid of spacing L / ceil(L / d) <= d
  const int nf = static_cast<int>(std::ceil(L / kD - 1e-9));
  const double hf = L / nf;
  for (int i = 0; i < nf; ++i)
    for (int j = 0; j < nf; ++j) {
      ParticleSpec p;
      p.x = Vec3((i + 0.5) * hf, (j + 0.5) * hf, 0.5 * kD);
      p.radius = 0.5 * kD;
      p.density = kRho;
      p.mobility = FROZEN;
      s.particles.push_back(p);
    }
  // lowest mobile layer clear of the floor: floor centre + r_floor + r_max + margin
  const double z0 = 0.5 * kD + (0.5 * kD + r_max) * (1 + gap) + 0.05 * kD;
  const double jitter = 0.5 * (a - 2 * r_max) / std::sqrt(3.0);  // each site moves < half the gap
  index_t placed = 0;
  double top = 0;
  for (int k = 0; k < layers && placed < n_mobile; ++k) {
    std::vector<std::pair<double, double>> sites;
    const double off = (k % 2) ? 0.5 : 0.0;
    for (int i = 0; i < cells; ++i)
      for (int j = 0; j < cells; ++j) {
        sites.emplace_back((i + off) * ac, j * ac);
        sites.emplace_back((i + 0.5 - off) * ac, (j + 0.5) * ac);
      }
    if (n_mobile - placed < static_cast<index_t>(sites.size())) std::shuffle(sites.begin(), sites.end(), rng);
    for (const auto& xy : sites) {
      if (placed == n_mobile) break;
      ParticleSpec p;
      p.x = Vec3(xy.first + 0.25 * ac + jitter * (2 * u(rng) - 1), xy.second + 0.25 * ac + jitter * (2 * u(rng) - 1),
                 z0 + k * 0.5 * ac + jitter * (2 * u(rng) - 1));
      p.v = Vec3(0.05 * (u(rng) - 0.5), 0.05 * (u(rng) - 0.5), 0.05 * (u(rng) - 0.5));
      p.radius = 0.5 * kD * (0.9 + 0.2 * u(rng));
      p.density = kRho;
      top = std::max(top, p.x.z);
      s.particles.push_back(p);
      ++placed;
    }
  }
  s.lo[0] = s.lo[1] = s.lo[2] = 0;
  s.len[0] = s.len[1] = L;
  s.len[2] = top + 2 * kD;  // cell grid height; particles above are clamped into the top layer
  info.L = L;
  info.lattice = a;
  info.cells = cells;
  info.layers = layers;
  info.floor = static_cast<index_t>(nf) * nf;
  info.top = top;
  return s;
}

struct PackingStats {
  double coordination = 0;       // 2 x touching pairs (with a mobile member) / mobile particles
  double coordination_bulk = 0;  // same, over mobile particles of the middle half of the bed height
  double phi_bulk = 0;           // solid fraction of the middle half of the bed height
  double bed_height = 0;         // m, mean z of the top 1 % of mobile particles (system 0)
  double max_overlap = 0;        // max delta / min radius
  double kinetic = 0;            // J, all systems
};

// Host-side analysis of the current state (all systems; bed height and slab from system 0's sizes).
PackingStats analyse(const Engine& e, double L) {
  const ParticleState& st = e.state();
  auto x = Kokkos::create_mirror_view_and_copy(HostSpace(), st.x);
  auto r = Kokkos::create_mirror_view_and_copy(HostSpace(), st.radius);
  auto mob = Kokkos::create_mirror_view_and_copy(HostSpace(), st.mobility);
  auto sys = Kokkos::create_mirror_view_and_copy(HostSpace(), st.system);
  auto off = Kokkos::create_mirror_view_and_copy(HostSpace(), e.neighbors().offset);
  auto idx = Kokkos::create_mirror_view_and_copy(HostSpace(), e.neighbors().idx);
  const index_t n = st.size();
  PackingStats ps;
  std::vector<double> zs;
  std::vector<int> contacts(n, 0);
  long pairs2 = 0;
  index_t mobile = 0;
  for (index_t i = 0; i < n; ++i) {
    if (mob(i) != MOBILE) continue;
    ++mobile;
    zs.push_back(x(i, 2));
    const SystemGeometry& g = e.geometry(sys(i));
    for (slot_t k = off(i); k < off(i + 1); ++k) {
      const index_t j = idx(k);
      Vec3 dxv(x(i, 0) - x(j, 0), x(i, 1) - x(j, 1), x(i, 2) - x(j, 2));
      dxv = minimum_image(g, dxv);
      const double delta = r(i) + r(j) - norm(dxv);
      if (delta > 0) {
        ++contacts[i];
        ++pairs2;
        ps.max_overlap = std::max(ps.max_overlap, delta / std::min(r(i), r(j)));
      }
    }
  }
  std::sort(zs.begin(), zs.end());
  const std::size_t top = std::max<std::size_t>(1, zs.size() / 100);
  double h = 0;
  for (std::size_t k = zs.size() - top; k < zs.size(); ++k) h += zs[k];
  h /= top;
  ps.bed_height = h;
  ps.coordination = mobile ? static_cast<double>(pairs2) / mobile : 0;
  const double zb = 0.25 * h, zt = 0.75 * h;
  double vol = 0;
  long cb = 0, nb = 0;
  for (index_t i = 0; i < n; ++i) {
    if (mob(i) != MOBILE || x(i, 2) < zb || x(i, 2) >= zt) continue;
    vol += (4.0 / 3.0) * M_PI * r(i) * r(i) * r(i);
    cb += contacts[i];
    ++nb;
  }
  ps.phi_bulk = vol / (e.nsystems() * L * L * (zt - zb));
  ps.coordination_bulk = nb ? static_cast<double>(cb) / nb : 0;
  for (const Diagnostics& d : e.diagnostics()) ps.kinetic += d.kinetic_translational + d.kinetic_rotational;
  return ps;
}

void quench(Engine& e) {
  Kokkos::deep_copy(e.state().v, 0.0);
  Kokkos::deep_copy(e.state().w, 0.0);
  Kokkos::fence();
}

// Global viscous drag while settling: v, w *= factor (mobile spheres only move anyway).
void scale_velocities(Engine& e, double factor) {
  auto v = e.state().v;
  auto w = e.state().w;
  Kokkos::parallel_for(
      "segforce_bench::drag", Kokkos::RangePolicy<ExecSpace>(0, e.state().size()), KOKKOS_LAMBDA(index_t i) {
        for (int a = 0; a < 3; ++a) {
          v(i, a) *= factor;
          w(i, a) *= factor;
        }
      });
}

void set_gravity(Engine& e, double g) {
  for (index_t s = 0; s < e.nsystems(); ++s) e.control(s).gravity[2] = -g;
  e.push_controls();
}

// The systems with the engine's current positions and velocities (same order, gid order).
std::vector<SystemSpec> respec(const Engine& e, const std::vector<SystemSpec>& old) {
  const ParticleState& st = e.state();
  auto x = Kokkos::create_mirror_view_and_copy(HostSpace(), st.x);
  auto v = Kokkos::create_mirror_view_and_copy(HostSpace(), st.v);
  auto w = Kokkos::create_mirror_view_and_copy(HostSpace(), st.w);
  auto map = Kokkos::create_mirror_view_and_copy(HostSpace(), e.index_of_gid());
  std::vector<SystemSpec> out = old;
  segforce::gid_t gd = 0;
  for (SystemSpec& s : out)
    for (ParticleSpec& p : s.particles) {
      const index_t i = map(gd++);
      p.x = Vec3(x(i, 0), x(i, 1), x(i, 2));
      p.v = Vec3(v(i, 0), v(i, 1), v(i, 2));
      p.w = Vec3(w(i, 0), w(i, 1), w(i, 2));
    }
  return out;
}

// LIGGGHTS/LAMMPS read_data file of system 0 (atom_style sphere; type 1 mobile, type 2 floor).
void write_data(const Engine& e, const std::string& path, double L, double zhi) {
  const ParticleState& st = e.state();
  auto x = Kokkos::create_mirror_view_and_copy(HostSpace(), st.x);
  auto v = Kokkos::create_mirror_view_and_copy(HostSpace(), st.v);
  auto w = Kokkos::create_mirror_view_and_copy(HostSpace(), st.w);
  auto r = Kokkos::create_mirror_view_and_copy(HostSpace(), st.radius);
  auto mob = Kokkos::create_mirror_view_and_copy(HostSpace(), st.mobility);
  auto map = Kokkos::create_mirror_view_and_copy(HostSpace(), e.index_of_gid());
  const SystemGeometry& g0 = e.geometry(0);
  std::ofstream out(path);
  if (!out) throw std::runtime_error("cannot write " + path);
  out.precision(17);
  out << "LIGGGHTS data file written by segforce_bench (commit " << kGitCommit << ")\n\n";
  out << (g0.end - g0.begin) << " atoms\n2 atom types\n\n";
  out << "0 " << L << " xlo xhi\n0 " << L << " ylo yhi\n0 " << zhi << " zlo zhi\n\nAtoms\n\n";
  for (segforce::gid_t gd = g0.begin; gd < g0.end; ++gd) {
    const index_t i = map(gd);
    out << gd + 1 << ' ' << (mob(i) == MOBILE ? 1 : 2) << ' ' << 2 * r(i) << ' ' << kRho << ' ' << x(i, 0) << ' '
        << x(i, 1) << ' ' << x(i, 2) << '\n';
  }
  out << "\nVelocities\n\n";
  for (segforce::gid_t gd = g0.begin; gd < g0.end; ++gd) {
    const index_t i = map(gd);
    out << gd + 1 << ' ' << v(i, 0) << ' ' << v(i, 1) << ' ' << v(i, 2) << ' ' << w(i, 0) << ' ' << w(i, 1) << ' '
        << w(i, 2) << '\n';
  }
}

// Reads a file written by write_data (or any atom_style sphere data file with types 1 mobile,
// 2 frozen and x/y periodic from 0): one system. The cell grid covers [zlo, zhi].
SystemSpec read_data(const std::string& path, PackingInfo& info, index_t& n_mobile) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot read " + path);
  SystemSpec s;
  s.control.gravity[2] = -kG;
  std::string line;
  long natoms = -1;
  double lo[3] = {0, 0, 0}, hi[3] = {0, 0, 0};
  std::map<long, std::size_t> slot;
  std::string section;
  while (std::getline(in, line)) {
    if (line.find("atoms") != std::string::npos && section.empty()) std::istringstream(line) >> natoms;
    for (int a = 0; a < 3; ++a) {
      const std::string key = std::string(1, "xyz"[a]) + "lo " + std::string(1, "xyz"[a]) + "hi";
      if (line.find(key) != std::string::npos) std::istringstream(line) >> lo[a] >> hi[a];
    }
    if (line.rfind("Atoms", 0) == 0) { section = "Atoms"; continue; }
    if (line.rfind("Velocities", 0) == 0) { section = "Velocities"; continue; }
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    std::istringstream ls(line);
    if (section == "Atoms") {
      long id; int type; double dia, rho, x, y, z;
      if (!(ls >> id >> type >> dia >> rho >> x >> y >> z)) throw std::runtime_error(path + ": bad Atoms line: " + line);
      ParticleSpec p;
      p.x = Vec3(x, y, z);
      p.radius = 0.5 * dia;
      p.density = rho;
      p.mobility = type == 1 ? MOBILE : FROZEN;
      slot[id] = s.particles.size();
      s.particles.push_back(p);
    } else if (section == "Velocities") {
      long id; double v[6];
      if (!(ls >> id >> v[0] >> v[1] >> v[2] >> v[3] >> v[4] >> v[5]))
        throw std::runtime_error(path + ": bad Velocities line: " + line);
      ParticleSpec& p = s.particles.at(slot.at(id));
      p.v = Vec3(v[0], v[1], v[2]);
      p.w = Vec3(v[3], v[4], v[5]);
    }
  }
  if (natoms != static_cast<long>(s.particles.size()))
    throw std::runtime_error(path + ": header says " + std::to_string(natoms) + " atoms, found " +
                             std::to_string(s.particles.size()));
  // Engine order: floor first, as make_system builds it (gid order = file order otherwise).
  std::stable_partition(s.particles.begin(), s.particles.end(), [](const ParticleSpec& p) { return p.mobility != MOBILE; });
  for (int a = 0; a < 3; ++a) {
    s.lo[a] = lo[a];
    s.len[a] = hi[a] - lo[a];
  }
  info.L = s.len[0];
  info.floor = 0;
  n_mobile = 0;
  for (const ParticleSpec& p : s.particles) (p.mobility == MOBILE ? n_mobile : info.floor)++;
  info.top = hi[2];
  return s;
}

std::string cpu_model() {
  std::ifstream in("/proc/cpuinfo");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("model name", 0) == 0) {
      auto p = line.find(':');
      if (p != std::string::npos) return line.substr(p + 2);
    }
  return "unknown";
}

std::string loadavg() {
  std::ifstream in("/proc/loadavg");
  std::string a, b, c;
  in >> a >> b >> c;
  return a + " " + b + " " + c;
}

std::string device_name() {
#if defined(KOKKOS_ENABLE_CUDA)
  return Kokkos::Cuda().cuda_device_prop().name;
#else
  return cpu_model();
#endif
}

struct RunTimes {
  double wall = 0, diag = 0, cpu = 0;
  long rebuilds = 0;
  bool warned = false;
};

// `steps` engine steps with a diagnostics reduction every diag_every steps (and at the end).
RunTimes timed_loop(Engine& e, long steps, long diag_every) {
  RunTimes rt;
  const long rb0 = e.rebuild_count();
  Kokkos::fence();
  const double c0 = cpu_seconds();
  const auto t0 = Clock::now();
  for (long k = 1; k <= steps; ++k) {
    e.step();
    if ((diag_every > 0 && k % diag_every == 0) || k == steps) {
      const auto td = Clock::now();
      if (g_timer) g_timer->in_diagnostics = true;
      Kokkos::fence();
      const std::string warn = e.check(e.diagnostics());
      if (g_timer) g_timer->in_diagnostics = false;
      rt.diag += seconds_since(td);
      if (!warn.empty() && !rt.warned) {
        std::cerr << "step " << e.step_count() << ": " << warn << "(further warnings of this loop not shown)\n";
        rt.warned = true;
      }
    }
  }
  Kokkos::fence();
  rt.wall = seconds_since(t0);
  rt.cpu = cpu_seconds() - c0;
  rt.rebuilds = e.rebuild_count() - rb0;
  return rt;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"segforce_bench: engine throughput on a dense random packing under gravity"};
  double n_d = 1e4;
  long steps = 1000, warmup = 200, settle = -1, relax = 500, diag_every = 100;
  int systems = 1, threads = -1;
  std::uint64_t seed = 1;
  double dt = 1e-5, skin = 0, gap = 0.02, boost = 2, settle_friction = 0.0, settle_restitution = 0.1,
         rest_speed = 0.005, settle_dt = 2e-5, drag_tau = 2e-3;
  int layers = 32;
  bool small = false, no_phases = false, unsynchronised = false;
  std::string json_path, data_path, read_path;
  app.add_option("--n", n_d, "mobile particles per system (a floor of frozen spheres is added)")->capture_default_str();
  app.add_option("--steps", steps, "timed steps")->capture_default_str();
  app.add_option("--warmup", warmup, "untimed steps after settling, before timing")->capture_default_str();
  app.add_option("--settle", settle, "cap on the steps of each settling stage (-1: 20000)")->capture_default_str();
  app.add_option("--relax", relax, "steps with the paper material at 1 g after settling")->capture_default_str();
  app.add_option("--systems", systems, "batch of S systems of the same size, different seeds")->capture_default_str();
  app.add_option("--seed", seed, "seed of system 0 (system s uses seed + s)")->capture_default_str();
  app.add_option("--dt", dt, "time step, s")->capture_default_str();
  app.add_option("--skin", skin, "neighbour skin, m (0: engine default, 0.2 x median radius)")->capture_default_str();
  app.add_option("--gap", gap, "initial lattice gap, fraction of 2 r_max")->capture_default_str();
  app.add_option("--layers", layers, "initial lattice layers (sets the box width for a given --n)")
      ->capture_default_str();
  app.add_option("--settle-friction", settle_friction, "friction coefficient while settling")->capture_default_str();
  app.add_option("--settle-restitution", settle_restitution, "restitution coefficient while settling")
      ->capture_default_str();
  app.add_option("--rest-speed", rest_speed, "a settling stage ends below this rms speed, m/s")->capture_default_str();
  app.add_option("--settle-dt", settle_dt, "time step while settling, s")->capture_default_str();
  app.add_option("--drag-tau", drag_tau, "time constant of the drag in the rest stage, s")->capture_default_str();
  app.add_option("--boost", boost, "gravity multiplier during compaction")->capture_default_str();
  app.add_option("--diag-every", diag_every, "diagnostics reduction every this many steps (0: only at the end)")
      ->capture_default_str();
  app.add_option("--threads", threads, "host threads (default: OMP_NUM_THREADS / all)");
  app.add_option("--json", json_path, "write a JSON record to this file");
  app.add_option("--write-data", data_path, "write system 0 after settling as a LIGGGHTS read_data file");
  app.add_option("--read-data", read_path, "start from this data file instead of settling (one system; --n unused)");
  std::string scheme = "auto";
  app.add_option("--scheme", scheme, "contact-force scheme: auto (scatter on CPUs, gather on GPUs), gather, pair-once, sliced, scatter")
      ->check(CLI::IsMember({"auto", "gather", "pair-once", "sliced", "scatter"}))
      ->capture_default_str();
  app.add_flag("--no-phases", no_phases, "skip the second, phase-timed pass");
  app.add_flag("--unsynchronised", unsynchronised,
               "the velocity split of LIGGGHTS (the normal at t + dt), not the synchronised one of Vyas et al. "
               "(segforce's default; one square root and one division more per touching pair)");
  bool copy_bandwidth = false;
  app.add_flag("--copy-bandwidth", copy_bandwidth, "only measure the device's copy bandwidth (1 GiB deep_copy)");
  app.add_flag("--small", small, "tiny run for ctest (n 500 in 10 layers, 40 steps)");
  app.allow_extras();  // --kokkos-* arguments
  CLI11_PARSE(app, argc, argv);
  if (small) {
    n_d = 500;
    steps = 40;
    warmup = 10;
    if (settle < 0) settle = 3000;
    relax = 100;
    layers = 10;
    diag_every = 20;
  }
  if (!(n_d >= 1) || n_d > 2e9 || std::floor(n_d) != n_d) {
    std::cerr << "--n must be a positive integer\n";
    return 2;
  }
  if (systems < 1 || steps < 1 || warmup < 0) {
    std::cerr << "--systems and --steps must be >= 1, --warmup >= 0\n";
    return 2;
  }
  index_t n_mobile = static_cast<index_t>(n_d);

  Kokkos::InitArguments kargs;
  kargs.num_threads = threads;
  Kokkos::initialize(kargs);
  int rc = 0;
  if (copy_bandwidth) {
    // The roofline's bandwidth: a device-to-device copy of 2^27 doubles (1 GiB read + 1 GiB
    // written per copy), best of 10 after one untimed copy.
    {
      const std::size_t n = std::size_t(1) << 27;
      Kokkos::View<double*, MemSpace> a(Kokkos::ViewAllocateWithoutInitializing("bw::a"), n),
          b(Kokkos::ViewAllocateWithoutInitializing("bw::b"), n);
      Kokkos::deep_copy(a, 1.0);
      Kokkos::deep_copy(b, a);
      Kokkos::fence();
      double best = 1e30;
      for (int r = 0; r < 10; ++r) {
        const auto t0 = Clock::now();
        Kokkos::deep_copy(b, a);
        Kokkos::fence();
        best = std::min(best, seconds_since(t0));
      }
      const double gbs = 2.0 * n * sizeof(double) / best / 1e9;
      std::printf("device: %s  exec space %s\ncopy bandwidth: %.1f GB/s (read + write, 1 GiB deep_copy, best of 10)\n",
                  device_name().c_str(), ExecSpace::name(), gbs);
      if (!json_path.empty()) {
        const nlohmann::json j{{"device", device_name()}, {"commit", kGitCommit}, {"copy_bandwidth_GBps", gbs}};
        std::ofstream(json_path) << j.dump(2) << "\n";
      }
    }
    Kokkos::finalize();
    return 0;
  }
  try {
    std::vector<SystemSpec> specs;
    PackingInfo info;
    if (!read_path.empty()) {
      if (systems != 1) throw std::invalid_argument("--read-data gives one system; leave --systems at 1");
      specs.push_back(read_data(read_path, info, n_mobile));
    } else {
      for (int s = 0; s < systems; ++s) specs.push_back(make_system(n_mobile, gap, layers, seed + s, info));
    }
    const index_t n_floor = info.floor;
    const index_t n_total = static_cast<index_t>(specs.size() * specs[0].particles.size());

    Material m;
    m.youngs_modulus = 5e7;
    m.poisson_ratio = 0.4;
    m.restitution = 0.8;
    m.friction = 0.5;
    EngineConfig cfg;
    cfg.dt = dt;
    cfg.skin = skin;
    cfg.force_scheme = scheme == "auto" ? ForceScheme::automatic : force_scheme_of(scheme);
    cfg.synchronised = !unsynchronised;
    const auto t_setup = Clock::now();

    std::printf("segforce_bench  commit %s  version %s  backend %s\n", kGitCommit, kVersion, kBackend);
    std::printf("device: %s  exec space %s  concurrency %d  precision fp64\n", device_name().c_str(),
                ExecSpace::name(), ExecSpace::concurrency());
    std::printf("load average at start: %s\n", loadavg().c_str());
    std::printf("systems %d x (%d mobile + %d floor) = %d particles; box %.4f x %.4f m", systems, n_mobile, n_floor,
                n_total, info.L, info.L);
    if (read_path.empty())
      std::printf(" (%d FCC cells, %d layers)\n", info.cells, info.layers);
    else
      std::printf(" (from %s)\n", read_path.c_str());
    std::printf("force scheme: %s\n", scheme.c_str());
    std::printf("dt %.3g s  skin %.3g m%s  velocity split %s\n", cfg.dt, cfg.skin > 0 ? cfg.skin : 0.1 * kD,
                cfg.skin > 0 ? "" : " (engine default: 0.2 x median radius)",
                cfg.synchronised ? "synchronised (Vyas et al.)" : "unsynchronised (LIGGGHTS)");

    // Settling, in a separate engine with the settling material (frictionless and strongly
    // damped by default, which gives an isostatic packing of ~6 contacts per sphere):
    //   1. boost x g until the lattice has collapsed and the bed is at rest,
    //   2. 1 g until at rest again (elastic unloading),
    // each ending once the mean kinetic energy of a mobile sphere is below that of 1 mm/s
    // (checked every 100 steps, capped at --settle steps per stage). The state then moves into
    // the benchmark engine with the paper material (springs start at zero), which runs
    // --relax steps at 1 g; statics of a frictionless packing hold with friction as well.
    if (settle < 0) settle = 20000;
    const bool trace = std::getenv("SEGFORCE_BENCH_TRACE") != nullptr;
    const double ke_rest = 0.5 * kRho * (M_PI / 6) * kD * kD * kD * rest_speed * rest_speed;  // J per sphere
    const double n_mob_all = static_cast<double>(n_mobile) * systems;
    long settle_steps = 0;
    auto kinetic = [&](const Engine& en) {
      double ke = 0;
      for (const Diagnostics& d : en.diagnostics()) ke += d.kinetic_translational + d.kinetic_rotational;
      return ke;
    };
    auto report = [&](const Engine& en, const char* what) {
      if (!trace) return;
      const auto d = en.diagnostics();
      std::printf("  settle %-8s step %6ld KE/sphere %.3g J contact pairs %.0f max overlap %.3g\n", what,
                  en.step_count(), kinetic(en) / n_mob_all, d[0].contacts, d[0].max_overlap_ratio);
    };
    // Stage 1, collapse: gravity boost x g, until the kinetic energy has peaked and fallen below
    // 5 % of the peak. Stage 2, rest: 1 g with a global drag of time constant tau (about the
    // period of the bed's slowest elastic mode over 10), until the rms speed is below rest_speed.
    // Each stage is capped at `settle` steps.
    auto stage = [&](Engine& en, const char* what, double g, double tau) {
      set_gravity(en, g);
      const double factor = tau > 0 ? std::exp(-en.config().dt / tau) : 1.0;
      long k = 0;
      double peak = 0;
      while (k < settle) {
        for (int q = 0; q < 100; ++q) {
          en.step();
          if (tau > 0) scale_velocities(en, factor);
        }
        k += 100;
        const double ke = kinetic(en) / n_mob_all;
        peak = std::max(peak, ke);
        if (k % 1000 == 0) report(en, what);
        if (tau > 0 ? ke < ke_rest : (ke < 0.05 * peak && peak > 100 * ke_rest)) break;
      }
      report(en, what);
      en.check(en.diagnostics());
      settle_steps += k;
      return k;
    };
    std::unique_ptr<Engine> owner;
    long steps_compact = 0, steps_unload = 0;
    if (!read_path.empty()) {
      owner = std::make_unique<Engine>(cfg, MaterialTable({m}), specs);
      relax = 0;
    } else {
      Material ms = m;
      ms.friction = settle_friction;
      ms.restitution = settle_restitution;
      EngineConfig cs = cfg;
      cs.dt = settle_dt;
      cs.synchronised = true;  // the same packing whatever the timed split (--unsynchronised)
      Engine pre(cs, MaterialTable({ms}), specs);
      steps_compact = stage(pre, "collapse", boost * kG, 0.0);
      steps_unload = stage(pre, "rest", kG, drag_tau);
      quench(pre);
      specs = respec(pre, specs);
    }
    owner = std::make_unique<Engine>(cfg, MaterialTable({m}), specs);
    set_gravity(*owner, kG);
    owner->run(relax);
    settle_steps += relax;
    report(*owner, "relax");
    Engine& e = *owner;
    const double t_settle = seconds_since(t_setup);
    const PackingStats ps = analyse(e, info.L);
    if (read_path.empty())
      std::printf("settled in %ld steps: %ld at %.0f g and %ld at 1 g (friction %.2f, restitution %.2f), then %ld with"
                  " the paper material; %.1f s\n",
                  settle_steps, steps_compact, boost, steps_unload, settle_friction, settle_restitution, relax, t_settle);
    std::printf("packing: bed height %.2f d  phi (middle half) %.3f  contacts/particle %.2f (middle half %.2f)"
                "  max overlap %.2f %% r  KE %.3g J\n",
                ps.bed_height / kD, ps.phi_bulk, ps.coordination, ps.coordination_bulk, 100 * ps.max_overlap,
                ps.kinetic);
    if (ps.coordination < 5 || ps.coordination > 7)
      std::printf("WARNING: contacts/particle %.2f outside [5, 7]; more --settle steps or another --gap\n",
                  ps.coordination);
    if (!data_path.empty()) {
      write_data(e, data_path, info.L, ps.bed_height + 6 * kD);
      std::printf("wrote %s (system 0, %d atoms)\n", data_path.c_str(), n_mobile + n_floor);
    }

    e.run(warmup);
    const RunTimes rt = timed_loop(e, steps, diag_every);
    const double rate = static_cast<double>(n_total) * steps / rt.wall;
    const double bytes_pp = static_cast<double>(e.device_bytes()) / n_total;
    std::printf("timed: %ld steps after %ld warm-up, wall %.3f s, %.3f ms/step, %ld rebuilds; process CPU time %.3f s"
                " (%.0f %% of wall x threads)\n",
                steps, warmup, rt.wall, 1e3 * rt.wall / steps, rt.rebuilds, rt.cpu,
                100 * rt.cpu / (rt.wall * ExecSpace::concurrency()));
    std::printf("particle-steps/s: %.4g  (%.4g per thread)\n", rate, rate / ExecSpace::concurrency());
    std::printf("device memory: %.1f MB, %.0f B/particle, neighbour slots/particle %.2f\n", e.device_bytes() / 1e6,
                bytes_pp, static_cast<double>(e.neighbors().slots) / n_total);

    nlohmann::json phases = nlohmann::json::object();
    nlohmann::json labels = nlohmann::json::object();
    double phase_wall = 0;
    if (!no_phases) {
      PhaseTimer timer;
      g_timer = &timer;
      install_phase_callbacks();
      const RunTimes pt = timed_loop(e, steps, diag_every);
      remove_phase_callbacks();
      g_timer = nullptr;
      timer.t[PH_DIAG] += pt.diag;
      phase_wall = pt.wall;
      double sum = 0;
      for (double v : timer.t) sum += v;
      std::printf("phases (second pass of %ld steps, fenced per kernel: wall %.3f s, %.3f ms/step, %ld rebuilds):\n",
                  steps, pt.wall, 1e3 * pt.wall / steps, pt.rebuilds);
      for (int p = 0; p < PH_COUNT; ++p) {
        std::printf("  %-16s %9.4f ms/step  %5.1f %%\n", kPhaseName[p], 1e3 * timer.t[p] / steps,
                    100 * timer.t[p] / pt.wall);
        phases[kPhaseName[p]] = timer.t[p] / steps;
      }
      std::printf("  %-16s %9.4f ms/step  %5.1f %%\n", "host/untimed", 1e3 * (pt.wall - sum) / steps,
                  100 * (pt.wall - sum) / pt.wall);
      phases["host/untimed"] = (pt.wall - sum) / steps;
      for (const auto& kv : timer.by_label) labels[kv.first] = kv.second / steps;
    }

    if (!json_path.empty()) {
      char host[256] = {0};
      gethostname(host, sizeof host - 1);
      nlohmann::json j;
      j["code"] = "segforce";
      j["commit"] = kGitCommit;
      j["version"] = kVersion;
      j["backend"] = kBackend;
      j["exec_space"] = ExecSpace::name();
      j["concurrency"] = ExecSpace::concurrency();
      j["device"] = device_name();
      j["cpu_model"] = cpu_model();
      j["host"] = host;
      j["load_average_end"] = loadavg();
      j["precision"] = "fp64";
      j["case"] = "packing";
      j["systems"] = systems;
      j["n_mobile_per_system"] = n_mobile;
      j["n_floor_per_system"] = n_floor;
      j["n_total"] = n_total;
      j["box_m"] = {info.L, info.L};
      j["dt_s"] = e.config().dt;
      j["force_scheme"] = force_scheme_name(e.force_scheme());
      j["synchronised"] = e.config().synchronised;
      j["skin_m"] = e.config().skin;
      j["read_data"] = read_path;
      j["settle_steps"] = settle_steps;
      j["settle_restitution"] = settle_restitution;
      j["settle_friction"] = settle_friction;
      j["settle_boost_g"] = boost;
      j["warmup_steps"] = warmup;
      j["steps"] = steps;
      j["diag_every"] = diag_every;
      j["phi_bulk"] = ps.phi_bulk;
      j["contacts_per_particle"] = ps.coordination;
      j["contacts_per_particle_bulk"] = ps.coordination_bulk;
      j["max_overlap_ratio"] = ps.max_overlap;
      j["wall_s"] = rt.wall;
      j["s_per_step"] = rt.wall / steps;
      j["cpu_s"] = rt.cpu;
      j["rebuilds"] = rt.rebuilds;
      j["particle_steps_per_s"] = rate;
      j["device_bytes"] = e.device_bytes();
      j["bytes_per_particle"] = bytes_pp;
      j["neighbor_slots_per_particle"] = static_cast<double>(e.neighbors().slots) / n_total;
      if (!no_phases) {
        j["phase_pass_wall_s"] = phase_wall;
        j["phase_s_per_step"] = phases;
        j["kernel_s_per_step"] = labels;
      }
      std::ofstream out(json_path);
      out << j.dump(2) << "\n";
      std::printf("wrote %s\n", json_path.c_str());
    }
  } catch (const std::exception& ex) {
    std::fprintf(stderr, "segforce_bench: %s\n", ex.what());
    rc = 1;
  }
  Kokkos::finalize();
  return rc;
}
