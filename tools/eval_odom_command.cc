// `d3vo eval-odom`: KITTI t_rel / r_rel, ATE (no / SE(3) / Sim(3) alignment) and RPE of one or
// several estimated trajectories against ground truth; a table, metrics.json and plots.
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <map>

#include "common/error.h"
#include "common/files.h"
#include "common/logging.h"
#include "tools/command.h"
#include "tools/odometry_metrics.h"
#include "tools/plot.h"

namespace d3vo {
namespace fs = std::filesystem;
namespace {

enum class RpeUnit { kFrames, kMetres };  // EvalOdomOptions::rpe_unit.
constexpr std::array<EnumChoice<RpeUnit>, 2> EnumChoices(RpeUnit) {
  return {{{RpeUnit::kFrames, "frames"}, {RpeUnit::kMetres, "m"}}};
}

// A trajectory file's format as an option: auto (from the file's content) or one of TrajectoryFormat's.
enum class FileFormat { kAuto, kKitti, kTum, kEuroc };
constexpr std::array<EnumChoice<FileFormat>, 4> EnumChoices(FileFormat) {
  return {{{FileFormat::kAuto, "auto"}, {FileFormat::kKitti, "kitti"}, {FileFormat::kTum, "tum"}, {FileFormat::kEuroc, "euroc"}}};
}
TrajectoryFormat FormatOf(FileFormat format, const std::string& path) {
  switch (format) {
    case FileFormat::kKitti:
      return TrajectoryFormat::kKitti;
    case FileFormat::kTum:
      return TrajectoryFormat::kTum;
    case FileFormat::kEuroc:
      return TrajectoryFormat::kEuroc;
    case FileFormat::kAuto:
      break;
  }
  return DetectTrajectoryFormat(path);
}

struct EvalOdomOptions {
  FileFormat est_format = FileFormat::kAuto;  // auto: from the file's content.
  FileFormat gt_format = FileFormat::kAuto;
  double max_dt = 0.02;             // Timestamp association tolerance, seconds (TUM / EuRoC).
  double offset = 0.0;              // Added to estimate timestamps before association, seconds.
  Alignment align = Alignment::kSE3;  // Alignment used for the plots and the error-vs-distance curve.
  int align_first = 0;              // Align on the first N pairs only (0: all).
  double rpe_delta = 1;             // RPE pair spacing.
  RpeUnit rpe_unit = RpeUnit::kFrames;  // frames | m.
  int kitti_step = 10;              // KITTI segments start every N frames (the devkit uses 10).
  std::vector<double> kitti_lengths = {100, 200, 300, 400, 500, 600, 700, 800};  // Segment lengths, metres.
  bool plots = true;                                                             // Write PNG and SVG plots.

