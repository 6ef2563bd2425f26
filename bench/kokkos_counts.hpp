#pragma once
// Counts of what costs latency on a GPU whatever its size: kernel launches (parallel_for, _reduce,
// _scan, View initialisations included), View allocations and deep copies, through the Kokkos
// Tools callbacks (Kokkos >= 3.4). For the benches and tests that check how the work of a step
// scales with the number of systems, on any backend: the counts are the same on a CPU.
//
// On a host backend a host mirror of a host View is the View itself: the mirror allocations a GPU
// makes (create_mirror_view of a device View) do not show here, nor the copies of
// create_mirror_view_and_copy (which then returns the View without copying). Explicit deep_copy
// calls do show (Kokkos calls the callback before it looks whether source and destination are the
// same memory).
//
// The callbacks are process-wide: one KokkosCounter at a time (the constructor refuses a second).
#include <Kokkos_Core.hpp>

#include <cstdint>
#include <cstring>
#include <stdexcept>

namespace segforce {

struct KokkosCounts {
  long launches = 0, allocations = 0, deep_copies = 0;
  KokkosCounts operator-(const KokkosCounts& o) const {
    return {launches - o.launches, allocations - o.allocations, deep_copies - o.deep_copies};
  }
};

class KokkosCounter {
 public:
  KokkosCounter() {
    if (installed()) throw std::logic_error("KokkosCounter: one counter at a time");
    live() = {};
    install(true);
  }
  ~KokkosCounter() { install(false); }
  KokkosCounter(const KokkosCounter&) = delete;
  KokkosCounter& operator=(const KokkosCounter&) = delete;

  // Totals since the counter was made.
  KokkosCounts counts() const { return live(); }

 private:
  // Function-local statics: the callbacks are plain function pointers and see no object.
  static KokkosCounts& live() {
    static KokkosCounts c;
    return c;
  }
  static bool& installed() {
    static bool b = false;
    return b;
  }
  static void install(bool on) {
    namespace T = Kokkos::Tools::Experimental;
    T::set_begin_parallel_for_callback(on ? on_launch : nullptr);
    T::set_begin_parallel_reduce_callback(on ? on_launch : nullptr);
    T::set_begin_parallel_scan_callback(on ? on_launch : nullptr);
    T::set_allocate_data_callback(on ? on_allocate : nullptr);
    T::set_begin_deep_copy_callback(on ? on_deep_copy : nullptr);
    installed() = on;
  }
  // A host-to-host deep copy of more than 80 KB with more than one thread is a parallel_for of
  // Kokkos's own (Kokkos_HostSpace_deepcopy.cpp): the copy it belongs to is counted already, and
  // counting it as a launch too would make the launches of a host backend grow with the size.
  static void on_launch(const char* name, std::uint32_t, std::uint64_t*) {
    if (std::strncmp(name, "Kokkos::Impl::host_space_deepcopy", 33) != 0) ++live().launches;
  }
  static void on_allocate(Kokkos::Tools::SpaceHandle, const char*, const void*, std::uint64_t) {
    ++live().allocations;
  }
  static void on_deep_copy(Kokkos::Tools::SpaceHandle, const char*, const void*, Kokkos::Tools::SpaceHandle,
                           const char*, const void*, std::uint64_t) {
    ++live().deep_copies;
  }
};

}  // namespace segforce
