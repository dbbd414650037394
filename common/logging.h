// Minimal levelled logging to stderr, and a progress bar with rate and ETA for long loops.
//
//   D3VO_LOG(Info) << "read " << n << " frames";
//   ProgressBar bar("synth", num_frames);
//   for (...) { ...; bar.Advance(); }
#pragma once

#include <chrono>
#include <cstdio>
#include <sstream>
#include <string>

namespace d3vo {

enum class LogLevel { kDebug = 0, kInfo = 1, kWarning = 2, kError = 3, kSilent = 4 };

// Messages below this level are dropped. Default kInfo; `--verbose` sets kDebug.
void SetLogLevel(LogLevel level);
LogLevel GetLogLevel();

// Parses "debug|info|warning|error|silent"; throws ConfigError otherwise.
LogLevel ParseLogLevel(const std::string& name);

namespace internal {
// Collects one message and writes it, with level and time, when destroyed.
class LogMessage {
 public:
  LogMessage(LogLevel level, const char* file, int line);
  ~LogMessage();
  std::ostream& stream() { return stream_; }

 private:
  LogLevel level_;
  std::ostringstream stream_;
};

// Swallows a message below the current level without formatting it.
struct LogVoidify {
  void operator&(std::ostream&) {}
};
}  // namespace internal

// A progress bar on stderr: "name [####......] 45/100 12.3/s ETA 0:04".
// On a terminal it redraws one line at most 10 times a second; otherwise (logs, CI) it prints a
// line every `log_interval_s` seconds. Silent when the log level is above kInfo.
class ProgressBar {
 public:
  ProgressBar(std::string name, long total, double log_interval_s = 10.0);
  ~ProgressBar();  // Finishes the line if Finish() was not called.
  ProgressBar(const ProgressBar&) = delete;
  ProgressBar& operator=(const ProgressBar&) = delete;

  void Advance(long steps = 1);
  // Sets an extra text shown after the ETA (e.g. the current loss).
  void SetStatus(std::string status) { status_ = std::move(status); }
  void Finish();

  long done() const { return done_; }
  // The line that would be printed now (exposed for tests).
  std::string Render() const;

 private:
  using Clock = std::chrono::steady_clock;
  void Print(bool final_line);

  std::string name_;
  long total_;
  long done_ = 0;
  double log_interval_s_;
  std::string status_;
  Clock::time_point start_;
  Clock::time_point last_print_;
  bool is_tty_;
  bool finished_ = false;
};

// Formats seconds as "m:ss" or "h:mm:ss".
std::string FormatDuration(double seconds);

}  // namespace d3vo

#define D3VO_LOG(severity)                                \
  (::d3vo::LogLevel::k##severity < ::d3vo::GetLogLevel()) \
      ? (void)0                                           \
      : ::d3vo::internal::LogVoidify() &                  \
            ::d3vo::internal::LogMessage(::d3vo::LogLevel::k##severity, __FILE__, __LINE__).stream()
