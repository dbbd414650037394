// `d3vo eval-depth`: the standard depth metrics of a model (or of maps another tool wrote) against
// ground truth: the KITTI Eigen split from raw velodyne scans, a rendered dataset's exact depth, or a
// folder of depth maps.
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <map>
#include <memory>
#include <optional>
#include <sstream>

#include "common/dataset.h"
#include "common/depth_metrics.h"
#include "common/error.h"
#include "common/files.h"
#include "common/image_io.h"
#include "common/interrupt.h"
#include "common/kitti.h"
#include "common/kitti_depth.h"
#include "common/logging.h"
#include "common/prediction_quality.h"
#include "infer/depth_model.h"
#include "tools/command.h"
#include "tools/depth_maps.h"

namespace d3vo {
namespace fs = std::filesystem;
namespace {

struct EvalDepthOptions {
  double min_depth = 1e-3;  // Ground truth outside (min_depth, max_depth) is not compared; predictions
  double max_depth = 80.0;  // are clamped to the same range (the literature's 1e-3 .. 80 m).
  bool garg_crop = true;    // KITTI split: compare inside Garg et al.'s crop only.
  // Frames of a dataset folder, "first:end" as Python slices (negative counts from the end;
  // "" = all), e.g. "1:-1" for the frames with both neighbours (what training validates on).
  std::string frames;
  int worst_frames = 5;  // Error maps of the worst frames by abs_rel (0: none).
  int batch = 4;
  int loader_threads = 2;
  bool focal_scaling = true;  // As `d3vo infer` (the dataset's fx against the training camera's).
  // Where the ground truth built from velodyne scans is kept between runs: "auto" =
  // $XDG_CACHE_HOME/d3vo or ~/.cache/d3vo; "" = no cache.
  std::string cache_dir = "auto";
  // Several velodyne points on one pixel of the KITTI split's ground truth: "as_published" (the maps
  // the literature's figures are computed on, Monodepth2's export with its index collision at the
  // image's left edge) or "nearest" (the nearest point everywhere). common/kitti_depth.h.
  VelodyneDuplicates velodyne_duplicates = VelodyneDuplicates::kAsPublished;
  std::vector<int> input_size;      // As `d3vo infer`'s: the networks' [width, height]; empty: the model's.
  Precision precision = Precision::kFloat;  // As `d3vo infer`'s: DepthNet's arithmetic, float | bf16.
  // With --model on a render: also what the VO's deep terms are fed: the right-depth head against
  // the right image's exact depth (virtual stereo), how the uncertainty ranks the depth errors (the
  // uncertainty weights), PoseNet's relative pose and a, b on consecutive frames against the true
  // poses and exposures (the pose prior and factors).
  bool term_inputs = true;

