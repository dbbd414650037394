// SIGINT / SIGTERM for long commands: the first signal asks the running command to stop at a safe
// point, write what it has computed and exit with 128 + signal; a second one ends the process at
// once (the default action is restored when the first arrives).
#pragma once

#include <string>

namespace d3vo {

// Installs the handlers (idempotent).
void InstallInterruptHandler();
// A line written to stderr the moment the first signal arrives (from the handler itself, so that a
// user who pressed Ctrl-C during a long step learns at once what the command is waiting for).
// "" (the default) writes nothing. Longer texts are cut at 511 bytes.
void SetInterruptNotice(const std::string& text);
// 0, or the number of the signal that asked to stop.
int PendingInterrupt();
// Throws InterruptedError("<what>: stopped by SIGINT") when a signal arrived.
void ThrowIfInterrupted(const std::string& what);
// "SIGINT" | "SIGTERM" | "signal N".
std::string SignalName(int signal);
// For tests: forgets a pending signal.
void ClearInterrupt();

}  // namespace d3vo
