// The command table, and the commands that are not built yet.
#include <iostream>

#include "common/error.h"
#include "tools/command.h"

namespace d3vo {
namespace {

// Options of a command that has none yet: any config key is unknown.
struct NoOptions {
  template <class V>
  void VisitFields(V&) {}
  void Check(const std::string&) const {}
};

Command NotBuilt(const std::string& name, const std::string& summary) {
  Command command;
  command.name = name;
  command.summary = summary + " (not built yet)";
  command.run = [name](const CommonFlags& flags) -> int {
    ResolveCommandOptions<NoOptions>(flags);  // Still reject bad --config / --set input.
    D3VO_THROW(NotImplementedError, "'d3vo " << name << "' is not built yet in this version of d3vo "
                                             << "(see the Status section of README.md)");
  };
  return command;
}

Command DemoCommand() {
  Command command;
  command.name = "demo";
  command.summary = "Run the whole pipeline on a built-in synthetic scene";
  command.run = [](const CommonFlags& flags) -> int {
    ResolveCommandOptions<NoOptions>(flags);
    std::cout << "d3vo demo: the end-to-end demo (render -> train -> vo -> eval-odom -> report) is not yet\n"
                 "available in this version; the Status section of README.md lists what is built.\n"
                 "What works today:\n"
                 "  d3vo info DATASET                 describe a KITTI raw / KITTI odometry / EuRoC folder\n"
                 "  d3vo eval-odom --est E --gt G     KITTI t_rel/r_rel, ATE, RPE, plots\n";
    return 0;
  };
  return command;
}

}  // namespace

std::vector<Command> AllCommands() {
  return {
      SynthCommand(),
      NotBuilt("train", "Train DepthNet and PoseNet on stereo video"),
      NotBuilt("export", "Export a checkpoint as a model file"),
      NotBuilt("infer", "Predict depth and uncertainty maps for images"),
      NotBuilt("eval-depth", "Evaluate predicted depth against ground truth"),
      NotBuilt("vo", "Run monocular visual odometry with a model"),
      EvalOdomCommand(),
      NotBuilt("report", "Write an HTML report with plots"),
      DemoCommand(),
      NotBuilt("bench", "Run the benchmarks"),
      InfoCommand(),
  };
}

}  // namespace d3vo