  template <class V>
  void VisitFields(V& v) {
    v("min_depth", min_depth);
    v("max_depth", max_depth);
    v("garg_crop", garg_crop);
    v("frames", frames);
    v("worst_frames", worst_frames);
    v("batch", batch);
    v("loader_threads", loader_threads);
    v("focal_scaling", focal_scaling);
    v("cache_dir", cache_dir);
    v("velodyne_duplicates", velodyne_duplicates);
    v("input_size", input_size);
    v("precision", precision);
    v("term_inputs", term_inputs);
  }
  void Check(const std::string& prefix) const {
    CheckModelInputSize(prefix, "input_size", input_size);
    CheckRange(prefix, "min_depth", min_depth, 0.0, 1e6);
    CheckRange(prefix, "max_depth", max_depth, min_depth, 1e7);
    CheckRange(prefix, "worst_frames", worst_frames, 0, 1000);
    CheckRange(prefix, "batch", batch, 1, 256);
    CheckRange(prefix, "loader_threads", loader_threads, 1, 64);
  }
};

struct EvalDepthCommandOptions {
  EvalDepthOptions eval_depth;
  template <class V>
  void VisitFields(V& v) {
    v("eval_depth", eval_depth);
  }
  void Check(const std::string& prefix) const {
    eval_depth.Check(prefix.empty() ? "eval_depth" : prefix + ".eval_depth");
  }
};

struct EvalDepthFlags {
  std::string data;      // KITTI raw root (with --split) or a dataset folder.
  std::string split;     // Split file (KITTI raw, velodyne ground truth).
  std::string gt;        // A folder of ground-truth maps instead.
  std::string model;     // Predict with this model...
  std::string pred;      // ... or read these maps.
  std::string write_gt;  // Write the ground truth used as PFM files here.
  bool median_scaling = false;
  bool skip_missing = false;
};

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

FrameList SplitFrames(const std::string& root, const std::string& split, const EvalDepthOptions& o) {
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

FrameList DatasetFrames(const std::string& path, const EvalDepthOptions& o, bool need_truth) {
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

int RunEvalDepth(const CommonFlags& flags, const EvalDepthFlags& given) {
  RefuseUnusedFlags(flags, "eval-depth", false, true);
  const EvalDepthCommandOptions options = ResolveCommandOptions<EvalDepthCommandOptions>(flags);
  if (PrintOptions(flags, OptionsToJson(options))) return 0;
  const EvalDepthOptions& o = options.eval_depth;
  EvalDepthFlags e = given;
  D3VO_CHECK_AS(ConfigError, e.model.empty() || e.pred.empty(), "give --model or --pred, not both");
  // Neither a model nor predictions (and not only writing the ground truth): the default model.
  const bool use_default = e.model.empty() && e.pred.empty() && e.write_gt.empty();
  const bool predict = use_default || !e.model.empty() || !e.pred.empty();
  D3VO_CHECK_AS(ConfigError, !predict || !flags.out.empty(), "d3vo eval-depth needs --out DIR");
  if (use_default) e.model = DefaultModel("eval-depth");
  D3VO_CHECK_AS(ConfigError, e.split.empty() || e.gt.empty(), "give --split (velodyne ground truth) or --gt, not both");

  // The frames and their ground truth.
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

  // What is missing: an error naming the first, or skipped and counted.
  std::vector<EvalFrame> frames;
  std::vector<std::string> skipped;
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
    skipped.push_back(f.what + ": " + missing);
  }
  D3VO_CHECK_AS(DataError, !frames.empty(), "no frame to evaluate (" << skipped.size() << " skipped)");
  if (!skipped.empty()) D3VO_LOG(Info) << "eval-depth: " << skipped.size() << " frames skipped (--skip-missing)";

  // Velodyne ground truth: from the cache, or built once and cached.
  if (list.velodyne && e.gt.empty()) {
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
    } else {
      std::map<std::string, KittiRawCalibration> calibrations;
      ProgressBar progress("ground truth", static_cast<long>(entries.size()));
      list.velodyne->assign(entries.size(), GreyImage());
      bool complete = true;
      for (size_t i = 0; i < entries.size(); ++i) {
        std::error_code ec;
        if (fs::is_regular_file(SplitEntryVelodynePath(e.data, entries[i]), ec)) {
          (*list.velodyne)[i] = SplitEntryGroundTruth(e.data, entries[i], &calibrations, rule);
        } else {
          complete = false;  // Skipped above (--skip-missing); not cached.
        }
        progress.Advance();
      }
      progress.Finish();
      if (complete && cache.Save(*list.velodyne)) {
        D3VO_LOG(Info) << "eval-depth: ground truth cached in " << cache.path();
      }
    }
  }
  if (!e.write_gt.empty()) {
    CreateDirectories(e.write_gt);
    for (const EvalFrame& f : frames) WritePfm((fs::path(e.write_gt) / (f.name + ".pfm")).string(), f.truth());
    std::cout << "eval-depth: wrote the ground truth of " << frames.size() << " frames to " << e.write_gt
              << " (NAME.pfm, float metres, 0 = none)\n";
    if (!predict) return 0;
  }

  PrepareOutputFolder(flags);
  WriteResolvedConfig(flags, "eval-depth", OptionsToJson(options));
  const fs::path out(flags.out);
  std::unique_ptr<LineFile> per_image = std::make_unique<LineFile>((out / "per_image.csv").string());
  per_image->AppendLine("name,abs_rel,sq_rel,rmse,rmse_log,a1,a2,a3,pixels,scale\n");

  std::vector<DepthMetrics> metrics;
  std::vector<double> ratios;
  // The same metrics per ground-truth depth range (where the error comes from).
  const std::vector<std::pair<double, double>> ranges = {{0, 10}, {10, 20}, {20, 40}, {40, 80}};
  std::vector<std::vector<DepthMetrics>> by_range(ranges.size());
  // And per surface kind where the ground truth is a render with flags.
  std::vector<std::vector<DepthMetrics>> by_surface(Surfaces().size());
  std::vector<Worst> worst;
  const auto evaluate = [&](const EvalFrame& f, const RgbImage* image, const GreyImage& predicted) {
    const GreyImage truth = f.truth();
    D3VO_CHECK_AS(DataError, predicted.width() == truth.width() && predicted.height() == truth.height(),
                  f.what << ": the prediction is " << predicted.width() << "x" << predicted.height()
                         << " but the ground truth " << truth.width() << "x" << truth.height());
    GreyImage mask;
    if (f.crop) mask = CropMask(truth.width(), truth.height(), GargCrop(truth.width(), truth.height()));
    const GreyImage* m = mask.empty() ? nullptr : &mask;
    double scale = 1.0;
    if (e.median_scaling) {
      scale = MedianScale(predicted, truth, o.min_depth, o.max_depth, m);
      ratios.push_back(scale);
    }
    const DepthMetrics d = ComputeDepthMetrics(predicted, truth, o.min_depth, o.max_depth, scale, m);
    std::ostringstream line;
    line << std::setprecision(9) << f.name << "," << d.abs_rel << "," << d.sq_rel << "," << d.rmse << "," << d.rmse_log
         << "," << d.a1 << "," << d.a2 << "," << d.a3 << "," << d.pixels << "," << scale << "\n";
    per_image->AppendLine(line.str());
    if (d.pixels == 0) {
      D3VO_LOG(Warning) << "eval-depth: " << f.what << " has no valid ground-truth pixel";
      return;
    }
    metrics.push_back(d);
    // The metrics over the (cropped) pixels where `selected(i)` holds, added to `parts` when any.
    const auto add_part = [&](const auto& selected, std::vector<DepthMetrics>* parts) {
      GreyImage on(truth.width(), truth.height(), 0.0f);
      for (int i = 0; i < truth.width() * truth.height(); ++i) {
        on.data()[i] = selected(i) && (!m || m->data()[i] != 0) ? 1.0f : 0.0f;
      }
      const DepthMetrics part = ComputeDepthMetrics(predicted, truth, o.min_depth, o.max_depth, scale, &on);
      if (part.pixels > 0) parts->push_back(part);
    };
    for (size_t r = 0; r < ranges.size(); ++r) {
      const auto [low, high] = ranges[r];
      add_part([&](int i) { return truth.data()[i] >= low && truth.data()[i] < high; }, &by_range[r]);
    }
    const GreyImage flags = f.flags ? f.flags() : GreyImage();
    if (!flags.empty() && flags.width() == truth.width() && flags.height() == truth.height()) {
      for (size_t k = 0; k < Surfaces().size(); ++k) {
        const int bits = Surfaces()[k].bits;
        add_part(
            [&](int i) {
              const int v = static_cast<int>(flags.data()[i]);
              return bits == 0 ? v == 0 : (v & bits) != 0;
            },
            &by_surface[k]);
      }
    }
    if (o.worst_frames > 0) {
      const bool enters = worst.size() < static_cast<size_t>(o.worst_frames) || d.abs_rel > worst.back().abs_rel;
      if (enters) {
        Worst w{d.abs_rel, f.name, image ? *image : RgbImage(), predicted, truth, mask, scale};
        worst.insert(std::upper_bound(worst.begin(), worst.end(), w,
                                      [](const Worst& a, const Worst& b) { return a.abs_rel > b.abs_rel; }),
                     std::move(w));
        if (worst.size() > static_cast<size_t>(o.worst_frames)) worst.pop_back();
      }
    }
    ThrowIfInterrupted("eval-depth: interrupted after " + std::to_string(metrics.size()) + " frames");
  };

  // What the VO's deep terms are fed (term_inputs: a model on a render).
  std::vector<DepthMetrics> right_metrics;
  std::vector<std::vector<DepthMetrics>> right_by_range(ranges.size());
  // Per frame median(truth) / median(prediction) of each head: a scale bias the VO inherits.
  std::vector<double> left_scales, right_scales;
  UncertaintyCalibration calibration;
  PoseQuality pose_quality;
  const auto evaluate_terms = [&](const EvalFrame& f, const DepthMaps& maps) {
    if (f.right_truth && !maps.right_depth.empty()) {
      const GreyImage truth = f.right_truth();
      const DepthMetrics d = ComputeDepthMetrics(maps.right_depth, truth, o.min_depth, o.max_depth);
      if (d.pixels > 0) right_metrics.push_back(d);
      const double right_scale = MedianScale(maps.right_depth, truth, o.min_depth, o.max_depth);
      if (right_scale > 0) right_scales.push_back(right_scale);
      for (size_t r = 0; r < ranges.size(); ++r) {
        GreyImage on(truth.width(), truth.height(), 0.0f);
        for (int i = 0; i < truth.width() * truth.height(); ++i) {
          on.data()[i] = truth.data()[i] >= ranges[r].first && truth.data()[i] < ranges[r].second ? 1.0f : 0.0f;
        }
        const DepthMetrics part = ComputeDepthMetrics(maps.right_depth, truth, o.min_depth, o.max_depth, 1.0, &on);
        if (part.pixels > 0) right_by_range[r].push_back(part);
      }
    }
    {
      const GreyImage truth = f.truth();
      GreyImage mask;
      if (f.crop) mask = CropMask(truth.width(), truth.height(), GargCrop(truth.width(), truth.height()));
      const double left_scale =
          MedianScale(maps.depth, truth, o.min_depth, o.max_depth, mask.empty() ? nullptr : &mask);
      if (left_scale > 0) left_scales.push_back(left_scale);
      if (maps.uncertainty.empty()) return;
      calibration.Add(maps.depth, truth, maps.uncertainty, f.flags ? f.flags() : GreyImage(), o.min_depth, o.max_depth,
                      1.0, mask.empty() ? nullptr : &mask);
    }
  };

  InstallInterruptHandler();
  std::string prediction_source;
  if (!e.model.empty()) {
    DepthModel model(e.model, flags.device);
    if (!o.input_size.empty()) model.SetInputSize(o.input_size[0], o.input_size[1]);
    model.SetPrecision(o.precision);
    prediction_source = "model " + e.model + (o.precision == Precision::kFloat ? "" : std::string(" (") + EnumName(o.precision) + ")");
    std::vector<DepthInput> inputs;
    for (const EvalFrame& f : frames) inputs.push_back(*f.image);
    // Heads the model was not trained for are not measured (their maps mean nothing).
    const bool terms = o.term_inputs && !e.median_scaling;
    PredictAll(
        model, inputs, o.batch, o.loader_threads, o.focal_scaling,
        [&](size_t i, const RgbImage& image, DepthMaps& maps) {
          evaluate(frames[i], &image, maps.depth);
          if (!terms) return;
          if (!model.TrainedRightDepth()) maps.right_depth = GreyImage();
          if (!model.TrainedUncertainty()) maps.uncertainty = GreyImage();
          evaluate_terms(frames[i], maps);
        },
        "eval-depth");
    // PoseNet on each pair of consecutive frames evaluated, against the render's poses and exposures.
    if (terms && list.render && list.render->exposures().size() == list.render->NumFrames()) {
      const SyntheticGroundTruth& gt = *list.render;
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
        pose_quality.Add(p.second_from_first, truth, p.a, p.b, true_a, true_b);
        previous = std::move(current);
        previous_index = static_cast<long>(b);
        progress.Advance();
        ThrowIfInterrupted("eval-depth: interrupted during the PoseNet pairs");
      }
      progress.Finish();
    }
  } else {
    prediction_source = "maps in " + e.pred;
    ProgressBar progress("eval-depth", static_cast<long>(frames.size()));
    for (const EvalFrame& f : frames) {
      const RgbImage image = f.image && o.worst_frames > 0 ? f.image->load() : RgbImage();
      evaluate(f, image.empty() ? nullptr : &image, ReadPrediction(FindMap(e.pred, f.name)));
      progress.Advance();
    }
    progress.Finish();
  }
  per_image.reset();
  D3VO_CHECK_AS(DataError, !metrics.empty(), "no frame had valid ground truth");
  const DepthMetrics mean = MeanDepthMetrics(metrics);

