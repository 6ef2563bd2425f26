#pragma once
// `segforce --profile ...`: where a run's wall time goes, per kernel label, on any backend.
//
// Through the Kokkos Tools callbacks: every kernel launch and deep copy fences before and after,
// so that on a GPU each kernel's time is its own and not that of the queue in front of it. That
// serialises host and device, so a profiled run is slower than a plain one (the report says by
// how much the kernels and copies add up against the wall time; what is left is host work: the
// controllers, output, launch latency). Regions (Kokkos::Profiling::pushRegion) are timed
// inclusively, which shows e.g. what one neighbour rebuild costs as a whole.
//
// The callbacks are process-wide function pointers: one KernelProfile at a time.
#include <chrono>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace segforce {

struct ProfileEntry {
  long count = 0;
  double seconds = 0;
  double bytes = 0;  // deep copies only
};

class KernelProfile {
 public:
  KernelProfile();  // installs the callbacks; throws std::logic_error when one is live already
  ~KernelProfile();
  KernelProfile(const KernelProfile&) = delete;
  KernelProfile& operator=(const KernelProfile&) = delete;

  const std::map<std::string, ProfileEntry>& kernels() const;  // by kernel label
  const std::map<std::string, ProfileEntry>& regions() const;  // by region name, inclusive
  const ProfileEntry& copies() const;                         // every deep copy together
  // The kernels launched while `region` was the outermost open region (a run's phase), by label.
  std::map<std::string, ProfileEntry> kernels_within(const std::string& region) const;
  double wall_seconds() const;                                // since construction
  // The table: kernels by time (the first `rows`, then the rest summed), copies, regions,
  // and the wall time outside kernels and copies; then, for each outermost region holding
  // `phase_share` of the wall or more (a run's phases), its own kernels, copies and host time.
  std::string report(std::size_t rows = 25, double phase_share = 0.1) const;
};

// A named region for the profile (Kokkos::Profiling push/pop), closed on every way out of a scope.
struct ProfileRegion {
  explicit ProfileRegion(const char* name);
  ~ProfileRegion();
  ProfileRegion(const ProfileRegion&) = delete;
  ProfileRegion& operator=(const ProfileRegion&) = delete;
};

}  // namespace segforce
