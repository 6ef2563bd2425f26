#include "host/run/stop.hpp"

#include <csignal>

namespace segforce {

namespace {
// Process-wide by nature: a signal handler can reach nothing else. Only ever written with one
// store (by the handler or request_stop) and read by the time loop.
volatile std::sig_atomic_t g_stop = 0;

extern "C" void on_stop_signal(int sig) { g_stop = sig; }
}  // namespace

void install_stop_handlers() {
  struct sigaction sa {};
  sa.sa_handler = on_stop_signal;
  sigemptyset(&sa.sa_mask);
  sa.sa_flags = SA_RESETHAND;  // a second signal takes the default action: the process ends
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
}

bool stop_requested() { return g_stop != 0; }
int stop_signal() { return g_stop > 0 ? static_cast<int>(g_stop) : 0; }
void request_stop() { g_stop = -1; }
void clear_stop_request() { g_stop = 0; }

}  // namespace segforce
