#include "tests/tools/cli_util.h"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cstdio>
#include <ctime>
#include <filesystem>

#include "common/files.h"

namespace d3vo::testing {
namespace fs = std::filesystem;

void RenderTinyDrive(const TempDir& dir, int frames) {
  const RunResult r = RunD3vo("synth --layout kitti-odometry --phenomena none --frames " + std::to_string(frames) +
                              " --set width=160 --set height=96 --set velodyne=false --out " + dir.File("data"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
}

RunResult RunD3vo(const std::string& args, const std::string& shell_prefix) {
  const std::string command = shell_prefix + " " + std::string(D3VO_BINARY) + " " + args + " 2>&1";
  FILE* pipe = popen(command.c_str(), "r");
  RunResult result;
  if (!pipe) return result;
  std::array<char, 4096> buffer;
  size_t n;
  while ((n = fread(buffer.data(), 1, buffer.size(), pipe)) > 0) result.output.append(buffer.data(), n);
  const int status = pclose(pipe);
  result.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return result;
}

BackgroundD3vo::BackgroundD3vo(const std::string& args, const std::string& log_path) : log_path_(log_path) {
  const std::string command = "exec " + std::string(D3VO_BINARY) + " " + args + " > '" + log_path + "' 2>&1";
  pid_ = fork();
  if (pid_ == 0) {
    execl("/bin/sh", "sh", "-c", command.c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
}

BackgroundD3vo::~BackgroundD3vo() {
  if (Running()) {
    kill(pid_, SIGKILL);
    Wait();
  }
}

bool BackgroundD3vo::Running() {
  if (pid_ <= 0 || status_ != -1) return false;
  int status = 0;
  if (waitpid(pid_, &status, WNOHANG) == pid_) {
    status_ = status;
    return false;
  }
  return true;
}

void BackgroundD3vo::Signal(int signal) const {
  if (pid_ > 0) kill(pid_, signal);
}

RunResult BackgroundD3vo::Wait() {
  if (status_ == -1 && pid_ > 0) waitpid(pid_, &status_, 0);
  RunResult result;
  if (WIFEXITED(status_)) result.exit_code = WEXITSTATUS(status_);
  if (WIFSIGNALED(status_)) result.exit_code = 128 + WTERMSIG(status_);
  std::error_code ec;
  if (fs::is_regular_file(log_path_, ec)) result.output = ReadTextFile(log_path_);
  return result;
}

size_t CountLinesIn(const std::string& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) return 0;
  size_t n = 0;
  for (const TextLine& line : ReadTextLines(path)) n += !Trim(line.text).empty();
  return n;
}

std::map<std::string, std::string> FilesUnder(const std::string& root) {
  std::map<std::string, std::string> files;
  for (const auto& entry : fs::recursive_directory_iterator(root)) {
    if (entry.is_regular_file()) {
      files[fs::relative(entry.path(), root).generic_string()] = ReadTextFile(entry.path().string());
    }
  }
  return files;
}

}  // namespace d3vo::testing