  template <class V>
  void VisitFields(V& v) {
    v("est_format", est_format);
    v("gt_format", gt_format);
    v("max_dt", max_dt);
    v("offset", offset);
    v("align", align);
    v("align_first", align_first);
    v("rpe_delta", rpe_delta);
    v("rpe_unit", rpe_unit);
    v("kitti_step", kitti_step);
    v("kitti_lengths", kitti_lengths);
    v("plots", plots);
  }
  void Check(const std::string& prefix) const {
    CheckRange(prefix, "max_dt", max_dt, 0.0, 10.0);
    CheckRange(prefix, "align_first", align_first, 0, 1 << 30);
    CheckRange(prefix, "rpe_delta", rpe_delta, 1e-6, 1e9);
    CheckOption(rpe_unit != RpeUnit::kFrames || rpe_delta == std::floor(rpe_delta), prefix, "rpe_delta", Json(rpe_delta).dump(),
                "a whole number of frames");
    CheckRange(prefix, "kitti_step", kitti_step, 1, 1 << 20);
    CheckOption(!kitti_lengths.empty(), prefix, "kitti_lengths", "[]", "a non-empty list of lengths");
    for (double l : kitti_lengths) CheckOption(l > 0, prefix, "kitti_lengths", Json(l).dump(), "positive lengths");
  }
};

struct SequenceInput {
  std::string name;
  std::string est_path;
  std::string gt_path;
};

Json StatsJson(const ErrorStats& s) {
  return Json{{"rmse", s.rmse}, {"mean", s.mean}, {"median", s.median}, {"std", s.std},
              {"min", s.min},   {"max", s.max},   {"count", s.count}};
}

struct SequenceResult {
  std::string name;
  PosePairs pairs;
  double path_length = 0;
  KittiResult kitti;
  std::map<Alignment, AteResult> ate;
  RpeResult rpe;
  Json json;
};

SequenceResult EvaluateSequence(const SequenceInput& input, const EvalOdomOptions& options) {
  const TrajectoryFormat est_format = FormatOf(options.est_format, input.est_path);
  const TrajectoryFormat gt_format = FormatOf(options.gt_format, input.gt_path);
  const Trajectory est = ReadTrajectory(input.est_path, est_format);
  const Trajectory gt = ReadTrajectory(input.gt_path, gt_format);
  SequenceResult r;
  r.name = input.name;
  const bool by_index = est_format == TrajectoryFormat::kKitti || gt_format == TrajectoryFormat::kKitti;
  r.pairs = by_index ? PairByIndex(est, gt, input.est_path, input.gt_path)
                     : PairByTimestamp(est, gt, options.max_dt, options.offset, input.est_path, input.gt_path);
  D3VO_CHECK_AS(DataError, r.pairs.estimate.size() >= 3,
                input.est_path << " and " << input.gt_path << " share only " << r.pairs.estimate.size()
                               << " poses; at least 3 are needed");
  r.path_length = DistanceTravelled(r.pairs.ground_truth).back();
  r.kitti = EvaluateKitti(r.pairs, options.kitti_lengths, static_cast<size_t>(options.kitti_step));
  for (Alignment a : {Alignment::kNone, Alignment::kSE3, Alignment::kSim3}) {
    try {
      r.ate[a] = EvaluateAte(r.pairs, a, static_cast<size_t>(options.align_first));
    } catch (const DataError& e) {
      D3VO_THROW(DataError, "cannot align " << input.est_path << " to " << input.gt_path << " (" << AlignmentName(a)
                                            << "): " << WithoutLocation(e));
    }
  }
  r.rpe = options.rpe_unit == RpeUnit::kFrames ? EvaluateRpeFrames(r.pairs, static_cast<size_t>(options.rpe_delta))
                                       : EvaluateRpeMetres(r.pairs, options.rpe_delta);

  Json kitti = nullptr;
  if (r.kitti.valid()) {
    Json per_length = Json::array();
    for (const KittiLengthResult& l : r.kitti.per_length) {
      per_length.push_back({{"length_m", l.length},
                            {"segments", l.segments},
                            {"t_rel_percent", l.t_rel_percent},
                            {"r_rel_deg_per_100m", l.r_rel_deg_per_100m}});
    }
    kitti = {{"t_rel_percent", r.kitti.t_rel_percent},
             {"r_rel_deg_per_100m", r.kitti.r_rel_deg_per_100m},
             {"segments", r.kitti.segments.size()},
             {"per_length", per_length}};
  }
  Json ate = Json::object();
  for (const auto& [a, result] : r.ate) {
    Json entry = StatsJson(result.translation);
    entry["scale"] = result.scale;
    ate[AlignmentName(a)] = entry;
  }
  r.json = {{"name", r.name},
            {"estimate", input.est_path},
            {"ground_truth", input.gt_path},
            {"estimate_format", TrajectoryFormatName(est_format)},
            {"ground_truth_format", TrajectoryFormatName(gt_format)},
            {"association", by_index ? "index" : "timestamp"},
            {"pairs", r.pairs.estimate.size()},
            {"path_length_m", r.path_length},
            {"kitti", kitti},
            {"ate_m", ate},
            {"align_first", options.align_first},
            {"rpe",
             {{"delta", r.rpe.delta_description},
              {"translation_m", StatsJson(r.rpe.translation)},
              {"rotation_deg", StatsJson(r.rpe.rotation)}}}};
  return r;
}

void WriteSequencePlots(const SequenceResult& r, Alignment alignment, const std::string& out_dir) {
  const AteResult& ate = r.ate.at(alignment);
  const std::vector<SE3> est = TransformPoses(ate.gt_from_est, r.pairs.estimate);
  const std::string align_text = std::string(" (") + AlignmentName(alignment) + " aligned)";
  const std::array<int, 3> gt_colour = {40, 40, 40}, est_colour = {214, 39, 40};
  // Camera frames: x right, y down, z forward. Top view: x-z; side view: z against height (-y).
  PlotSpec top{r.name + ": top view" + align_text,
               "x [m]",
               "z [m]",
               true,
               900,
               640,
               {TrajectorySeries(r.pairs.ground_truth, true, "ground truth", gt_colour, true),
                TrajectorySeries(est, true, "estimate", est_colour, false)}};
  WritePlot(top, (fs::path(out_dir) / (r.name + "_top")).string());
  PlotSpec side{r.name + ": side view" + align_text,
                "z [m]",
                "height -y [m]",
                false,
                900,
                400,
                {TrajectorySeries(r.pairs.ground_truth, false, "ground truth", gt_colour, true),
                 TrajectorySeries(est, false, "estimate", est_colour, false)}};
  WritePlot(side, (fs::path(out_dir) / (r.name + "_side")).string());
  PlotSeries error;
  error.label = "position error";
  error.rgb = est_colour;
  error.x = DistanceTravelled(r.pairs.ground_truth);
  error.y = ate.errors;
  PlotSpec curve{r.name + ": position error vs distance" + align_text,
                 "distance travelled [m]",
                 "error [m]",
                 false,
                 900,
                 400,
                 {error}};
  WritePlot(curve, (fs::path(out_dir) / (r.name + "_error")).string());
}

std::vector<SequenceInput> CollectInputs(const std::string& est, const std::string& gt, const std::string& est_dir,
                                         const std::string& gt_dir) {
  std::vector<SequenceInput> inputs;
  if (!est_dir.empty() || !gt_dir.empty()) {
    D3VO_CHECK_AS(ConfigError, !est_dir.empty() && !gt_dir.empty() && est.empty() && gt.empty(),
                  "give either --est and --gt (one sequence) or --est-dir and --gt-dir (several)");
    for (const std::string& path : ListFiles(est_dir, "")) {
      const fs::path p(path);
      if (p.extension() != ".txt" && p.extension() != ".csv") continue;
      std::string gt_path;
      for (const char* ext : {".txt", ".csv"}) {
        const fs::path candidate = fs::path(gt_dir) / (p.stem().string() + ext);
        std::error_code ec;
        if (fs::is_regular_file(candidate, ec)) gt_path = candidate.string();
      }
      if (gt_path.empty()) {
        D3VO_LOG(Warning) << "no ground truth for " << path << " in " << gt_dir << " (expected " << p.stem().string()
                          << ".txt or .csv); skipped";
        continue;
      }
      inputs.push_back({p.stem().string(), path, gt_path});
    }
    D3VO_CHECK_AS(IoError, !inputs.empty(),
                  "no trajectory in " << est_dir << " has a ground truth file of the same name in " << gt_dir);
    return inputs;
  }
  D3VO_CHECK_AS(ConfigError, !est.empty() && !gt.empty(), "give --est and --gt (or --est-dir and --gt-dir)");
  RequireFile(est, "estimated trajectory");
  RequireFile(gt, "ground-truth trajectory");
  inputs.push_back({fs::path(est).stem().string(), est, gt});
  return inputs;
}

void PrintTable(const std::vector<SequenceResult>& results, const Json& mean, const std::string& rpe_delta) {
  std::cout << std::left << std::setw(14) << "sequence" << std::right << std::setw(7) << "poses" << std::setw(11)
            << "length[m]" << std::setw(10) << "t_rel[%]" << std::setw(12) << "r_rel[d/hm]" << std::setw(11) << "ATE[m]"
            << std::setw(10) << "ATE-se3" << std::setw(10) << "ATE-sim3" << std::setw(8) << "scale" << std::setw(11)
            << "RPE-t[m]" << std::setw(11) << "RPE-r[deg]"
            << "\n";
  const auto num = [](double v, int precision, int width) {
    std::ostringstream s;
    s << std::fixed << std::setprecision(precision) << v;
    return std::string(std::max(0, width - static_cast<int>(s.str().size())), ' ') + s.str();
  };
  for (const SequenceResult& r : results) {
    std::cout << std::left << std::setw(14) << r.name.substr(0, 13) << std::right << std::setw(7)
              << r.pairs.estimate.size() << num(r.path_length, 1, 11)
              << (r.kitti.valid() ? num(r.kitti.t_rel_percent, 3, 10) + num(r.kitti.r_rel_deg_per_100m, 3, 12)
                                  : std::string(10 - 3, ' ') + "n/a" + std::string(12 - 3, ' ') + "n/a")
              << num(r.ate.at(Alignment::kNone).translation.rmse, 4, 11)
              << num(r.ate.at(Alignment::kSE3).translation.rmse, 4, 10)
              << num(r.ate.at(Alignment::kSim3).translation.rmse, 4, 10) << num(r.ate.at(Alignment::kSim3).scale, 4, 8)
              << num(r.rpe.translation.rmse, 4, 11) << num(r.rpe.rotation.rmse, 4, 11) << "\n";
  }
  if (results.size() > 1) {
    std::cout << std::left << std::setw(14) << "mean" << std::right << std::setw(18) << ""
              << (mean["t_rel_percent"].is_null() ? std::string(7, ' ') + "n/a" + std::string(9, ' ') + "n/a"
                                                  : num(mean["t_rel_percent"].get<double>(), 3, 10) +
                                                        num(mean["r_rel_deg_per_100m"].get<double>(), 3, 12))
              << num(mean["ate_rmse_m"]["none"].get<double>(), 4, 11)
              << num(mean["ate_rmse_m"]["se3"].get<double>(), 4, 10)
              << num(mean["ate_rmse_m"]["sim3"].get<double>(), 4, 10) << "\n";
  }
  std::cout
      << "t_rel/r_rel: KITTI benchmark (segments of 100..800 m, no alignment); ATE: RMSE of positions; RPE: RMSE over "
      << rpe_delta << "\n";
}

}  // namespace

Command EvalOdomCommand() {
  struct Flags {
    std::string est, gt, est_dir, gt_dir, format, gt_format, align;
    double max_dt = -1, offset = 0;
    int align_first = -1;
  };
  auto f = std::make_shared<Flags>();
  Command command;
  command.name = "eval-odom";
  command.summary = "Evaluate trajectories (KITTI t_rel/r_rel, ATE, RPE) with plots";
  command.add_flags = [f](CLI::App* app) {
    app->add_option("--est", f->est, "Estimated trajectory (KITTI, TUM or EuRoC CSV)");
    app->add_option("--gt", f->gt, "Ground-truth trajectory");
    app->add_option("--est-dir", f->est_dir, "Folder of estimated trajectories (NAME.txt)");
    app->add_option("--gt-dir", f->gt_dir, "Folder of ground truths with the same names");
    app->add_option("--format", f->format, "Format of the estimate: auto|kitti|tum|euroc (default auto)");
    app->add_option("--gt-format", f->gt_format, "Format of the ground truth: auto|kitti|tum|euroc (default auto)");
    app->add_option("--max-dt", f->max_dt, "Timestamp association tolerance in seconds (default 0.02)")
        ->check(FiniteNumber(0.0, 10.0));
    app->add_option("--offset", f->offset, "Seconds added to estimate timestamps before association")
        ->check(FiniteNumber(-1e12, 1e12));
    app->add_option("--align", f->align, "Alignment for plots: none|se3|sim3 (default se3; ATE reports all three)");
    app->add_option("--align-first", f->align_first, "Align on the first N poses only (default all)")
        ->check(CLI::Range(0, 1 << 30));
  };
  command.run = [f](const CommonFlags& flags) -> int {
    RefuseUnusedFlags(flags, "eval-odom", false, false);
    std::vector<std::string> overrides;
    if (!f->format.empty()) overrides.push_back(Override("est_format", f->format));
    if (!f->gt_format.empty()) overrides.push_back(Override("gt_format", f->gt_format));
    if (f->max_dt >= 0) overrides.push_back(Override("max_dt", f->max_dt));
    if (f->offset != 0) overrides.push_back(Override("offset", f->offset));
    if (!f->align.empty()) overrides.push_back(Override("align", f->align));
    if (f->align_first >= 0) overrides.push_back(Override("align_first", f->align_first));
    const EvalOdomOptions options = ResolveCommandOptions<EvalOdomOptions>(flags, overrides);
    if (PrintOptions(flags, OptionsToJson(options))) return 0;
    const std::vector<SequenceInput> inputs = CollectInputs(f->est, f->gt, f->est_dir, f->gt_dir);
    // Evaluate everything before writing anything, so bad input leaves no partial output.
    std::vector<SequenceResult> results;
    for (const SequenceInput& input : inputs) results.push_back(EvaluateSequence(input, options));

    Json mean = {{"sequences", results.size()}};
    double t = 0, r = 0;
    size_t kitti_count = 0;
    Json ate_mean = Json::object();
    for (Alignment a : {Alignment::kNone, Alignment::kSE3, Alignment::kSim3}) {
      double sum = 0;
      for (const SequenceResult& s : results) sum += s.ate.at(a).translation.rmse;
      ate_mean[AlignmentName(a)] = sum / results.size();
    }
    for (const SequenceResult& s : results) {
      if (!s.kitti.valid()) continue;
      t += s.kitti.t_rel_percent;
      r += s.kitti.r_rel_deg_per_100m;
      ++kitti_count;
    }
    mean["t_rel_percent"] = kitti_count ? Json(t / kitti_count) : Json(nullptr);
    mean["r_rel_deg_per_100m"] = kitti_count ? Json(r / kitti_count) : Json(nullptr);
    mean["ate_rmse_m"] = ate_mean;
    PrintTable(results, mean, results.front().rpe.delta_description);

    if (!flags.out.empty()) {
      PrepareOutputFolder(flags);
      WriteResolvedConfig(flags, "eval-odom", OptionsToJson(options));
      Json sequences = Json::array();
      for (const SequenceResult& s : results) sequences.push_back(s.json);
      const Json metrics = {{"sequences", sequences}, {"mean", mean}};
      WriteFileAtomically((fs::path(flags.out) / "metrics.json").string(), DumpJson(metrics, 2) + "\n");
      if (options.plots) {
        for (const SequenceResult& s : results) WriteSequencePlots(s, options.align, flags.out);
      }
      std::cout << "wrote " << (fs::path(flags.out) / "metrics.json").string()
                << (options.plots ? " and plots (PNG, SVG)" : "") << "\n";
    }
    return 0;
  };
  return command;
}

}  // namespace d3vo
