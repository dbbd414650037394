// The command table and running a command line in-process.
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <memory>

#include "common/error.h"
#include "common/trajectory.h"
#include "tools/command.h"
#include "tools/odometry_metrics.h"
#include "tools/torch_binary.h"

namespace d3vo {

#ifdef D3VO_LITE
// The libtorch commands, as this binary lists them: main hands their command lines to d3vo-torch
// before parsing (tools/torch_binary.h); should one get here, it goes there too.
Command InTorchBinary(const std::string& name, const std::string& summary) {
  Command command;
  command.name = name;
  command.summary = summary;
  command.add_flags = [](CLI::App* app) { app->allow_extras(); };
  command.run = [](const CommonFlags&) -> int { RunInTorchBinary(); };
  return command;
}
Command TrainCommand() { return InTorchBinary("train", kTrainSummary); }
Command ExportCommand() { return InTorchBinary("export", kExportSummary); }
Command InferCommand() { return InTorchBinary("infer", kInferSummary); }
Command EvalDepthCommand() { return InTorchBinary("eval-depth", kEvalDepthSummary); }
Command DemoCommand() { return InTorchBinary("demo", kDemoSummary); }
Command BenchCommand() { return InTorchBinary("bench", kBenchSummary); }
#endif

std::vector<Command> AllCommands() {
  return {
      SynthCommand(),    TrainCommand(),  ExportCommand(), InferCommand(), EvalDepthCommand(), VoCommand(),
      EvalOdomCommand(), ReportCommand(), DemoCommand(),   BenchCommand(), InfoCommand(),
  };
}

int RunCommandLine(const std::vector<std::string>& args) {
  D3VO_CHECK_AS(InternalError, !args.empty(), "RunCommandLine without a command");
  for (const Command& command : AllCommands()) {
    if (command.name != args[0]) continue;
    CLI::App app(command.summary, "d3vo " + command.name);
    CommonFlags flags;
    AddCommonFlags(&app, &flags);
    if (command.add_flags) command.add_flags(&app);
    std::vector<std::string> reversed(args.rbegin(), args.rend() - 1);  // CLI11 takes them last first.
    try {
      app.parse(reversed);
    } catch (const CLI::ParseError& e) {
      D3VO_THROW(ConfigError, "d3vo " << command.name << ": " << e.what());
    }
    flags.seed_given = app.get_option("--seed")->count() > 0;
    flags.threads_given = app.get_option("--threads")->count() > 0;
    return command.run(flags);
  }
  D3VO_THROW(InternalError, "no command '" << args[0] << "' in this build");
}

}  // namespace d3vo
