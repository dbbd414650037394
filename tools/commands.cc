// The command table, and the commands that are not built yet.
#include <filesystem>
#include <iostream>
#include <memory>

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
  auto frames = std::make_shared<int>(100);
  Command command;
  command.name = "demo";
  command.summary = "Run the whole pipeline on a built-in synthetic scene";
  command.add_flags = [frames](CLI::App* app) {
    app->add_option("--frames", *frames, "Frames of the synthetic road sequence")->default_val(100);
  };
  command.run = [frames](const CommonFlags& flags) -> int {
    ResolveCommandOptions<NoOptions>(flags);
    // The demo replaces what an earlier demo (or synth run) left in its folder; any other non-empty
    // folder still needs --force.
    CommonFlags demo = flags;
    if (demo.out.empty()) demo.out = "runs/demo";
    std::error_code ec;
    demo.force = flags.force || std::filesystem::is_regular_file(std::filesystem::path(demo.out) / "manifest.json", ec);
    demo.sets.clear();
    SynthFlags synth;
    synth.frames = *frames;
    std::cout << "d3vo demo, step 1: render the synthetic default (road scene, KITTI raw layout, mild phenomena)\n";
    const int code = RunSynth(demo, synth);
    if (code != 0) return code;
    std::cout << "\nd3vo demo: rendered " << *frames << " stereo frames with exact depth, poses and exposures into "
              << demo.out << " (see " << demo.out << "/manifest.json and " << demo.out
              << "/preview/).\nThe next steps (train -> vo -> eval-odom -> report) join the demo as those commands "
                 "are built;\nthe Status section of README.md lists what works. Try:\n"
              << "  d3vo info " << demo.out << "/2020_06_16/2020_06_16_drive_0001_sync\n"
              << "  d3vo synth --scene room --variant difficult --frames 200 --out runs/room\n"
              << "  d3vo eval-odom --est EST.txt --gt GT.txt --out runs/eval\n";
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
