#pragma once
// Stopping a run cleanly. SIGINT and SIGTERM (Ctrl-C, a batch system's time limit) only set a
// flag, as a signal handler must; the time loops look at it after every step, write a
// checkpoint, mark the result file interrupted and throw RunInterrupted, which the command line
// turns into exit code kExitInterrupted. A second signal of the same kind ends the process at
// once (the handler is reset after the first), without a checkpoint.
#include <stdexcept>
#include <string>

namespace segforce {

constexpr int kExitInterrupted = 5;

struct RunInterrupted : std::runtime_error {
  RunInterrupted(const std::string& what, std::string checkpoint_path, double at)
      : std::runtime_error(what), checkpoint(std::move(checkpoint_path)), time(at) {}
  std::string checkpoint;  // where the run can be continued from
  double time = 0;         // s, the run's clock at the checkpoint
};

void install_stop_handlers();
bool stop_requested();
// The signal that asked for the stop (0: none, or asked by request_stop).
int stop_signal();
// For tests and embedding programs: ask for a stop as a signal would; clear it again.
void request_stop();
void clear_stop_request();

}  // namespace segforce
