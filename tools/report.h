// `d3vo report`: one self-contained HTML page (no scripts, fonts or links outside it: plots are
// inline SVG images, pictures inline PNG / JPEG) from the output folders of synth, train, vo,
// eval-odom, eval-depth, infer and demo. What a folder lacks is shown as absent, never an error.
#pragma once

#include <array>
#include <string>
#include <vector>

#include "common/config.h"

namespace d3vo {

// The alignment of the report's trajectory plots: each eval-odom folder's own (its --align), or one
// for all.
enum class ReportAlignment { kOwn, kNone, kSE3, kSim3 };
constexpr std::array<EnumChoice<ReportAlignment>, 4> EnumChoices(ReportAlignment) {
  return {{{ReportAlignment::kOwn, "own"},
           {ReportAlignment::kNone, "none"},
           {ReportAlignment::kSE3, "se3"},
           {ReportAlignment::kSim3, "sim3"}}};
}

struct ReportOptions {
  std::string title = "d3vo report";
  ReportAlignment align = ReportAlignment::kOwn;  // Of the estimated trajectories in the plots.
  int max_images = 6;  // Pictures per folder (error maps, previews).

  template <class V>
  void VisitFields(V& v) {
    v("title", title);
    v("align", align);
    v("max_images", max_images);
  }
  void Check(const std::string& prefix) const;
};

// One output folder the report found.
struct ReportRun {
  std::string kind;  // The command that wrote it (run.json), "demo", or "" when unknown.
  std::string path;
  std::string label;  // Its name in the page: the folder's name, made unique.
};

struct Report {
  std::string html;
  std::vector<ReportRun> runs;
  // One row per evaluated trajectory: {"run", "mode", "depth", "t_rel_percent", ...} (the numbers
  // of the page's odometry table, as the eval-odom and vo files give them).
  Json odometry = Json::array();
  std::vector<std::string> absent;  // The parts the page shows as absent.
  int plots = 0;                    // Plots drawn.
  int images = 0;                   // Pictures embedded.
};

// The folders `inputs` name, and the d3vo output folders one level inside each (a demo's steps, a
// folder of runs). Throws IoError when an input is not a folder, DataError when an input holds no
// d3vo output at all.
std::vector<ReportRun> FindReportRuns(const std::vector<std::string>& inputs);

// The page for `runs`.
Report BuildReport(const std::vector<ReportRun>& runs, const ReportOptions& options);

// Base64 of `bytes` (RFC 4648, with padding): for data: URLs.
std::string Base64(const std::string& bytes);

}  // namespace d3vo
