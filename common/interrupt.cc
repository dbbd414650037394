#include "common/interrupt.h"

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cstring>
#include <csignal>

#include "common/error.h"

namespace d3vo {
namespace {

std::atomic<int> pending_signal{0};
static_assert(std::atomic<int>::is_always_lock_free, "the signal handler needs a lock-free flag");
// The notice and its length; the handler reads them (write(2) is async-signal-safe).
char notice[512];
std::atomic<size_t> notice_length{0};

extern "C" void OnInterrupt(int signal) {
  pending_signal.store(signal);
  const size_t n = notice_length.load();
  if (n > 0) {
    const ssize_t ignored = ::write(STDERR_FILENO, notice, n);
    (void)ignored;
  }
}

}  // namespace

void InstallInterruptHandler() {
  struct sigaction action {};
  action.sa_handler = OnInterrupt;
  sigemptyset(&action.sa_mask);
  action.sa_flags = SA_RESETHAND;  // A second signal takes the default action: the process ends.
  sigaction(SIGINT, &action, nullptr);
  sigaction(SIGTERM, &action, nullptr);
}

void SetInterruptNotice(const std::string& text) {
  notice_length.store(0);
  const size_t n = std::min(text.size(), sizeof(notice) - 1);
  std::memcpy(notice, text.data(), n);
  notice_length.store(n);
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
