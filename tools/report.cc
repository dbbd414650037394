#include "tools/report.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <map>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <set>
#include <sstream>

#include "common/error.h"
#include "common/files.h"
#include "common/trajectory.h"
#include "tools/odometry_metrics.h"
#include "tools/plot.h"

namespace d3vo {
namespace fs = std::filesystem;
namespace {

// ---------------------------------------------------------------- small helpers

const std::array<std::array<int, 3>, 8> kPalette = {{{214, 39, 40},
                                                     {31, 119, 180},
                                                     {44, 160, 44},
                                                     {255, 127, 14},
                                                     {148, 103, 189},
                                                     {140, 86, 75},
                                                     {227, 119, 194},
                                                     {23, 190, 207}}};
const std::array<int, 3> kTruthColour = {60, 60, 60};
constexpr int kPictureWidth = 1400;

// A JSON file's content, or why there is none.
struct Loaded {
  Json json;
  std::string problem;  // "" when loaded.
  bool ok() const { return problem.empty(); }
};

Loaded TryLoadJson(const fs::path& path) {
  Loaded loaded;
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) {
    loaded.problem = path.filename().string() + " absent";
    return loaded;
  }
  try {
    loaded.json = LoadJsonFile(path.string());
  } catch (const std::exception& e) {
    loaded.problem = path.filename().string() + " unreadable (" + WithoutLocation(e) + ")";
  }
  return loaded;
}

// The records of a JSON-lines file that parse (a line cut off by an interruption is skipped).
std::vector<Json> LoadJsonLines(const fs::path& path, size_t* bad_lines) {
  std::vector<Json> records;
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line)) {
    if (Trim(line).empty()) continue;
    Json record = Json::parse(line, nullptr, false);
    if (record.is_discarded() || !record.is_object()) {
      if (bad_lines) ++*bad_lines;
      continue;
    }
    records.push_back(std::move(record));
  }
  return records;
}

// json[a][b]... or null when any step is missing.
Json Get(const Json& json, std::initializer_list<const char*> path) {
  const Json* at = &json;
  for (const char* key : path) {
    if (!at->is_object() || !at->contains(key)) return nullptr;
    at = &(*at)[key];
  }
  return *at;
}

std::optional<double> Number(const Json& value) {
  if (value.is_number()) return value.get<double>();
  return std::nullopt;
}

std::string Fixed(const Json& value, int precision, const std::string& unit = "") {
  const std::optional<double> v = Number(value);
  if (!v || !std::isfinite(*v)) return "<span class=\"na\">n/a</span>";
  std::ostringstream out;
  out << std::fixed << std::setprecision(precision) << *v << unit;
  return out.str();
}

std::string Text(const Json& value) {
  if (value.is_string()) return EscapeMarkup(value.get<std::string>());
  if (value.is_null()) return "<span class=\"na\">n/a</span>";
  return EscapeMarkup(value.dump());
}

std::string ReadBytes(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream bytes;
  bytes << in.rdbuf();
  return bytes.str();
}

std::string FormatUtcNow() {
  const std::time_t now = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  std::tm tm{};
  gmtime_r(&now, &tm);
  std::ostringstream out;
  out << std::put_time(&tm, "%Y-%m-%d %H:%M UTC");
  return out.str();
}

// ---------------------------------------------------------------- the page

class Page {
 public:
  explicit Page(Report* report) : report_(report) {}

  std::ostringstream& html() { return html_; }

  void Plot(const PlotSpec& spec, const std::string& id) {
    html_ << "<img class=\"plot\" id=\"" << EscapeMarkup(id) << "\" alt=\"" << EscapeMarkup(spec.title)
          << "\" src=\"data:image/svg+xml;base64," << Base64(RenderSvg(spec)) << "\">\n";
    ++report_->plots;
  }

  // A picture file, as JPEG at most kPictureWidth wide (the page stays a few MB); one that does
  // not decode is shown as absent.
  void Picture(const fs::path& path, const std::string& caption) {
    const std::string bytes = ReadBytes(path);
    cv::Mat image = cv::imdecode(cv::Mat(1, static_cast<int>(bytes.size()), CV_8U, const_cast<char*>(bytes.data())),
                                 cv::IMREAD_COLOR);
    if (image.empty()) {
      Absent(path.string() + " (not a readable image)");
      return;
    }
    if (image.cols > kPictureWidth) {
      cv::resize(image, image, {kPictureWidth, std::max(1, image.rows * kPictureWidth / image.cols)}, 0, 0,
                 cv::INTER_AREA);
    }
    std::vector<uchar> jpeg;
    cv::imencode(".jpg", image, jpeg, {cv::IMWRITE_JPEG_QUALITY, 85});
    html_ << "<figure><img class=\"picture\" src=\"data:image/jpeg;base64,"
          << Base64(std::string(jpeg.begin(), jpeg.end())) << "\"><figcaption>" << EscapeMarkup(caption)
          << "</figcaption></figure>\n";
    ++report_->images;
  }

  // A part the inputs do not hold: said where it would be, and listed.
  void Absent(const std::string& what, const std::string& how = "") {
    html_ << "<p class=\"absent\">Absent: " << EscapeMarkup(what) << (how.empty() ? "" : ". " + EscapeMarkup(how))
          << "</p>\n";
    report_->absent.push_back(what);
  }

  void Table(const std::vector<std::string>& header, const std::vector<std::vector<std::string>>& rows,
             const std::string& id = "") {
    html_ << "<table" << (id.empty() ? "" : " id=\"" + id + "\"") << "><tr>";
    for (const std::string& h : header) html_ << "<th>" << h << "</th>";
    html_ << "</tr>\n";
    for (const auto& row : rows) {
      html_ << "<tr>";
      for (const std::string& cell : row) html_ << "<td>" << cell << "</td>";
      html_ << "</tr>\n";
    }
    html_ << "</table>\n";
  }

