// `d3vo report RUN... --out DIR`: DIR/index.html (one self-contained page) and DIR/report.json
// (what it found and the odometry table's numbers) from d3vo output folders.
#include <filesystem>
#include <iostream>
#include <memory>

#include "common/error.h"
#include "common/files.h"
#include "common/logging.h"
#include "tools/command.h"
#include "tools/report.h"

namespace d3vo {
namespace fs = std::filesystem;

int WriteReport(const CommonFlags& flags, const std::vector<std::string>& inputs,
                const std::vector<std::string>& extra_sets) {
  RefuseUnusedFlags(flags, "report", false, false);
  const ReportOptions options = ResolveCommandOptions<ReportOptions>(flags, extra_sets);
  if (PrintOptions(flags, OptionsToJson(options))) return 0;
  D3VO_CHECK_AS(ConfigError, !inputs.empty(), "give the folders to report on (d3vo report RUN... --out DIR)");
  D3VO_CHECK_AS(ConfigError, !flags.out.empty(), "give --out DIR: the folder index.html is written to");
  // Read everything before writing anything: a bad input leaves no partial report.
  const std::vector<ReportRun> runs = FindReportRuns(inputs);
  for (const ReportRun& run : runs) {
    std::error_code ec;
    D3VO_CHECK_AS(ConfigError, fs::weakly_canonical(run.path, ec) != fs::weakly_canonical(flags.out, ec),
                  "--out " << flags.out << " is one of the folders reported on; give another");
  }
  const Report report = BuildReport(runs, options);
  PrepareOutputFolder(flags);
  WriteResolvedConfig(flags, "report", OptionsToJson(options));
  const fs::path out(flags.out);
  WriteFileAtomically((out / "index.html").string(), report.html);
  Json found = Json::array();
  for (const ReportRun& run : report.runs)
    found.push_back({{"kind", run.kind}, {"path", run.path}, {"label", run.label}});
  const Json summary = {{"runs", found},
                        {"odometry", report.odometry},
                        {"absent", report.absent},
                        {"plots", report.plots},
                        {"images", report.images}};
  WriteFileAtomically((out / "report.json").string(), DumpJson(summary, 2) + "\n");
  std::cout << "report: " << report.runs.size() << " folders, " << report.plots << " plots, " << report.images
            << " pictures"
            << (report.absent.empty() ? "" : ", " + std::to_string(report.absent.size()) + " parts absent") << "\n  "
            << (out / "index.html").string() << "\n";
  return 0;
}

Command ReportCommand() {
  struct Flags {
    std::vector<std::string> inputs;
    std::string title, align;
  };
  auto f = std::make_shared<Flags>();
  Command command;
  command.name = "report";
  command.summary = "Write an HTML report with plots from output folders";
  command.add_flags = [f](CLI::App* app) {
    app->add_option("runs", f->inputs,
                    "Output folders of synth, train, vo, eval-odom, eval-depth, infer or demo (and folders of them)")
        ->required();
    app->add_option("--title", f->title, "The page's title (default \"d3vo report\")");
    app->add_option("--align", f->align, "Alignment of the plotted trajectories: own|none|se3|sim3 (default: own, each eval-odom folder's --align)");
  };
  command.run = [f](const CommonFlags& flags) -> int {
    std::vector<std::string> sets;
    if (!f->title.empty()) sets.push_back(Override("title", f->title));
    if (!f->align.empty()) sets.push_back(Override("align", f->align));
    return WriteReport(flags, f->inputs, sets);
  };
  return command;
}

}  // namespace d3vo
