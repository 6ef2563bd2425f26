#include "host/run/kernel_profile.hpp"

#include "host/io/format.hpp"

#include <Kokkos_Core.hpp>

#include <algorithm>
#include <stdexcept>

namespace segforce {
namespace {

using Clock = std::chrono::steady_clock;

double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// The state the callbacks see (plain function pointers carry no object).
struct Live {
  std::map<std::string, ProfileEntry> kernels, regions;
  ProfileEntry copies;
  // The same per outermost open region (a run's phases): kernels by label, and the copies.
  std::map<std::string, std::map<std::string, ProfileEntry>> kernels_in;
  std::map<std::string, ProfileEntry> copies_in;
  Clock::time_point start, kernel_t0, copy_t0;
  std::string kernel_label;
  std::vector<std::pair<std::string, Clock::time_point>> open_regions;
  int in_copy = 0;    // Kokkos may run a deep copy as a kernel of its own: counted as the copy
  bool in_kernel = false;
};
Live* g_live = nullptr;

void begin_kernel(const char* name, const std::uint32_t, std::uint64_t*) {
  if (!g_live || g_live->in_copy) return;
  Kokkos::fence();
  g_live->kernel_label = name;
  g_live->in_kernel = true;
  g_live->kernel_t0 = Clock::now();
}
void end_kernel(std::uint64_t) {
  if (!g_live || g_live->in_copy || !g_live->in_kernel) return;
  Kokkos::fence();
  const double s = since(g_live->kernel_t0);
  ProfileEntry& e = g_live->kernels[g_live->kernel_label];
  e.seconds += s;
  ++e.count;
  if (!g_live->open_regions.empty()) {
    ProfileEntry& r = g_live->kernels_in[g_live->open_regions.front().first][g_live->kernel_label];
    r.seconds += s;
    ++r.count;
  }
  g_live->in_kernel = false;
}
void begin_copy(Kokkos::Tools::SpaceHandle, const char*, const void*, Kokkos::Tools::SpaceHandle, const char*,
                const void*, std::uint64_t bytes) {
  if (!g_live) return;
  if (g_live->in_copy++ == 0) {
    Kokkos::fence();
    g_live->copies.bytes += double(bytes);
    g_live->copy_t0 = Clock::now();
  }
}
void end_copy() {
  if (!g_live || g_live->in_copy == 0) return;
  if (--g_live->in_copy == 0) {
    Kokkos::fence();
    const double s = since(g_live->copy_t0);
    g_live->copies.seconds += s;
    ++g_live->copies.count;
    if (!g_live->open_regions.empty()) {
      ProfileEntry& r = g_live->copies_in[g_live->open_regions.front().first];
      r.seconds += s;
      ++r.count;
    }
  }
}
void push_region(const char* name) {
  if (!g_live) return;
  Kokkos::fence();
  g_live->open_regions.emplace_back(name, Clock::now());
}
void pop_region() {
  if (!g_live || g_live->open_regions.empty()) return;
  Kokkos::fence();
  const auto [name, t0] = g_live->open_regions.back();
  g_live->open_regions.pop_back();
  ProfileEntry& e = g_live->regions[name];
  e.seconds += since(t0);
  ++e.count;
}

void install(bool on) {
  namespace T = Kokkos::Tools::Experimental;
  T::set_begin_parallel_for_callback(on ? begin_kernel : nullptr);
  T::set_end_parallel_for_callback(on ? end_kernel : nullptr);
  T::set_begin_parallel_reduce_callback(on ? begin_kernel : nullptr);
  T::set_end_parallel_reduce_callback(on ? end_kernel : nullptr);
  T::set_begin_parallel_scan_callback(on ? begin_kernel : nullptr);
  T::set_end_parallel_scan_callback(on ? end_kernel : nullptr);
  T::set_begin_deep_copy_callback(on ? begin_copy : nullptr);
  T::set_end_deep_copy_callback(on ? end_copy : nullptr);
  T::set_push_region_callback(on ? push_region : nullptr);
  T::set_pop_region_callback(on ? pop_region : nullptr);
}

}  // namespace

KernelProfile::KernelProfile() {
  if (g_live) throw std::logic_error("KernelProfile: one profile at a time");
  g_live = new Live;
  g_live->start = Clock::now();
  install(true);
}

KernelProfile::~KernelProfile() {
  install(false);
  delete g_live;
  g_live = nullptr;
}

const std::map<std::string, ProfileEntry>& KernelProfile::kernels() const { return g_live->kernels; }
const std::map<std::string, ProfileEntry>& KernelProfile::regions() const { return g_live->regions; }
const ProfileEntry& KernelProfile::copies() const { return g_live->copies; }
std::map<std::string, ProfileEntry> KernelProfile::kernels_within(const std::string& region) const {
  const auto it = g_live->kernels_in.find(region);
  return it == g_live->kernels_in.end() ? std::map<std::string, ProfileEntry>{} : it->second;
}
double KernelProfile::wall_seconds() const { return since(g_live->start); }

namespace {

// Entries by time, longest first, and their total time.
std::vector<std::pair<std::string, ProfileEntry>> by_time(const std::map<std::string, ProfileEntry>& m) {
  std::vector<std::pair<std::string, ProfileEntry>> v(m.begin(), m.end());
  std::sort(v.begin(), v.end(), [](const auto& a, const auto& b) { return a.second.seconds > b.second.seconds; });
  return v;
}
double total_seconds(const std::vector<std::pair<std::string, ProfileEntry>>& v) {
  double sum = 0;
  for (const auto& e : v) sum += e.second.seconds;
  return sum;
}
double percent(double s, double span) { return span > 0 ? 100 * s / span : 0.0; }
// A row of launches: count, seconds, % of `span`, us per launch.
std::string entry_row(const std::string& name, const ProfileEntry& e, double span) {
  return format("  %-48s %10ld %11.4f %7.2f %11.2f", name.c_str(), e.count, e.seconds, percent(e.seconds, span),
                e.count ? 1e6 * e.seconds / e.count : 0.0);
}
// A row of a total: seconds and % of `span`.
std::string total_row(const char* label, double seconds, double span) {
  return format("  %-48s %10s %11.4f %7.2f\n", label, "", seconds, percent(seconds, span));
}

}  // namespace

std::string KernelProfile::report(std::size_t rows, double phase_share) const {
  const double wall = wall_seconds();
  const auto k = by_time(g_live->kernels);
  const double in_kernels = total_seconds(k);
  std::string out = format("profile (fenced; %.3f s of wall time)\n", wall);
  out += format("  %-48s %10s %11s %7s %11s\n", "kernel", "launches", "seconds", "% wall", "us/launch");
  ProfileEntry rest;
  for (std::size_t i = 0; i < k.size(); ++i) {
    const ProfileEntry& e = k[i].second;
    if (i < rows) {
      out += entry_row(k[i].first, e, wall) + "\n";
    } else {
      rest.count += e.count;
      rest.seconds += e.seconds;
    }
  }
  if (rest.count)
    out += format("  %-48s %10ld %11.4f %7.2f\n", format("(%zu more kernels)", k.size() - rows).c_str(), rest.count,
                  rest.seconds, percent(rest.seconds, wall));
  const ProfileEntry& c = g_live->copies;
  out += entry_row("deep copies", c, wall) + format("  (%.3g MB)\n", c.bytes / 1e6);
  out += total_row("kernels, all", in_kernels, wall);
  out += total_row("outside kernels and copies (host)", wall - in_kernels - c.seconds, wall);
  for (const auto& [name, e] : g_live->regions)
    out += entry_row("region " + name, e, wall) + "  (inclusive)\n";
  // Each outermost region that holds phase_share of the wall or more (a run's phases) on its
  // own: its kernels, in % of the region's time.
  for (const auto& [name, ks] : g_live->kernels_in) {
    const auto reg = g_live->regions.find(name);
    if (reg == g_live->regions.end() || reg->second.seconds < phase_share * wall) continue;
    const double span = reg->second.seconds;
    const auto v = by_time(ks);
    const double sum = total_seconds(v);
    const auto cp = g_live->copies_in.find(name);
    const double copy_s = cp == g_live->copies_in.end() ? 0.0 : cp->second.seconds;
    out += format("within region %s (%.3f s):\n", name.c_str(), span);
    for (std::size_t i = 0; i < std::min<std::size_t>(v.size(), 12); ++i)
      out += entry_row(v[i].first, v[i].second, span) + "\n";
    out += total_row("kernels, all", sum, span);
    out += total_row("deep copies", copy_s, span);
    out += total_row("outside kernels and copies (host)", span - sum - copy_s, span);
  }
  return out;
}

ProfileRegion::ProfileRegion(const char* name) { Kokkos::Profiling::pushRegion(name); }
ProfileRegion::~ProfileRegion() { Kokkos::Profiling::popRegion(); }

}  // namespace segforce