 private:
  Report* report_;
  std::ostringstream html_;
};

std::vector<const ReportRun*> RunsOf(const std::vector<ReportRun>& runs, const std::string& kind) {
  std::vector<const ReportRun*> out;
  for (const ReportRun& r : runs) {
    if (r.kind == kind) out.push_back(&r);
  }
  return out;
}

// ---------------------------------------------------------------- odometry

// A trajectory paired with its ground truth, aligned, with its per-pose errors and keyframes.
struct EvaluatedTrajectory {
  std::string label;  // Run label (+ sequence when the folder holds several).
  std::string gt_path;
  std::vector<SE3> truth, estimate;  // Estimate aligned.
  std::vector<double> errors, distance;
  std::vector<size_t> keyframes;  // Pair indices.
  std::string alignment;
  std::string problem;  // Why there is no trajectory ("" when there is).
};

// The vo folder an estimate file lies in, if it is one.
std::string VoFolderOf(const std::string& estimate) {
  const fs::path folder = fs::path(estimate).parent_path();
  const Loaded run = TryLoadJson(folder / "run.json");
  if (run.ok() && Get(run.json, {"command"}) == "vo") return folder.string();
  return "";
}

std::vector<size_t> KeyframePairs(const std::string& vo_folder, const PosePairs& pairs, bool by_index) {
  std::vector<size_t> keyframes;
  if (vo_folder.empty()) return keyframes;
  const std::vector<Json> frames = LoadJsonLines(fs::path(vo_folder) / "frames.jsonl", nullptr);
  for (size_t k = 0; k < frames.size(); ++k) {
    if (Get(frames[k], {"keyframe"}) != true) continue;
    if (by_index) {
      if (k < pairs.estimate.size()) keyframes.push_back(k);
      continue;
    }
    const std::optional<double> t = Number(Get(frames[k], {"timestamp"}));
    if (!t || pairs.timestamps.empty()) continue;
    const auto it = std::lower_bound(pairs.timestamps.begin(), pairs.timestamps.end(), *t - 1e-6);
    if (it != pairs.timestamps.end() && std::abs(*it - *t) < 0.05) keyframes.push_back(it - pairs.timestamps.begin());
  }
  return keyframes;
}

EvaluatedTrajectory EvaluateTrajectory(const Json& sequence, const Json& config, ReportAlignment align_option,
                                       const std::string& label) {
  EvaluatedTrajectory t;
  t.label = label;
  try {
    const std::string est_path = Get(sequence, {"estimate"}).get<std::string>();
    t.gt_path = Get(sequence, {"ground_truth"}).get<std::string>();
    const TrajectoryFormat est_format = ParseTrajectoryFormat(Get(sequence, {"estimate_format"}).get<std::string>());
    const TrajectoryFormat gt_format = ParseTrajectoryFormat(Get(sequence, {"ground_truth_format"}).get<std::string>());
    const Trajectory est = ReadTrajectory(est_path, est_format);
    const Trajectory gt = ReadTrajectory(t.gt_path, gt_format);
    const bool by_index = Get(sequence, {"association"}) == "index";
    const double max_dt = Number(Get(config, {"max_dt"})).value_or(0.02);
    const double offset = Number(Get(config, {"offset"})).value_or(0.0);
    const PosePairs pairs = by_index ? PairByIndex(est, gt, est_path, t.gt_path)
                                     : PairByTimestamp(est, gt, max_dt, offset, est_path, t.gt_path);
    std::string align = EnumName(align_option);
    if (align_option == ReportAlignment::kOwn) {
      align = Get(config, {"align"}).is_string() ? Get(config, {"align"}).get<std::string>() : "se3";
    }
    t.alignment = align;
    const size_t first_n = static_cast<size_t>(Number(Get(config, {"align_first"})).value_or(0));
    const AteResult ate = EvaluateAte(pairs, ParseAlignment(align), first_n);
    t.truth = pairs.ground_truth;
    t.estimate = TransformPoses(ate.gt_from_est, pairs.estimate);
    t.errors = ate.errors;
    t.distance = DistanceTravelled(pairs.ground_truth);
    t.keyframes = KeyframePairs(VoFolderOf(est_path), pairs, by_index);
  } catch (const std::exception& e) {
    t.problem = WithoutLocation(e);
  }
  return t;
}

void WriteTrajectoryPlots(Page* page, const EvaluatedTrajectory& t, int index) {
  const std::string align = " (" + t.alignment + " aligned)";
  const double max_error = std::max(1e-9, *std::max_element(t.errors.begin(), t.errors.end()));
  PlotSeries coloured = TrajectorySeries(t.estimate, true, "", kPalette[0], false);
  for (double e : t.errors) coloured.colours.push_back(ScaleColour(e / max_error));
  std::ostringstream label;
  label << "estimate: error 0 (blue) .. " << std::setprecision(3) << max_error << " m (red)";
  coloured.label = label.str();
  PlotSeries keyframes;
  keyframes.label = "keyframes (" + std::to_string(t.keyframes.size()) + ")";
  keyframes.markers = true;
  keyframes.rgb = {150, 150, 150};
  for (size_t k : t.keyframes) {
    keyframes.x.push_back(t.estimate[k].translation()(0));
    keyframes.y.push_back(t.estimate[k].translation()(2));
  }
  PlotSpec top{t.label + ": top view" + align,
               "x [m]",
               "z [m]",
               true,
               900,
               640,
               {TrajectorySeries(t.truth, true, "ground truth", kTruthColour, true)}};
  if (!t.keyframes.empty()) top.series.push_back(keyframes);  // Under the estimate.
  top.series.push_back(coloured);
  page->Plot(top, "trajectory-top-" + std::to_string(index));
  PlotSpec side{t.label + ": side view" + align,
                "z [m]",
                "height -y [m]",
                false,
                900,
                360,
                {TrajectorySeries(t.truth, false, "ground truth", kTruthColour, true),
                 TrajectorySeries(t.estimate, false, "estimate", kPalette[0], false)}};
  page->Plot(side, "trajectory-side-" + std::to_string(index));
  PlotSeries error;
  error.label = "position error";
  error.rgb = kPalette[0];
  error.x = t.distance;
  error.y = t.errors;
  PlotSpec curve{t.label + ": position error against distance" + align,
                 "distance travelled [m]",
                 "error [m]",
                 false,
                 900,
                 360,
                 {error}};
  page->Plot(curve, "error-distance-" + std::to_string(index));
}

