#include "host/io/run_info.hpp"

#include "kernels/types.hpp"
#include "segforce/version.hpp"

#if defined(KOKKOS_ENABLE_CUDA)
#include <cuda_runtime.h>
#elif defined(KOKKOS_ENABLE_HIP)
#include <hip/hip_runtime.h>
#endif

#include <ctime>
#include <fstream>

#include <unistd.h>

namespace segforce {

namespace {
constexpr int kFormatVersion = 1;  // docs/output-format.md; raise on incompatible changes

#if !defined(KOKKOS_ENABLE_CUDA) && !defined(KOKKOS_ENABLE_HIP)
std::string cpu_model() {
  std::ifstream in("/proc/cpuinfo");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("model name", 0) == 0) {
      const auto colon = line.find(':');
      if (colon != std::string::npos) return line.substr(line.find_first_not_of(" \t", colon + 1));
    }
  return "unknown CPU";
}
#endif
}  // namespace

std::string device_name() {
#if defined(KOKKOS_ENABLE_CUDA)
  int dev = 0;
  cudaDeviceProp p;
  if (cudaGetDevice(&dev) == cudaSuccess && cudaGetDeviceProperties(&p, dev) == cudaSuccess)
    return std::string(p.name) + " (CUDA device " + std::to_string(dev) + ")";
  return "CUDA device";
#elif defined(KOKKOS_ENABLE_HIP)
  int dev = 0;
  hipDeviceProp_t p;
  if (hipGetDevice(&dev) == hipSuccess && hipGetDeviceProperties(&p, dev) == hipSuccess)
    return std::string(p.name) + " (HIP device " + std::to_string(dev) + ")";
  return "HIP device";
#else
  return cpu_model();
#endif
}

std::string utc_now() { return utc_text(std::time(nullptr)); }

std::string utc_text(std::time_t t) {
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

void write_run_info(H5Output& out, const std::string& format, const std::string& job) {
  char host[256] = {0};
  if (gethostname(host, sizeof host - 1) != 0) host[0] = '\0';
  out.attr("/", "format", format);
  out.attr("/", "format_version", static_cast<double>(kFormatVersion));
  out.attr("/", "job", job);
  out.attr("/", "segforce_version", kVersion);
  out.attr("/", "git_commit", kGitCommit);
  out.attr("/", "backend", ExecSpace::name());
  out.attr("/", "device", device_name());
  out.attr("/", "threads", static_cast<double>(concurrency()));
  out.attr("/", "host", host);
  out.attr("/", "started", utc_now());
  out.attr("/", "status", "running");
}

}  // namespace segforce
