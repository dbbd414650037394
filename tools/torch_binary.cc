#include "tools/torch_binary.h"

#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <string>
#include <vector>

#include "common/error.h"

namespace d3vo {
namespace {

std::vector<char*>& CommandLine() {
  static std::vector<char*> args;
  return args;
}

}  // namespace

void RememberCommandLine(int argc, char** argv) { CommandLine().assign(argv, argv + argc); }

bool NeedsTorch(int argc, char** argv) {
  if (argc < 2) return false;
  const std::string command = argv[1];
  if (command == "train" || command == "export" || command == "infer" || command == "eval-depth" || command == "demo" ||
      command == "bench") {
    return true;
  }
  for (int i = 2; i < argc; ++i) {
    const std::string a = argv[i];
    const std::string next = i + 1 < argc ? argv[i + 1] : "";
    if (a == "--model" || a.rfind("--model=", 0) == 0) return true;
    if (a == "--device" && !next.empty() && next != "cpu") return true;
    if (a.rfind("--device=", 0) == 0 && a != "--device=cpu") return true;
  }
  return false;
}

void RunInTorchBinary() {
  std::error_code ec;
  const std::filesystem::path self = std::filesystem::read_symlink("/proc/self/exe", ec);
  D3VO_CHECK_AS(IoError, !ec, "cannot find this executable's folder (/proc/self/exe): " << ec.message());
  const std::filesystem::path torch = self.parent_path() / "d3vo-torch";
  D3VO_CHECK_AS(NotImplementedError, ::access(torch.c_str(), X_OK) == 0,
                "this command needs libtorch, which runs in " << torch.string()
                                                              << ", and that file is missing: build it "
                                                                 "(cmake --build build builds both)");
  std::vector<char*> args = CommandLine();
  D3VO_CHECK_AS(InternalError, !args.empty(), "RunInTorchBinary before RememberCommandLine");
  args.push_back(nullptr);
  std::cout.flush();
  std::cerr.flush();
  std::fflush(nullptr);
  ::execv(torch.c_str(), args.data());
  D3VO_THROW(IoError, "cannot start " << torch.string() << ": " << std::strerror(errno));
}

}  // namespace d3vo
