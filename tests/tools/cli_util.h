// Helpers for the end-to-end tests of the d3vo binary (D3VO_BINARY): run it and collect its output,
// start it in the background to send it signals, and look at the files it wrote.
#pragma once

#include <signal.h>
#include <sys/types.h>

#include <ctime>
#include <map>
#include <string>

#include "tests/test_util.h"

namespace d3vo::testing {

struct RunResult {
  int exit_code = -1;  // -1 when it did not exit normally.
  std::string output;  // stdout and stderr together.
};

// Runs `d3vo ARGS` (a shell word list) to completion; `shell_prefix`, when given, runs first in the
// same shell (limits such as "ulimit -v 4000000;").
RunResult RunD3vo(const std::string& args, const std::string& shell_prefix = "");

// `d3vo ARGS` started in the background, its output going to a file.
class BackgroundD3vo {
 public:
  BackgroundD3vo(const std::string& args, const std::string& log_path);
  ~BackgroundD3vo();  // Kills it if it still runs.
  BackgroundD3vo(const BackgroundD3vo&) = delete;
  BackgroundD3vo& operator=(const BackgroundD3vo&) = delete;

  // Waits (up to `timeout_s`) until `predicate()` holds; false when the process ended first or the
  // time ran out.
  template <class Predicate>
  bool WaitUntil(Predicate predicate, double timeout_s = 120.0);
  void Signal(int signal) const;
  // Waits for the end; the exit code, or 128 + signal when a signal ended it.
  RunResult Wait();
  bool Running();

 private:
  pid_t pid_ = -1;
  int status_ = -1;
  std::string log_path_;
};

// Renders a small clean road drive (160x96, KITTI odometry layout, `frames` frames) into
// dir/data with `d3vo synth` (a gtest assertion when that fails).
void RenderTinyDrive(const TempDir& dir, int frames);

// Lines of a text file that are not blank (0 when it does not exist).
size_t CountLinesIn(const std::string& path);
// Every regular file under `root` with its bytes, keyed by relative path.
std::map<std::string, std::string> FilesUnder(const std::string& root);

template <class Predicate>
bool BackgroundD3vo::WaitUntil(Predicate predicate, double timeout_s) {
  for (double waited = 0; waited < timeout_s; waited += 0.005) {
    if (predicate()) return true;
    if (!Running()) return predicate();
    struct timespec pause {
      0, 5000000
    };
    nanosleep(&pause, nullptr);
  }
  return false;
}

}  // namespace d3vo::testing
