#include "infer/depth_evaluation.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <map>
#include <memory>
#include <optional>
#include <sstream>

#include "common/colour_maps.h"
#include "common/dataset.h"
#include "common/depth_metrics.h"
#include "common/error.h"
#include "common/files.h"
#include "common/image_io.h"
#include "common/interrupt.h"
#include "common/kitti.h"
#include "common/logging.h"
#include "common/prediction_quality.h"
#include "infer/depth_model.h"
#include "infer/image_batches.h"

namespace d3vo {
namespace fs = std::filesystem;
namespace {

// One frame to evaluate.
struct EvalFrame {
  std::string name;                  // Output and prediction file names.
  std::string what;                  // For messages ("split line 12: 2011_09_26/... 69 l").
  std::function<GreyImage()> truth;  // Loads (or builds) the ground truth.
  std::string truth_file;            // What must exist for the truth ("" = built in memory).
  std::optional<DepthInput> image;   // The image, where the source has one.
  bool crop = false;                 // Garg crop.
  std::function<GreyImage()> flags;  // The renderer's surface flags (empty function or image: none).
  // Renders: the right image's exact depth and flags (what the right-depth head predicts), and
  // the frame's index in the dataset (its true pose and exposure); empty / -1: none.
  std::function<GreyImage()> right_truth, right_flags;
  long dataset_frame = -1;
};

// The surfaces of a rendered frame that the metrics are also given for (the renderer's flags).
struct Surface {
  const char* name;
  int bits;  // 0: no flag at all.
};
const std::vector<Surface>& Surfaces() {
  static const std::vector<Surface> surfaces = {{"plain", 0},
                                                {"mirror", kMirrorFlag},
                                                {"specular", kSpecularFlag},
                                                {"moving", kMovingFlag},
                                                {"clipped", kSaturatedFlag}};
  return surfaces;
}

std::string SixDigits(size_t i) {
  char name[32];
  std::snprintf(name, sizeof(name), "%06zu", i);
  return name;
}

// "first:end" of n frames, Python slice rules.
std::pair<size_t, size_t> FrameRange(const std::string& text, size_t n) {
  if (text.empty()) return {0, n};
  const size_t colon = text.find(':');
  D3VO_CHECK_AS(ConfigError, colon != std::string::npos, "eval_depth.frames '" << text << "': expected FIRST:END");
  const auto bound = [&](const std::string& part, long fallback) -> size_t {
    if (Trim(part).empty()) return static_cast<size_t>(fallback);
    char* end = nullptr;
    const long v = std::strtol(part.c_str(), &end, 10);
    D3VO_CHECK_AS(ConfigError, end != part.c_str() && Trim(end).empty(),
                  "eval_depth.frames '" << text << "': '" << part << "' is not an integer");
    const long resolved = v < 0 ? static_cast<long>(n) + v : v;
    return static_cast<size_t>(std::clamp(resolved, 0L, static_cast<long>(n)));
  };
  const size_t first = bound(text.substr(0, colon), 0), end = bound(text.substr(colon + 1), static_cast<long>(n));
  D3VO_CHECK_AS(ConfigError, first < end, "eval_depth.frames '" << text << "' selects no frame of " << n);
  return {first, end};
}

// ---------------------------------------------------------------- the velodyne ground-truth cache

// Sparse maps (pixel index, depth) of every split entry, keyed by what they were built from: the
// raw root, the split file's text and each scan's size and modification time.
class GroundTruthCache {
 public:
  GroundTruthCache(const std::string& dir, const std::string& key_text) {
    if (dir.empty()) return;
    uint64_t h = 1469598103934665603ull;  // FNV-1a.
    for (unsigned char c : key_text) h = (h ^ c) * 1099511628211ull;
    std::ostringstream name;
    name << "kitti_velodyne_gt_" << std::hex << std::setw(16) << std::setfill('0') << h << ".bin";
    path_ = (fs::path(dir) / name.str()).string();
  }
  const std::string& path() const { return path_; }

  bool Load(size_t count, std::vector<GreyImage>* maps) const {
    std::error_code ec;
    if (path_.empty() || !fs::exists(path_, ec)) return false;
    std::ifstream in(path_, std::ios::binary);
    char magic[8] = {};
    uint64_t n = 0;
    in.read(magic, 8);
    in.read(reinterpret_cast<char*>(&n), sizeof(n));
    if (!in || std::string(magic, 8) != kMagic || n != count) return false;
    maps->clear();
    for (uint64_t k = 0; k < n; ++k) {
      int32_t w = 0, h = 0;
      uint64_t points = 0;
      in.read(reinterpret_cast<char*>(&w), 4);
      in.read(reinterpret_cast<char*>(&h), 4);
      in.read(reinterpret_cast<char*>(&points), 8);
      if (!in || w <= 0 || h <= 0 || points > static_cast<uint64_t>(w) * h) return false;
      GreyImage map(w, h, 0.0f);
      std::vector<std::pair<uint32_t, float>> values(points);
      in.read(reinterpret_cast<char*>(values.data()), static_cast<std::streamsize>(points * sizeof(values[0])));
      if (!in) return false;
      for (const auto& [index, depth] : values) {
        if (index >= static_cast<uint64_t>(w) * h) return false;
        map.data()[index] = depth;
      }
      maps->push_back(std::move(map));
    }
    return true;
  }