void WriteOdometry(Page* page, const std::vector<ReportRun>& runs, const ReportOptions& options, Report* report) {
  page->html() << "<h2 id=\"odometry\">Odometry</h2>\n";
  const std::vector<const ReportRun*> evals = RunsOf(runs, "eval-odom");
  if (evals.empty()) {
    page->Absent("trajectory evaluation (no eval-odom folder among the inputs)",
                 "d3vo eval-odom --est VO/poses.txt --gt GROUND_TRUTH --out DIR writes one");
    return;
  }
  std::vector<std::vector<std::string>> rows;
  std::vector<EvaluatedTrajectory> trajectories;
  for (const ReportRun* run : evals) {
    const Loaded metrics = TryLoadJson(fs::path(run->path) / "metrics.json");
    const Loaded config = TryLoadJson(fs::path(run->path) / "config.json");
    if (!metrics.ok() || !Get(metrics.json, {"sequences"}).is_array()) {
      page->Absent(run->label + ": " + (metrics.ok() ? "metrics.json without sequences" : metrics.problem));
      continue;
    }
    const Json sequences = Get(metrics.json, {"sequences"});
    for (const Json& sequence : sequences) {
      const std::string name = Get(sequence, {"name"}).is_string() ? Get(sequence, {"name"}).get<std::string>() : "";
      const std::string label = sequences.size() > 1 ? run->label + "/" + name : run->label;
      const std::string estimate =
          Get(sequence, {"estimate"}).is_string() ? Get(sequence, {"estimate"}).get<std::string>() : "";
      const std::string vo_folder = VoFolderOf(estimate);
      const Json vo = vo_folder.empty() ? Json(nullptr) : TryLoadJson(fs::path(vo_folder) / "summary.json").json;
      const Json sim3_scale = Get(sequence, {"ate_m", "sim3", "scale"});
      const Json scale_error =
          Number(sim3_scale) ? Json(100.0 * std::abs(Number(sim3_scale).value() - 1.0)) : Json(nullptr);
      Json row = {{"run", label},
                  {"mode", Get(vo, {"mode"})},
                  {"depth", Get(vo, {"depth"})},
                  {"frames", Get(vo, {"frames"})},
                  {"lost", Get(vo, {"lost"})},
                  {"t_rel_percent", Get(sequence, {"kitti", "t_rel_percent"})},
                  {"r_rel_deg_per_100m", Get(sequence, {"kitti", "r_rel_deg_per_100m"})},
                  {"ate_se3_m", Get(sequence, {"ate_m", "se3", "rmse"})},
                  {"ate_sim3_m", Get(sequence, {"ate_m", "sim3", "rmse"})},
                  {"sim3_scale", sim3_scale},
                  {"scale_error_percent", scale_error},
                  {"ms_per_frame_median", Get(vo, {"ms_per_frame", "median"})},
                  {"path_m", Get(sequence, {"path_length_m"})}};
      report->odometry.push_back(row);
      rows.push_back({EscapeMarkup(label), Text(row["mode"]), Text(row["depth"]), Text(row["frames"]),
                      Text(row["lost"]), Fixed(row["t_rel_percent"], 2), Fixed(row["r_rel_deg_per_100m"], 3),
                      Fixed(row["ate_se3_m"], 3), Fixed(row["ate_sim3_m"], 3), Fixed(row["sim3_scale"], 4),
                      Fixed(row["scale_error_percent"], 1), Fixed(row["ms_per_frame_median"], 1)});
      trajectories.push_back(EvaluateTrajectory(sequence, config.json, options.align, label));
    }
  }
  page->html() << "<p>t_rel / r_rel: the KITTI benchmark's (segments of 100..800 m, no alignment); ATE: RMSE of the "
                  "positions after SE(3) / Sim(3) alignment; scale: the Sim(3) alignment's (ground truth = s x "
                  "estimate; below 1: the estimate is too long); ms/frame: median of the VO's frames.</p>\n";
  page->Table({"run", "mode", "depth", "frames", "lost", "t_rel [%]", "r_rel [&deg;/100 m]", "ATE SE3 [m]",
               "ATE Sim3 [m]", "scale", "scale error [%]", "ms/frame"},
              rows, "odometry-table");

  // Runs on the same ground truth overlaid (the ablation's picture).
  std::map<std::string, std::vector<const EvaluatedTrajectory*>> by_truth;
  for (const EvaluatedTrajectory& t : trajectories) {
    if (t.problem.empty()) by_truth[t.gt_path].push_back(&t);
  }
  int group = 0;
  for (const auto& [gt_path, group_runs] : by_truth) {
    if (group_runs.size() < 2) continue;
    for (bool top : {true, false}) {
      PlotSpec spec{"overlaid on " + fs::path(gt_path).filename().string() + (top ? ": top view" : ": side view"),
                    top ? "x [m]" : "z [m]",
                    top ? "z [m]" : "height -y [m]",
                    top,
                    900,
                    top ? 640 : 360,
                    {TrajectorySeries(group_runs.front()->truth, top, "ground truth", kTruthColour, true)}};
      for (size_t i = 0; i < group_runs.size(); ++i) {
        spec.series.push_back(TrajectorySeries(group_runs[i]->estimate, top,
                                               group_runs[i]->label + " (" + group_runs[i]->alignment + ")",
                                               kPalette[i % kPalette.size()], false));
      }
      page->Plot(spec, "overlay-" + std::string(top ? "top-" : "side-") + std::to_string(group));
    }
    ++group;
  }
  for (size_t i = 0; i < trajectories.size(); ++i) {
    const EvaluatedTrajectory& t = trajectories[i];
    page->html() << "<h3>" << EscapeMarkup(t.label) << "</h3>\n";
    if (!t.problem.empty()) {
      page->Absent(t.label + ": trajectory plots (" + t.problem + ")");
      continue;
    }
    WriteTrajectoryPlots(page, t, static_cast<int>(i));
  }
}

