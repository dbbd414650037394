#include "tools/launch.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <iterator>
#include <thread>

#include "common/error.h"

namespace d3vo {
namespace {

// The workers' pids, for the signal handler (async-signal-safe: a fixed array and kill()).
constexpr int kMaxWorkers = 1024;
pid_t g_workers[kMaxWorkers];
volatile sig_atomic_t g_worker_count = 0;
volatile sig_atomic_t g_signal = 0;

void Forward(int signal) {
  g_signal = signal;
  for (int i = 0; i < g_worker_count; ++i) {
    if (g_workers[i] > 0) ::kill(g_workers[i], signal);
  }
}

// A TCP port free on the loopback address now (the kernel's choice).
int FreePort() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  D3VO_CHECK_AS(IoError, fd >= 0, "cannot open a socket to find a free port: " << std::strerror(errno));
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  address.sin_port = 0;
  socklen_t length = sizeof(address);
  const bool ok = ::bind(fd, reinterpret_cast<sockaddr*>(&address), sizeof(address)) == 0 &&
                  ::getsockname(fd, reinterpret_cast<sockaddr*>(&address), &length) == 0;
  const int error = errno;
  ::close(fd);
  D3VO_CHECK_AS(IoError, ok, "cannot find a free port on 127.0.0.1: " << std::strerror(error));
  return ntohs(address.sin_port);
}

std::vector<std::string> OwnCommandLine() {
  std::ifstream file("/proc/self/cmdline", std::ios::binary);
  const std::string all((std::istreambuf_iterator<char>(file)), std::istreambuf_iterator<char>());
  std::vector<std::string> args;
  std::string arg;
  for (char c : all) {
    if (c == '\0') {
      args.push_back(arg);
      arg.clear();
    } else {
      arg += c;
    }
  }
  D3VO_CHECK_AS(IoError, !args.empty(), "cannot read this process's command line (/proc/self/cmdline)");
  return args;
}

std::string Ended(int status) {
  if (WIFSIGNALED(status)) {
    const int s = WTERMSIG(status);
    return "was killed by signal " + std::to_string(s) + " (" + strsignal(s) + ")";
  }
  return "exited with status " + std::to_string(WEXITSTATUS(status));
}

int ExitCode(int status) { return WIFSIGNALED(status) ? 128 + WTERMSIG(status) : WEXITSTATUS(status); }

}  // namespace

std::vector<std::string> WorkerCommandLine(const std::vector<std::string>& own, int rank, int world_size, int port,
                                           int threads) {
  std::vector<std::string> args;
  for (size_t i = 0; i < own.size(); ++i) {
    if (own[i] == "--nproc") {
      ++i;  // And its value.
      continue;
    }
    if (own[i].rfind("--nproc=", 0) == 0) continue;
    args.push_back(own[i]);
  }
  for (const std::string& flag : {std::string("--rank"), std::string("--world-size"), std::string("--master-addr"),
                                  std::string("--master-port")}) {
    D3VO_CHECK_AS(ConfigError, std::find(args.begin(), args.end(), flag) == args.end(),
                  "--nproc starts the ranks itself; leave out " << flag);
  }
  const std::vector<std::string> extra = {"--rank",        std::to_string(rank), "--world-size",
                                          std::to_string(world_size), "--master-addr", "127.0.0.1",
                                          "--master-port", std::to_string(port)};
  args.insert(args.end(), extra.begin(), extra.end());
  if (threads > 0) {
    args.push_back("--threads");
    args.push_back(std::to_string(threads));
  }
  return args;
}

int LaunchLocalRanks(const LaunchOptions& options) {
  const int n = options.processes;
  D3VO_CHECK_AS(ConfigError, n >= 1 && n <= kMaxWorkers, "--nproc " << n << ": expected 1-" << kMaxWorkers);
  const int cores = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  const int threads = options.threads_given ? 0 : std::max(1, cores / n);
  const int port = FreePort();
  std::error_code ec;
  const std::string self = std::filesystem::read_symlink("/proc/self/exe", ec).string();
  D3VO_CHECK_AS(IoError, !ec, "cannot find this executable (/proc/self/exe): " << ec.message());
  const std::vector<std::string> own = OwnCommandLine();
  std::cerr << "train: starting " << n << " ranks on this machine (rendezvous 127.0.0.1:" << port << ", "
            << (threads > 0 ? std::to_string(threads) : std::string("--threads as given")) << " threads each)\n";

  struct sigaction forward {};
  forward.sa_handler = Forward;
  sigemptyset(&forward.sa_mask);
  struct sigaction old_int {}, old_term {};
  sigaction(SIGINT, &forward, &old_int);
  sigaction(SIGTERM, &forward, &old_term);

  std::vector<pid_t> pids;
  for (int r = 0; r < n; ++r) {
    const std::vector<std::string> args = WorkerCommandLine(own, r, n, port, threads);
    std::vector<char*> argv;
    for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    const std::string local = "LOCAL_RANK=" + std::to_string(r);
    std::cout.flush();
    std::cerr.flush();
    const pid_t pid = ::fork();
    if (pid == 0) {
      // Its own process group: a Ctrl-C in the terminal reaches the launcher, which passes it on once.
      ::setpgid(0, 0);
      ::putenv(const_cast<char*>(local.c_str()));
      ::execv(self.c_str(), argv.data());
      ::_exit(127);
    }
    if (pid < 0) {
      Forward(SIGTERM);
      D3VO_THROW(IoError, "cannot start rank " << r << ": " << std::strerror(errno));
    }
    pids.push_back(pid);
    g_workers[r] = pid;
    g_worker_count = r + 1;
  }

  std::vector<int> status(static_cast<size_t>(n), -1);
  int running = n, first_failed = -1;
  std::chrono::steady_clock::time_point deadline{};
  while (running > 0) {
    int s = 0;
    const pid_t pid = ::waitpid(-1, &s, first_failed >= 0 ? WNOHANG : 0);
    if (pid > 0) {
      const auto it = std::find(pids.begin(), pids.end(), pid);
      if (it == pids.end()) continue;
      const int r = static_cast<int>(it - pids.begin());
      status[static_cast<size_t>(r)] = s;
      g_workers[r] = 0;
      --running;
      const bool failed = !(WIFEXITED(s) && WEXITSTATUS(s) == 0);
      if (failed && first_failed < 0) {
        first_failed = r;
        if (g_signal == 0) {
          std::cerr << "train: rank " << r << " (pid " << pid << ") " << Ended(s) << "; the other ranks stop too\n";
        }
        deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(static_cast<long>(options.grace_s * 1e3));
      }
      continue;
    }
    if (pid < 0 && errno == EINTR) continue;
    if (pid < 0) break;
    // WNOHANG after a failure: the others get until the deadline to stop on their own.
    if (std::chrono::steady_clock::now() > deadline) {
      for (int r = 0; r < n; ++r) {
        if (g_workers[r] > 0) {
          std::cerr << "train: rank " << r << " did not stop within " << options.grace_s << " s; killing it\n";
          ::kill(g_workers[r], SIGKILL);
        }
      }
      deadline = std::chrono::steady_clock::now() + std::chrono::hours(1);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  sigaction(SIGINT, &old_int, nullptr);
  sigaction(SIGTERM, &old_term, nullptr);
  g_worker_count = 0;
  if (first_failed < 0) return 0;
  const int rank0 = status[0];
  if (rank0 != -1 && ExitCode(rank0) != 0) return ExitCode(rank0);
  return ExitCode(status[static_cast<size_t>(first_failed)]);
}

}  // namespace d3vo
