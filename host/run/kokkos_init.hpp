#pragma once
// Kokkos start-up settings that compile on Kokkos 3.4 (InitArguments) and on 3.7 and newer
// (InitializationSettings; InitArguments was removed in 4.x).
#include <Kokkos_Core.hpp>

namespace segforce {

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