// ---------------------------------------------------------------- tracking over time

void WriteTracking(Page* page, const std::vector<ReportRun>& runs) {
  page->html() << "<h2 id=\"tracking\">Tracking over time</h2>\n";
  const std::vector<const ReportRun*> vos = RunsOf(runs, "vo");
  if (vos.empty()) {
    page->Absent("per-frame VO statistics (no vo folder among the inputs)");
    return;
  }
  for (size_t v = 0; v < vos.size(); ++v) {
    const ReportRun& run = *vos[v];
    page->html() << "<h3>" << EscapeMarkup(run.label) << "</h3>\n";
    const Loaded summary = TryLoadJson(fs::path(run.path) / "summary.json");
    if (summary.ok()) {
      const Json& s = summary.json;
      std::ostringstream terms;
      if (Get(s, {"terms"}).is_object()) {
        for (const auto& [key, value] : s["terms"].items()) terms << EscapeMarkup(key) << " " << Text(value) << "<br>";
      }
      std::ostringstream stages;
      if (Get(s, {"ms_per_frame"}).is_object()) {
        for (const auto& [key, value] : s["ms_per_frame"].items())
          stages << EscapeMarkup(key) << " " << Fixed(value, 1) << "<br>";
      }
      page->Table(
          {"mode", "depth", "model", "frames", "keyframes", "lost", "points", "ms per frame", "terms applied"},
          {{Text(Get(s, {"mode"})), Text(Get(s, {"depth"})), Text(Get(s, {"model"})), Text(Get(s, {"frames"})),
            Text(Get(s, {"keyframes"})), Text(Get(s, {"lost"})), Text(Get(s, {"points"})), stages.str(), terms.str()}});
    } else {
      page->Absent(run.label + ": " + summary.problem);
    }
    size_t bad = 0;
    const std::vector<Json> frames = LoadJsonLines(fs::path(run.path) / "frames.jsonl", &bad);
    if (frames.empty()) {
      page->Absent(run.label + ": frames.jsonl (per-frame statistics)");
      continue;
    }
    PlotSeries active = Series("active points", kPalette[1]);
    PlotSeries immature = Series("immature points", kPalette[2]);
    PlotSeries keyframes = Series("keyframes", {20, 20, 20});
    keyframes.markers = true;
    PlotSeries failed = Series("lost / diverged / degenerate", kPalette[0]);
    failed.markers = true;
    PlotSeries total = Series("total", kPalette[1]);
    PlotSeries tracking = Series("tracking", kPalette[2]);
    PlotSeries backend = Series("backend (keyframes)", kPalette[3]);
    for (size_t k = 0; k < frames.size(); ++k) {
      const Json& f = frames[k];
      const double x = Number(Get(f, {"frame"})).value_or(static_cast<double>(k));
      const double points = Number(Get(f, {"active_points"})).value_or(0);
      active.x.push_back(x);
      active.y.push_back(points);
      immature.x.push_back(x);
      immature.y.push_back(Number(Get(f, {"immature_points"})).value_or(0));
      if (Get(f, {"keyframe"}) == true) {
        keyframes.x.push_back(x);
        keyframes.y.push_back(points);
      }
      const Json status = Get(f, {"status"});
      if (status == "lost" || status == "diverged" || status == "degenerate") {
        failed.x.push_back(x);
        failed.y.push_back(0);
      }
      total.x.push_back(x);
      total.y.push_back(Number(Get(f, {"ms_total"})).value_or(NAN));
      tracking.x.push_back(x);
      tracking.y.push_back(Number(Get(f, {"ms_tracking"})).value_or(NAN));
      backend.x.push_back(x);
      backend.y.push_back(Number(Get(f, {"ms_backend"})).value_or(NAN));
    }
    PlotSpec points{
        run.label + ": points and status per frame", "frame", "points", false, 900, 360, {active, immature, keyframes}};
    if (!failed.x.empty()) points.series.push_back(failed);
    page->Plot(points, "points-" + std::to_string(v));
    PlotSpec latency{run.label + ": latency per frame", "frame", "ms", false, 900, 360, {total, tracking, backend}};
    page->Plot(latency, "latency-" + std::to_string(v));
    page->html() << "<p>" << frames.size() << " frames; " << failed.x.size() << " lost, diverged or degenerate; "
                 << keyframes.x.size() << " keyframes" << (bad ? "; " + std::to_string(bad) + " unreadable lines" : "")
                 << ".</p>\n";
  }
}

