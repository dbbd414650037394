#include "common/logging.h"

#include <unistd.h>

#include <atomic>
#include <cmath>
#include <ctime>
#include <iomanip>
#include <iostream>
#include <mutex>

#include "common/error.h"

namespace d3vo {
namespace {
std::atomic<int> g_level{static_cast<int>(LogLevel::kInfo)};
std::mutex g_stderr_mutex;

const char* LevelName(LogLevel level) {
  switch (level) {
    case LogLevel::kDebug:
      return "debug";
    case LogLevel::kInfo:
      return "info";
    case LogLevel::kWarning:
      return "warning";
    case LogLevel::kError:
      return "error";
    default:
      return "";
  }
}
}  // namespace

void SetLogLevel(LogLevel level) { g_level = static_cast<int>(level); }
LogLevel GetLogLevel() { return static_cast<LogLevel>(g_level.load()); }

LogLevel ParseLogLevel(const std::string& name) {
  if (name == "debug") return LogLevel::kDebug;
  if (name == "info") return LogLevel::kInfo;
  if (name == "warning") return LogLevel::kWarning;
  if (name == "error") return LogLevel::kError;
  if (name == "silent") return LogLevel::kSilent;
  D3VO_THROW(ConfigError, "unknown log level '" << name << "', expected debug|info|warning|error|silent");
}

namespace internal {
LogMessage::LogMessage(LogLevel level, const char* file, int line) : level_(level) {
  const std::time_t now = std::time(nullptr);
  std::tm local{};
  localtime_r(&now, &local);
  stream_ << std::put_time(&local, "%H:%M:%S") << ' ' << LevelName(level) << ": ";
  if (level == LogLevel::kDebug) stream_ << SourceLocation(file, line);
}

LogMessage::~LogMessage() {
  std::lock_guard<std::mutex> lock(g_stderr_mutex);
  std::cerr << stream_.str() << '\n';
  if (level_ >= LogLevel::kWarning) std::cerr.flush();
}
}  // namespace internal

std::string FormatDuration(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return "?";
  long s = std::lround(seconds);
  std::ostringstream out;
  const long hours = s / 3600;
  s %= 3600;
  if (hours > 0) out << hours << ':' << std::setw(2) << std::setfill('0');
  out << s / 60 << ':' << std::setw(2) << std::setfill('0') << s % 60;
  return out.str();
}

ProgressBar::ProgressBar(std::string name, long total, double log_interval_s)
    : name_(std::move(name)),
      total_(total),
      log_interval_s_(log_interval_s),
      start_(Clock::now()),
      last_print_(start_),
      is_tty_(isatty(STDERR_FILENO) != 0) {}

ProgressBar::~ProgressBar() {
  if (!finished_) Finish();
}

void ProgressBar::Advance(long steps) {
  done_ += steps;
  const double since_print = std::chrono::duration<double>(Clock::now() - last_print_).count();
  if (since_print >= (is_tty_ ? 0.1 : log_interval_s_)) Print(false);
}

void ProgressBar::Finish() {
  if (finished_) return;
  finished_ = true;
  Print(true);
}

std::string ProgressBar::Render() const {
  const double elapsed = std::chrono::duration<double>(Clock::now() - start_).count();
  const double rate = elapsed > 0 ? done_ / elapsed : 0.0;
  std::ostringstream out;
  out << name_ << ' ';
  if (total_ > 0) {
    constexpr int kWidth = 24;
    const double fraction = std::min(1.0, static_cast<double>(done_) / total_);
    const int filled = static_cast<int>(fraction * kWidth);
    out << '[' << std::string(filled, '#') << std::string(kWidth - filled, '.') << "] " << done_ << '/' << total_;
  } else {
    out << done_;
  }
  out << ' ' << std::fixed << std::setprecision(rate < 10 ? 2 : 1) << rate << "/s";
  if (total_ > 0 && done_ < total_) {
    out << " ETA " << (rate > 0 ? FormatDuration((total_ - done_) / rate) : std::string("?"));
  } else {
    out << " in " << FormatDuration(elapsed);
  }
  if (!status_.empty()) out << "  " << status_;
  return out.str();
}

void ProgressBar::Print(bool final_line) {
  last_print_ = Clock::now();
  if (GetLogLevel() > LogLevel::kInfo) return;
  std::lock_guard<std::mutex> lock(g_stderr_mutex);
  if (is_tty_) {
    std::cerr << '\r' << Render() << "\033[K" << (final_line ? "\n" : "") << std::flush;
  } else {
    std::cerr << Render() << '\n' << std::flush;
  }
}

}  // namespace d3vo
