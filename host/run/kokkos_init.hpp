#pragma once
// Kokkos start-up settings that compile on Kokkos 3.4 (InitArguments) and on 3.7 and newer
// (InitializationSettings; InitArguments was removed in 4.x).
#include <Kokkos_Core.hpp>

#include <type_traits>

namespace segforce {

// Whether the default execution space runs on the host (OpenMP, Serial): a campaign's worker
// processes then share the CPU cores instead of having one device each.
inline constexpr bool host_backend() {
  return std::is_same<Kokkos::DefaultExecutionSpace::memory_space, Kokkos::HostSpace>::value;
}

// Devices this process may use, without initialising Kokkos (the parent of a campaign's worker
// processes must not hold a device itself): the CUDA or HIP runtime's count, which follows
// CUDA_VISIBLE_DEVICES / HIP_VISIBLE_DEVICES (Kokkos device ids index these); 1 on a host backend.
inline int visible_device_count() {
#if defined(KOKKOS_ENABLE_CUDA)
  int n = 0;
  return cudaGetDeviceCount(&n) == cudaSuccess ? n : 0;
#elif defined(KOKKOS_ENABLE_HIP)
  int n = 0;
  return hipGetDeviceCount(&n) == hipSuccess ? n : 0;
#else
  return 1;
#endif
}

// threads <= 0: the backend's default; device_id < 0: the default device (one process per GPU
// passes its own, e.g. --device-id 1).
inline auto kokkos_settings(int threads, int device_id = -1) {
#if KOKKOS_VERSION >= 30700
  Kokkos::InitializationSettings s;
  if (threads > 0) s.set_num_threads(threads);
  if (device_id >= 0) s.set_device_id(device_id);
#else
  Kokkos::InitArguments s;
  if (threads > 0) s.num_threads = threads;
  if (device_id >= 0) s.device_id = device_id;
#endif
  return s;
}

}  // namespace segforce