// ---------------------------------------------------------------- training

void WriteTraining(Page* page, const std::vector<ReportRun>& runs) {
  page->html() << "<h2 id=\"training\">Training</h2>\n";
  const std::vector<const ReportRun*> trains = RunsOf(runs, "train");
  if (trains.empty()) {
    page->Absent("training curves (no train folder among the inputs)");
    return;
  }
  for (size_t i = 0; i < trains.size(); ++i) {
    const ReportRun& run = *trains[i];
    page->html() << "<h3>" << EscapeMarkup(run.label) << "</h3>\n";
    const std::vector<Json> steps = LoadJsonLines(fs::path(run.path) / "train.jsonl", nullptr);
    if (steps.empty()) {
      page->Absent(run.label + ": train.jsonl (the training log)");
      continue;
    }
    std::map<long long, double> minutes_at_step;
    PlotSeries loss = Series("total loss", kPalette[1]);
    PlotSeries photometric = Series("photometric", kPalette[3]);
    for (const Json& s : steps) {
      const std::optional<double> elapsed = Number(Get(s, {"elapsed_s"}));
      const std::optional<double> step = Number(Get(s, {"step"}));
      if (!elapsed || !step) continue;
      minutes_at_step[static_cast<long long>(*step)] = *elapsed / 60;
      loss.x.push_back(*elapsed / 60);
      loss.y.push_back(Number(Get(s, {"loss", "total"})).value_or(NAN));
      photometric.x.push_back(*elapsed / 60);
      photometric.y.push_back(Number(Get(s, {"loss", "photometric"})).value_or(NAN));
    }
    page->Plot(PlotSpec{run.label + ": training loss", "minutes", "loss", false, 900, 360, {loss, photometric}},
               "train-loss-" + std::to_string(i));
    const std::vector<Json> vals = LoadJsonLines(fs::path(run.path) / "val.jsonl", nullptr);
    PlotSeries abs_rel = Series("validation abs_rel", kPalette[0]);
    abs_rel.mark_start = true;
    std::vector<std::vector<std::string>> rows;
    for (const Json& v : vals) {
      const std::optional<double> step = Number(Get(v, {"step"}));
      const std::optional<double> a = Number(Get(v, {"depth", "abs_rel"}));
      if (!step || !a) continue;
      const auto at = minutes_at_step.lower_bound(static_cast<long long>(*step));
      if (at != minutes_at_step.end()) {
        abs_rel.x.push_back(at->second);
        abs_rel.y.push_back(*a);
      }
      rows.push_back({Fixed(*step, 0), at != minutes_at_step.end() ? Fixed(at->second, 1) : "n/a", Fixed(*a, 4),
                      Fixed(Get(v, {"depth", "a1"}), 3), Fixed(Get(v, {"depth", "median_scale"}), 3),
                      Text(Get(v, {"depth", "source"}))});
    }
    if (abs_rel.x.empty()) {
      page->Absent(run.label + ": validation depth (val.jsonl: train with train.data.val_data)");
    } else {
      page->Plot(PlotSpec{run.label + ": validation depth error", "minutes", "abs_rel", false, 900, 360, {abs_rel}},
                 "train-abs-rel-" + std::to_string(i));
      page->Table({"step", "minutes", "abs_rel", "a1", "median scale", "ground truth"}, rows);
    }
  }
}

// ---------------------------------------------------------------- depth

std::vector<std::string> MetricCells(const Json& m) {
  return {Fixed(Get(m, {"abs_rel"}), 4),  Fixed(Get(m, {"sq_rel"}), 4), Fixed(Get(m, {"rmse"}), 3),
          Fixed(Get(m, {"rmse_log"}), 4), Fixed(Get(m, {"a1"}), 3),     Fixed(Get(m, {"a2"}), 3),
          Fixed(Get(m, {"a3"}), 3)};
}
const std::vector<std::string> kMetricHeader = {"abs_rel", "sq_rel", "rmse [m]", "rmse_log", "a1", "a2", "a3"};

std::vector<std::string> Prepend(std::vector<std::string> cells, const std::vector<std::string>& first) {
  cells.insert(cells.begin(), first.begin(), first.end());
  return cells;
}

void WriteUncertainty(Page* page, const Json& uncertainty, const std::string& label, int index) {
  page->html() << "<p>Uncertainty (the VO's weights): rank correlation of &Sigma; with |log depth error| "
               << Fixed(Get(uncertainty, {"rank_correlation"}), 3) << " over " << Text(Get(uncertainty, {"pixels"}))
               << " pixels (1: ranks the errors perfectly, 0: says nothing about them).</p>\n";
  PlotSpec spec{
      label + ": uncertainty calibration", "mean sigma in the bin", "mean |log depth error|", false, 900, 400, {}};
  const auto add = [&](const Json& bins, const std::string& name, int colour) {
    if (!bins.is_array()) return;
    PlotSeries s = Series(name, kPalette[colour % kPalette.size()]);
    s.mark_start = true;
    for (const Json& b : bins) {
      const std::optional<double> sigma = Number(Get(b, {"mean_sigma"})),
                                  error = Number(Get(b, {"mean_abs_log_error"}));
      if (sigma && error && Number(Get(b, {"pixels"})).value_or(0) > 0) {
        s.x.push_back(*sigma);
        s.y.push_back(*error);
      }
    }
    if (!s.x.empty()) spec.series.push_back(s);
  };
  add(Get(uncertainty, {"bins"}), "all pixels", 0);
  int colour = 1;
  for (const char* group : {"by_depth_range", "by_surface"}) {
    const Json list = Get(uncertainty, {group});
    if (!list.is_array()) continue;
    for (const Json& entry : list) {
      std::string name = Get(entry, {"surface"}).is_string() ? Get(entry, {"surface"}).get<std::string>() : "";
      if (Get(entry, {"range_m"}).is_array() && entry["range_m"].size() == 2)
        name = Fixed(entry["range_m"][0], 0) + "-" + Fixed(entry["range_m"][1], 0) + " m";
      add(Get(entry, {"bins"}), name, colour++);
    }
  }
  if (spec.series.empty()) {
    page->Absent(label + ": uncertainty calibration bins");
    return;
  }
  page->Plot(spec, "uncertainty-" + std::to_string(index));
}

