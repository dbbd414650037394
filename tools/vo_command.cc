// `d3vo vo DATASET`: monocular direct sparse odometry on the left images of a dataset, with the
// depth (and D3VO's network outputs) from one of predictors/registry.h's sources: a trained model,
// the synthetic ground truth, the oracle, or stereo matching of the right image.
// Writes poses (KITTI and TUM), per-frame and per-keyframe statistics (JSONL), keyframe points (PLY).
#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <limits>
#include <thread>

#include "common/dataset.h"
#include "common/error.h"
#include "common/files.h"
#include "common/interrupt.h"
#include "common/lie.h"
#include "common/logging.h"
#include "common/trajectory.h"
#include "infer/precision.h"
#ifndef D3VO_LITE
#include "predictors/model_predictor.h"
#endif
#include "predictors/registry.h"
#include "tools/command.h"
#include "tools/torch_binary.h"
#include "vo/system.h"

namespace d3vo {
namespace fs = std::filesystem;
namespace {

enum class BadFrame { kStop, kSkip };  // VoCommandOptions::on_bad_frame.
constexpr std::array<EnumChoice<BadFrame>, 2> EnumChoices(BadFrame) {
  return {{{BadFrame::kStop, "stop"}, {BadFrame::kSkip, "skip"}}};
}

struct VoCommandOptions {
  DatasetLayout layout = DatasetLayout::kAuto;
  // auto (model when `model` is given or a D3VO term needs the network, else ground-truth when
  // present, else stereo) | model | ground-truth | oracle (the ground truth degraded as `oracle`
  // says) | stereo (predictors/registry.h).
  DepthSource depth = DepthSource::kAuto;
  std::string model;                      // Model file (d3vo export) for depth = model.
  std::vector<int> model_input_size;      // The networks' [width, height]; empty: the model's training size.
  Precision model_precision = Precision::kFloat;  // The networks' arithmetic, float | bf16 (as infer.precision).
  // The networks get the dataset's images in RGB as stored (colour, as in training and `d3vo
  // infer`); false: the grey image in three channels (only to measure what colour is worth).
  bool model_colour = true;
  OracleOptions oracle;               // For depth = oracle (predictors/oracle_predictor.h).
  StereoMatchingOptions stereo;       // For depth = stereo (predictors/stereo_predictor.h).
  BadFrame on_bad_frame = BadFrame::kStop;  // stop | skip: an unreadable frame ends the run or is skipped.
  int first_frame = 0;                // First frame to process.
  int max_frames = 0;                 // 0: all.
  // 0: frames as fast as the VO takes them; r > 0: each frame is handed over no earlier than its
  // timestamp (from the first frame's) divided by r, as a live camera would deliver it (1: its own
  // rate), and its latency from that moment is reported.
  double playback_rate = 0;
  VoOptions vo;

