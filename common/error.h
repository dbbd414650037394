// Exceptions thrown by d3vo libraries, and a CHECK macro that stays on in release builds.
//
// Library code throws; only `main` turns an exception into an exit code. Every message says
// what went wrong, where (file, line, key, frame index) and what was expected, e.g.
//   [common/kitti_odometry.cc:88] calib.txt line 2: row 'P1' has 11 numbers, expected 12 (file /data/00/calib.txt)
#pragma once

#include <sstream>
#include <stdexcept>
#include <string>

namespace d3vo {

// Base of every d3vo error.
class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// An option or config file is wrong: unknown key, wrong type, value out of range.
class ConfigError : public Error {
 public:
  using Error::Error;
};

// A file or folder cannot be read or written.
class IoError : public Error {
 public:
  using Error::Error;
};

// A calibration file is malformed or physically impossible (fx <= 0, missing row, ...).
class CalibrationError : public Error {
 public:
  using Error::Error;
};

// Input data is inconsistent: non-increasing timestamps, wrong image size, bad line in a file.
class DataError : public Error {
 public:
  using Error::Error;
};

// An internal invariant failed (a bug, not a user error).
class InternalError : public Error {
 public:
  using Error::Error;
};

// A command or feature that is not built yet.
class NotImplementedError : public Error {
 public:
  using Error::Error;
};

// The run was stopped by SIGINT or SIGTERM after writing what it had (exit code 128 + signal).
class InterruptedError : public Error {
 public:
  InterruptedError(const std::string& message, int signal) : Error(message), signal_(signal) {}
  int signal() const { return signal_; }

 private:
  int signal_;
};

// The message of a d3vo error without its leading "[file:line] " (for wrapping it in another
// message that carries its own location).
std::string WithoutLocation(const std::exception& error);

namespace internal {
// "[common/foo.cc:12] " with the path shortened to the project-relative part.
std::string SourceLocation(const char* file, int line);
}  // namespace internal

}  // namespace d3vo

// Throws `ErrorType` with a streamed message prefixed by the source location:
//   D3VO_THROW(d3vo::IoError, "cannot open " << path);
#define D3VO_THROW(ErrorType, message)                                                     \
  do {                                                                                     \
    std::ostringstream d3vo_throw_stream_;                                                 \
    d3vo_throw_stream_ << ::d3vo::internal::SourceLocation(__FILE__, __LINE__) << message; \
    throw ErrorType(d3vo_throw_stream_.str());                                             \
  } while (false)

// Throws `ErrorType` when `condition` is false. Stays on in release builds.
#define D3VO_CHECK_AS(ErrorType, condition, message)  \
  do {                                                \
    if (!(condition)) D3VO_THROW(ErrorType, message); \
  } while (false)

// An internal invariant: throws InternalError naming the failed condition.
#define D3VO_CHECK(condition, message) \
  D3VO_CHECK_AS(::d3vo::InternalError, condition, "check failed: " #condition ": " << message)