void WriteDepth(Page* page, const std::vector<ReportRun>& runs, const ReportOptions& options) {
  page->html() << "<h2 id=\"depth\">Depth</h2>\n";
  const std::vector<const ReportRun*> evals = RunsOf(runs, "eval-depth");
  if (evals.empty()) page->Absent("depth metrics (no eval-depth folder among the inputs)");
  for (size_t i = 0; i < evals.size(); ++i) {
    const ReportRun& run = *evals[i];
    page->html() << "<h3>" << EscapeMarkup(run.label) << "</h3>\n";
    const Loaded loaded = TryLoadJson(fs::path(run.path) / "metrics.json");
    if (!loaded.ok()) {
      page->Absent(run.label + ": " + loaded.problem);
      continue;
    }
    const Json& m = loaded.json;
    page->html() << "<p>Prediction: " << Text(Get(m, {"prediction"}))
                 << ". Ground truth: " << Text(Get(m, {"ground_truth"})) << ". Scaling: " << Text(Get(m, {"scaling"}))
                 << "; " << Text(Get(m, {"frames"})) << " frames.</p>\n";
    page->Table(Prepend(kMetricHeader, {"pixels"}), {Prepend(MetricCells(Get(m, {"metrics"})), {"all"})},
                "depth-table-" + std::to_string(i));
    std::vector<std::vector<std::string>> ranges, surfaces;
    for (const Json& r : Get(m, {"by_depth_range"}).is_array() ? m["by_depth_range"] : Json::array()) {
      const Json range = Get(r, {"range_m"});
      const std::string name =
          range.is_array() && range.size() == 2 ? Fixed(range[0], 0) + "-" + Fixed(range[1], 0) + " m" : "?";
      ranges.push_back(Prepend(MetricCells(r), {name}));
    }
    for (const Json& s : Get(m, {"by_surface"}).is_array() ? m["by_surface"] : Json::array()) {
      surfaces.push_back(Prepend(MetricCells(s), {Text(Get(s, {"surface"})), Fixed(Get(s, {"pixel_fraction"}), 3)}));
    }
    if (ranges.empty())
      page->Absent(run.label + ": metrics per depth range");
    else
      page->Table(Prepend(kMetricHeader, {"depth range"}), ranges);
    if (surfaces.empty())
      page->Absent(run.label + ": metrics per surface (the renderer's surface flags)");
    else
      page->Table(Prepend(kMetricHeader, {"surface", "pixel share"}), surfaces);

    // What D3VO's terms are fed.
    const Json terms = Get(m, {"term_inputs"});
    page->html() << "<h4>What the VO's terms are fed</h4>\n";
    if (!terms.is_object()) {
      page->Absent(run.label + ": term inputs (right depth, uncertainty, pose: eval-depth of a model on ground truth)");
    } else {
      std::vector<std::vector<std::string>> rows;
      rows.push_back(Prepend(MetricCells(Get(terms, {"right_depth", "metrics"})),
                             {"right depth (virtual stereo)", Fixed(Get(terms, {"right_depth", "scale_median"}), 3)}));
      page->Table(Prepend(kMetricHeader, {"map", "median(truth) / median(prediction)"}), rows);
      page->html() << "<p>Left depth: median(truth) / median(prediction) "
                   << Fixed(Get(terms, {"left_scale_median"}), 3) << " (above 1: too near).</p>\n";
      if (Get(terms, {"uncertainty"}).is_object())
        WriteUncertainty(page, terms["uncertainty"], run.label, static_cast<int>(i));
      else
        page->Absent(run.label + ": uncertainty calibration (the model has no uncertainty head)");
      const Json pose = Get(terms, {"pose"});
      if (pose.is_object()) {
        page->Table({"pairs", "translation RMSE [m]", "true step mean [m]", "step scale (median)",
                     "direction error (median) [&deg;]", "rotation RMSE [&deg;]", "a RMSE (a = 1)", "b RMSE (b = 0)"},
                    {{Text(Get(pose, {"pairs"})), Fixed(Get(pose, {"translation_rmse_m"}), 4),
                      Fixed(Get(pose, {"true_translation_mean_m"}), 4), Fixed(Get(pose, {"scale_ratio_median"}), 3),
                      Fixed(Get(pose, {"direction_error_median_deg"}), 1), Fixed(Get(pose, {"rotation_rmse_deg"}), 3),
                      Fixed(Get(pose, {"a_rmse"}), 4) + " (" + Fixed(Get(pose, {"a_rmse_identity"}), 4) + ")",
                      Fixed(Get(pose, {"b_rmse"}), 4) + " (" + Fixed(Get(pose, {"b_rmse_identity"}), 4) + ")"}});
      } else {
        page->Absent(run.label + ": PoseNet's relative pose and a, b");
      }
    }
    // The worst frames.
    const fs::path maps = fs::path(run.path) / "error_maps";
    std::error_code ec;
    if (!fs::is_directory(maps, ec)) {
      page->Absent(run.label + ": error maps of the worst frames");
      continue;
    }
    const std::vector<std::string> files = ListFiles(maps.string(), ".png");
    for (size_t k = 0; k < files.size() && static_cast<int>(k) < options.max_images; ++k) {
      page->Picture(files[k], fs::path(files[k]).stem().string() + ": image | prediction | abs_rel 0..0.5");
    }
  }
}