  template <class V>
  void VisitFields(V& v) {
    v("layout", layout);
    v("depth", depth);
    v("model", model);
    v("model_input_size", model_input_size);
    v("model_precision", model_precision);
    v("model_colour", model_colour);
    v("oracle", oracle);
    v("stereo", stereo);
    v("on_bad_frame", on_bad_frame);
    v("first_frame", first_frame);
    v("max_frames", max_frames);
    v("playback_rate", playback_rate);
    v("vo", vo);
  }
  void Check(const std::string& prefix) const {
    CheckModelInputSize(prefix, "model_input_size", model_input_size);
    oracle.Check(prefix.empty() ? "oracle" : prefix + ".oracle");
    stereo.Check(prefix.empty() ? "stereo" : prefix + ".stereo");
    CheckRange(prefix, "first_frame", first_frame, 0, 1 << 30);
    CheckRange(prefix, "max_frames", max_frames, 0, 1 << 30);
    CheckRange(prefix, "playback_rate", playback_rate, 0.0, 1e6);
    vo.Check(prefix.empty() ? "vo" : prefix + ".vo");
  }
};

// The q-quantile (0..1) of the values, nearest rank; 0 for none.
double Percentile(std::vector<double> values, double q) {
  if (values.empty()) return 0.0;
  const size_t k = std::min(values.size() - 1, static_cast<size_t>(q * static_cast<double>(values.size())));
  std::nth_element(values.begin(), values.begin() + static_cast<long>(k), values.end());
  return values[k];
}

// Collects the keyframe point clouds for the PLY file.
class PointCollector : public VoObserver {
 public:
  void OnFrame(const FrameStats&, const SE3&) override {}
  void OnKeyframeMarginalized(const WindowKeyframe& kf, const std::vector<WindowPoint>& points) override {
    const SE3 world_from_cam = kf.cam_from_world.inverse();
    const PinholeCamera& cam = kf.frame->camera(0);
    for (const WindowPoint& p : points) {
      if (!(p.idepth > 0)) continue;
      const Vec3 x = world_from_cam * cam.Unproject(p.uv, 1.0 / p.idepth);
      points_.push_back({x.cast<float>(), static_cast<uint8_t>(std::clamp(p.host_intensity[4], 0.0f, 255.0f))});
    }
  }
  void Write(const std::string& path) const {
    std::ostringstream out;
    out << "ply\nformat ascii 1.0\nelement vertex " << points_.size()
        << "\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\n"
           "property uchar blue\nend_header\n";
    for (const auto& [x, grey] : points_) {
      out << x.x() << ' ' << x.y() << ' ' << x.z() << ' ' << int(grey) << ' ' << int(grey) << ' ' << int(grey) << '\n';
    }
    WriteFileAtomically(path, out.str());
  }
  size_t size() const { return points_.size(); }

 private:
  std::vector<std::pair<Eigen::Vector3f, uint8_t>> points_;
};

// Per keyframe, the bundle adjustment's depth of its points against the predictor's depth of the
// same pixels (keyframes.jsonl): where the window moved the prediction, in the median and per
// third of the predicted depths.
class KeyframeDepths : public VoObserver {
 public:
  void OnFrame(const FrameStats&, const SE3&) override {}
  void OnKeyframeMarginalized(const WindowKeyframe& kf, const std::vector<WindowPoint>& points) override {
    std::vector<std::pair<double, double>> pairs;  // (predicted depth, BA depth / predicted).
    for (const WindowPoint& p : points) {
      if (p.idepth > 0 && p.idepth_prior > 0) pairs.emplace_back(1.0 / p.idepth_prior, p.idepth_prior / p.idepth);
    }
    Json line{{"vo_frame", kf.id}, {"points", points.size()}, {"with_prediction", pairs.size()}};
    if (!pairs.empty()) {
      std::sort(pairs.begin(), pairs.end());
      std::vector<double> ratios, depths;
      for (const auto& [z, r] : pairs) ratios.push_back(r), depths.push_back(z);
      line["median_predicted_depth"] = Percentile(depths, 0.5);
      line["ratio_median"] = Percentile(ratios, 0.5);
      line["ratio_p10"] = Percentile(ratios, 0.1);
      line["ratio_p90"] = Percentile(ratios, 0.9);
      // Near / middle / far thirds of the predicted depths: the ratio's median in each.
      Json thirds = Json::array();
      for (int t = 0; t < 3; ++t) {
        const size_t a = pairs.size() * t / 3, b = pairs.size() * (t + 1) / 3;
        if (b <= a) continue;
        const std::vector<double> part(ratios.begin() + static_cast<long>(a), ratios.begin() + static_cast<long>(b));
        thirds.push_back({{"max_predicted_depth", pairs[b - 1].first}, {"ratio_median", Percentile(part, 0.5)}});
      }
      line["by_predicted_depth"] = thirds;
    }
    lines_.push_back(std::move(line));
  }
  // `processed`: the dataset index of each frame the VO was given (vo_frame -> frame).
  void Write(const std::string& path, const std::vector<size_t>& processed) const {
    std::vector<Json> lines = lines_;  // In the keyframes' order (they are marginalized in another).
    std::sort(lines.begin(), lines.end(), [](const Json& x, const Json& y) { return x["vo_frame"] < y["vo_frame"]; });
    std::string text;
    for (Json line : lines) {
      const size_t vo_frame = line["vo_frame"].get<size_t>();
      if (vo_frame < processed.size()) line["frame"] = processed[vo_frame];
      text += line.dump() + "\n";
    }
    WriteFileAtomically(path, text);
  }
  // The keyframes' median ratios: their median (0 for none), and how many keyframes had one.
  double MedianRatio() const { return Percentile(Ratios(), 0.5); }
  size_t keyframes() const { return Ratios().size(); }