  Json result{{"metrics", mean.ToJson()},
              {"frames", metrics.size()},
              {"skipped", skipped.size()},
              {"skipped_frames", skipped},
              {"ground_truth", list.source},
              {"prediction", prediction_source},
              {"depth_range", {o.min_depth, o.max_depth}},
              {"scaling", e.median_scaling ? "median (per image)" : "metric (none)"}};
  Json ranges_json = Json::array();
  for (size_t r = 0; r < ranges.size(); ++r) {
    if (by_range[r].empty()) continue;
    Json entry = MeanDepthMetrics(by_range[r]).ToJson();
    entry["range_m"] = {ranges[r].first, ranges[r].second};
    entry["frames"] = by_range[r].size();
    ranges_json.push_back(entry);
  }
  result["by_depth_range"] = ranges_json;
  Json surfaces_json = Json::array();
  for (size_t k = 0; k < Surfaces().size(); ++k) {
    if (by_surface[k].empty()) continue;
    Json entry = MeanDepthMetrics(by_surface[k]).ToJson();
    entry["surface"] = Surfaces()[k].name;
    entry["frames"] = by_surface[k].size();
    entry["pixel_fraction"] = static_cast<double>(entry["pixels"].get<long>()) / std::max<long>(mean.pixels, 1);
    surfaces_json.push_back(entry);
  }
  if (!surfaces_json.empty()) result["by_surface"] = surfaces_json;
  // What the VO's deep terms are fed.
  Json term_inputs = Json::object();
  const auto median_of = [](std::vector<double> v) {
    std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
    return v[v.size() / 2];
  };
  if (!left_scales.empty()) term_inputs["left_scale_median"] = median_of(left_scales);
  if (!right_metrics.empty()) {
    Json right{{"metrics", MeanDepthMetrics(right_metrics).ToJson()}, {"frames", right_metrics.size()}};
    Json by = Json::array();
    for (size_t r = 0; r < ranges.size(); ++r) {
      if (right_by_range[r].empty()) continue;
      Json entry = MeanDepthMetrics(right_by_range[r]).ToJson();
      entry["range_m"] = {ranges[r].first, ranges[r].second};
      by.push_back(entry);
    }
    right["by_depth_range"] = by;
    if (!right_scales.empty()) right["scale_median"] = median_of(right_scales);
    term_inputs["right_depth"] = right;
  }
  if (calibration.pixels() > 0) term_inputs["uncertainty"] = calibration.ToJson();
  if (pose_quality.pairs() > 0) term_inputs["pose"] = pose_quality.ToJson();
  if (!term_inputs.empty()) result["term_inputs"] = term_inputs;
  if (e.median_scaling) {
    std::vector<double> sorted = ratios;
    std::sort(sorted.begin(), sorted.end());
    double mean_ratio = 0, var = 0;
    for (double r : ratios) mean_ratio += r / ratios.size();
    for (double r : ratios) var += (r - mean_ratio) * (r - mean_ratio) / ratios.size();
    const double median = sorted[sorted.size() / 2];
    result["median_scaling"] = {{"median", median}, {"std", std::sqrt(var) / std::max(mean_ratio, 1e-12)}};
    std::cout << std::fixed << std::setprecision(3) << "eval-depth: scaling ratios median " << median << ", std/mean "
              << std::sqrt(var) / std::max(mean_ratio, 1e-12) << "\n";
  }
  if (!worst.empty()) {
    CreateDirectories((out / "error_maps").string());
    Json list_json = Json::array();
    for (const Worst& w : worst) {
      WriteRgb((out / "error_maps" / (w.name + ".png")).string(), ErrorMap(w, o.min_depth, o.max_depth));
      list_json.push_back({{"name", w.name}, {"abs_rel", w.abs_rel}});
    }
    result["worst_frames"] = list_json;
  }
  WriteFileAtomically((out / "metrics.json").string(), DumpJson(result, 2) + "\n");