// ---------------------------------------------------------------- pictures and data

void WritePictures(Page* page, const std::vector<ReportRun>& runs, const ReportOptions& options) {
  page->html() << "<h2 id=\"images\">Images, depth and uncertainty</h2>\n";
  const std::vector<const ReportRun*> infers = RunsOf(runs, "infer");
  const std::vector<const ReportRun*> synths = RunsOf(runs, "synth");
  if (infers.empty()) page->Absent("predicted depth and uncertainty maps (no infer folder among the inputs)");
  for (const ReportRun* run : infers) {
    page->html() << "<h3>" << EscapeMarkup(run->label) << "</h3>\n";
    std::error_code ec;
    const fs::path preview = fs::path(run->path) / "preview";
    if (!fs::is_directory(preview, ec)) {
      page->Absent(run->label + ": previews (infer writes them with preview=true)");
      continue;
    }
    const std::vector<std::string> files = ListFiles(preview.string(), ".jpg");
    for (size_t k = 0; k < files.size() && static_cast<int>(k) < options.max_images; ++k)
      page->Picture(files[k], fs::path(files[k]).stem().string() + ": image | depth | uncertainty");
  }
  for (const ReportRun* run : synths) {
    page->html() << "<h3>" << EscapeMarkup(run->label) << " (rendered)</h3>\n";
    const Loaded manifest = TryLoadJson(fs::path(run->path) / "manifest.json");
    if (manifest.ok()) {
      const Json& m = manifest.json;
      page->Table({"scene", "variant", "layout", "seed", "frames", "image size", "length [m]", "world"},
                  {{Text(Get(m, {"scene"})), Text(Get(m, {"variant"})), Text(Get(m, {"layout"})),
                    Text(Get(m, {"seed"})), Text(Get(m, {"frames"})), Text(Get(m, {"image_size"})),
                    Fixed(Get(m, {"trajectory", "length_m"}), 1), Text(Get(m, {"world"}))}});
    } else {
      page->Absent(run->label + ": " + manifest.problem);
    }
    std::error_code ec;
    const fs::path preview = fs::path(run->path) / "preview";
    if (!fs::is_directory(preview, ec)) continue;
    int shown = 0;
    for (const std::string& file : ListFiles(preview.string(), ".png")) {
      if (shown >= options.max_images) break;
      const std::string stem = fs::path(file).stem().string();
      if (stem.rfind("frame_", 0) != 0 && stem.rfind("depth_", 0) != 0) continue;
      page->Picture(file, stem);
      ++shown;
    }
  }
}

void WriteDemo(Page* page, const std::vector<ReportRun>& runs) {
  const std::vector<const ReportRun*> demos = RunsOf(runs, "demo");
  if (demos.empty()) return;
  page->html() << "<h2 id=\"demo\">Demo</h2>\n";
  for (const ReportRun* run : demos) {
    const Loaded summary = TryLoadJson(fs::path(run->path) / "summary.json");
    if (!summary.ok()) {
      page->Absent(run->label + ": the demo's summary (" + summary.problem + "; the demo has not finished)");
      continue;
    }
    const Json& s = summary.json;
    page->html() << "<p>" << EscapeMarkup(run->label) << ": test drive seed " << Text(Get(s, {"settings", "seed"}))
                 << ", " << Text(Get(s, {"settings", "frames"})) << " frames, "
                 << Fixed(Get(s, {"drive", "length_m"}), 0) << " m.</p>\n";
    std::vector<std::vector<std::string>> rows;
    for (const Json& model : Get(s, {"models"}).is_array() ? s["models"] : Json::array()) {
      const Json vo = Get(model, {"vo"});
      if (!vo.is_object()) continue;
      for (const auto& [mode, r] : vo.items()) {
        rows.push_back({Text(Get(model, {"model"})), Fixed(Get(model, {"depth", "abs_rel"}), 3), EscapeMarkup(mode),
                        Fixed(Get(r, {"t_rel_percent"}), 2), Fixed(Get(r, {"ate_se3_m"}), 2),
                        Fixed(Get(r, {"sim3_scale"}), 3), Fixed(Get(r, {"ms_per_frame_median"}), 1)});
      }
    }
    page->Table({"model", "depth abs_rel", "mode", "t_rel [%]", "ATE SE3 [m]", "scale", "ms/frame"}, rows,
                "demo-table");
  }
}

void WriteConfigs(Page* page, const std::vector<ReportRun>& runs) {
  page->html() << "<h2 id=\"configs\">Resolved configs</h2>\n";
  for (const ReportRun& run : runs) {
    const Loaded config = TryLoadJson(fs::path(run.path) / "config.json");
    const Loaded meta = TryLoadJson(fs::path(run.path) / "run.json");
    page->html() << "<details><summary>" << EscapeMarkup(run.label) << " (" << EscapeMarkup(run.kind)
                 << ")</summary>\n<pre>" << EscapeMarkup(config.ok() ? DumpJson(config.json, 2) : config.problem)
                 << "\n"
                 << EscapeMarkup(meta.ok() ? "run.json: " + DumpJson(meta.json) : "") << "</pre></details>\n";
  }
}

