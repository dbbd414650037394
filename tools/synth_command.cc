// `d3vo synth`: renders a synthetic stereo video with exact ground truth in the KITTI raw, KITTI
// odometry or EuRoC layout (see tools/synth/ and docs/synth.md).
#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <filesystem>
#include <iomanip>
#include <mutex>
#include <sstream>
#include <thread>

#include "common/dataset.h"
#include "common/error.h"
#include "common/files.h"
#include "common/image_io.h"
#include "common/interrupt.h"
#include "common/logging.h"
#include "tools/command.h"
#include "common/colour_maps.h"
#include "tools/plot.h"
#include "tools/synth/layout_writer.h"
#include "tools/synth/sequence.h"

#ifndef D3VO_VERSION
#define D3VO_VERSION "unknown"
#endif

namespace d3vo {
namespace fs = std::filesystem;
namespace {

// Inverse depth as colours (near: yellow, far: dark purple; no depth: black).
// While `d3vo synth` writes, a marker in --out (and in the dataset folder, where the readers look)
// names the folders it writes; it is removed once the manifest is written. The readers refuse a
// dataset folder holding it ("incomplete render").
constexpr const char* kInProgressMarker = kRenderInProgressMarker;

// The paths (relative to --out) a record written by `d3vo synth` names: the manifest's "paths" or
// the marker's "paths".
std::vector<std::string> RecordedPaths(const Json& record) {
  std::vector<std::string> paths;
  if (!record.is_object() || !record.contains("paths") || !record["paths"].is_object()) return paths;
  for (const auto& [key, value] : record["paths"].items()) {
    if (value.is_string()) paths.push_back(value.get<std::string>());
  }
  return paths;
}

// With --force, what a previous `d3vo synth` run wrote into --out (named by its manifest, or by the
// marker of a run that never finished) is removed first, so that no frames of the old sequence stay
// behind. Only paths that resolve strictly inside --out are ever removed; nothing else is touched.
void RemovePreviousSynthOutput(const std::string& out) {
  std::vector<std::string> paths;
  for (const char* name : {"manifest.json", kInProgressMarker}) {
    const fs::path file = fs::path(out) / name;
    std::error_code ec;
    if (!fs::is_regular_file(file, ec)) continue;
    Json record;
    try {
      record = LoadJsonFile(file.string());
    } catch (const Error& e) {
      D3VO_LOG(Warning) << "ignoring unreadable " << file.string() << ": " << WithoutLocation(e);
      continue;
    }
    if (!record.contains("generator") || record["generator"] != "d3vo synth") continue;
    for (const std::string& p : RecordedPaths(record)) paths.push_back(p);
  }
  for (const std::string& rel : paths) {
    const fs::path target = fs::path(out) / rel;
    if (fs::path(rel).is_absolute() || !IsStrictlyInside(target.string(), out)) {
      D3VO_LOG(Warning) << "not removing '" << rel << "' named by the previous run: it is not strictly inside " << out;
      continue;
    }
    std::error_code ec;
    fs::remove_all(target, ec);  // A symlink is removed itself, never followed.
    D3VO_CHECK_AS(IoError, !ec, "cannot remove " << target.string() << " of the previous run: " << ec.message());
  }
  std::error_code ec;
  fs::remove(fs::path(out) / "manifest.json", ec);  // Never left beside a new, partial render.
}

std::string Relative(const std::string& path, const std::string& root) {
  return path.empty() ? std::string() : fs::path(path).lexically_relative(root).generic_string();
}

void WritePreviews(const LayoutWriter& writer, const std::vector<SyntheticFrame>& samples, const std::string& folder) {
  CreateDirectories(folder);
  for (const SyntheticFrame& f : samples) {
    std::ostringstream name;
    name << std::setw(6) << std::setfill('0') << f.index;
    const std::string frame_path = (fs::path(folder) / ("frame_" + name.str() + ".png")).string();
    if (writer.layout() == DatasetLayout::kEuroc) {
      WriteGrey(frame_path, f.left_grey);  // As the layout stores it.
    } else {
      WriteRgb(frame_path, f.left_rgb);
    }
    WriteRgb((fs::path(folder) / ("depth_" + name.str() + ".png")).string(), ColourizeDepth(f.left_depth));
  }
  PlotSpec top;
  top.title = "Ground-truth trajectory (top view, first left camera frame)";
  top.x_label = "x (m)";
  top.y_label = "z (m)";
  top.equal_aspect = true;
  PlotSeries path;
  path.label = "left camera";
  path.mark_start = true;
  for (const StampedPose& p : writer.LeftPoses()) {
    path.x.push_back(p.world_from_cam.translation().x());
    path.y.push_back(p.world_from_cam.translation().z());
  }
  top.series.push_back(path);
  WritePlot(top, (fs::path(folder) / "trajectory_top").string());
}

}  // namespace

int RunSynth(const CommonFlags& flags, const SynthFlags& synth) {
  std::vector<std::string> overrides;
  if (!synth.phenomena.empty()) {
    const Json preset = OptionsToJson(Phenomena::Preset(synth.phenomena));  // Outlives the loop.
    for (const auto& [key, value] : preset.items()) {
      overrides.push_back(Override("phenomena." + key, value));
    }
  }
  overrides.insert(overrides.end(), flags.sets.begin(), flags.sets.end());
  if (!synth.scene.empty()) overrides.push_back(Override("scene", synth.scene));
  if (!synth.variant.empty()) overrides.push_back(Override("variant", synth.variant));
  if (!synth.layout.empty()) overrides.push_back(Override("layout", synth.layout));
  if (synth.frames != -1) overrides.push_back(Override("frames", synth.frames));
  const SynthOptions options = ResolveOptions<SynthOptions>(flags.config, overrides);
  if (PrintOptions(flags, OptionsToJson(options))) return 0;

  PrepareOutputFolder(flags);
  if (flags.force) RemovePreviousSynthOutput(flags.out);

  const auto start = std::chrono::steady_clock::now();
  const SyntheticSequence sequence(options, flags.seed);
  D3VO_LOG(Info) << sequence.world().summary;
  const LayoutWriter writer(sequence, flags.out);
  Json paths{{"dataset", Relative(writer.DatasetFolder(), flags.out)},
             {"ground_truth", Relative(writer.GroundTruthFolder(), flags.out)},
             {"preview", "preview"}};
  if (!writer.SplitsFolder().empty()) paths["splits"] = Relative(writer.SplitsFolder(), flags.out);
  if (writer.layout() == DatasetLayout::kKittiOdometry) paths["poses"] = "poses";
  // Marked before anything is written, so that an interrupted run is recognised and cleaned.
  const Json marker{{"generator", "d3vo synth"},
                    {"state", "rendering; an interrupted render: rerun `d3vo synth` with --force"},
                    {"paths", paths}};
  const std::string root_marker = (fs::path(flags.out) / kInProgressMarker).string();
  const std::string dataset_marker = (fs::path(writer.DatasetFolder()) / kInProgressMarker).string();
  WriteFileAtomically(root_marker, DumpJson(marker, 2) + "\n");
  CreateDirectories(writer.DatasetFolder());
  WriteFileAtomically(dataset_marker, DumpJson(marker, 2) + "\n");
  WriteResolvedConfig(flags, "synth", OptionsToJson(options));
  InstallInterruptHandler();
  writer.WriteSequenceFiles();
  const auto built = std::chrono::steady_clock::now();

  const size_t n = sequence.NumFrames();
  const int threads = std::max(
      1, std::min<int>(flags.threads > 0 ? flags.threads : static_cast<int>(std::thread::hardware_concurrency()),
                       static_cast<int>(n)));
  const std::vector<size_t> preview_frames = n > 1 ? std::vector<size_t>{0, n / 2} : std::vector<size_t>{0};
  std::vector<SyntheticFrame> previews;
  std::atomic<size_t> next{0};
  std::mutex mutex;
  std::condition_variable done_signal;
  size_t done = 0;
  std::exception_ptr failure;
  const auto work = [&] {
    for (size_t i = next++; i < n; i = next++) {
      try {
        ThrowIfInterrupted("synth: interrupted; " + flags.out + " holds an incomplete render (" + kInProgressMarker +
                           "); rerun with --force");
        SyntheticFrame frame = sequence.Render(i, options.right_depth);
        writer.WriteFrame(frame);
        std::lock_guard<std::mutex> lock(mutex);
        if (std::find(preview_frames.begin(), preview_frames.end(), i) != preview_frames.end()) {
          previews.push_back(std::move(frame));
        }
        ++done;
      } catch (...) {
        std::lock_guard<std::mutex> lock(mutex);
        if (!failure) failure = std::current_exception();
        next = n;  // Stop the other workers after their current frame.
      }
      done_signal.notify_one();
    }
  };
  {
    ProgressBar progress("synth", static_cast<long>(n));
    std::vector<std::thread> pool;
    for (int t = 0; t < threads; ++t) pool.emplace_back(work);
    size_t reported = 0;
    {
      std::unique_lock<std::mutex> lock(mutex);
      while (reported < n && !failure) {
        done_signal.wait_for(lock, std::chrono::milliseconds(200));
        if (done > reported) {
          progress.Advance(static_cast<long>(done - reported));
          reported = done;
        }
      }
    }
    for (std::thread& t : pool) t.join();
    if (failure) std::rethrow_exception(failure);
    progress.Finish();
  }
  const auto rendered = std::chrono::steady_clock::now();

  std::sort(previews.begin(), previews.end(), [](const auto& a, const auto& b) { return a.index < b.index; });
  const std::string preview_folder = (fs::path(flags.out) / "preview").string();
  WritePreviews(writer, previews, preview_folder);

  // The manifest holds nothing run-dependent (no timings), so equal seeds and options give equal bytes.
  const Trajectory poses = writer.LeftPoses();
  double length = 0, max_speed = 0;
  for (size_t i = 1; i < poses.size(); ++i) {
    const double step = (poses[i].world_from_cam.translation() - poses[i - 1].world_from_cam.translation()).norm();
    length += step;
    max_speed = std::max(max_speed, step * sequence.options().ResolvedFps());
  }
  double gain_min = 1e9, gain_max = 0;
  for (size_t i = 0; i < n; ++i) {
    const FrameExposure e = sequence.Exposure(i);
    gain_min = std::min({gain_min, e.left_gain, e.right_gain});
    gain_max = std::max({gain_max, e.left_gain, e.right_gain});
  }
  const PinholeCamera& cam = sequence.rig().left();
  const Json manifest{
      {"generator", "d3vo synth"},
      {"version", D3VO_VERSION},
      {"seed", flags.seed},
      {"scene", EnumName(options.scene)},
      {"variant", EnumName(options.variant)},
      {"layout", EnumName(writer.layout())},
      {"frames", n},
      {"fps", options.ResolvedFps()},
      {"image_size", {cam.width(), cam.height()}},
      {"camera", {{"fx", cam.fx()}, {"fy", cam.fy()}, {"cx", cam.cx()}, {"cy", cam.cy()}}},
      {"baseline", sequence.rig().baseline()},
      {"world", sequence.world().summary},
      {"trajectory", {{"length_m", length}, {"duration_s", sequence.Time(n - 1)}, {"max_speed_m_s", max_speed}}},
      {"exposure_gain_range", {gain_min, gain_max}},
      {"paths", paths},
      {"options", OptionsToJson(options)},
  };
  WriteFileAtomically((fs::path(flags.out) / "manifest.json").string(), DumpJson(manifest, 2) + "\n");
  fs::remove(dataset_marker);
  fs::remove(root_marker);

  const double build_s = std::chrono::duration<double>(built - start).count();
  const double render_s = std::chrono::duration<double>(rendered - built).count();
  D3VO_LOG(Info) << "wrote " << n << " stereo frames (" << cam.width() << "x" << cam.height() << ", "
                 << std::lround(length) << " m) to " << writer.DatasetFolder() << " in "
                 << FormatDuration(build_s + render_s) << " (" << std::fixed << std::setprecision(1)
                 << static_cast<double>(n) / std::max(render_s, 1e-9) << " frames/s with " << threads
                 << " threads); look: d3vo info " << writer.DatasetFolder();
  return 0;
}

Command SynthCommand() {
  auto synth = std::make_shared<SynthFlags>();
  Command command;
  command.name = "synth";
  command.summary = "Render a synthetic stereo video with ground truth";
  command.add_flags = [synth](CLI::App* app) {
    app->add_option("--scene", synth->scene, "road (KITTI-like) | room (EuRoC-like); default road");
    app->add_option("--variant", synth->variant, "room: default | difficult");
    app->add_option("--frames", synth->frames, "Number of stereo frames (default 200)")->check(CLI::Range(1, 1 << 30));
    app->add_option("--layout", synth->layout, "auto | kitti-raw | kitti-odometry | euroc (auto: by scene)");
    app->add_option("--phenomena", synth->phenomena,
                    "none | mild | strong: preset for exposure changes, saturation, speculars, mirrors, moving "
                    "objects, low texture, noise, blur (default mild; --set phenomena.KEY=V after it)");
  };
  command.run = [synth](const CommonFlags& flags) { return RunSynth(flags, *synth); };
  return command;
}

}  // namespace d3vo
