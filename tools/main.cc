// The `d3vo` binary: one subcommand per job. Library code throws; this file alone picks exit codes:
//   0 success, 1 internal error, 2 usage or config error, 3 bad input data (missing/corrupt file,
//   malformed calibration, inconsistent data), 4 a part not in this build, 5 the run finished but failed
//   (vo: most frames lost), 128 + N stopped by signal N
//   (SIGINT 130, SIGTERM 143) after writing what it had.

#include <iostream>

#include "common/error.h"
#include "common/logging.h"
#include "common/malloc_tuning.h"
#include "tools/command.h"
#ifdef D3VO_LITE
#include "tools/torch_binary.h"
#else
#include "infer/torch_runtime.h"
#endif

namespace {

constexpr int kExitInternal = 1;
constexpr int kExitUsage = 2;
constexpr int kExitInput = 3;
constexpr int kExitNotBuilt = 4;

std::string CommandList(const std::vector<d3vo::Command>& commands) {
  std::string list;
  for (const d3vo::Command& c : commands)
    list += "  " + c.name + std::string(12 - std::min<size_t>(11, c.name.size()), ' ') + c.summary + "\n";
  return list;
}

}  // namespace

int main(int argc, char** argv) {
#ifdef D3VO_LITE
  // What needs libtorch runs in d3vo-torch (tools/torch_binary.h), before anything else happens here.
  d3vo::RememberCommandLine(argc, argv);
  if (d3vo::NeedsTorch(argc, argv)) {
    try {
      d3vo::RunInTorchBinary();
    } catch (const d3vo::NotImplementedError& e) {
      std::cerr << "d3vo " << argv[1] << ": " << e.what() << "\n";
      return kExitNotBuilt;
    } catch (const std::exception& e) {
      std::cerr << "d3vo " << argv[1] << ": " << e.what() << "\n";
      return kExitInternal;
    }
  }
#endif
  d3vo::KeepLargeAllocationsMapped();

  const std::vector<d3vo::Command> commands = d3vo::AllCommands();
  CLI::App app(
      "d3vo: self-supervised deep depth, pose and uncertainty for monocular visual odometry.\n"
      "Run 'd3vo COMMAND --help' for the flags of a command.",
      "d3vo");
  app.require_subcommand(1, 1);
  app.footer(
      "Exit codes: 0 ok, 1 internal error, 2 usage/config error, 3 bad input data, 4 not in this build, 5 run failed (vo: "
      "most frames lost), 130/143 stopped by "
      "SIGINT/SIGTERM.");
  d3vo::CommonFlags flags;
  std::vector<CLI::App*> subcommands;
  for (const d3vo::Command& command : commands) {
    CLI::App* sub = app.add_subcommand(command.name, command.summary);
    d3vo::AddCommonFlags(sub, &flags);
    if (command.add_flags) command.add_flags(sub);
    subcommands.push_back(sub);
  }

  const std::string first = argc >= 2 ? argv[1] : "";
  if (argc < 2) {
    std::cerr << app.help() << "\nCommands:\n" << CommandList(commands);
    return kExitUsage;
  }
  if (!first.empty() && first[0] != '-') {
    bool known = false;
    for (const d3vo::Command& c : commands) known = known || c.name == first;
    if (!known) {
      std::cerr << "d3vo: unknown command '" << first << "'. Commands:\n" << CommandList(commands);
      return kExitUsage;
    }
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    std::cerr << "d3vo " << first << ": " << e.what() << "\n";
    for (CLI::App* sub : subcommands) {
      if (sub->get_name() == first) std::cerr << "\n" << sub->help();
    }
    return kExitUsage;
  }

  size_t chosen = 0;
  for (size_t i = 0; i < subcommands.size(); ++i) {
    if (subcommands[i]->parsed()) chosen = i;
  }
  const d3vo::Command& command = commands[chosen];
  flags.seed_given = subcommands[chosen]->get_option("--seed")->count() > 0;
  flags.threads_given = subcommands[chosen]->get_option("--threads")->count() > 0;
  if (flags.verbose) d3vo::SetLogLevel(d3vo::LogLevel::kDebug);
  // A user's error is said without the source location; --verbose (and an internal error) keep it.
  const auto Message = [&](const std::exception& e) { return flags.verbose ? std::string(e.what()) : d3vo::WithoutLocation(e); };
  try {
#ifndef D3VO_LITE
    d3vo::ConfigureTorchThreads(flags.threads);
    d3vo::RequireDevice(flags.device);
#endif
    return command.run(flags);
  } catch (const d3vo::InterruptedError& e) {
    std::string message = d3vo::WithoutLocation(e);
    const std::string own = command.name + ": ";  // Said once.
    if (message.compare(0, own.size(), own) == 0) message = message.substr(own.size());
    std::cerr << "d3vo " << command.name << ": " << message << "\n";
    return 128 + e.signal();
  } catch (const d3vo::ConfigError& e) {
    std::cerr << "d3vo " << command.name << ": config error: " << Message(e) << "\n";
    return kExitUsage;
  } catch (const d3vo::NotImplementedError& e) {
    std::cerr << "d3vo " << command.name << ": " << Message(e) << "\n";
    return kExitNotBuilt;
  } catch (const d3vo::IoError& e) {
    std::cerr << "d3vo " << command.name << ": input/output error: " << Message(e) << "\n";
    return kExitInput;
  } catch (const d3vo::CalibrationError& e) {
    std::cerr << "d3vo " << command.name << ": calibration error: " << Message(e) << "\n";
    return kExitInput;
  } catch (const d3vo::DataError& e) {
    std::cerr << "d3vo " << command.name << ": data error: " << Message(e) << "\n";
    return kExitInput;
  } catch (const std::exception& e) {
    std::cerr << "d3vo " << command.name << ": internal error: " << e.what() << "\n";
    return kExitInternal;
  }
}