constexpr char kStyle[] = R"(body{font-family:sans-serif;max-width:1000px;margin:2em auto;padding:0 1em;color:#222}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:2em}
table{border-collapse:collapse;margin:.8em 0;font-size:.9em}td,th{border:1px solid #ccc;padding:.25em .5em;text-align:right}
th{background:#f2f2f2}td:first-child{text-align:left}img.plot{display:block;width:100%;max-width:900px;margin:.6em 0}
img.picture{max-width:100%}figure{margin:.6em 0}figcaption{font-size:.85em;color:#555}
.absent{color:#8a6d3b;background:#fcf8e3;padding:.3em .6em}.na{color:#999}pre{background:#f7f7f7;padding:.6em;overflow:auto;font-size:.8em}
nav a{margin-right:1em})";

}  // namespace

void ReportOptions::Check(const std::string& prefix) const {
  CheckRange(prefix, "max_images", max_images, 0, 1000);
}

std::string Base64(const std::string& bytes) {
  static const char kDigits[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((bytes.size() + 2) / 3 * 4);
  size_t i = 0;
  for (; i + 2 < bytes.size(); i += 3) {
    const uint32_t v =
        (uint32_t(uint8_t(bytes[i])) << 16) | (uint32_t(uint8_t(bytes[i + 1])) << 8) | uint8_t(bytes[i + 2]);
    out += kDigits[(v >> 18) & 63];
    out += kDigits[(v >> 12) & 63];
    out += kDigits[(v >> 6) & 63];
    out += kDigits[v & 63];
  }
  if (i < bytes.size()) {
    uint32_t v = uint32_t(uint8_t(bytes[i])) << 16;
    if (i + 1 < bytes.size()) v |= uint32_t(uint8_t(bytes[i + 1])) << 8;
    out += kDigits[(v >> 18) & 63];
    out += kDigits[(v >> 12) & 63];
    out += i + 1 < bytes.size() ? kDigits[(v >> 6) & 63] : '=';
    out += '=';
  }
  return out;
}

std::vector<ReportRun> FindReportRuns(const std::vector<std::string>& inputs) {
  std::vector<ReportRun> runs;
  std::set<std::string> seen;
  std::map<std::string, int> labels;
  const auto add = [&](const fs::path& folder, const std::string& kind) {
    std::error_code ec;
    const std::string key = fs::weakly_canonical(folder, ec).string();
    if (!seen.insert(key).second) return;
    ReportRun run;
    run.kind = kind;
    run.path = folder.string();
    run.label = folder.filename().string();
    if (run.label.empty() || run.label == ".") run.label = fs::weakly_canonical(folder, ec).filename().string();
    const int n = ++labels[run.label];
    if (n > 1) run.label += " (" + std::to_string(n) + ")";
    runs.push_back(run);
  };
  const auto kind_of = [](const fs::path& folder) -> std::optional<std::string> {
    std::error_code ec;
    if (fs::is_regular_file(folder / "demo.json", ec)) return std::string("demo");
    if (!fs::is_regular_file(folder / "run.json", ec)) return std::nullopt;
    const Loaded run = TryLoadJson(folder / "run.json");
    return run.ok() && Get(run.json, {"command"}).is_string() ? run.json["command"].get<std::string>()
                                                              : std::string("");
  };
  for (const std::string& input : inputs) {
    RequireDirectory(input, "report input folder");
    const size_t before = runs.size();
    if (const auto kind = kind_of(input)) add(input, *kind);
    std::vector<fs::path> children;
    std::error_code ec;
    for (const fs::directory_entry& e : fs::directory_iterator(input, ec)) {
      if (e.is_directory(ec)) children.push_back(e.path());
    }
    std::sort(children.begin(), children.end());
    for (const fs::path& child : children) {
      const auto kind = kind_of(child);
      if (kind && *kind != "report") add(child, *kind);  // An earlier report is not reported on.
    }
    D3VO_CHECK_AS(DataError, runs.size() > before,
                  input << " holds no d3vo output (no run.json or demo.json in it or in its folders): give the --out "
                           "folders of synth, train, vo, eval-odom, eval-depth, infer or demo");
  }
  return runs;
}

Report BuildReport(const std::vector<ReportRun>& runs, const ReportOptions& options) {
  Report report;
  report.runs = runs;
  Page page(&report);
  page.html() << "<h1>" << EscapeMarkup(options.title) << "</h1>\n<p>Written " << FormatUtcNow()
              << " by d3vo report from " << runs.size() << " folder" << (runs.size() == 1 ? "" : "s") << ".</p>\n"
              << "<nav><a href=\"#demo\">demo</a><a href=\"#odometry\">odometry</a><a href=\"#tracking\">tracking</a>"
                 "<a href=\"#training\">training</a><a href=\"#depth\">depth</a><a href=\"#images\">images</a>"
                 "<a href=\"#configs\">configs</a></nav>\n";
  std::vector<std::vector<std::string>> rows;
  for (const ReportRun& run : runs)
    rows.push_back(
        {EscapeMarkup(run.label), EscapeMarkup(run.kind.empty() ? "unknown" : run.kind), EscapeMarkup(run.path)});
  page.Table({"folder", "written by", "path"}, rows, "runs");
  WriteDemo(&page, runs);
  WriteOdometry(&page, runs, options, &report);
  WriteTracking(&page, runs);
  WriteTraining(&page, runs);
  WriteDepth(&page, runs, options);
  WritePictures(&page, runs, options);
  WriteConfigs(&page, runs);
  report.html = "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>" +
                EscapeMarkup(options.title) + "</title>\n<style>" + kStyle + "</style></head>\n<body>\n" +
                page.html().str() + "</body></html>\n";
  return report;
}

}  // namespace d3vo
