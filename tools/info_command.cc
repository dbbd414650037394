// `d3vo info DATASET`: what a reader sees in a dataset folder (layout, frames, rig, ground truth).
#include <filesystem>
#include <iomanip>
#include <iostream>

#include "common/dataset.h"
#include "common/files.h"
#include "common/logging.h"
#include "tools/command.h"

namespace d3vo {
namespace {

struct InfoOptions {
  DatasetLayout layout = DatasetLayout::kAuto;
  bool read_images = false;     // Decode every image (finds corrupt files; slow on long sequences).
  template <class V>
  void VisitFields(V& v) {
    v("layout", layout);
    v("read_images", read_images);
  }
  void Check(const std::string& prefix) const {
  }
};

double PathLength(const Trajectory& trajectory) {
  double length = 0;
  for (size_t i = 1; i < trajectory.size(); ++i) {
    length += (trajectory[i].world_from_cam.translation() - trajectory[i - 1].world_from_cam.translation()).norm();
  }
  return length;
}

Json Describe(const StereoDataset& dataset) {
  const StereoRig rig = dataset.Rig();
  const PinholeCamera& cam = rig.left();
  size_t right_images = 0;
  for (size_t i = 0; i < dataset.NumFrames(); ++i) right_images += dataset.HasImage(i, Side::kRight) ? 1 : 0;
  const size_t n = dataset.NumFrames();
  const double duration = dataset.Timestamp(n - 1) - dataset.Timestamp(0);
  Json info{{"layout", dataset.layout()},
            {"root", dataset.root()},
            {"frames", n},
            {"right_images", right_images},
            {"first_timestamp", dataset.Timestamp(0)},
            {"duration_s", duration},
            {"rate_hz", n > 1 && duration > 0 ? (n - 1) / duration : 0.0},
            {"camera",
             {{"width", cam.width()},
              {"height", cam.height()},
              {"fx", cam.fx()},
              {"fy", cam.fy()},
              {"cx", cam.cx()},
              {"cy", cam.cy()}}},
            {"baseline_m", rig.baseline()}};
  const std::optional<Trajectory> gt = dataset.GroundTruth();
  if (gt) {
    info["ground_truth"] = {{"poses", gt->size()}, {"path_length_m", PathLength(*gt)}};
  } else {
    info["ground_truth"] = nullptr;
  }
  info["synthetic_ground_truth"] = SyntheticGroundTruth::ExistsIn(dataset.root());
  return info;
}

void PrintSummary(const Json& info) {
  const Json& cam = info["camera"];
  std::cout << std::fixed << std::setprecision(3) << "layout         " << info["layout"].get<std::string>() << "\n"
            << "folder         " << info["root"].get<std::string>() << "\n"
            << "frames         " << info["frames"] << " (" << info["right_images"] << " with a right image), "
            << info["duration_s"].get<double>() << " s at " << std::setprecision(1) << info["rate_hz"].get<double>()
            << " Hz\n"
            << std::setprecision(3) << "camera         " << cam["width"] << "x" << cam["height"] << "  fx "
            << cam["fx"].get<double>() << "  fy " << cam["fy"].get<double>() << "  cx " << cam["cx"].get<double>()
            << "  cy " << cam["cy"].get<double>() << " (rectified)\n"
            << std::setprecision(4) << "baseline       " << info["baseline_m"].get<double>() << " m\n";
  if (info["ground_truth"].is_null()) {
    std::cout << "ground truth   none\n";
  } else {
    std::cout << "ground truth   " << info["ground_truth"]["poses"] << " poses, path " << std::setprecision(2)
              << info["ground_truth"]["path_length_m"].get<double>() << " m"
              << (info["synthetic_ground_truth"].get<bool>() ? " (synthetic, with depth maps)" : "") << "\n";
  }
}

}  // namespace

Command InfoCommand() {
  struct Flags {
    std::string dataset;
    std::string layout;
    bool read_images = false;
  };
  auto state = std::make_shared<Flags>();
  Command command;
  command.name = "info";
  command.summary = "Describe a dataset folder (layout, frames, stereo rig, ground truth)";
  command.add_flags = [state](CLI::App* app) {
    app->add_option("dataset", state->dataset, "Dataset folder (KITTI raw drive, KITTI odometry sequence, EuRoC)")
        ->required();
    app->add_option("--layout", state->layout, "auto|kitti-raw|kitti-odometry|euroc (default: auto)");
    app->add_flag("--read-images", state->read_images, "Decode every image to find unreadable files");
  };
  command.run = [state](const CommonFlags& flags) -> int {
    RefuseUnusedFlags(flags, "info", false, false);
    std::vector<std::string> overrides;
    if (!state->layout.empty()) overrides.push_back(Override("layout", state->layout));
    if (state->read_images) overrides.push_back(Override("read_images", true));
    const InfoOptions options = ResolveCommandOptions<InfoOptions>(flags, overrides);
    if (PrintOptions(flags, OptionsToJson(options))) return 0;
    if (!flags.out.empty()) PrepareOutputFolder(flags);

    const std::unique_ptr<StereoDataset> dataset = OpenDataset(state->dataset, options.layout);
    if (options.read_images) {
      ProgressBar bar("reading images", static_cast<long>(dataset->NumFrames()));
      for (size_t i = 0; i < dataset->NumFrames(); ++i) {
        dataset->ReadGrey(i, Side::kLeft);
        if (dataset->HasImage(i, Side::kRight)) dataset->ReadGrey(i, Side::kRight);
        bar.Advance();
      }
    }
    const Json info = Describe(*dataset);
    PrintSummary(info);
    if (!flags.out.empty()) {
      WriteResolvedConfig(flags, "info", OptionsToJson(options));
      WriteFileAtomically((std::filesystem::path(flags.out) / "info.json").string(), DumpJson(info, 2) + "\n");
    }
    return 0;
  };
  return command;
}

}  // namespace d3vo