 private:
  std::vector<double> Ratios() const {
    std::vector<double> ratios;
    for (const Json& line : lines_) {
      if (line.contains("ratio_median")) ratios.push_back(line["ratio_median"].get<double>());
    }
    return ratios;
  }
  std::vector<Json> lines_;
};

// The pose of the newest frame, as the tracker reports it.
class LastPose : public VoObserver {
 public:
  void OnFrame(const FrameStats&, const SE3& world_from_cam) override { this->world_from_cam = world_from_cam; }
  void OnKeyframeMarginalized(const WindowKeyframe&, const std::vector<WindowPoint>&) override {}
  SE3 world_from_cam;
};

// The VO's poses (one per processed frame, `processed` their dataset indices) with a pose for every
// skipped frame, interpolated between its processed neighbours (the nearest one at either end), so
// that a KITTI-format file still pairs with the ground truth by index.
Trajectory WithSkippedFrames(const Trajectory& poses, const std::vector<size_t>& processed,
                             const std::vector<std::pair<size_t, double>>& skips) {
  D3VO_CHECK(poses.size() == processed.size(), poses.size() << " poses for " << processed.size() << " frames");
  if (skips.empty()) return poses;
  Trajectory all;
  size_t p = 0;
  for (size_t s = 0; s <= skips.size(); ++s) {
    const size_t until = s < skips.size() ? skips[s].first : std::numeric_limits<size_t>::max();
    while (p < processed.size() && processed[p] < until) all.push_back(poses[p++]);
    if (s == skips.size()) break;
    const double t = skips[s].second;
    SE3 pose;
    if (p > 0 && p < poses.size()) {
      const double t0 = poses[p - 1].timestamp, t1 = poses[p].timestamp;
      const double alpha = t1 > t0 ? std::clamp((t - t0) / (t1 - t0), 0.0, 1.0) : 0.0;
      pose = Interpolate(poses[p - 1].world_from_cam, poses[p].world_from_cam, alpha);
    } else if (p > 0) {
      pose = poses[p - 1].world_from_cam;
    } else if (p < poses.size()) {
      pose = poses[p].world_from_cam;
    }
    all.push_back({t, pose});
  }
  return all;
}


Json TrialsJson(const std::vector<HypothesisTrial>& trials) {
  Json all = Json::array();
  for (const HypothesisTrial& t : trials) {
    all.push_back(Json{{"kind", StartKindName(t.kind)}, {"ok", t.ok}, {"rmse", t.rmse}, {"residuals", t.residuals}, {"start_distance", t.start_distance}});
  }
  return all;
}

Json StatsJson(const FrameStats& s) {
  return Json{{"frame", s.index},
              {"timestamp", s.timestamp},
              {"keyframe", s.keyframe},
              {"status", EnumName(s.status)},
              {"reason", s.reason},
              {"trusted", s.trusted},
              {"rmse", s.rmse},
              {"residuals", s.residuals},
              {"inlier_ratio", s.inlier_ratio},
              {"tracker_iterations", s.tracker_iterations},
              {"hypotheses_tried", s.hypotheses_tried},
              {"hypothesis", s.hypothesis},
              {"tried", TrialsJson(s.trials)},
              {"far_result_rejected", s.far_result_rejected},
              {"pose_predicted", s.pose_predicted},
              {"pose_prior", s.pose_prior},
              {"motion_prior", s.motion_prior},
              {"weakest_sigma", s.weakest_sigma},
              {"motion_jump", s.motion_jump},
              {"prediction_sigmas", s.prediction_sigmas},
              {"drift_sigmas", s.drift_sigmas},
              {"motion_prior_sigmas", s.motion_prior_sigmas},
              {"pose_factor", s.pose_factor},
              {"pose_calibrated", s.pose_calibrated},
              {"calibrated_translation_sigma", s.calibrated_translation_sigma},
              {"keyframe_score", s.keyframe_score},
              {"active_points", s.active_points},
              {"immature_points", s.immature_points},
              {"traced_good", s.traced_good},
              {"traced_outliers", s.traced_outliers},
              {"activated_points", s.activated_points},
              {"affine_a", s.affine_a},
              {"affine_b", s.affine_b},
              {"ms_tracking", s.ms_tracking},
              {"ms_pose", s.ms_pose},
              {"ms_trace", s.ms_trace},
              {"ms_predict", s.ms_predict},
              {"ms_backend", s.ms_backend},
              {"ms_total", s.ms_total}};
}

}  // namespace

std::vector<std::string> VoModeNames() { return {"dso", "dd", "dd+dp", "dd+du", "full"}; }

std::string VoModeFolder() {
  const char* dir = std::getenv("D3VO_CONFIG_DIR");
  return (fs::path(dir != nullptr && *dir != '\0' ? dir : D3VO_SOURCE_CONFIG_DIR) / "modes").string();
}

std::vector<std::string> VoModeOverrides(const std::string& mode) {
  if (mode.empty()) return {};
  const std::vector<std::string> names = VoModeNames();
  const bool named = std::find(names.begin(), names.end(), mode) != names.end();
  std::string list;
  for (const std::string& n : names) list += (list.empty() ? "" : ", ") + n;
  D3VO_CHECK_AS(ConfigError, named || fs::path(mode).extension() == ".json",
                "--mode '" << mode << "': expected one of " << list << ", or a mode file (.json)");
  const std::string path = named ? (fs::path(VoModeFolder()) / (mode + ".json")).string() : mode;
  // The terms' weights each mode sets are in its file (measured on rendered drives: docs/trained_model_terms.md).
  std::error_code ec;
  D3VO_CHECK_AS(IoError, fs::is_regular_file(path, ec),
                "--mode " << mode << ": mode file " << path << " not found"
                          << (named ? " (set D3VO_CONFIG_DIR to the folder holding modes/)" : ""));
  try {
    const Json file = LoadJsonFile(path);
    VoCommandOptions checked;  // Unknown keys and wrong types are named with the file.
    Json merged = OptionsToJson(checked);
    MergeJson(file, &merged);
    OptionsFromJson(merged, &checked);
    return JsonToOverrides(file);
  } catch (const ConfigError& e) {
    throw ConfigError(std::string(e.what()) + " (in mode file " + path + ")");
  }
}

int RunVo(const CommonFlags& flags, const std::string& dataset_path, const std::vector<std::string>& extra_sets,
          const std::string& mode) {
  RefuseUnusedFlags(flags, "vo", true, true);  // --threads: checked below, once the depth source is known.
  // The mode's values first, so that --set changes any of them; then what the caller adds.
  std::vector<std::string> sets = VoModeOverrides(mode);
  sets.insert(sets.end(), flags.sets.begin(), flags.sets.end());
  sets.insert(sets.end(), extra_sets.begin(), extra_sets.end());
  if (flags.seed_given) sets.push_back(Override("vo.selector.seed", flags.seed));  // Pixel selection.
  const VoCommandOptions options = ResolveOptions<VoCommandOptions>(flags.config, sets);
  if (PrintOptions(flags, OptionsToJson(options))) return 0;
  const std::unique_ptr<StereoDataset> data = OpenDataset(dataset_path, options.layout);
  // auto: a model when one is named or when a D3VO term needs the network's outputs (right depth,
  // uncertainty, pose: the default model then), else the renderer's exact depth, else stereo.
  const VoOptions& v = options.vo;
  const bool network_terms = v.window.virtual_stereo_weight > 0 || UsesUncertainty(v) ||
                             v.tracker.pose_prior_weight > 0 ||
                             v.window.pose_factor_weight > 0 || v.pose_hypothesis;
  // (Whether the ground truth is there; the registry reads it only for the sources built from it.)
  const DepthSource depth = ResolveDepthSource(options.depth, !options.model.empty(), network_terms,
                                               SyntheticGroundTruth::ExistsIn(data->root()));
  D3VO_CHECK_AS(ConfigError, depth == DepthSource::kModel || !flags.threads_given,
                "--threads has no effect on `d3vo vo` without a model (it sets the networks' threads; "
                "vo.threading splits the VO itself)");
  PredictorSettings settings;
  if (depth == DepthSource::kModel) {
#ifdef D3VO_LITE
    RunInTorchBinary();  // The network runs in the libtorch binary: the same command line there.
#else
    RegisterModelPredictor();
    settings.model = options.model.empty() ? DefaultModel("vo") : options.model;
#endif
  }
  settings.model_input_size = options.model_input_size;
  settings.model_precision = options.model_precision;
  settings.device = flags.device;
  settings.oracle = options.oracle;
  settings.stereo = options.stereo;
  settings.first_frame = static_cast<size_t>(options.first_frame);
  const MadePredictor made = MakePredictor(depth, *data, settings);
  Predictor* predictor = made.predictor.get();
  const std::string& model_path = made.model_path;  // The model file the depth comes from ("" otherwise).
  // Before anything is written: a term the predictor cannot feed is refused here.
  VisualOdometry vo(data->Rig().left(), options.vo, predictor);
  // The networks were trained on the dataset's colour images: they get them (the VO itself runs on grey).
  const bool colour = predictor->Capabilities().colour && options.model_colour;
  PrepareOutputFolder(flags);
  WriteResolvedConfig(flags, "vo", OptionsToJson(options));
  const fs::path out(flags.out);

  PointCollector cloud;
  vo.AddObserver(&cloud);
  KeyframeDepths keyframe_depths;
  vo.AddObserver(&keyframe_depths);
  const size_t first = static_cast<size_t>(options.first_frame);
  D3VO_CHECK_AS(ConfigError, first < data->NumFrames(),
                "first_frame " << first << " but the dataset has " << data->NumFrames() << " frames");
  size_t last = data->NumFrames();
  if (options.max_frames > 0) last = std::min(last, first + options.max_frames);
  D3VO_LOG(Info) << "vo: " << data->layout() << " " << data->root() << ", frames " << first << ".." << last - 1
                 << ", depth from " << EnumName(depth) << "; D3VO terms: virtual stereo "
                 << (options.vo.window.virtual_stereo_weight > 0 ? "on" : "off") << ", uncertainty weights "
                 << (UsesUncertainty(options.vo) ? "on" : "off")
                 << ", pose prior / factors " << (options.vo.tracker.pose_prior_weight > 0 ? "on" : "off") << " / "
                 << (options.vo.window.pose_factor_weight > 0 ? "on" : "off")
                 << (options.vo.pose_hypothesis ? ", predicted pose first" : "")
                 << (mode.empty() ? "" : " (--mode " + mode + ")")
                 << (colour ? "; the networks get the images in RGB as stored" : "");

  // Poses and statistics are appended as frames finish (whole lines), so an interrupted or killed run
  // leaves a valid prefix; at the end (also after an error or a signal) the poses are rewritten with
  // the window's final estimates.
  LineFile stats((out / "frames.jsonl").string());
  LineFile kitti_stream((out / "poses.txt").string());
  LineFile tum_stream((out / "poses_tum.txt").string());
  LastPose last_pose;
  vo.AddObserver(&last_pose);
  std::vector<size_t> processed;                 // Dataset indices given to the VO, in order.
  std::vector<std::pair<size_t, double>> skips;  // Skipped frames: index, timestamp.
  const auto stream_pose = [&](double timestamp, const SE3& world_from_cam) {
    kitti_stream.AppendLine(KittiTrajectoryLine(world_from_cam));
    tum_stream.AppendLine(TumTrajectoryLine({timestamp, world_from_cam}));
  };
  const auto write_outputs = [&] {
    Trajectory poses = vo.Poses();
    // A frame whose AddFrame threw (its depth unreadable, say) may have a pose but is not processed.
    if (poses.size() == processed.size() + 1) poses.pop_back();
    poses = WithSkippedFrames(poses, processed, skips);
    WriteKittiTrajectory((out / "poses.txt").string(), poses);
    WriteTumTrajectory((out / "poses_tum.txt").string(), poses);
    cloud.Write((out / "points.ply").string());
    keyframe_depths.Write((out / "keyframes.jsonl").string(), processed);
  };
  InstallInterruptHandler();
  ProgressBar progress("vo", static_cast<long>(last - first));
  int lost = 0, keyframes = 0, reported_failures = 0;
  std::vector<size_t> untrusted;  // Dataset indices of the frames tracked but not trusted (FrameStats::trusted).
  double ms_tracking = 0, ms_pose = 0, ms_trace = 0, ms_predict = 0, ms_backend = 0;
  std::vector<double> frame_ms;  // Per frame, all stages (what a caller waits for each frame).
  // playback_rate > 0: per frame, from the moment it is due (its timestamp) to its pose.
  std::vector<double> latency_ms;
  using Clock = std::chrono::steady_clock;
  const Clock::time_point playback_start = Clock::now();
  const double first_timestamp = data->Timestamp(first);
  size_t stopped_at = last;
  try {
    for (size_t i = first; i < last; ++i) {
      if (PendingInterrupt() != 0) {
        stopped_at = i;
        break;
      }
      Clock::time_point due = Clock::now();
      if (options.playback_rate > 0) {
        const double seconds = std::max(0.0, (data->Timestamp(i) - first_timestamp) / options.playback_rate);
        due = playback_start + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
        std::this_thread::sleep_until(due);  // Returns at once when the VO is behind.
      }
      GreyImage image;
      RgbImage colour_image;
      try {
        image = data->ReadGrey(i, Side::kLeft);
        if (colour) colour_image = data->ReadRgb(i, Side::kLeft);
      } catch (const Error& e) {
        const bool bad_frame = dynamic_cast<const IoError*>(&e) || dynamic_cast<const DataError*>(&e);
        if (!bad_frame || options.on_bad_frame == BadFrame::kStop) throw;
        D3VO_LOG(Warning) << "skipping frame " << i << ": " << WithoutLocation(e);
        skips.push_back({i, data->Timestamp(i)});
        stream_pose(data->Timestamp(i), last_pose.world_from_cam);  // Replaced at the end.
        stats.AppendLine(
            Json{{"frame", i}, {"timestamp", data->Timestamp(i)}, {"status", "skipped"}, {"error", WithoutLocation(e)}}
                .dump(-1, ' ', false, Json::error_handler_t::replace) +
            "\n");
        progress.Advance();
        continue;
      }
      const FrameStats s = vo.AddFrame(image, data->Timestamp(i), i, colour ? &colour_image : nullptr);
      processed.push_back(i);
      Json line = StatsJson(s);
      line["frame"] = i;  // The dataset's index (the VO counts the frames it was given).
      if (options.playback_rate > 0) {
        latency_ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - due).count());
        line["ms_latency"] = latency_ms.back();  // Due -> pose: reading the image, waiting, AddFrame.
      }
      stats.AppendLine(line.dump() + "\n");
      stream_pose(s.timestamp, last_pose.world_from_cam);
      const bool failed = s.status == FrameStatus::kLost || s.status == FrameStatus::kDiverged ||
                          s.status == FrameStatus::kDegenerate;
      lost += failed;
      if (!s.trusted) {
        if (untrusted.size() < 10) {
          D3VO_LOG(Warning) << "frame " << i << ": tracked, but not trusted (" << s.reason
                            << "); its pose is kept and the trajectory from here on may carry its error";
        }
        untrusted.push_back(i);
      }
      // Each frame that did not track is said (the first ones; then only counted): it takes the
      // motion prior's pose and becomes a keyframe with new predicted depth.
      if (failed && ++reported_failures <= 10) {
        D3VO_LOG(Warning) << "frame " << i << ": " << EnumName(s.status) << " (" << s.reason
                          << "); continuing from the motion prior's pose with a new keyframe"
                          << (reported_failures == 10 ? " (further such frames are only counted)" : "");
      }
      keyframes += s.keyframe;
      ms_tracking += s.ms_tracking, ms_pose += s.ms_pose, ms_trace += s.ms_trace;
      ms_predict += s.ms_predict, ms_backend += s.ms_backend;
      frame_ms.push_back(s.ms_total);
      std::ostringstream status;
      status << std::fixed << std::setprecision(1) << "rmse " << s.rmse << ", " << keyframes << " kf";
      progress.SetStatus(status.str());
      progress.Advance();
    }
    vo.Finish();
  } catch (...) {
    // What was computed is written; a failure there never hides the error that stopped the run.
    try {
      write_outputs();
      D3VO_LOG(Error) << "stopped; the poses of the frames processed so far are in " << (out / "poses.txt").string();
    } catch (const std::exception& e) {
      D3VO_LOG(Error) << "stopped; the poses could not be rewritten (" << WithoutLocation(e)
                      << "); the lines streamed to " << (out / "poses.txt").string() << " stay";
    }
    throw;
  }
  progress.Finish();
  write_outputs();
  const size_t skipped = skips.size();
  const size_t n = processed.size();
  D3VO_LOG(Info) << "vo: " << n << " frames, " << keyframes << " keyframes, " << lost << " lost, " << skipped
                 << " skipped; " << std::fixed << std::setprecision(1) << ms_tracking / std::max<size_t>(n, 1)
                 << " ms/frame tracking, " << ms_pose / std::max<size_t>(n, 1) << " pose prediction, "
                 << ms_trace / std::max<size_t>(n, 1) << " epipolar search, " << ms_predict / std::max<size_t>(n, 1)
                 << " keyframe prediction (depth), " << ms_backend / std::max<size_t>(n, 1)
                 << " ms/frame backend; per frame " << Percentile(frame_ms, 0.5) << " ms median, "
                 << Percentile(frame_ms, 0.95) << " ms 95th percentile; " << cloud.size() << " points; wrote "
                 << (out / "poses.txt").string();
  const TermUsage usage = vo.Usage();
  D3VO_LOG(Info) << "vo: D3VO's terms: " << usage.Summary(options.vo);
  if (keyframe_depths.keyframes() > 0) {
    D3VO_LOG(Info) << "vo: the window's depth against the prediction's, median over " << keyframe_depths.keyframes()
                   << " keyframes: " << std::fixed << std::setprecision(3) << keyframe_depths.MedianRatio()
                   << " (keyframes.jsonl: per keyframe, and per third of the predicted depths)";
  }
  {
    // The run in one record (what `d3vo demo` and `d3vo report` read).
    const double per = 1.0 / static_cast<double>(std::max<size_t>(n, 1));
    const Json summary{{"dataset", data->root()},
                       {"layout", data->layout()},
                       {"frames", n},
                       {"keyframes", keyframes},
                       {"lost", lost},
                       {"untrusted", untrusted.size()},
                       {"untrusted_frames", untrusted},
                       {"skipped", skipped},
                       {"interrupted", stopped_at < last},
                       {"depth", EnumName(depth)},
                       {"model", model_path},
                       {"mode", mode},
                       {"stereo", made.record},
                       {"points", cloud.size()},
                       {"keyframe_depth_ratio", keyframe_depths.MedianRatio()},
                       {"ms_per_frame",
                        {{"tracking", ms_tracking * per},
                         {"pose_prediction", ms_pose * per},
                         {"epipolar_search", ms_trace * per},
                         {"keyframe_prediction", ms_predict * per},
                         {"backend", ms_backend * per},
                         {"median", Percentile(frame_ms, 0.5)},
                         {"p95", Percentile(frame_ms, 0.95)}}},
                       {"terms",
                        {{"virtual_stereo_keyframes", usage.virtual_stereo_keyframes},
                         {"virtual_stereo_points", usage.virtual_stereo_points},
                         {"uncertainty_points", usage.uncertainty_points},
                         {"uncertainty_tracked_frames", usage.uncertainty_tracked_frames},
                         {"pose_prior_frames", usage.pose_prior_frames},
                         {"pose_factor_keyframes", usage.pose_factor_keyframes},
                         {"pose_hypothesis_frames", usage.pose_hypothesis_frames},
                         {"moved_points", usage.moved_points},
                         {"moved_window_points", usage.moved_window_points}}}};
    WriteFileAtomically((out / "summary.json").string(), DumpJson(summary, 2) + "\n");
  }
  if (options.playback_rate > 0 && !latency_ms.empty()) {
    // A live camera's view: from the moment each frame was due to its pose.
    const double span = n > 1 ? data->Timestamp(processed.back()) - data->Timestamp(processed.front()) : 0.0;
    const double interval_ms = n > 1 ? 1000.0 * span / options.playback_rate / (n - 1) : 0.0;
    D3VO_LOG(Info) << "vo: played back at " << options.playback_rate << "x the camera's rate (" << std::fixed
                   << std::setprecision(1) << interval_ms << " ms between frames): latency "
                   << Percentile(latency_ms, 0.5) << " ms median, " << Percentile(latency_ms, 0.95)
                   << " ms 95th percentile, " << *std::max_element(latency_ms.begin(), latency_ms.end())
                   << " ms at most";
  }
  if (n > 0 && 2 * static_cast<size_t>(lost) > n) {
    D3VO_LOG(Error) << "vo: FAILED: " << lost << " of " << n
                    << " frames were lost, diverged or degenerate; the poses are not a usable trajectory (exit code "
                    << kExitRunFailed << ")";
    return kExitRunFailed;
  }
  if (lost > 0) {
    D3VO_LOG(Warning) << "vo: " << lost << " of " << n
                      << " frames were lost, diverged or degenerate (frames.jsonl: status, reason)";
  }
  if (!untrusted.empty()) {
    D3VO_LOG(Warning) << "vo: " << untrusted.size() << " frames tracked to a pose the VO does not trust, from frame "
                      << untrusted.front() << " on (frames.jsonl: trusted, reason; summary.json: untrusted_frames): "
                      << "the trajectory after them may carry their error";
  }
  if (stopped_at < last) {
    std::ostringstream what;
    what << "vo: interrupted before frame " << stopped_at << "; the poses of the " << n + skipped
         << " frames before it are in " << (out / "poses.txt").string();
    ThrowIfInterrupted(what.str());
  }
  return 0;
}

Command VoCommand() {
  auto dataset = std::make_shared<std::string>();
  auto model = std::make_shared<std::string>();
  auto mode = std::make_shared<std::string>();
  Command command;
  command.name = "vo";
  command.summary = "Run monocular visual odometry on a dataset";
  command.add_flags = [dataset, model, mode](CLI::App* app) {
    app->add_option("dataset", *dataset, "Dataset folder (KITTI raw drive, KITTI odometry sequence, EuRoC)")
        ->required();
    app->add_option("--model", *model, "Model file (d3vo export): point depth from the network");
    app->add_option("--mode", *mode,
                    "D3VO's terms: dso (none) | dd (+ virtual stereo) | dd+dp (+ predicted pose) | dd+du (+ "
                    "uncertainty weights) | full (default: as configured)");
  };
  command.run = [dataset, model, mode](const CommonFlags& flags) {
    return RunVo(flags, *dataset,
                 model->empty() ? std::vector<std::string>{} : std::vector<std::string>{Override("model", *model)},
                 *mode);
  };
  return command;
}

}  // namespace d3vo