  std::cout << "eval-depth: " << metrics.size() << " frames, " << list.source << "; " << prediction_source << "; "
            << (e.median_scaling ? "median scaling" : "metric") << ", depth " << o.min_depth << ".." << o.max_depth
            << " m";
  if (!skipped.empty()) std::cout << "; " << skipped.size() << " skipped";
  std::cout << "\n";
  for (const std::string& n : DepthMetrics::Names()) std::cout << std::setw(10) << n;
  std::cout << "\n" << std::fixed << std::setprecision(4);
  const Json m = mean.ToJson();
  for (const std::string& n : DepthMetrics::Names()) std::cout << std::setw(10) << m[n].get<double>();
  std::cout << "\n";
  for (const Json& r : ranges_json) {  // Where the error comes from.
    std::cout << "  truth " << std::setprecision(0) << r["range_m"][0].get<double>() << "-"
              << r["range_m"][1].get<double>() << " m: " << std::setprecision(4) << "abs_rel "
              << r["abs_rel"].get<double>() << "  rmse " << r["rmse"].get<double>() << "  a1 " << r["a1"].get<double>()
              << "  (" << r["pixels"].get<long>() << " pixels)\n";
  }
  for (const Json& r : surfaces_json) {  // The renderer's surface kinds (rendered ground truth only).
    std::cout << "  " << std::left << std::setw(9) << r["surface"].get<std::string>() << std::right
              << " surfaces: abs_rel " << std::setprecision(4) << r["abs_rel"].get<double>() << "  rmse "
              << r["rmse"].get<double>() << "  a1 " << r["a1"].get<double>() << "  (" << std::setprecision(1)
              << 100 * r["pixel_fraction"].get<double>() << "% of the pixels)\n";
  }
  if (term_inputs.contains("right_depth")) {
    const Json& r = term_inputs["right_depth"]["metrics"];
    std::cout << "  right-depth head (virtual stereo) against the right image's depth: abs_rel " << std::setprecision(4)
              << r["abs_rel"].get<double>() << "  rmse " << r["rmse"].get<double>() << "  a1 " << r["a1"].get<double>()
              << "; median(truth)/median(prediction) per frame, median: right "
              << term_inputs["right_depth"].value("scale_median", 0.0) << ", left "
              << term_inputs.value("left_scale_median", 0.0) << "\n";
  }
  if (calibration.pixels() > 0) {
    std::cout << "  uncertainty (the weights): rank correlation with |log depth error| " << std::setprecision(3)
              << calibration.RankCorrelation() << "; abs_rel by sigma:\n"
              << calibration.Table();
  }
  if (pose_quality.pairs() > 0) {
    const Json p = pose_quality.ToJson();
    std::cout << "  PoseNet (the pose prior) on " << p["pairs"].get<size_t>()
              << " consecutive pairs: translation error " << std::setprecision(4)
              << p["translation_rmse_m"].get<double>() << " m RMS (steps of "
              << p["true_translation_mean_m"].get<double>() << " m), scale ratio "
              << p["scale_ratio_median"].get<double>() << " (median), rotation " << p["rotation_rmse_deg"].get<double>()
              << " deg RMS; a, b RMS error " << p["a_rmse"].get<double>() << ", " << p["b_rmse"].get<double>()
              << " (a = 1, b = 0: " << p["a_rmse_identity"].get<double>() << ", " << p["b_rmse_identity"].get<double>()
              << ")\n";
  }
  std::cout << "  " << (out / "metrics.json").string() << ", per_image.csv"
            << (worst.empty() ? "" : ", error_maps/ (worst frames: image | prediction | abs_rel 0..0.5)") << "\n";
  return 0;
}

}  // namespace

