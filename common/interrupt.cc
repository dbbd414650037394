#include "common/interrupt.h"

#include <atomic>
#include <csignal>

#include "common/error.h"

namespace d3vo {
namespace {

std::atomic<int> pending_signal{0};
static_assert(std::atomic<int>::is_always_lock_free, "the signal handler needs a lock-free flag");

extern "C" void OnInterrupt(int signal) { pending_signal.store(signal); }

}  // namespace

void InstallInterruptHandler() {
  struct sigaction action {};
  action.sa_handler = OnInterrupt;
  sigemptyset(&action.sa_mask);
  action.sa_flags = SA_RESETHAND;  // A second signal takes the default action: the process ends.
  sigaction(SIGINT, &action, nullptr);
  sigaction(SIGTERM, &action, nullptr);
}

int PendingInterrupt() { return pending_signal.load(); }

void ClearInterrupt() { pending_signal.store(0); }

std::string SignalName(int signal) {
  if (signal == SIGINT) return "SIGINT";
  if (signal == SIGTERM) return "SIGTERM";
  return "signal " + std::to_string(signal);
}

void ThrowIfInterrupted(const std::string& what) {
  const int signal = PendingInterrupt();
  if (signal != 0) throw InterruptedError(what + ": stopped by " + SignalName(signal), signal);
}

}  // namespace d3vo
