// The command table, and the commands that are not built yet.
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
namespace {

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
    app->add_option("--frames", *frames, "Frames of the synthetic road sequence (at least 3)")
        ->check(CLI::Range(3, 1000000))
        ->default_val(100);
  };
  command.run = [frames](const CommonFlags& flags) -> int {
    ResolveCommandOptions<NoOptions>(flags);
    // Like every command, the demo refuses a non-empty --out unless --force is given; its steps then
    // write into data/ and vo/ (with --force, replacing an earlier demo's).
    CommonFlags demo = flags;
    if (demo.out.empty()) demo.out = "runs/demo";
    PrepareOutputFolder(demo);
    demo.force = true;  // The steps' subfolders: the check above covered the demo's folder.
    demo.sets.clear();
    const std::string data = demo.out + "/data";
    const std::string drive = data + "/2020_06_16/2020_06_16_drive_0001_sync";
    std::cout << "d3vo demo, step 1 of 3: render the synthetic default (road scene, KITTI raw layout, mild "
                 "phenomena)\n";
    CommonFlags synth_flags = demo;
    synth_flags.out = data;
    SynthFlags synth;
    synth.frames = *frames;
    int code = RunSynth(synth_flags, synth);
    if (code != 0) return code;
    std::cout << "\nd3vo demo, step 2 of 3: monocular VO on the left images (point depth from the renderer's "
                 "ground truth, standing in for the network)\n";
    CommonFlags vo_flags = demo;
    vo_flags.threads_given = false;  // --threads is for the renderer.
    vo_flags.out = demo.out + "/vo";
    code = RunVo(vo_flags, drive, {"vo.window.depth_prior_sigma=0.02"});
    if (code != 0) return code;
    std::cout << "\nd3vo demo, step 3 of 3: evaluate against the ground truth\n";
    const PosePairs pairs = PairByIndex(ReadKittiTrajectory(vo_flags.out + "/poses.txt"),
                                        ReadKittiTrajectory(drive + "/ground_truth/poses_left.txt"), "vo", "truth");
    const double length = DistanceTravelled(pairs.ground_truth).back();
    const AteResult ate = EvaluateAte(pairs, Alignment::kSE3);
    const AteResult sim3 = EvaluateAte(pairs, Alignment::kSim3);
    const KittiResult kitti = EvaluateKitti(pairs);
    std::cout << std::fixed << std::setprecision(3) << "  path " << length << " m, ATE (SE3 alignment, no scale) "
              << ate.translation.rmse << " m = " << 100.0 * ate.translation.rmse / std::max(length, 1e-9)
              << "% of the path, scale error " << 100.0 * std::abs(1.0 - sim3.scale) << "%";
    if (kitti.valid()) std::cout << ", KITTI t_rel " << kitti.t_rel_percent << "%";
    std::cout << "\n\nd3vo demo: done. Outputs in " << demo.out << ": data/ (the rendered dataset, manifest.json, "
              << "preview/), vo/ (poses.txt, poses_tum.txt, frames.jsonl, points.ply).\n"
              << "Training and the report join the demo as they are built (README.md, Status). Try:\n"
              << "  d3vo eval-odom --est " << vo_flags.out << "/poses.txt --gt " << drive
              << "/ground_truth/poses_left.txt --out " << demo.out << "/eval\n"
              << "  d3vo synth --scene room --variant difficult --frames 200 --out runs/room\n";
    return 0;
  };
  return command;
}

}  // namespace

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
#endif

std::vector<Command> AllCommands() {
  return {
      SynthCommand(),
      TrainCommand(),
      ExportCommand(),
      InferCommand(),
      EvalDepthCommand(),
      VoCommand(),
      EvalOdomCommand(),
      NotBuilt("report", "Write an HTML report with plots"),
      DemoCommand(),
      NotBuilt("bench", "Run the benchmarks"),
      InfoCommand(),
  };
}

}  // namespace d3vo