Command EvalDepthCommand() {
  auto f = std::make_shared<EvalDepthFlags>();
  Command command;
  command.name = "eval-depth";
  command.summary = kEvalDepthSummary;
  command.add_flags = [f](CLI::App* app) {
    app->add_option("data", f->data, "KITTI raw root (with --split) or a dataset folder");
    app->add_option("--split", f->split, "Split file (e.g. splits/eigen/test_files.txt): velodyne ground truth");
    app->add_option("--gt", f->gt, "Folder of ground-truth maps NAME.pfm / NAME.png (KITTI 16-bit)");
    app->add_option("--model", f->model, "Predict with this model file (default: the default model, models/README.md)");
    app->add_option("--pred", f->pred, "Predicted maps NAME.pfm / NAME.png (d3vo infer's depth/ folder or its --out)");
    app->add_option("--write-gt", f->write_gt, "Write the ground truth used, one NAME.pfm per frame");
    app->add_flag("--median-scaling", f->median_scaling, "Scale each prediction by median(truth)/median(prediction)");
    app->add_flag("--skip-missing", f->skip_missing, "Leave out frames without ground truth or image (counted)");
  };
  command.run = [f](const CommonFlags& flags) { return RunEvalDepth(flags, *f); };
  return command;
}

}  // namespace d3vo