  // True when the maps were written.
  bool Save(const std::vector<GreyImage>& maps) const {
    if (path_.empty()) return false;
    std::string bytes(kMagic, 8);
    const auto put = [&](const void* p, size_t n) { bytes.append(static_cast<const char*>(p), n); };
    const uint64_t n = maps.size();
    put(&n, 8);
    for (const GreyImage& m : maps) {
      const int32_t w = m.width(), h = m.height();
      std::vector<std::pair<uint32_t, float>> values;
      for (uint32_t i = 0; i < static_cast<uint32_t>(w * h); ++i) {
        if (m.data()[i] > 0) values.emplace_back(i, m.data()[i]);
      }
      const uint64_t points = values.size();
      put(&w, 4), put(&h, 4), put(&points, 8);
      put(values.data(), values.size() * sizeof(values[0]));
    }
    try {
      CreateDirectories(fs::path(path_).parent_path().string());
      WriteFileAtomically(path_, bytes);
      return true;
    } catch (const Error& e) {
      D3VO_LOG(Warning) << "eval-depth: the ground truth could not be cached (" << WithoutLocation(e) << ")";
      return false;
    }
  }

 private:
  static constexpr const char* kMagic = "d3vogt01";
  std::string path_;
};

std::string CacheDir(const std::string& option) {
  if (option != "auto") return option;
  if (const char* xdg = std::getenv("XDG_CACHE_HOME"); xdg != nullptr && *xdg != '\0') {
    return (fs::path(xdg) / "d3vo").string();
  }
  if (const char* home = std::getenv("HOME"); home != nullptr && *home != '\0') {
    return (fs::path(home) / ".cache" / "d3vo").string();
  }
  return "";
}

// ---------------------------------------------------------------- frame lists

struct FrameList {
  std::vector<EvalFrame> frames;
  std::string source;  // "KITTI split ... (velodyne ground truth, Garg crop)".
  // The split's entries and their velodyne maps, built (or read from the cache) before evaluating.
  std::vector<SplitEntry> entries;
  std::shared_ptr<std::vector<GreyImage>> velodyne;
  std::shared_ptr<const SyntheticGroundTruth> render;  // A rendered dataset's ground truth (poses, exposures).
};

FrameList SplitFrames(const std::string& root, const std::string& split, const DepthEvaluationOptions& o) {
  RequireDirectory(root, "KITTI raw root (the folder holding the date folders)");
  FrameList list;
  list.entries = ReadSplitFile(split);
  const std::vector<SplitEntry>& entries = list.entries;
  auto drives = std::make_shared<std::map<std::string, std::shared_ptr<KittiRawDrive>>>();
  list.velodyne = std::make_shared<std::vector<GreyImage>>();
  for (size_t i = 0; i < entries.size(); ++i) {
    const SplitEntry e = entries[i];
    EvalFrame f;
    f.name = SixDigits(i);
    f.what = "split line " + std::to_string(i + 1) + " '" + e.folder + " " + std::to_string(e.frame) + " " +
             (e.side == Side::kLeft ? "l" : "r") + "'";
    f.truth_file = SplitEntryVelodynePath(root, e);
    const auto maps = list.velodyne;
    f.truth = [maps, i] { return (*maps)[i]; };
    f.crop = o.garg_crop;
    const std::string folder = (fs::path(root) / e.folder).string();
    std::error_code ec;
    if (fs::is_directory(folder, ec)) {
      auto found = drives->find(folder);
      if (found == drives->end()) found = drives->emplace(folder, std::make_shared<KittiRawDrive>(folder)).first;
      const std::shared_ptr<KittiRawDrive> drive = found->second;
      const size_t frame = static_cast<size_t>(e.frame);
      if (frame < drive->NumFrames() && drive->HasImage(frame, e.side)) {
        const Side side = e.side;
        f.image = DepthInput{f.name, drive->ImagePath(frame, side),
                             [drive, frame, side] { return drive->ReadRgb(frame, side); }, drive->Rig().left().fx()};
      }
    }
    list.frames.push_back(std::move(f));
  }
  list.source =
      "KITTI split " + split + " under " + root + ": velodyne ground truth (" +
      (o.velodyne_duplicates == VelodyneDuplicates::kNearest ? std::string("nearest point per pixel")
                                          : std::string("as published: Monodepth2's export")) +
      ")" + (o.garg_crop ? ", Garg crop" : "");
  return list;
}

FrameList DatasetFrames(const std::string& path, const DepthEvaluationOptions& o, bool need_truth) {
  std::shared_ptr<const StereoDataset> data = OpenDataset(path);
  FrameList list;
  std::shared_ptr<const SyntheticGroundTruth> gt;
  if (auto g = OpenSyntheticGroundTruth(*data)) gt = std::make_shared<const SyntheticGroundTruth>(std::move(*g));
  D3VO_CHECK_AS(DataError, gt || !need_truth,
                path << " has no ground_truth/ folder (a rendered dataset): name the maps with --gt DIR, or use a "
                        "KITTI raw root with --split");
  const auto [first, end] = FrameRange(o.frames, data->NumFrames());
  const double fx = data->Rig().left().fx();
  for (size_t frame = first; frame < end; ++frame) {
    EvalFrame f;
    f.name = SixDigits(frame);
    f.what = "frame " + std::to_string(frame) + " of " + path;
    if (gt) {
      f.truth_file = gt->DepthPath(frame, Side::kLeft, ".pfm");
      f.truth = [gt, frame] { return gt->ReadDepth(frame, Side::kLeft); };
      f.flags = [gt, frame] { return gt->ReadFlags(frame, Side::kLeft); };
      std::error_code ec;
      if (fs::is_regular_file(gt->DepthPath(frame, Side::kRight, ".pfm"), ec)) {
        f.right_truth = [gt, frame] { return gt->ReadDepth(frame, Side::kRight); };
        f.right_flags = [gt, frame] { return gt->ReadFlags(frame, Side::kRight); };
      }
      f.dataset_frame = static_cast<long>(frame);
    }
    if (data->HasImage(frame, Side::kLeft)) {
      f.image = DepthInput{f.name, data->ImagePath(frame, Side::kLeft),
                           [data, frame] { return data->ReadRgb(frame, Side::kLeft); }, fx};
    }
    list.frames.push_back(std::move(f));
  }
  list.render = gt;
  list.source = data->layout() + " " + path + " frames " + std::to_string(first) + ".." + std::to_string(end - 1) +
                (gt ? ": the renderer's exact depth" : "");
  return list;
}

// A depth map file NAME.pfm or NAME.png (KITTI 16-bit) in `dir` or `dir/depth`; "" when none.
std::string FindMap(const std::string& dir, const std::string& name) {
  std::error_code ec;
  for (const fs::path& folder : {fs::path(dir), fs::path(dir) / "depth"}) {
    for (const char* ext : {".pfm", ".png"}) {
      const fs::path p = folder / (name + ext);
      if (fs::is_regular_file(p, ec)) return p.string();
    }
  }
  return "";
}

GreyImage ReadMap(const std::string& path) {
  return fs::path(path).extension() == ".pfm" ? ReadPfm(path) : ReadDepthPng(path);
}

// A predicted map: NaN or infinite depths are refused (clamped they would score as the depth cap,
// and median scaling would turn them into a scale of 0).
GreyImage ReadPrediction(const std::string& path) {
  GreyImage map = ReadMap(path);
  size_t bad = 0;
  const size_t n = static_cast<size_t>(map.width()) * map.height();
  for (size_t i = 0; i < n; ++i) bad += !std::isfinite(map.data()[i]);
  D3VO_CHECK_AS(DataError, bad == 0,
                "predicted map " << path << ": " << bad << " of " << n
                                 << " depths are NaN or infinite (a prediction from a diverged model?)");
  return map;
}

// ---------------------------------------------------------------- evaluation

struct Worst {
  double abs_rel = 0;
  std::string name;
  RgbImage image;  // Empty when the source has no image.
  GreyImage predicted, truth;
  GreyImage mask;      // The crop (empty: none).
  double scale = 1.0;  // The prediction's scale (median scaling).
};

RgbImage ErrorMap(const Worst& w, double min_depth, double max_depth) {
  const GreyImage& mask = w.mask;
  const double scale = w.scale;
  GreyImage error(w.truth.width(), w.truth.height(), 0.0f);
  for (int y = 0; y < error.height(); ++y) {
    for (int x = 0; x < error.width(); ++x) {
      const float t = w.truth.at(x, y);
      if (!(t > min_depth && t < max_depth) || (!mask.empty() && mask.at(x, y) == 0)) continue;
      const double p = std::clamp(w.predicted.at(x, y) * scale, min_depth, max_depth);
      error.at(x, y) = static_cast<float>(std::max(std::abs(p - t) / t, 1e-6));
    }
  }
  // Sparse ground truth (velodyne) is dilated for visibility: each point as a 3x3 block.
  GreyImage shown = error;
  for (int y = 1; y + 1 < error.height(); ++y) {
    for (int x = 1; x + 1 < error.width(); ++x) {
      if (error.at(x, y) == 0) continue;
      for (int dy = -1; dy <= 1; ++dy) {
        for (int dx = -1; dx <= 1; ++dx) {
          if (error.at(x + dx, y + dy) == 0) shown.at(x + dx, y + dy) = error.at(x, y);
        }
      }
    }
  }
  std::vector<RgbImage> panels;
  if (!w.image.empty() && w.image.width() == w.truth.width() && w.image.height() == w.truth.height()) {
    panels.push_back(w.image);
  }
  panels.push_back(ColourizeDepth(w.predicted));
  panels.push_back(ColourMap(shown, 0.5f));  // abs_rel 0 .. 0.5 (and above).
  return SideBySide(panels);
}

// ---------------------------------------------------------------- the frames

// The frames named by the inputs and their ground truth (before anything is checked to exist).
FrameList ListFrames(const DepthEvaluationOptions& o, const DepthEvaluationInputs& e) {
  FrameList list;
  if (!e.split.empty()) {
    D3VO_CHECK_AS(ConfigError, !e.data.empty(), "--split needs the KITTI raw root as DATA");
    list = SplitFrames(e.data, e.split, o);
  } else if (!e.data.empty()) {
    list = DatasetFrames(e.data, o, e.gt.empty());
  } else {
    D3VO_CHECK_AS(ConfigError, !e.gt.empty() && !e.pred.empty(),
                  "d3vo eval-depth needs DATA (a dataset folder, or a KITTI raw root with --split), or --gt DIR with "
                  "--pred DIR");
    for (const char* ext : {".pfm", ".png"}) {
      for (const std::string& file : ListFiles(e.gt, ext)) {
        const std::string name = fs::path(file).stem().string();
        if (std::any_of(list.frames.begin(), list.frames.end(), [&](const EvalFrame& f) { return f.name == name; }))
          continue;
        EvalFrame f;
        f.name = name;
        f.what = "ground-truth map " + file;
        list.frames.push_back(std::move(f));
      }
    }
    std::sort(list.frames.begin(), list.frames.end(),
              [](const EvalFrame& a, const EvalFrame& b) { return a.name < b.name; });
    D3VO_CHECK_AS(IoError, !list.frames.empty(), e.gt << " holds no depth map (.pfm or 16-bit .png)");
  }
  if (!e.gt.empty()) {
    list.source = (e.data.empty() ? std::string() : list.source + "; ") + "ground-truth maps in " + e.gt;
    for (EvalFrame& f : list.frames) {
      f.truth_file = FindMap(e.gt, f.name);
      const std::string file = f.truth_file;
      f.truth = [file] { return ReadMap(file); };
      f.crop = false;
      f.flags = f.right_truth = f.right_flags = nullptr;
      f.dataset_frame = -1;
    }
    list.render = nullptr;
  }
  return list;
}

// The frames whose ground truth, image and prediction are there; what is missing is an error
// naming the first, or (skip_missing) left out and listed in `skipped`.
std::vector<EvalFrame> PresentFrames(FrameList& list, const DepthEvaluationInputs& e, std::vector<std::string>* skipped) {
  std::vector<EvalFrame> frames;
  for (EvalFrame& f : list.frames) {
    std::error_code ec;
    std::string missing;
    if (f.truth_file.empty() || !fs::is_regular_file(f.truth_file, ec)) {
      missing = "no ground truth" + (f.truth_file.empty() ? std::string() : " (" + f.truth_file + ")");
    } else if (!e.model.empty() && !f.image) {
      missing = "no image";
    } else if (!e.pred.empty() && FindMap(e.pred, f.name).empty()) {
      missing = "no predicted map " + f.name + ".pfm/.png in " + e.pred;
    }
    if (missing.empty()) {
      frames.push_back(std::move(f));
      continue;
    }
    D3VO_CHECK_AS(IoError, e.skip_missing, f.what << ": " << missing << " (pass --skip-missing to leave it out)");
    skipped->push_back(f.what + ": " + missing);
  }
  D3VO_CHECK_AS(DataError, !frames.empty(), "no frame to evaluate (" << skipped->size() << " skipped)");
  if (!skipped->empty()) D3VO_LOG(Info) << "eval-depth: " << skipped->size() << " frames skipped (--skip-missing)";
  return frames;
}

// The split's velodyne ground truth into list.velodyne: from the cache, or built once and cached.
void LoadVelodyneTruth(const DepthEvaluationOptions& o, const DepthEvaluationInputs& e, FrameList& list) {
  std::ostringstream key;
  const VelodyneDuplicates rule = o.velodyne_duplicates;
  key << "v1\n" << EnumName(rule) << "\n"
      << fs::absolute(e.data).lexically_normal().string() << "\n" << ReadTextFile(e.split) << "\n";
  const std::vector<SplitEntry>& entries = list.entries;
  for (const SplitEntry& s : entries) {
    std::error_code ec;
    const std::string scan = SplitEntryVelodynePath(e.data, s);
    const auto size = fs::file_size(scan, ec);
    const auto time = fs::last_write_time(scan, ec).time_since_epoch().count();
    key << (ec ? 0 : size) << " " << (ec ? 0 : time) << "\n";
  }
  const GroundTruthCache cache(CacheDir(o.cache_dir), key.str());
  if (cache.Load(entries.size(), list.velodyne.get())) {
    D3VO_LOG(Info) << "eval-depth: velodyne ground truth from the cache " << cache.path();
    return;
  }
  std::map<std::string, KittiRawCalibration> calibrations;
  ProgressBar progress("ground truth", static_cast<long>(entries.size()));
  list.velodyne->assign(entries.size(), GreyImage());
  bool complete = true;
  for (size_t i = 0; i < entries.size(); ++i) {
    std::error_code ec;
    if (fs::is_regular_file(SplitEntryVelodynePath(e.data, entries[i]), ec)) {
      (*list.velodyne)[i] = SplitEntryGroundTruth(e.data, entries[i], &calibrations, rule);
    } else {
      complete = false;  // Skipped (skip_missing); not cached.
    }
    progress.Advance();
  }
  progress.Finish();
  if (complete && cache.Save(*list.velodyne)) D3VO_LOG(Info) << "eval-depth: ground truth cached in " << cache.path();
}

// ---------------------------------------------------------------- the metrics

// The ground-truth depth ranges the metrics are also given for (where the error comes from).
const std::vector<std::pair<double, double>>& Ranges() {
  static const std::vector<std::pair<double, double>> ranges = {{0, 10}, {10, 20}, {20, 40}, {40, 80}};
  return ranges;
}

double MedianOf(std::vector<double> v) {
  std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

// Every frame's metrics as they come (per_image.csv line by line), and what metrics.json reports.
class MetricsAccumulator {
 public:
  MetricsAccumulator(const DepthEvaluationOptions& o, bool median_scaling, const fs::path& out)
      : o_(o), median_scaling_(median_scaling), per_image_((out / "per_image.csv").string()) {
    per_image_.AppendLine("name,abs_rel,sq_rel,rmse,rmse_log,a1,a2,a3,pixels,scale\n");
  }

  // The left depth `predicted` of frame `f` (`image`: its image for the error map, or null).
  void Add(const EvalFrame& f, const RgbImage* image, const GreyImage& predicted) {
    const GreyImage truth = f.truth();
    D3VO_CHECK_AS(DataError, predicted.width() == truth.width() && predicted.height() == truth.height(),
                  f.what << ": the prediction is " << predicted.width() << "x" << predicted.height()
                         << " but the ground truth " << truth.width() << "x" << truth.height());
    GreyImage mask;
    if (f.crop) mask = CropMask(truth.width(), truth.height(), GargCrop(truth.width(), truth.height()));
    const GreyImage* m = mask.empty() ? nullptr : &mask;
    double scale = 1.0;
    if (median_scaling_) {
      scale = MedianScale(predicted, truth, o_.min_depth, o_.max_depth, m);
      ratios_.push_back(scale);
    }
    const DepthMetrics d = ComputeDepthMetrics(predicted, truth, o_.min_depth, o_.max_depth, scale, m);
    std::ostringstream line;
    line << std::setprecision(9) << f.name << "," << d.abs_rel << "," << d.sq_rel << "," << d.rmse << "," << d.rmse_log
         << "," << d.a1 << "," << d.a2 << "," << d.a3 << "," << d.pixels << "," << scale << "\n";
    per_image_.AppendLine(line.str());
    if (d.pixels == 0) {
      D3VO_LOG(Warning) << "eval-depth: " << f.what << " has no valid ground-truth pixel";
      return;
    }
    metrics_.push_back(d);
    AddParts(f, predicted, truth, m, scale);
    if (o_.worst_frames > 0) KeepIfWorst(Worst{d.abs_rel, f.name, image ? *image : RgbImage(), predicted, truth, mask, scale});
    ThrowIfInterrupted("eval-depth: interrupted after " + std::to_string(metrics_.size()) + " frames");
  }

  // What the VO's deep terms are fed: the right-depth head against the right image's depth, each
  // head's scale bias, the uncertainty's ranking of the left depth's errors.
  void AddTermInputs(const EvalFrame& f, const DepthMaps& maps) {
    if (f.right_truth && !maps.right_depth.empty()) {
      const GreyImage truth = f.right_truth();
      const DepthMetrics d = ComputeDepthMetrics(maps.right_depth, truth, o_.min_depth, o_.max_depth);
      if (d.pixels > 0) right_metrics_.push_back(d);
      const double right_scale = MedianScale(maps.right_depth, truth, o_.min_depth, o_.max_depth);
      if (right_scale > 0) right_scales_.push_back(right_scale);
      for (size_t r = 0; r < Ranges().size(); ++r) {
        GreyImage on(truth.width(), truth.height(), 0.0f);
        for (int i = 0; i < truth.width() * truth.height(); ++i) {
          on.data()[i] = truth.data()[i] >= Ranges()[r].first && truth.data()[i] < Ranges()[r].second ? 1.0f : 0.0f;
        }
        const DepthMetrics part =
            ComputeDepthMetrics(maps.right_depth, truth, o_.min_depth, o_.max_depth, 1.0, &on);
        if (part.pixels > 0) right_by_range_[r].push_back(part);
      }
    }
    const GreyImage truth = f.truth();
    GreyImage mask;
    if (f.crop) mask = CropMask(truth.width(), truth.height(), GargCrop(truth.width(), truth.height()));
    const double left_scale =
        MedianScale(maps.depth, truth, o_.min_depth, o_.max_depth, mask.empty() ? nullptr : &mask);
    if (left_scale > 0) left_scales_.push_back(left_scale);
    if (maps.uncertainty.empty()) return;
    calibration_.Add(maps.depth, truth, maps.uncertainty, f.flags ? f.flags() : GreyImage(), o_.min_depth,
                     o_.max_depth, 1.0, mask.empty() ? nullptr : &mask);
  }

  PoseQuality& pose_quality() { return pose_quality_; }

  // metrics.json's record (the error maps of the worst frames written to out/error_maps/).
  Json Finish(const fs::path& out) {
    per_image_ = LineFile();
    D3VO_CHECK_AS(DataError, !metrics_.empty(), "no frame had valid ground truth");
    const DepthMetrics mean = MeanDepthMetrics(metrics_);
    Json result{{"metrics", mean.ToJson()}, {"frames", metrics_.size()}};
    Json ranges_json = Json::array();
    for (size_t r = 0; r < Ranges().size(); ++r) {
      if (by_range_[r].empty()) continue;
      Json entry = MeanDepthMetrics(by_range_[r]).ToJson();
      entry["range_m"] = {Ranges()[r].first, Ranges()[r].second};
      entry["frames"] = by_range_[r].size();
      ranges_json.push_back(entry);
    }
    result["by_depth_range"] = ranges_json;
    Json surfaces_json = Json::array();
    for (size_t k = 0; k < Surfaces().size(); ++k) {
      if (by_surface_[k].empty()) continue;
      Json entry = MeanDepthMetrics(by_surface_[k]).ToJson();
      entry["surface"] = Surfaces()[k].name;
      entry["frames"] = by_surface_[k].size();
      entry["pixel_fraction"] = static_cast<double>(entry["pixels"].get<long>()) / std::max<long>(mean.pixels, 1);
      surfaces_json.push_back(entry);
    }
    if (!surfaces_json.empty()) result["by_surface"] = surfaces_json;
    const Json terms = TermInputsJson();
    if (!terms.empty()) result["term_inputs"] = terms;
    if (median_scaling_) result["median_scaling"] = ScalingJson();
    if (!worst_.empty()) result["worst_frames"] = WriteErrorMaps(out);
    return result;
  }

 private:
  // The metrics per depth range and per surface kind (renders with flags) of one frame.
  void AddParts(const EvalFrame& f, const GreyImage& predicted, const GreyImage& truth, const GreyImage* m,
                double scale) {
    // The metrics over the (cropped) pixels where `selected(i)` holds, added to `parts` when any.
    const auto add_part = [&](const auto& selected, std::vector<DepthMetrics>* parts) {
      GreyImage on(truth.width(), truth.height(), 0.0f);
      for (int i = 0; i < truth.width() * truth.height(); ++i) {
        on.data()[i] = selected(i) && (!m || m->data()[i] != 0) ? 1.0f : 0.0f;
      }
      const DepthMetrics part = ComputeDepthMetrics(predicted, truth, o_.min_depth, o_.max_depth, scale, &on);
      if (part.pixels > 0) parts->push_back(part);
    };
    for (size_t r = 0; r < Ranges().size(); ++r) {
      const auto [low, high] = Ranges()[r];
      add_part([&](int i) { return truth.data()[i] >= low && truth.data()[i] < high; }, &by_range_[r]);
    }
    const GreyImage flags = f.flags ? f.flags() : GreyImage();
    if (flags.empty() || flags.width() != truth.width() || flags.height() != truth.height()) return;
    for (size_t k = 0; k < Surfaces().size(); ++k) {
      const int bits = Surfaces()[k].bits;
      add_part(
          [&](int i) {
            const int v = static_cast<int>(flags.data()[i]);
            return bits == 0 ? v == 0 : (v & bits) != 0;
          },
          &by_surface_[k]);
    }
  }

  void KeepIfWorst(Worst w) {
    const size_t n = static_cast<size_t>(o_.worst_frames);
    if (worst_.size() >= n && w.abs_rel <= worst_.back().abs_rel) return;
    worst_.insert(std::upper_bound(worst_.begin(), worst_.end(), w,
                                   [](const Worst& a, const Worst& b) { return a.abs_rel > b.abs_rel; }),
                  std::move(w));
    if (worst_.size() > n) worst_.pop_back();
  }

  Json TermInputsJson() const {
    Json terms = Json::object();
    if (!left_scales_.empty()) terms["left_scale_median"] = MedianOf(left_scales_);
    if (!right_metrics_.empty()) {
      Json right{{"metrics", MeanDepthMetrics(right_metrics_).ToJson()}, {"frames", right_metrics_.size()}};
      Json by = Json::array();
      for (size_t r = 0; r < Ranges().size(); ++r) {
        if (right_by_range_[r].empty()) continue;
        Json entry = MeanDepthMetrics(right_by_range_[r]).ToJson();
        entry["range_m"] = {Ranges()[r].first, Ranges()[r].second};
        by.push_back(entry);
      }
      right["by_depth_range"] = by;
      if (!right_scales_.empty()) right["scale_median"] = MedianOf(right_scales_);
      terms["right_depth"] = right;
    }
    if (calibration_.pixels() > 0) terms["uncertainty"] = calibration_.ToJson();
    if (pose_quality_.pairs() > 0) terms["pose"] = pose_quality_.ToJson();
    return terms;
  }

  // The per-image scaling ratios: median, and std over mean.
  Json ScalingJson() const {
    std::vector<double> sorted = ratios_;
    std::sort(sorted.begin(), sorted.end());
    double mean_ratio = 0, var = 0;
    for (double r : ratios_) mean_ratio += r / ratios_.size();
    for (double r : ratios_) var += (r - mean_ratio) * (r - mean_ratio) / ratios_.size();
    return {{"median", sorted[sorted.size() / 2]}, {"std", std::sqrt(var) / std::max(mean_ratio, 1e-12)}};
  }

  Json WriteErrorMaps(const fs::path& out) const {
    CreateDirectories((out / "error_maps").string());
    Json list = Json::array();
    for (const Worst& w : worst_) {
      WriteRgb((out / "error_maps" / (w.name + ".png")).string(), ErrorMap(w, o_.min_depth, o_.max_depth));
      list.push_back({{"name", w.name}, {"abs_rel", w.abs_rel}});
    }
    return list;
  }

  const DepthEvaluationOptions& o_;
  const bool median_scaling_;
  LineFile per_image_;
  std::vector<DepthMetrics> metrics_;
  std::vector<double> ratios_;  // Median scaling's, per frame.
  std::vector<std::vector<DepthMetrics>> by_range_ = std::vector<std::vector<DepthMetrics>>(Ranges().size());
  std::vector<std::vector<DepthMetrics>> by_surface_ = std::vector<std::vector<DepthMetrics>>(Surfaces().size());
  std::vector<Worst> worst_;
  // The term inputs (a model on a render).
  std::vector<DepthMetrics> right_metrics_;
  std::vector<std::vector<DepthMetrics>> right_by_range_ = std::vector<std::vector<DepthMetrics>>(Ranges().size());
  // Per frame median(truth) / median(prediction) of each head: a scale bias the VO inherits.
  std::vector<double> left_scales_, right_scales_;
  UncertaintyCalibration calibration_;
  PoseQuality pose_quality_;
};

// PoseNet on each pair of consecutive frames evaluated, against the render's poses and exposures.
void AddPoseQuality(const DepthModel& model, const std::vector<EvalFrame>& frames, const SyntheticGroundTruth& gt,
                    PoseQuality* quality) {
  std::vector<size_t> pairs;
  for (size_t i = 1; i < frames.size(); ++i) {
    const long a = frames[i - 1].dataset_frame, b = frames[i].dataset_frame;
    if (a >= 0 && b == a + 1 && static_cast<size_t>(b) < gt.NumFrames()) pairs.push_back(i);
  }
  ProgressBar progress("posenet", static_cast<long>(pairs.size()));
  RgbImage previous;
  long previous_index = -1;
  for (size_t i : pairs) {
    const size_t a = static_cast<size_t>(frames[i - 1].dataset_frame), b = a + 1;
    if (previous_index != static_cast<long>(a)) previous = frames[i - 1].image->load();
    RgbImage current = frames[i].image->load();
    const PairPrediction p = model.PredictPair(previous, current);
    const SE3 truth = gt.poses()[b].world_from_cam.inverse() * gt.poses()[a].world_from_cam;
    const FrameExposure& e1 = gt.exposures()[a];
    const FrameExposure& e2 = gt.exposures()[b];
    const double true_a = e2.left_gain / e1.left_gain, true_b = e2.left_bias - true_a * e1.left_bias;
    quality->Add(p.second_from_first, truth, p.a, p.b, true_a, true_b);
    previous = std::move(current);
    previous_index = static_cast<long>(b);
    progress.Advance();
    ThrowIfInterrupted("eval-depth: interrupted during the PoseNet pairs");
  }
  progress.Finish();
}

// The model's maps of every frame into `acc`; returns what metrics.json calls the prediction.
std::string EvaluateModel(const DepthEvaluationOptions& o, const DepthEvaluationInputs& e, const FrameList& list,
                          const std::vector<EvalFrame>& frames, MetricsAccumulator* acc) {
  DepthModel model(e.model, e.device);
  if (!o.input_size.empty()) model.SetInputSize(o.input_size[0], o.input_size[1]);
  model.SetPrecision(o.precision);
  std::vector<DepthInput> inputs;
  for (const EvalFrame& f : frames) inputs.push_back(*f.image);
  // Heads the model was not trained for are not measured (their maps mean nothing).
  const bool terms = o.term_inputs && !e.median_scaling;
  PredictAll(
      model, inputs, o.batch, o.loader_threads, o.focal_scaling,
      [&](size_t i, const RgbImage& image, DepthMaps& maps) {
        acc->Add(frames[i], &image, maps.depth);
        if (!terms) return;
        if (!model.TrainedRightDepth()) maps.right_depth = GreyImage();
        if (!model.TrainedUncertainty()) maps.uncertainty = GreyImage();
        acc->AddTermInputs(frames[i], maps);
      },
      "eval-depth");
  if (terms && list.render && list.render->exposures().size() == list.render->NumFrames()) {
    AddPoseQuality(model, frames, *list.render, &acc->pose_quality());
  }
  return "model " + e.model + (o.precision == Precision::kFloat ? "" : std::string(" (") + EnumName(o.precision) + ")");
}

// The maps in e.pred of every frame into `acc`.
std::string EvaluateMaps(const DepthEvaluationOptions& o, const DepthEvaluationInputs& e,
                         const std::vector<EvalFrame>& frames, MetricsAccumulator* acc) {
  ProgressBar progress("eval-depth", static_cast<long>(frames.size()));
  for (const EvalFrame& f : frames) {
    const RgbImage image = f.image && o.worst_frames > 0 ? f.image->load() : RgbImage();
    acc->Add(f, image.empty() ? nullptr : &image, ReadPrediction(FindMap(e.pred, f.name)));
    progress.Advance();
  }
  progress.Finish();
  return "maps in " + e.pred;
}

}  // namespace

DepthEvaluation EvaluateDepth(const DepthEvaluationOptions& o, const DepthEvaluationInputs& e) {
  D3VO_CHECK_AS(ConfigError, e.model.empty() || e.pred.empty(), "give --model or --pred, not both");
  const bool predict = !e.model.empty() || !e.pred.empty();
  D3VO_CHECK_AS(ConfigError, predict || !e.write_gt.empty(), "d3vo eval-depth needs --model, --pred or --write-gt");
  D3VO_CHECK_AS(ConfigError, !predict || !e.out.empty(), "d3vo eval-depth needs --out DIR");
  D3VO_CHECK_AS(ConfigError, e.split.empty() || e.gt.empty(), "give --split (velodyne ground truth) or --gt, not both");
  FrameList list = ListFrames(o, e);
  std::vector<std::string> skipped;
  const std::vector<EvalFrame> frames = PresentFrames(list, e, &skipped);
  if (list.velodyne && e.gt.empty()) LoadVelodyneTruth(o, e, list);
  DepthEvaluation evaluation;
  if (!e.write_gt.empty()) {
    CreateDirectories(e.write_gt);
    for (const EvalFrame& f : frames) WritePfm((fs::path(e.write_gt) / (f.name + ".pfm")).string(), f.truth());
    evaluation.ground_truth_written = frames.size();
  }
  if (!predict) return evaluation;

  if (e.prepare_out) e.prepare_out();
  const fs::path out(e.out);
  MetricsAccumulator acc(o, e.median_scaling, out);
  InstallInterruptHandler();
  const std::string prediction =
      !e.model.empty() ? EvaluateModel(o, e, list, frames, &acc) : EvaluateMaps(o, e, frames, &acc);
  Json result = acc.Finish(out);
  // The sources first, as metrics.json has always listed them.
  Json record{{"metrics", result["metrics"]},
              {"frames", result["frames"]},
              {"skipped", skipped.size()},
              {"skipped_frames", skipped},
              {"ground_truth", list.source},
              {"prediction", prediction},
              {"depth_range", {o.min_depth, o.max_depth}},
              {"scaling", e.median_scaling ? "median (per image)" : "metric (none)"}};
  for (auto it = result.begin(); it != result.end(); ++it) {
    if (!record.contains(it.key())) record[it.key()] = it.value();
  }
  WriteFileAtomically((out / "metrics.json").string(), DumpJson(record, 2) + "\n");
  evaluation.metrics = std::move(record);
  return evaluation;
}

std::string DepthEvaluationReport(const Json& result, const std::string& out_dir) {
  std::ostringstream s;
  const fs::path out(out_dir);
  const bool median = result.contains("median_scaling");
  if (median) {
    s << std::fixed << std::setprecision(3) << "eval-depth: scaling ratios median "
      << result["median_scaling"]["median"].get<double>() << ", std/mean "
      << result["median_scaling"]["std"].get<double>() << "\n";
  }
  const size_t skipped = result["skipped"].get<size_t>();
  s << "eval-depth: " << result["frames"].get<size_t>() << " frames, " << result["ground_truth"].get<std::string>()
    << "; " << result["prediction"].get<std::string>() << "; " << (median ? "median scaling" : "metric") << ", depth "
    << result["depth_range"][0].get<double>() << ".." << result["depth_range"][1].get<double>() << " m";
  if (skipped > 0) s << "; " << skipped << " skipped";
  s << "\n";
  for (const std::string& n : DepthMetrics::Names()) s << std::setw(10) << n;
  s << "\n" << std::fixed << std::setprecision(4);
  const Json& m = result["metrics"];
  for (const std::string& n : DepthMetrics::Names()) s << std::setw(10) << m[n].get<double>();
  s << "\n";
  for (const Json& r : result["by_depth_range"]) {  // Where the error comes from.
    s << "  truth " << std::setprecision(0) << r["range_m"][0].get<double>() << "-" << r["range_m"][1].get<double>()
      << " m: " << std::setprecision(4) << "abs_rel " << r["abs_rel"].get<double>() << "  rmse "
      << r["rmse"].get<double>() << "  a1 " << r["a1"].get<double>() << "  (" << r["pixels"].get<long>()
      << " pixels)\n";
  }
  for (const Json& r : result.value("by_surface", Json::array())) {  // The renderer's surface kinds.
    s << "  " << std::left << std::setw(9) << r["surface"].get<std::string>() << std::right << " surfaces: abs_rel "
      << std::setprecision(4) << r["abs_rel"].get<double>() << "  rmse " << r["rmse"].get<double>() << "  a1 "
      << r["a1"].get<double>() << "  (" << std::setprecision(1) << 100 * r["pixel_fraction"].get<double>()
      << "% of the pixels)\n";
  }
  const Json terms = result.value("term_inputs", Json::object());
  if (terms.contains("right_depth")) {
    const Json& r = terms["right_depth"]["metrics"];
    s << "  right-depth head (virtual stereo) against the right image's depth: abs_rel " << std::setprecision(4)
      << r["abs_rel"].get<double>() << "  rmse " << r["rmse"].get<double>() << "  a1 " << r["a1"].get<double>()
      << "; median(truth)/median(prediction) per frame, median: right " << terms["right_depth"].value("scale_median", 0.0)
      << ", left " << terms.value("left_scale_median", 0.0) << "\n";
  }
  if (terms.contains("uncertainty")) {
    s << "  uncertainty (the weights): rank correlation with |log depth error| " << std::setprecision(3)
      << terms["uncertainty"]["rank_correlation"].get<double>() << "; abs_rel by sigma:\n"
      << UncertaintyCalibration::Table(terms["uncertainty"]);
  }
  if (terms.contains("pose")) {
    const Json& p = terms["pose"];
    s << "  PoseNet (the pose prior) on " << p["pairs"].get<size_t>() << " consecutive pairs: translation error "
      << std::setprecision(4) << p["translation_rmse_m"].get<double>() << " m RMS (steps of "
      << p["true_translation_mean_m"].get<double>() << " m), scale ratio " << p["scale_ratio_median"].get<double>()
      << " (median), rotation " << p["rotation_rmse_deg"].get<double>() << " deg RMS; a, b RMS error "
      << p["a_rmse"].get<double>() << ", " << p["b_rmse"].get<double>() << " (a = 1, b = 0: "
      << p["a_rmse_identity"].get<double>() << ", " << p["b_rmse_identity"].get<double>() << ")\n";
  }
  s << "  " << (out / "metrics.json").string() << ", per_image.csv"
    << (result.contains("worst_frames") ? ", error_maps/ (worst frames: image | prediction | abs_rel 0..0.5)" : "")
    << "\n";
  return s.str();
}

}  // namespace d3vo
