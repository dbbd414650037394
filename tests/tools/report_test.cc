// `d3vo report` end to end: the page shows what the folders hold with the files' numbers, names what
// they lack, refers to nothing outside itself, and a browser (headless Chromium) draws its plots.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <iomanip>
#include <set>
#include <sstream>

#include "common/config.h"
#include "common/files.h"
#include "common/image_io.h"
#include "tests/test_util.h"
#include "tests/tools/cli_util.h"

namespace d3vo {
namespace {
namespace fs = std::filesystem;
using testing::RunD3vo;
using testing::RunResult;

// A tiny drive, the VO on it (the renderer's depth) and its evaluation: dir/data, dir/vo, dir/eval.
void MakeRuns(const testing::TempDir& dir) {
  ASSERT_NO_FATAL_FAILURE(testing::RenderTinyDrive(dir, 24));
  const RunResult vo = RunD3vo("vo " + dir.File("data/sequences/00") + " --out " + dir.File("vo"));
  ASSERT_EQ(vo.exit_code, 0) << vo.output;
  const RunResult eval =
      RunD3vo("eval-odom --est " + dir.File("vo/poses.txt") + " --gt " +
              dir.File("data/sequences/00/ground_truth/poses_left.txt") + " --out " + dir.File("eval"));
  ASSERT_EQ(eval.exit_code, 0) << eval.output;
}

std::string Fixed(double v, int digits) {
  std::ostringstream s;
  s << std::fixed << std::setprecision(digits) << v;
  return s.str();
}

TEST(CliReport, ShowsTheFoldersNumbersAndNamesWhatIsAbsent) {
  testing::TempDir dir;
  ASSERT_NO_FATAL_FAILURE(MakeRuns(dir));
  // The parent folder: its runs one level down are found.
  const RunResult r = RunD3vo("report " + dir.path() + " --out " + dir.File("report"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("index.html"), std::string::npos) << r.output;
  const std::string html = ReadTextFile(dir.File("report/index.html"));
  const Json report = LoadJsonFile(dir.File("report/report.json"));
  std::set<std::string> kinds;
  for (const Json& run : report["runs"]) kinds.insert(run["kind"].get<std::string>());
  EXPECT_EQ(kinds, (std::set<std::string>{"synth", "vo", "eval-odom"})) << report.dump(2);
  // The odometry table's numbers are the files'.
  const Json seq = LoadJsonFile(dir.File("eval/metrics.json"))["sequences"][0];
  const Json vo = LoadJsonFile(dir.File("vo/summary.json"));
  ASSERT_EQ(report["odometry"].size(), 1u);
  const Json& row = report["odometry"][0];
  EXPECT_EQ(row["ate_se3_m"], seq["ate_m"]["se3"]["rmse"]);
  EXPECT_EQ(row["sim3_scale"], seq["ate_m"]["sim3"]["scale"]);
  EXPECT_EQ(row["ms_per_frame_median"], vo["ms_per_frame"]["median"]);
  EXPECT_EQ(row["depth"], vo["depth"]);
  EXPECT_NE(html.find("<td>" + Fixed(seq["ate_m"]["se3"]["rmse"].get<double>(), 3) + "</td>"), std::string::npos);
  // Plots: trajectory top / side, error against distance, points and latency per frame.
  EXPECT_GE(report["plots"].get<int>(), 5);
  for (const char* id : {"trajectory-top-0", "trajectory-side-0", "error-distance-0", "points-0", "latency-0"})
    EXPECT_NE(html.find("id=\"" + std::string(id) + "\""), std::string::npos) << id;
  // What these folders lack is named, not an error.
  std::string absent;
  for (const Json& a : report["absent"]) absent += a.get<std::string>() + "\n";
  EXPECT_NE(absent.find("training curves"), std::string::npos) << absent;
  EXPECT_NE(absent.find("depth metrics"), std::string::npos) << absent;
  EXPECT_NE(html.find("class=\"absent\""), std::string::npos);
  // Self-contained: nothing loaded from outside the page.
  for (const char* outside : {"<script", "<link", "src=\"http", "src=\"file", "url(http", "@import"})
    EXPECT_EQ(html.find(outside), std::string::npos) << outside;

  // A damaged or missing part is shown as absent; the rest of the page stays.
  WriteFileAtomically(dir.File("vo/summary.json"), "{\"frames\": ");
  fs::remove(dir.File("vo/frames.jsonl"));
  const RunResult damaged =
      RunD3vo("report " + dir.File("vo") + " " + dir.File("eval") + " --out " + dir.File("report2"));
  ASSERT_EQ(damaged.exit_code, 0) << damaged.output;
  std::string absent2;
  const Json report2 = LoadJsonFile(dir.File("report2/report.json"));
  for (const Json& a : report2["absent"]) absent2 += a.get<std::string>() + "\n";
  EXPECT_NE(absent2.find("summary.json unreadable"), std::string::npos) << absent2;
  EXPECT_NE(absent2.find("frames.jsonl"), std::string::npos) << absent2;
  EXPECT_NE(ReadTextFile(dir.File("report2/index.html")).find("trajectory-top-0"), std::string::npos);

  // Bad input: a clear error, nothing written.
  const RunResult missing = RunD3vo("report " + dir.File("nothing") + " --out " + dir.File("r3"));
  EXPECT_EQ(missing.exit_code, 3) << missing.output;
  EXPECT_NE(missing.output.find("nothing"), std::string::npos) << missing.output;
  fs::create_directories(dir.File("empty"));
  const RunResult empty = RunD3vo("report " + dir.File("empty") + " --out " + dir.File("r3"));
  EXPECT_EQ(empty.exit_code, 3) << empty.output;
  EXPECT_NE(empty.output.find("holds no d3vo output"), std::string::npos) << empty.output;
  EXPECT_FALSE(fs::exists(dir.File("r3")));
  EXPECT_EQ(RunD3vo("report " + dir.File("vo")).exit_code, 2);
  EXPECT_EQ(RunD3vo("report " + dir.File("vo") + " --out " + dir.File("vo")).exit_code, 2);
  const RunResult again = RunD3vo("report " + dir.File("vo") + " --out " + dir.File("report"));
  EXPECT_EQ(again.exit_code, 3) << again.output;  // Not empty: needs --force.
  EXPECT_EQ(LoadJsonFile(dir.File("report/report.json")), report);
}

// Pixels of `image` (unit RGB) within `tolerance` (per channel) of `rgb`.
size_t CountColour(const RgbImage& image, std::array<int, 3> rgb, int tolerance = 24) {
  size_t n = 0;
  for (int y = 0; y < image.height(); ++y) {
    for (int x = 0; x < image.width(); ++x) {
      bool near = true;
      for (int c = 0; c < 3; ++c) near = near && std::abs(255.0f * image.at(x, y, c) - rgb[c]) <= tolerance;
      n += near;
    }
  }
  return n;
}

std::string Chromium() {
  const char* given = std::getenv("D3VO_CHROMIUM");
  if (given && *given) return given;
  for (const char* path : {"/usr/bin/chromium", "/usr/bin/chromium-browser"}) {
    std::error_code ec;
    if (fs::exists(path, ec)) return path;
  }
  return "";
}

// Chromium's picture of `page`, 1000 pixels wide.
RgbImage Screenshot(const std::string& chromium, const testing::TempDir& dir, const std::string& page,
                    const std::string& png) {
  const std::string command =
      "timeout 120 " + chromium +
      " --headless --no-sandbox --disable-gpu --hide-scrollbars --user-data-dir=" + dir.File("chromium-profile") +
      " --window-size=1000,4000 --screenshot=" + png + " file://" + page + " > " + dir.File("chromium.log") + " 2>&1";
  const int status = std::system(command.c_str());
  EXPECT_EQ(status, 0) << command << "\n" << ReadTextFile(dir.File("chromium.log"));
  return fs::exists(png) ? ReadRgb(png) : RgbImage();
}

TEST(CliReport, HeadlessChromiumDrawsThePlots) {
  const std::string chromium = Chromium();
  if (chromium.empty()) {
    if (testing::InCi()) FAIL() << "CI=true but chromium is not installed (apt-get install chromium)";
    GTEST_SKIP() << "chromium is not installed (apt-get install chromium; scripts/test.sh does it)";
  }
  testing::TempDir dir;
  ASSERT_NO_FATAL_FAILURE(MakeRuns(dir));
  ASSERT_EQ(RunD3vo("report " + dir.path() + " --out " + dir.File("report")).exit_code, 0);
  const RgbImage shot = Screenshot(chromium, dir, dir.File("report/index.html"), dir.File("shot.png"));
  ASSERT_GT(shot.width(), 0);
  // The series colours of the plots: the estimate and the error curve (red), the active points
  // (blue), the immature points (green); the trajectory coloured by error (its blue end).
  const size_t red = CountColour(shot, {214, 39, 40}), blue = CountColour(shot, {31, 119, 180}),
               green = CountColour(shot, {44, 160, 44});
  EXPECT_GT(red, 400u);
  EXPECT_GT(blue, 400u);
  EXPECT_GT(green, 200u);
  // The check fails on a page whose plots do not draw (their SVG data broken): the same page with
  // the images' data cut off.
  std::string broken = ReadTextFile(dir.File("report/index.html"));
  const std::string marker = "data:image/svg+xml;base64,";
  for (size_t at = broken.find(marker); at != std::string::npos; at = broken.find(marker, at + 1))
    broken.replace(at + marker.size(), 40, "AAAA");
  WriteFileAtomically(dir.File("report/broken.html"), broken);
  const RgbImage blank = Screenshot(chromium, dir, dir.File("report/broken.html"), dir.File("broken.png"));
  ASSERT_GT(blank.width(), 0);
  EXPECT_LT(CountColour(blank, {214, 39, 40}), red / 10);
  EXPECT_LT(CountColour(blank, {31, 119, 180}), blue / 10);
}

// `d3vo bench --quick`: every stage measured, the baselines in the same run, the CPU named; the
// table and bench.json agree.
TEST(CliBench, QuickMeasuresEveryStageAgainstItsBaselines) {
  testing::TempDir dir;
  const RunResult r = RunD3vo("bench --quick --repeats 1 --threads 2 --out " + dir.File("bench"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const Json bench = LoadJsonFile(dir.File("bench/bench.json"));
  EXPECT_FALSE(bench["cpu"]["model"].get<std::string>().empty());
  EXPECT_NE(r.output.find(bench["cpu"]["model"].get<std::string>()), std::string::npos) << r.output;
  std::set<std::string> stages, with_baseline;
  for (const Json& row : bench["rows"]) {
    stages.insert(row["stage"].get<std::string>());
    EXPECT_GT(row["median"].get<double>(), 0.0) << row.dump();
    EXPECT_LE(row["min"].get<double>(), row["median"].get<double>()) << row.dump();
    if (row.contains("baseline")) {
      with_baseline.insert(row["stage"].get<std::string>());
      EXPECT_GT(row["speedup"].get<double>(), 0.0) << row.dump();
      std::ostringstream ratio;
      ratio << std::fixed << std::setprecision(2) << row["speedup"].get<double>() << "x";
      EXPECT_NE(r.output.find(ratio.str()), std::string::npos) << ratio.str() << "\n" << r.output;
    }
  }
  EXPECT_EQ(stages, (std::set<std::string>{"render", "train", "train_dist", "infer", "vo", "vo_full"}));
  EXPECT_EQ(with_baseline, (std::set<std::string>{"train", "train_dist", "infer"}));
  // --only one stage; again into the same folder; an unknown stage is a usage error.
  const RunResult only = RunD3vo("bench --quick --repeats 1 --only infer --out " + dir.File("bench"));
  ASSERT_EQ(only.exit_code, 0) << only.output;
  for (const Json& row : LoadJsonFile(dir.File("bench/bench.json"))["rows"]) EXPECT_EQ(row["stage"], "infer");
  const RunResult bad = RunD3vo("bench --only warp --out " + dir.File("bench2"));
  EXPECT_EQ(bad.exit_code, 2) << bad.output;
  EXPECT_NE(bad.output.find("render, train, train_dist, infer, vo, vo_full"), std::string::npos) << bad.output;
}

}  // namespace
}  // namespace d3vo
