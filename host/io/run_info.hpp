#pragma once
// The facts every segforce file carries about the program and the machine that wrote it (the
// run metadata of docs/output-format.md): version, commit, backend, device, threads, host.
#include "host/io/h5.hpp"

#include <ctime>
#include <string>

namespace segforce {

// The compute device: the GPU's name on CUDA and HIP, the CPU model otherwise.
std::string device_name();
// A time as UTC ISO 8601 (2025-01-31T12:00:00Z), and the current one.
std::string utc_text(std::time_t t);
std::string utc_now();

// Writes format, format_version, job and the program/machine facts as root attributes, and
// status = "running". `format` names the file kind ("segforce-result", "segforce-checkpoint",
// "segforce-snapshot").
void write_run_info(H5Output& out, const std::string& format, const std::string& job);

}  // namespace segforce
