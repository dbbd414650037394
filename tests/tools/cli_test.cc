// The d3vo binary end to end: commands, flags, configs and bad input give the documented exit
// codes and messages, and nothing already written is damaged.
#include <gtest/gtest.h>

#include <array>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <iomanip>
#include <map>
#include <sstream>

#include "common/config.h"
#include "common/dataset.h"
#include "common/files.h"
#include "common/image_io.h"
#include "tests/test_util.h"
#include "tests/tools/cli_util.h"

namespace d3vo {
using testing::CountLinesIn;
using testing::FilesUnder;
using testing::RenderTinyDrive;
using testing::RunD3vo;
using testing::RunResult;
namespace {
namespace fs = std::filesystem;

std::string KittiSample() { return testing::SampleDataDir() + "/kitti_odometry_00_sample/sequences/00"; }

TEST(Cli, HelpListsEveryCommand) {
  const RunResult result = RunD3vo("--help");
  EXPECT_EQ(result.exit_code, 0) << result.output;
  for (const char* command :
       {"synth", "train", "export", "infer", "eval-depth", "vo", "eval-odom", "report", "demo", "bench", "info"}) {
    EXPECT_NE(result.output.find(command), std::string::npos) << command;
  }
  for (const char* command : {"synth", "train", "vo", "eval-odom", "info", "demo"}) {
    const RunResult sub = RunD3vo(std::string(command) + " --help");
    EXPECT_EQ(sub.exit_code, 0) << command;
    EXPECT_NE(sub.output.find("--config"), std::string::npos) << command;
    EXPECT_NE(sub.output.find("--set"), std::string::npos) << command;
    EXPECT_NE(sub.output.find("--device"), std::string::npos) << command;
  }
}

TEST(Cli, UnknownCommandListsTheCommands) {
  const RunResult result = RunD3vo("odometry");
  EXPECT_EQ(result.exit_code, 2);
  EXPECT_NE(result.output.find("unknown command 'odometry'"), std::string::npos) << result.output;
  EXPECT_NE(result.output.find("eval-odom"), std::string::npos);
  EXPECT_EQ(RunD3vo("").exit_code, 2);
}

TEST(Cli, UnknownFlagListsTheFlags) {
  const RunResult result = RunD3vo("info --frobnicate " + KittiSample());
  EXPECT_EQ(result.exit_code, 2);
  EXPECT_NE(result.output.find("--frobnicate"), std::string::npos) << result.output;
  EXPECT_NE(result.output.find("--read-images"), std::string::npos) << result.output;  // The flags that exist.
  EXPECT_EQ(RunD3vo("info --device tpu " + KittiSample()).exit_code, 2);
  EXPECT_EQ(RunD3vo("info --threads -3 " + KittiSample()).exit_code, 2);
}

// The demo with the default model on a short drive: every step, the summary's numbers equal the
// JSON files' (summary.json and each step's own), an interrupted demo continues after its last
// finished step, a finished one only prints its summary again, and other settings need --force.
TEST(Cli, DemoMeasuresTheDefaultModelAndContinuesAfterAnInterruption) {
  testing::TempDir dir;
  const std::string out = dir.File("demo");
  const std::string args = "demo --frames 40 --out " + out;
  {  // Interrupted in the first VO run: the render and the depth evaluation are done by then.
    testing::BackgroundD3vo first(args, dir.File("first.log"));
    ASSERT_TRUE(first.WaitUntil([&] { return fs::exists(out + "/vo_full/config.json"); }, 300))
        << ReadTextFile(dir.File("first.log"));
    first.Signal(SIGINT);
    const RunResult stopped = first.Wait();
    EXPECT_EQ(stopped.exit_code, 130) << stopped.output;
    EXPECT_NE(stopped.output.find("continues from there"), std::string::npos) << stopped.output;
  }
  const Json partial = LoadJsonFile(out + "/demo.json");
  EXPECT_TRUE(partial["done"].contains("render"));
  EXPECT_TRUE(partial["done"].contains("depth"));
  EXPECT_FALSE(partial["done"].contains("vo_full"));
  const RunResult resumed = RunD3vo(args);
  ASSERT_EQ(resumed.exit_code, 0) << resumed.output;
  EXPECT_NE(resumed.output.find("step 1 of 6: render the test drive"), std::string::npos) << resumed.output;
  EXPECT_NE(resumed.output.find("(done earlier)"), std::string::npos) << resumed.output;
  EXPECT_EQ(resumed.output.find("synth ["), std::string::npos) << "rendered again:\n" << resumed.output;
  EXPECT_NE(resumed.output.find("vo ["), std::string::npos) << resumed.output;
  // The summary's numbers are the files'.
  const Json summary = LoadJsonFile(out + "/summary.json");
  const Json& model = summary["models"][0];
  EXPECT_NE(model["model"].get<std::string>().find("d3vo_road.d3vo"), std::string::npos);
  const Json depth = LoadJsonFile(out + "/depth/metrics.json");
  EXPECT_EQ(model["depth"]["abs_rel"], depth["metrics"]["abs_rel"]);
  std::ostringstream abs_rel;
  abs_rel << std::fixed << std::setprecision(3) << depth["metrics"]["abs_rel"].get<double>();
  EXPECT_NE(resumed.output.find("abs_rel " + abs_rel.str()), std::string::npos) << resumed.output;
  for (const char* mode : {"full", "dd", "dso"}) {
    const Json odom = LoadJsonFile(out + "/eval_" + std::string(mode) + "/metrics.json")["sequences"][0];
    EXPECT_EQ(model["vo"][mode]["ate_se3_m"], odom["ate_m"]["se3"]["rmse"]) << mode;
    EXPECT_EQ(model["vo"][mode]["frames"], 40) << mode;
    EXPECT_EQ(CountLinesIn(out + "/vo_" + std::string(mode) + "/poses.txt"), 40u) << mode;
    std::ostringstream ate;
    ate << std::fixed << std::setprecision(2) << odom["ate_m"]["se3"]["rmse"].get<double>();
    EXPECT_NE(resumed.output.find("| " + std::string(mode) + " | "), std::string::npos) << resumed.output;
    EXPECT_NE(resumed.output.find(ate.str() + " m"), std::string::npos) << mode << resumed.output;
  }
  EXPECT_EQ(LoadJsonFile(out + "/vo_dd/summary.json")["depth"], "model");
  // Every frame of the demo's drive tracks with steps the VO trusts (vo.step_check), and says so.
  EXPECT_EQ(LoadJsonFile(out + "/vo_dd/summary.json")["untrusted"], 0);
  EXPECT_NE(ReadTextFile(out + "/vo_dd/frames.jsonl").find("\"trusted\":true"), std::string::npos);
  // Per keyframe, the window's depth against the prediction's (keyframes.jsonl).
  const std::string keyframe_lines = ReadTextFile(out + "/vo_dd/keyframes.jsonl");
  EXPECT_NE(keyframe_lines.find("\"ratio_median\":"), std::string::npos) << keyframe_lines.substr(0, 500);
  EXPECT_GT(LoadJsonFile(out + "/vo_dd/summary.json")["keyframe_depth_ratio"].get<double>(), 0.5);
  // The report: every step's folder, its odometry table the summary's numbers, the maps' previews.
  EXPECT_NE(resumed.output.find(out + "/report/index.html"), std::string::npos) << resumed.output;
  const Json report = LoadJsonFile(out + "/report/report.json");
  ASSERT_EQ(report["odometry"].size(), 3u) << report.dump(2);
  for (const Json& row : report["odometry"]) {
    const std::string mode = row["mode"].get<std::string>();
    EXPECT_EQ(row["run"], "eval_" + mode);
    EXPECT_EQ(row["t_rel_percent"], model["vo"][mode].value("t_rel_percent", Json())) << mode;  // null: < 100 m
    EXPECT_EQ(row["ate_se3_m"], model["vo"][mode]["ate_se3_m"]) << mode;
    EXPECT_EQ(row["ms_per_frame_median"], model["vo"][mode]["ms_per_frame_median"]) << mode;
  }
  EXPECT_GE(report["images"].get<int>(), 3) << report.dump(2);  // The three maps' previews at least.
  EXPECT_TRUE(fs::is_regular_file(out + "/maps/infer.json"));
  EXPECT_GT(LoadJsonFile(out + "/vo_full/summary.json")["terms"]["virtual_stereo_points"].get<long>(), 0);
  // Done: running it again only prints the summary.
  const RunResult again = RunD3vo(args);
  ASSERT_EQ(again.exit_code, 0) << again.output;
  EXPECT_EQ(again.output.find("vo ["), std::string::npos) << again.output;
  EXPECT_EQ(LoadJsonFile(out + "/summary.json"), summary);
  // Other settings in the same folder: refused (nothing lost), or started over with --force.
  const RunResult other = RunD3vo("demo --frames 30 --out " + out);
  EXPECT_EQ(other.exit_code, 2) << other.output;
  EXPECT_NE(other.output.find("--force"), std::string::npos) << other.output;
  EXPECT_TRUE(fs::exists(out + "/vo_full/poses.txt"));
  fs::create_directories(dir.File("busy"));
  dir.Write("busy/file.txt", "mine");
  const RunResult busy = RunD3vo("demo --frames 30 --out " + dir.File("busy"));
  EXPECT_EQ(busy.exit_code, 3) << busy.output;
  EXPECT_TRUE(fs::exists(dir.File("busy/file.txt")));
}

// docs/options.md is what the binary prints (scripts/options_reference.sh writes it), and
// --print-config prints a --config file that resolves to the same options.
TEST(Cli, TheOptionsReferenceIsTheBinarysOptions) {
  const std::string reference = ReadTextFile(std::string(D3VO_SOURCE_DIR) + "/docs/options.md");
  const std::vector<std::pair<std::string, std::string>> commands = {
      {"synth", ""},           {"train", "DATA"}, {"export", "RUN"}, {"infer", "INPUT"},
      {"eval-depth", "INPUT"}, {"vo", "DATASET"}, {"eval-odom", ""}, {"report", "RUN"},
      {"info", "DATASET"},     {"demo", ""},      {"bench", ""}};
  for (const auto& [name, positional] : commands) {
    const RunResult r = RunD3vo(name + (positional.empty() ? "" : " x") + " --print-options");
    ASSERT_EQ(r.exit_code, 0) << name << ": " << r.output;
    const std::string heading = "## `d3vo " + name + (positional.empty() ? "" : " " + positional) + "`\n";
    const size_t at = reference.find(heading);
    ASSERT_NE(at, std::string::npos) << heading << "missing: run scripts/options_reference.sh";
    const size_t end = reference.find("\n## ", at + 1);
    const std::string section = reference.substr(at, end == std::string::npos ? std::string::npos : end - at);
    EXPECT_NE(section.find(r.output), std::string::npos)
        << "docs/options.md is not what `d3vo " << name << " --print-options` prints; run "
        << "scripts/options_reference.sh. It prints:\n"
        << r.output;
  }
  // A known key with its default and its check.
  EXPECT_NE(reference.find("| `eval_depth.precision` | `\"float\"` | one of float\\|bf16 |"), std::string::npos);
  // --print-config: the options after --mode and --set, a --config file that gives them back.
  testing::TempDir dir;
  const RunResult full = RunD3vo("vo x --mode full --set vo.window.virtual_stereo_weight=0.5 --print-config");
  ASSERT_EQ(full.exit_code, 0) << full.output;
  const Json config = Json::parse(full.output);
  EXPECT_EQ(config["vo"]["window"]["virtual_stereo_weight"], 0.5);
  EXPECT_EQ(config["vo"]["window"]["pose_factor_weight"], 1.0);
  const std::string file = dir.Write("vo.json", full.output);
  const RunResult again = RunD3vo("vo x --config " + file + " --print-config");
  ASSERT_EQ(again.exit_code, 0) << again.output;
  EXPECT_EQ(Json::parse(again.output), config);
  // Nothing ran, nothing was written.
  EXPECT_EQ(RunD3vo("synth --print-config --out " + dir.File("s")).exit_code, 0);
  EXPECT_FALSE(fs::exists(dir.File("s")));
}

TEST(Cli, InfoDescribesTheRealSampleAndRecordsItsConfig) {
  D3VO_REQUIRE_SAMPLE_DATA();
  testing::TempDir dir;
  const std::string out = dir.File("run");
  const RunResult result = RunD3vo("info " + KittiSample() + " --read-images --out " + out);
  ASSERT_EQ(result.exit_code, 0) << result.output;
  EXPECT_NE(result.output.find("kitti-odometry"), std::string::npos) << result.output;
  EXPECT_NE(result.output.find("baseline       0.5372 m"), std::string::npos) << result.output;
  const Json config = LoadJsonFile(out + "/config.json");
  EXPECT_EQ(config["read_images"], true);
  EXPECT_EQ(config["layout"], "auto");
  const Json run = LoadJsonFile(out + "/run.json");
  EXPECT_EQ(run["command"], "info");
  EXPECT_EQ(run["flags"]["device"], "cpu");
  // The resolved config is a valid --config for the same command.
  EXPECT_EQ(RunD3vo("info " + KittiSample() + " --config " + out + "/config.json").exit_code, 0);
  const Json info = LoadJsonFile(out + "/info.json");
  EXPECT_EQ(info["frames"], 6);
  EXPECT_EQ(info["ground_truth"]["poses"], 6);

  // An existing output folder is never silently overwritten.
  const std::string before = ReadTextFile(out + "/info.json");
  const RunResult again = RunD3vo("info " + KittiSample() + " --out " + out);
  EXPECT_EQ(again.exit_code, 3);
  EXPECT_NE(again.output.find("--force"), std::string::npos) << again.output;
  EXPECT_EQ(ReadTextFile(out + "/info.json"), before);
  EXPECT_EQ(RunD3vo("info " + KittiSample() + " --out " + out + " --force").exit_code, 0);
}

TEST(Cli, ConfigErrorsNameTheKey) {
  D3VO_REQUIRE_SAMPLE_DATA();
  testing::TempDir dir;
  const std::string config = dir.Write("c.json", R"({"layout": "kitti-odometry", "read_imagse": true})");
  RunResult result = RunD3vo("info " + KittiSample() + " --config " + config);
  EXPECT_EQ(result.exit_code, 2);
  EXPECT_NE(result.output.find("unknown config key 'read_imagse'"), std::string::npos) << result.output;
  EXPECT_NE(result.output.find("c.json"), std::string::npos) << result.output;

  result = RunD3vo("info " + KittiSample() + " --set layout=tum");
  EXPECT_EQ(result.exit_code, 2);
  EXPECT_NE(result.output.find("'layout' = 'tum' must be one of"), std::string::npos) << result.output;

  // The networks' input size: two multiples of 32 (checked before anything loads a model).
  result = RunD3vo("vo " + KittiSample() + " --set model_input_size=[100,64] --out " + dir.File("vo"));
  EXPECT_EQ(result.exit_code, 2);
  EXPECT_NE(result.output.find("'model_input_size' = [100,64] must be"), std::string::npos) << result.output;
  result = RunD3vo("infer " + KittiSample() + " --model m.d3vo --set infer.input_size=[640] --out " + dir.File("i"));
  EXPECT_EQ(result.exit_code, 2);
  EXPECT_NE(result.output.find("'infer.input_size' = [640] must be"), std::string::npos) << result.output;
  // DepthNet's precision: float or bf16, for each command that runs it.
  result = RunD3vo("vo " + KittiSample() + " --set model_precision=half --out " + dir.File("vo"));
  EXPECT_EQ(result.exit_code, 2);
  EXPECT_NE(result.output.find("'model_precision' = 'half' must be one of"), std::string::npos) << result.output;
  result = RunD3vo("infer " + KittiSample() + " --model m.d3vo --set infer.precision=f16 --out " + dir.File("i"));
  EXPECT_EQ(result.exit_code, 2);
  EXPECT_NE(result.output.find("'infer.precision' = 'f16' must be one of"), std::string::npos) << result.output;
  result =
      RunD3vo("eval-depth " + KittiSample() + " --model m.d3vo --set eval_depth.precision=int8 --out " + dir.File("e"));
  EXPECT_EQ(result.exit_code, 2);
  EXPECT_NE(result.output.find("'eval_depth.precision' = 'int8' must be one of"), std::string::npos) << result.output;
  result = RunD3vo("vo " + KittiSample() + " --set playback_rate=-1 --out " + dir.File("vo"));
  EXPECT_EQ(result.exit_code, 2);
  EXPECT_NE(result.output.find("'playback_rate' = -1.0 must be"), std::string::npos) << result.output;
  // --threads sets the networks' threads: without a model it does nothing, and is refused.
  result = RunD3vo("vo " + KittiSample() + " --threads 2 --out " + dir.File("vo"));
  EXPECT_EQ(result.exit_code, 2);
  EXPECT_NE(result.output.find("--threads has no effect on `d3vo vo` without a model"), std::string::npos)
      << result.output;
  EXPECT_FALSE(fs::exists(dir.File("vo")));

  result = RunD3vo("train --set scene.name=road");
  EXPECT_EQ(result.exit_code, 2) << "the config is checked first";
  EXPECT_NE(result.output.find("unknown config key 'scene'"), std::string::npos) << result.output;
}

TEST(Cli, BadInputIsAClearErrorWithExitCode3) {
  testing::TempDir dir;
  RunResult result = RunD3vo("info " + dir.File("no_such_folder"));
  EXPECT_EQ(result.exit_code, 3);
  EXPECT_NE(result.output.find("no_such_folder does not exist"), std::string::npos) << result.output;

  CreateDirectories(dir.File("empty"));
  result = RunD3vo("info " + dir.File("empty"));
  EXPECT_EQ(result.exit_code, 3);
  EXPECT_NE(result.output.find("matches no known layout"), std::string::npos) << result.output;

  // A KITTI odometry sequence with a corrupt image and a calibration with fx <= 0.
  D3VO_REQUIRE_SAMPLE_DATA();
  const std::string seq = dir.File("seq");
  fs::copy(KittiSample(), seq, fs::copy_options::recursive);
  dir.Write("seq/image_0/000003.png", "not a png");
  result = RunD3vo("info " + seq + " --read-images");
  EXPECT_EQ(result.exit_code, 3);
  EXPECT_NE(result.output.find("000003.png is corrupt"), std::string::npos) << result.output;

  std::string calib = ReadTextFile(seq + "/calib.txt");
  calib.replace(calib.find("P0: 7.18856"), 11, "P0: -7.1885");
  dir.Write("seq/calib.txt", calib);
  result = RunD3vo("info " + seq);
  EXPECT_EQ(result.exit_code, 3);
  EXPECT_NE(result.output.find("calibration error"), std::string::npos) << result.output;
  EXPECT_NE(result.output.find("fx=-718.85"), std::string::npos) << result.output;

  dir.Write("seq/calib.txt", calib.substr(0, calib.find("P1:")));
  result = RunD3vo("info " + seq);
  EXPECT_EQ(result.exit_code, 3);
  EXPECT_NE(result.output.find("has no row 'P1'"), std::string::npos) << result.output;
}

TEST(Cli, NonIncreasingTimestampsExitWith3) {
  D3VO_REQUIRE_SAMPLE_DATA();
  testing::TempDir dir;
  const std::string seq = dir.File("seq");
  fs::copy(KittiSample(), seq, fs::copy_options::recursive);
  dir.Write("seq/times.txt", "0.0\n0.1\n0.3\n0.2\n0.4\n0.5\n");
  const RunResult result = RunD3vo("info " + seq);
  EXPECT_EQ(result.exit_code, 3);
  EXPECT_NE(result.output.find("times.txt line 4"), std::string::npos) << result.output;
}

TEST(Cli, CudaOnACpuBuildIsAClearError) {
  D3VO_REQUIRE_SAMPLE_DATA();
  const RunResult result = RunD3vo("info " + KittiSample() + " --device cuda");
  if (result.exit_code == 0) GTEST_SKIP() << "this build has CUDA";
  EXPECT_EQ(result.exit_code, 2);
  EXPECT_NE(result.output.find("--device cuda"), std::string::npos) << result.output;
}

// `d3vo` starts without libtorch; what needs it runs in d3vo-torch beside it, on the same command
// line, whether the model comes as --model or only in a --config file.
TEST(Cli, TheLibtorchCommandsRunInD3voTorch) {
  const fs::path binary(D3VO_BINARY);
  ASSERT_TRUE(fs::exists(binary.parent_path() / "d3vo-torch"));
  FILE* ldd = popen(("ldd " + binary.string() + " 2>&1").c_str(), "r");
  ASSERT_NE(ldd, nullptr);
  std::string libraries;
  std::array<char, 4096> buffer;
  while (fgets(buffer.data(), buffer.size(), ldd)) libraries += buffer.data();
  pclose(ldd);
  EXPECT_NE(libraries.find("libopencv_core"), std::string::npos) << libraries;  // ldd did run.
  EXPECT_EQ(libraries.find("libtorch"), std::string::npos) << "d3vo links libtorch:\n" << libraries;
  // Each libtorch command answers with its own help (d3vo-torch's).
  for (const std::string command : {"train", "export", "infer", "eval-depth", "demo"}) {
    const RunResult help = RunD3vo(command + " --help");
    EXPECT_EQ(help.exit_code, 0) << command << ": " << help.output;
    EXPECT_NE(help.output.find("Usage: d3vo " + command), std::string::npos) << help.output;
  }
  D3VO_REQUIRE_SAMPLE_DATA();
  const testing::TempDir dir;
  dir.Write("model.json", "{\"model\": \"" + dir.path() + "/missing.d3vo\"}");
  for (const std::string& how : {"--model " + dir.path() + "/missing.d3vo", "--config " + dir.path() + "/model.json"}) {
    const RunResult vo = RunD3vo("vo " + KittiSample() + " " + how + " --out " + dir.path() + "/vo");
    EXPECT_EQ(vo.exit_code, 3) << how << ": " << vo.output;
    EXPECT_NE(vo.output.find("missing.d3vo does not exist"), std::string::npos) << vo.output;
    EXPECT_FALSE(fs::exists(dir.path() + "/vo/poses.txt"));
  }
}

// A 1 km KITTI-format drive and an estimate with 1% scale error.
void WriteDrive(const testing::TempDir& dir, const std::string& est_name, const std::string& gt_name, double scale) {
  std::string gt, est;
  for (int i = 0; i <= 1000; ++i) {
    const double x = 50 * std::sin(0.002 * i), z = 1.0 * i + 50 * (1 - std::cos(0.002 * i));
    gt += "1 0 0 " + std::to_string(x) + " 0 1 0 0 0 0 1 " + std::to_string(z) + "\n";
    est += "1 0 0 " + std::to_string(scale * x) + " 0 1 0 0 0 0 1 " + std::to_string(scale * z) + "\n";
  }
  dir.Write(gt_name, gt);
  dir.Write(est_name, est);
}

TEST(Cli, EvalOdomWritesTableMetricsAndPlots) {
  testing::TempDir dir;
  WriteDrive(dir, "est/09.txt", "gt/09.txt", 1.01);
  WriteDrive(dir, "est/10.txt", "gt/10.txt", 1.0);
  const std::string out = dir.File("eval");
  const RunResult result =
      RunD3vo("eval-odom --est " + dir.File("est/09.txt") + " --gt " + dir.File("gt/09.txt") + " --out " + out);
  ASSERT_EQ(result.exit_code, 0) << result.output;
  EXPECT_NE(result.output.find("t_rel[%]"), std::string::npos) << result.output;
  const Json metrics = LoadJsonFile(out + "/metrics.json");
  const Json& seq = metrics["sequences"][0];
  EXPECT_NEAR(seq["kitti"]["t_rel_percent"].get<double>(), 1.0, 0.01);
  EXPECT_NEAR(seq["ate_m"]["sim3"]["scale"].get<double>(), 1 / 1.01, 1e-6);
  EXPECT_LT(seq["ate_m"]["sim3"]["rmse"].get<double>(), 1e-3);
  for (const char* plot : {"09_top", "09_side", "09_error"}) {
    EXPECT_TRUE(fs::is_regular_file(out + "/" + plot + ".png")) << plot;
    EXPECT_TRUE(fs::is_regular_file(out + "/" + plot + ".svg")) << plot;
  }

  // Several sequences: a row each and the mean.
  const RunResult both = RunD3vo("eval-odom --est-dir " + dir.File("est") + " --gt-dir " + dir.File("gt") + " --out " +
                                 dir.File("both") + " --set plots=false");
  ASSERT_EQ(both.exit_code, 0) << both.output;
  EXPECT_NE(both.output.find("\nmean"), std::string::npos) << both.output;
  const Json mean = LoadJsonFile(dir.File("both/metrics.json"))["mean"];
  EXPECT_EQ(mean["sequences"], 2);
  EXPECT_NEAR(mean["t_rel_percent"].get<double>(), 0.5, 0.01);
}

TEST(Cli, EvalOdomBadInputNamesFileAndLine) {
  testing::TempDir dir;
  WriteDrive(dir, "est.txt", "gt.txt", 1.0);
  dir.Write("short.txt", "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1 1\n1 0 0 0 0 1 0 0 0 0 1 2\n");
  RunResult result = RunD3vo("eval-odom --est " + dir.File("short.txt") + " --gt " + dir.File("gt.txt"));
  EXPECT_EQ(result.exit_code, 3);
  EXPECT_NE(result.output.find("has 3 poses and"), std::string::npos) << result.output;

  dir.Write("bad.txt", "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1 oops\n");
  result = RunD3vo("eval-odom --est " + dir.File("bad.txt") + " --gt " + dir.File("gt.txt"));
  EXPECT_EQ(result.exit_code, 3);
  EXPECT_NE(result.output.find("bad.txt line 2: column 12 'oops'"), std::string::npos) << result.output;

  dir.Write("empty.txt", "");
  result = RunD3vo("eval-odom --est " + dir.File("empty.txt") + " --gt " + dir.File("gt.txt"));
  EXPECT_EQ(result.exit_code, 3);
  EXPECT_NE(result.output.find("empty.txt holds no poses"), std::string::npos) << result.output;

  dir.Write("a.tum", "1.0 0 0 0 0 0 0 1\n2.0 1 0 0 0 0 0 1\n3.0 2 0 0 0 0 0 1\n");
  dir.Write("b.tum", "50.0 0 0 0 0 0 0 1\n51.0 1 0 0 0 0 0 1\n52.0 2 0 0 0 0 0 1\n");
  result = RunD3vo("eval-odom --est " + dir.File("a.tum") + " --gt " + dir.File("b.tum"));
  EXPECT_EQ(result.exit_code, 3);
  EXPECT_NE(result.output.find("no timestamps of"), std::string::npos) << result.output;
  result = RunD3vo("eval-odom --est " + dir.File("a.tum") + " --gt " + dir.File("b.tum") + " --offset 49");
  EXPECT_EQ(result.exit_code, 0) << result.output;

  dir.Write("c.tum", "1.0 0 0 0 0 0 0 1\n0.5 1 0 0 0 0 0 1\n");
  result = RunD3vo("eval-odom --est " + dir.File("c.tum") + " --gt " + dir.File("b.tum"));
  EXPECT_EQ(result.exit_code, 3);
  EXPECT_NE(result.output.find("c.tum line 2: timestamp 0.5 is before 1"), std::string::npos) << result.output;

  result = RunD3vo("eval-odom --est " + dir.File("est.txt"));
  EXPECT_EQ(result.exit_code, 2);
  EXPECT_NE(result.output.find("--gt"), std::string::npos) << result.output;
}

}  // namespace
}  // namespace d3vo

namespace d3vo {
namespace {

const char* kTinySynth = " --frames 3 --set width=96 --set height=48";

TEST(CliSynth, WritesEveryLayoutDeterministically) {
  testing::TempDir dir;
  for (const std::string layout : {"kitti-raw", "kitti-odometry", "euroc"}) {
    const std::string scene = layout == "euroc" ? "room" : "road";
    const std::string args = "synth --scene " + scene + " --layout " + layout + kTinySynth + " --seed 5 --out ";
    const RunResult a = RunD3vo(args + dir.File(layout + "_a") + " --threads 2");
    ASSERT_EQ(a.exit_code, 0) << a.output;
    EXPECT_NE(a.output.find("synth ["), std::string::npos) << a.output;  // The progress bar.
    const RunResult b = RunD3vo(args + dir.File(layout + "_b") + " --threads 1");
    ASSERT_EQ(b.exit_code, 0) << b.output;
    auto files_a = FilesUnder(dir.File(layout + "_a")), files_b = FilesUnder(dir.File(layout + "_b"));
    files_a.erase("run.json"), files_b.erase("run.json");  // Records --threads.
    EXPECT_GT(files_a.size(), 20u);
    EXPECT_TRUE(files_a == files_b) << layout << ": two runs with the same seed differ";
    EXPECT_TRUE(files_a.count("manifest.json") && files_a.count("preview/trajectory_top.png")) << layout;
    const RunResult info = RunD3vo("info " + dir.File(layout + "_a") +
                                   (layout == "kitti-raw" ? "/2020_06_16/2020_06_16_drive_0001_sync"
                                    : layout == "euroc"   ? "/mav0"
                                                          : "/sequences/00"));
    EXPECT_EQ(info.exit_code, 0) << info.output;
    EXPECT_NE(info.output.find("3 poses"), std::string::npos) << info.output;
  }
  const RunResult other =
      RunD3vo("synth --layout kitti-odometry" + std::string(kTinySynth) + " --seed 6 --out " + dir.File("other"));
  ASSERT_EQ(other.exit_code, 0) << other.output;
  EXPECT_NE(ReadTextFile(dir.File("other/sequences/00/image_2/000001.png")),
            ReadTextFile(dir.File("kitti-odometry_a/sequences/00/image_2/000001.png")));
}

TEST(CliSynth, BadOptionsAreClearErrors) {
  testing::TempDir dir;
  const auto expect = [&](const std::string& args, int code, const std::string& message) {
    const RunResult r = RunD3vo("synth " + args);
    EXPECT_EQ(r.exit_code, code) << args << ": " << r.output;
    EXPECT_NE(r.output.find(message), std::string::npos) << args << ": " << r.output;
  };
  expect("--scene forest --out " + dir.File("a"), 2, "scene");
  expect("--frames 0 --out " + dir.File("a"), 2, "frames");
  expect("--set baseline=-0.5 --out " + dir.File("a"), 2, "baseline");
  expect("--phenomena wild --out " + dir.File("a"), 2, "none|mild|strong");
  expect("--frames 2", 2, "--out");
  EXPECT_FALSE(fs::exists(dir.File("a")));  // Nothing written for a bad config.
  // An output folder that cannot be created.
  const std::string file = dir.Write("plain_file", "x");
  expect("--frames 2 --out " + file + "/sub", 3, file);
}

TEST(CliSynth, ExistingOutputNeedsForceAndForceReplacesTheOldSequence) {
  testing::TempDir dir;
  const std::string out = dir.File("run");
  const std::string keep = dir.Write("run/notes.txt", "mine");
  const RunResult refused = RunD3vo("synth" + std::string(kTinySynth) + " --out " + out);
  EXPECT_EQ(refused.exit_code, 3) << refused.output;
  EXPECT_NE(refused.output.find("--force"), std::string::npos) << refused.output;
  EXPECT_EQ(FilesUnder(out).size(), 1u);
  const std::string args = "synth --layout kitti-odometry --set width=96 --set height=48 --out " + out + " --force";
  ASSERT_EQ(RunD3vo(args + " --frames 4").exit_code, 0);
  ASSERT_TRUE(fs::exists(out + "/sequences/00/image_2/000003.png"));
  const RunResult again = RunD3vo(args + " --frames 2");
  ASSERT_EQ(again.exit_code, 0) << again.output;
  EXPECT_FALSE(fs::exists(out + "/sequences/00/image_2/000003.png"));  // No stale frames of the old run.
  EXPECT_EQ(ReadTextFile(keep), "mine");
  EXPECT_EQ(RunD3vo("info " + out + "/sequences/00").exit_code, 0);
}

}  // namespace
}  // namespace d3vo

namespace d3vo {
namespace {

// A short clean 160x96 drive in the KITTI odometry layout at dir/data (sequence 00).
TEST(CliVo, RunsOnASyntheticSequenceAndWritesItsOutputs) {
  testing::TempDir dir;
  ASSERT_NO_FATAL_FAILURE(RenderTinyDrive(dir, 12));
  const RunResult r = RunD3vo("vo " + dir.File("data/sequences/00") + " --out " + dir.File("vo"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("vo ["), std::string::npos) << r.output;
  EXPECT_EQ(CountLinesIn(dir.File("vo/poses.txt")), 12u);
  EXPECT_EQ(CountLinesIn(dir.File("vo/poses_tum.txt")), 12u);
  EXPECT_EQ(CountLinesIn(dir.File("vo/frames.jsonl")), 12u);
  const Json first = Json::parse(ReadTextLines(dir.File("vo/frames.jsonl")).front().text);
  EXPECT_EQ(first["status"], "first");
  EXPECT_TRUE(first.contains("ms_tracking") && first.contains("active_points"));
  EXPECT_EQ(ReadTextFile(dir.File("vo/points.ply")).rfind("ply\nformat ascii 1.0\nelement vertex ", 0), 0u);
  // Per keyframe, the window's depth against the prediction (the exact depth here): the same in the
  // median, within a few percent, and said for every keyframe.
  const Json summary = LoadJsonFile(dir.File("vo/summary.json"));
  EXPECT_NEAR(summary["keyframe_depth_ratio"].get<double>(), 1.0, 0.03) << summary.dump();
  EXPECT_EQ(summary["untrusted"], 0);
  const std::vector<TextLine> keyframe_lines = ReadTextLines(dir.File("vo/keyframes.jsonl"));
  ASSERT_FALSE(keyframe_lines.empty());
  EXPECT_EQ(Json::parse(keyframe_lines.front().text)["frame"], 0) << keyframe_lines.front().text;
  EXPECT_EQ(Json::parse(keyframe_lines.front().text)["by_predicted_depth"].size(), 3u) << keyframe_lines.front().text;
  // The estimate follows the truth on this short clean drive (metric: no scale correction).
  const RunResult eval =
      RunD3vo("eval-odom --est " + dir.File("vo/poses.txt") + " --gt " +
              dir.File("data/sequences/00/ground_truth/poses_left.txt") + " --out " + dir.File("eval"));
  ASSERT_EQ(eval.exit_code, 0) << eval.output;
  const Json metrics = LoadJsonFile(dir.File("eval/metrics.json"));
  const Json& seq = metrics["sequences"][0];
  EXPECT_EQ(seq["pairs"], 12);
  EXPECT_LT(seq["ate_m"]["se3"]["rmse"].get<double>(), 0.05 * seq["path_length_m"].get<double>()) << seq.dump();
  // Deterministic: the same poses again.
  ASSERT_EQ(RunD3vo("vo " + dir.File("data/sequences/00") + " --out " + dir.File("vo2")).exit_code, 0);
  EXPECT_EQ(ReadTextFile(dir.File("vo/poses.txt")), ReadTextFile(dir.File("vo2/poses.txt")));
  // Played back as a live camera delivers frames (10 Hz, here at 4x): no frame before it is due
  // (11 intervals of 25 ms), each frame's latency reported, the same poses.
  const auto start = std::chrono::steady_clock::now();
  const RunResult live =
      RunD3vo("vo " + dir.File("data/sequences/00") + " --set playback_rate=4 --out " + dir.File("vo_live"));
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  ASSERT_EQ(live.exit_code, 0) << live.output;
  EXPECT_GE(seconds, 11 * 0.025);
  EXPECT_NE(live.output.find("played back at 4x the camera's rate (25.0 ms between frames): latency"),
            std::string::npos)
      << live.output;
  for (const TextLine& line : ReadTextLines(dir.File("vo_live/frames.jsonl"))) {
    EXPECT_GE(Json::parse(line.text).at("ms_latency").get<double>(), 0.0) << line.text;
  }
  EXPECT_EQ(ReadTextFile(dir.File("vo/poses.txt")), ReadTextFile(dir.File("vo_live/poses.txt")));
  // The folder above the sequence works too; with two sequences there it names them.
  const RunResult root = RunD3vo("info " + dir.File("data"));
  EXPECT_EQ(root.exit_code, 0) << root.output;
  EXPECT_NE(root.output.find("sequences/00"), std::string::npos) << root.output;
  CreateDirectories(dir.File("data/sequences/01"));
  WriteFileAtomically(dir.File("data/sequences/01/calib.txt"), "");
  const RunResult two = RunD3vo("info " + dir.File("data"));
  EXPECT_EQ(two.exit_code, 3) << two.output;
  EXPECT_NE(two.output.find("holds 2 sequences"), std::string::npos) << two.output;
  // Tracking and mapping in two threads: every pose too.
  const RunResult split =
      RunD3vo("vo " + dir.File("data/sequences/00") + " --set vo.threading=split --out " + dir.File("vo3"));
  ASSERT_EQ(split.exit_code, 0) << split.output;
  EXPECT_EQ(CountLinesIn(dir.File("vo3/poses.txt")), 12u);
  EXPECT_NE(ReadTextFile(dir.File("vo3/frames.jsonl")).find("traced_good"), std::string::npos);
}

TEST(CliVo, EveryPresetLoadsAndRuns) {
  testing::TempDir dir;
  ASSERT_NO_FATAL_FAILURE(RenderTinyDrive(dir, 6));
  int presets = 0;
  for (const auto& e : fs::directory_iterator(testing::ConfigDir())) {
    const std::string name = e.path().filename().string();
    if (name.rfind("vo_", 0) != 0 || e.path().extension() != ".json") continue;
    ++presets;
    const RunResult r =
        RunD3vo("vo " + dir.File("data") + " --config " + e.path().string() + " --out " + dir.File("vo_" + name));
    EXPECT_EQ(r.exit_code, 0) << name << "\n" << r.output;
    EXPECT_EQ(CountLinesIn(dir.File("vo_" + name + "/poses.txt")), 6u) << name;
  }
  EXPECT_GE(presets, 3);
}

TEST(CliVo, BadFramesStopOrAreSkippedAndThePosesSoFarAreKept) {
  testing::TempDir dir;
  ASSERT_NO_FATAL_FAILURE(RenderTinyDrive(dir, 8));
  // Frame 5 becomes unreadable.
  WriteFileAtomically(dir.File("data/sequences/00/image_2/000005.png"), "not a png");
  const RunResult stop = RunD3vo("vo " + dir.File("data/sequences/00") + " --out " + dir.File("stop"));
  EXPECT_EQ(stop.exit_code, 3) << stop.output;
  EXPECT_NE(stop.output.find("000005.png"), std::string::npos) << stop.output;
  EXPECT_EQ(CountLinesIn(dir.File("stop/poses.txt")), 5u);  // Frames 0..4.
  const RunResult skip =
      RunD3vo("vo " + dir.File("data/sequences/00") + " --set on_bad_frame=skip --out " + dir.File("skip"));
  EXPECT_EQ(skip.exit_code, 0) << skip.output;
  EXPECT_NE(skip.output.find("skipping frame 5"), std::string::npos) << skip.output;
  // The skipped frame still gets a pose line (KITTI files pair with the ground truth by index) and a
  // flagged line in frames.jsonl.
  EXPECT_EQ(CountLinesIn(dir.File("skip/poses.txt")), 8u);
  EXPECT_EQ(CountLinesIn(dir.File("skip/poses_tum.txt")), 8u);
  const std::vector<TextLine> lines = ReadTextLines(dir.File("skip/frames.jsonl"));
  ASSERT_EQ(lines.size(), 8u);
  const Json skipped = Json::parse(lines[5].text);
  EXPECT_EQ(skipped["frame"], 5);
  EXPECT_EQ(skipped["status"], "skipped");
  EXPECT_EQ(Json::parse(lines[6].text)["frame"], 6);
  // A frame of the wrong size is skipped the same way.
  WriteGrey(dir.File("data/sequences/00/image_2/000005.png"), GreyImage(64, 32, 100.0f));
  const RunResult size =
      RunD3vo("vo " + dir.File("data/sequences/00") + " --set on_bad_frame=skip --out " + dir.File("skip_size"));
  EXPECT_EQ(size.exit_code, 0) << size.output;
  EXPECT_NE(size.output.find("64x32"), std::string::npos) << size.output;
  EXPECT_EQ(CountLinesIn(dir.File("skip_size/poses.txt")), 8u);
  // A missing dataset and an unknown depth source are clear errors.
  EXPECT_EQ(RunD3vo("vo " + dir.File("nothing") + " --out " + dir.File("x")).exit_code, 3);
  EXPECT_EQ(RunD3vo("vo " + dir.File("data/sequences/00") + " --set depth=lidar --out " + dir.File("y")).exit_code, 2);
}

TEST(CliVo, WrongImageSizeAndMissingCalibrationAreClearErrors) {
  testing::TempDir dir;
  ASSERT_NO_FATAL_FAILURE(RenderTinyDrive(dir, 6));
  WriteGrey(dir.File("data/sequences/00/image_2/000004.png"), GreyImage(64, 32, 100.0f));
  const RunResult size = RunD3vo("vo " + dir.File("data/sequences/00") + " --out " + dir.File("size"));
  EXPECT_EQ(size.exit_code, 3) << size.output;
  EXPECT_NE(size.output.find("64x32"), std::string::npos) << size.output;
  EXPECT_EQ(CountLinesIn(dir.File("size/poses.txt")), 4u);  // Frames 0..3 are kept.
  fs::remove(dir.File("data/sequences/00/calib.txt"));
  const RunResult calib = RunD3vo("vo " + dir.File("data/sequences/00") + " --out " + dir.File("calib"));
  EXPECT_EQ(calib.exit_code, 3) << calib.output;
  EXPECT_NE(calib.output.find("calib.txt"), std::string::npos) << calib.output;
}

TEST(CliVo, RunsOnTheRealKittiSampleWithStereoDepth) {
  D3VO_REQUIRE_SAMPLE_DATA();
  testing::TempDir dir;
  const RunResult r = RunD3vo("vo " + KittiSample() + " --out " + dir.File("vo"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(CountLinesIn(dir.File("vo/poses.txt")), 6u);
  EXPECT_EQ(CountLinesIn(dir.File("vo/frames.jsonl")), 6u);
  EXPECT_NE(r.output.find("depth from stereo"), std::string::npos) << r.output;
}

}  // namespace
}  // namespace d3vo

namespace d3vo {
namespace {

TEST(CliTrain, TrainsExportsAndRefusesBadInput) {
  testing::TempDir dir;
  const RunResult synth =
      RunD3vo("synth --frames 8 --set width=160 --set height=96 --set velodyne=false --out " + dir.File("data"));
  ASSERT_EQ(synth.exit_code, 0) << synth.output;
  const std::string tiny =
      " --set train.data.width=128 --set train.data.height=64 --set train.batch_size=2"
      " --set train.steps=2 --set train.val_frames=1 --set train.data.val_every=3";
  const RunResult train = RunD3vo("train " + dir.File("data") + tiny + " --loss full --out " + dir.File("run"));
  ASSERT_EQ(train.exit_code, 0) << train.output;
  EXPECT_NE(train.output.find("train ["), std::string::npos) << train.output;  // Progress bar.
  EXPECT_NE(train.output.find("validation abs_rel"), std::string::npos) << train.output;
  for (const char* file : {"checkpoint.pt", "train.jsonl", "val.jsonl", "loss_curve.png", "loss_curve_abs_rel.png",
                           "config.json", "run.json"}) {
    EXPECT_TRUE(fs::exists(dir.File(std::string("run/") + file))) << file;
  }
  EXPECT_EQ(CountLinesIn(dir.File("run/train.jsonl")), 2u);
  // The recorded config is a valid --config for the same command.
  const RunResult again = RunD3vo("train " + dir.File("data") + " --config " + dir.File("run/config.json") +
                                  " --set train.steps=1 --out " + dir.File("run2"));
  EXPECT_EQ(again.exit_code, 0) << again.output;
  // Resume with more steps: continues at step 2.
  const RunResult resumed = RunD3vo("train --resume " + dir.File("run") + " --set train.steps=3");
  EXPECT_EQ(resumed.exit_code, 0) << resumed.output;
  EXPECT_NE(resumed.output.find("at step 2"), std::string::npos) << resumed.output;
  EXPECT_EQ(CountLinesIn(dir.File("run/train.jsonl")), 3u);

  const RunResult exported = RunD3vo("export " + dir.File("run") + " --out " + dir.File("m.d3vo"));
  ASSERT_EQ(exported.exit_code, 0) << exported.output;
  EXPECT_NE(exported.output.find("128x64"), std::string::npos) << exported.output;
  EXPECT_EQ(RunD3vo("export " + dir.File("run") + " --out " + dir.File("m.d3vo")).exit_code, 3);  // Needs --force.
  EXPECT_EQ(RunD3vo("export " + dir.File("run") + " --out " + dir.File("m.d3vo") + " --force").exit_code, 0);
  // Half-precision weights and an "about" record.
  const RunResult half = RunD3vo("export " + dir.File("run") + " --out " + dir.File("h.d3vo") +
                                 " --weights float16 --about " + dir.Write("about.json", R"({"data": "8 frames"})"));
  ASSERT_EQ(half.exit_code, 0) << half.output;
  EXPECT_NE(half.output.find("float16 weights"), std::string::npos) << half.output;
  EXPECT_LT(fs::file_size(dir.File("h.d3vo")), 0.55 * fs::file_size(dir.File("m.d3vo")));
  const RunResult not_object = RunD3vo("export " + dir.File("run") + " --out " + dir.File("h2.d3vo") + " --about " +
                                       dir.Write("list.json", "[1, 2]"));
  EXPECT_EQ(not_object.exit_code, 3) << not_object.output;
  EXPECT_NE(not_object.output.find("list.json"), std::string::npos) << not_object.output;
  EXPECT_FALSE(fs::exists(dir.File("h2.d3vo")));
  const RunResult foreign = RunD3vo("export " + dir.Write("foreign.pt", "hello") + " --out " + dir.File("f.d3vo"));
  EXPECT_EQ(foreign.exit_code, 3) << foreign.output;
  EXPECT_NE(foreign.output.find("foreign.pt"), std::string::npos) << foreign.output;
  EXPECT_FALSE(fs::exists(dir.File("f.d3vo")));

  const RunResult bad_key = RunD3vo("train " + dir.File("data") + " --set train.data.widht=128 --out " + dir.File("x"));
  EXPECT_EQ(bad_key.exit_code, 2) << bad_key.output;
  EXPECT_NE(bad_key.output.find("widht"), std::string::npos) << bad_key.output;
  const RunResult bad_size =
      RunD3vo("train " + dir.File("data") + " --set train.data.width=100 --out " + dir.File("x"));
  EXPECT_EQ(bad_size.exit_code, 2) << bad_size.output;
  EXPECT_NE(bad_size.output.find("multiple of 32"), std::string::npos) << bad_size.output;
  EXPECT_EQ(RunD3vo("train " + dir.File("data") + " --loss mono --out " + dir.File("x")).exit_code, 2);
  const RunResult no_data = RunD3vo("train " + dir.File("nothing") + " --out " + dir.File("y"));
  EXPECT_EQ(no_data.exit_code, 3) << no_data.output;
}

// Each training preset (configs/train_*.json) is a valid --config; a --loss preset switches the terms
// and keeps the file's weights; the defaults are configs/train_synth.json's recipe.
TEST(CliTrain, EveryTrainingPresetLoadsAndTheLossPresetKeepsItsWeights) {
  testing::TempDir dir;
  ASSERT_EQ(RunD3vo("synth --frames 6 --set width=160 --set height=96 --set velodyne=false --out " + dir.File("data"))
                .exit_code,
            0);
  const std::string tiny =
      " --set train.data.width=128 --set train.data.height=64 --set train.batch_size=1 --set train.steps=1"
      " --set train.epochs=1 --set train.val_frames=0";
  int presets = 0;
  for (const auto& e : fs::directory_iterator(testing::ConfigDir())) {
    const std::string name = e.path().filename().string();
    if (name.rfind("train_", 0) != 0 || e.path().extension() != ".json") continue;
    ++presets;
    const std::string out = dir.File("run_" + name);
    const RunResult r = RunD3vo("train " + dir.File("data") + " --config " + e.path().string() + " --loss baseline" +
                                tiny + " --out " + out);
    ASSERT_EQ(r.exit_code, 0) << name << "\n" << r.output;
    const Json file = LoadJsonFile(e.path().string())["train"];
    const Json used = LoadJsonFile(out + "/config.json")["train"];
    EXPECT_EQ(used["loss"]["uncertainty"], false) << name;  // --loss baseline
    EXPECT_EQ(used["loss"]["right_depth"], false) << name;
    EXPECT_EQ(used["loss"]["smoothness"], file["loss"]["smoothness"]) << name;  // The file's weight stays.
    EXPECT_EQ(used["loss"]["full_resolution_scales"], file["loss"]["full_resolution_scales"]) << name;
    EXPECT_EQ(used["learning_rate"], file["learning_rate"]) << name;
  }
  EXPECT_GE(presets, 3);
  // The defaults: the train_synth recipe's loss and schedule.
  const RunResult plain = RunD3vo("train " + dir.File("data") + tiny + " --out " + dir.File("plain"));
  ASSERT_EQ(plain.exit_code, 0) << plain.output;
  const Json synth = LoadJsonFile(testing::ConfigDir() + "/train_synth.json")["train"];
  const Json used = LoadJsonFile(dir.File("plain/config.json"))["train"];
  for (const char* key : {"smoothness", "full_resolution_scales", "ab_weight", "ab_placement", "scales"}) {
    EXPECT_EQ(used["loss"][key], synth["loss"][key]) << key;
  }
  EXPECT_EQ(used["learning_rate"], synth["learning_rate"]);
  EXPECT_EQ(used["lr_drop_at"], synth["lr_drop_at"]);
  EXPECT_EQ(used["posenet"], synth["posenet"]);
}

// The repository's default model serves each command that needs a model when none is named: vo in a
// mode whose terms need the network, infer and eval-depth.
TEST(CliDepth, TheDefaultModelServesVoInferAndEvalDepth) {
  testing::TempDir dir;
  ASSERT_NO_FATAL_FAILURE(RenderTinyDrive(dir, 8));
  const std::string seq = dir.File("data/sequences/00");
  const RunResult vo = RunD3vo("vo " + seq + " --mode full --out " + dir.File("vo"));
  ASSERT_EQ(vo.exit_code, 0) << vo.output;
  EXPECT_NE(vo.output.find("no --model given: the default model"), std::string::npos) << vo.output;
  EXPECT_NE(vo.output.find("depth from model"), std::string::npos) << vo.output;
  EXPECT_EQ(CountLinesIn(dir.File("vo/poses.txt")), 8u);
  // dso mode needs no network: the renderer's exact depth, as before.
  const RunResult dso = RunD3vo("vo " + seq + " --mode dso --out " + dir.File("vo_dso"));
  ASSERT_EQ(dso.exit_code, 0) << dso.output;
  EXPECT_NE(dso.output.find("depth from ground-truth"), std::string::npos) << dso.output;
  const RunResult infer = RunD3vo("infer " + seq + "/image_2/000003.png --out " + dir.File("inf"));
  ASSERT_EQ(infer.exit_code, 0) << infer.output;
  EXPECT_NE(infer.output.find("the default model"), std::string::npos) << infer.output;
  EXPECT_TRUE(fs::exists(dir.File("inf/depth/000003.pfm"))) << infer.output;
  const RunResult eval = RunD3vo("eval-depth " + seq + " --set eval_depth.frames=0:2 --out " + dir.File("ed"));
  ASSERT_EQ(eval.exit_code, 0) << eval.output;
  EXPECT_NE(eval.output.find("the default model"), std::string::npos) << eval.output;
  EXPECT_TRUE(fs::exists(dir.File("ed/metrics.json"))) << eval.output;
}

// train -> export -> infer -> eval-depth on the synthetic KITTI raw layout: the abs_rel eval-depth
// reports for the trainer's validation frames is the one the trainer reported (the model is
// validated on the drive it was trained on: this checks the pipeline, not accuracy). Then the
// split path with velodyne ground truth, its cache, --write-gt, --skip-missing and median scaling.
TEST(CliDepth, InferAndEvalDepthReproduceTheTrainersValidation) {
  testing::TempDir dir;
  ASSERT_EQ(RunD3vo("synth --frames 8 --set width=160 --set height=96 --out " + dir.File("data")).exit_code, 0);
  const std::string drive = dir.File("data/2020_06_16/2020_06_16_drive_0001_sync");
  const RunResult train = RunD3vo("train " + drive +
                                  " --set train.data.width=128 --set train.data.height=64 --set train.batch_size=2"
                                  " --set train.steps=2 --set train.val_frames=100 --set train.data.val_data=" +
                                  drive + " --out " + dir.File("run"));
  ASSERT_EQ(train.exit_code, 0) << train.output;
  const std::vector<TextLine> validations = ReadTextLines(dir.File("run/val.jsonl"));
  ASSERT_FALSE(validations.empty());
  const Json validation = Json::parse(validations.back().text)["depth"];
  ASSERT_EQ(validation["frames"], 6) << validation.dump();  // Frames 1..6 of 8 have both neighbours.
  ASSERT_EQ(RunD3vo("export " + dir.File("run") + " --out " + dir.File("m.d3vo")).exit_code, 0);

  const RunResult infer = RunD3vo("infer --model " + dir.File("m.d3vo") + " " + drive + " --out " + dir.File("inf"));
  ASSERT_EQ(infer.exit_code, 0) << infer.output;
  EXPECT_NE(infer.output.find("images/s"), std::string::npos) << infer.output;
  EXPECT_NE(infer.output.find("infer ["), std::string::npos) << infer.output;  // Progress bar.
  for (const char* file : {"depth/000000.png", "depth/000007.pfm", "right_depth/000003.pfm", "uncertainty/000003.pfm",
                           "preview/000003.jpg", "infer.json", "config.json"}) {
    EXPECT_TRUE(fs::exists(dir.File(std::string("inf/") + file))) << file;
  }
  const GreyImage depth = ReadPfm(dir.File("inf/depth/000003.pfm"));
  EXPECT_EQ(depth.width(), 160);  // The input's size, not the network's 128x64.
  EXPECT_EQ(depth.height(), 96);
  const GreyImage png = ReadDepthPng(dir.File("inf/depth/000003.png"));
  EXPECT_NEAR(png.at(80, 60), depth.at(80, 60), 1.0 / 256);

  for (const std::string& source : {"--pred " + dir.File("inf"), "--model " + dir.File("m.d3vo")}) {
    const std::string out = dir.File("ev" + std::to_string(source.size()));
    const RunResult eval = RunD3vo("eval-depth " + drive + " " + source + " --set eval_depth.frames=1:-1 --out " + out);
    ASSERT_EQ(eval.exit_code, 0) << eval.output;
    EXPECT_NE(eval.output.find("abs_rel"), std::string::npos) << eval.output;
    const Json metrics = LoadJsonFile(out + "/metrics.json");
    EXPECT_EQ(metrics["frames"], 6);
    for (const char* name : {"abs_rel", "sq_rel", "rmse", "a1"}) {
      EXPECT_NEAR(metrics["metrics"][name].get<double>(), validation[name].get<double>(),
                  1e-5 * std::max(1.0, validation[name].get<double>()))
          << source << " " << name;
    }
    EXPECT_EQ(CountLinesIn(out + "/per_image.csv"), 7u);  // Header + 6 frames.
    EXPECT_EQ(ListFiles(out + "/error_maps", ".png").size(), 5u);
    // Per surface kind of the render: the plain pixels are those without any flag, counted directly.
    const SyntheticGroundTruth gt((fs::path(drive) / SyntheticGroundTruth::kFolder).string());
    long plain = 0, flagged = 0;
    for (size_t frame = 1; frame <= 6; ++frame) {
      const GreyImage truth = gt.ReadDepth(frame, Side::kLeft), flags = gt.ReadFlags(frame, Side::kLeft);
      ASSERT_FALSE(flags.empty());
      for (int i = 0; i < truth.width() * truth.height(); ++i) {
        if (truth.data()[i] > 1e-3f && truth.data()[i] < 80.0f) (flags.data()[i] == 0 ? plain : flagged) += 1;
      }
    }
    ASSERT_TRUE(metrics.contains("by_surface")) << metrics.dump();
    ASSERT_EQ(metrics["by_surface"][0]["surface"], "plain");
    EXPECT_EQ(metrics["by_surface"][0]["pixels"].get<long>(), plain);
    EXPECT_EQ(metrics["metrics"]["pixels"].get<long>(), plain + flagged);
    long flagged_reported = 0;
    for (const Json& s : metrics["by_surface"]) {
      if (s["surface"] != "plain") flagged_reported += s["pixels"].get<long>();
    }
    EXPECT_GE(flagged_reported, flagged);  // A pixel may carry several flags.
    EXPECT_EQ(flagged > 0, flagged_reported > 0);
  }

  // The VO with the model's depth: a pose for every frame.
  const RunResult vo = RunD3vo("vo " + drive + " --model " + dir.File("m.d3vo") + " --out " + dir.File("vo"));
  ASSERT_EQ(vo.exit_code, 0) << vo.output;
  EXPECT_NE(vo.output.find("depth from model"), std::string::npos) << vo.output;
  EXPECT_EQ(CountLinesIn(dir.File("vo/poses.txt")), 8u);

  // Any input size: the maps come back at it.
  RgbImage odd(100, 70);
  for (int y = 0; y < 70; ++y) {
    for (int x = 0; x < 100; ++x) odd.at(x, y, x % 3) = 0.3f + 0.5f * ((x / 7 + y / 5) % 2);
  }
  WriteRgb(dir.File("odd.png"), odd);
  ASSERT_EQ(RunD3vo("infer --model " + dir.File("m.d3vo") + " " + dir.File("odd.png") + " --out " + dir.File("inf2"))
                .exit_code,
            0);
  const GreyImage odd_depth = ReadPfm(dir.File("inf2/depth/odd.pfm"));
  EXPECT_EQ(odd_depth.width(), 100);
  EXPECT_EQ(odd_depth.height(), 70);

  // A split file over the synthetic raw root: velodyne ground truth, one entry missing.
  const std::string split = dir.Write("split.txt",
                                      "2020_06_16/2020_06_16_drive_0001_sync 3 l\n"
                                      "2020_06_16/2020_06_16_drive_0001_sync 4 r\n"
                                      "2020_06_16/2020_06_16_drive_0001_sync 99 l\n");
  const std::string split_args = "eval-depth " + dir.File("data") + " --split " + split + " --model " +
                                 dir.File("m.d3vo") + " --set eval_depth.cache_dir=" + dir.File("cache");
  const RunResult missing = RunD3vo(split_args + " --out " + dir.File("ev_split"));
  EXPECT_EQ(missing.exit_code, 3) << missing.output;
  EXPECT_NE(missing.output.find("split line 3"), std::string::npos) << missing.output;
  EXPECT_NE(missing.output.find("--skip-missing"), std::string::npos) << missing.output;
  const RunResult first =
      RunD3vo(split_args + " --skip-missing --write-gt " + dir.File("gt1") + " --out " + dir.File("ev_split"));
  ASSERT_EQ(first.exit_code, 0) << first.output;
  EXPECT_NE(first.output.find("1 skipped"), std::string::npos) << first.output;
  const Json split_metrics = LoadJsonFile(dir.File("ev_split/metrics.json"));
  EXPECT_EQ(split_metrics["frames"], 2);
  EXPECT_EQ(split_metrics["skipped"], 1);
  EXPECT_NE(split_metrics["ground_truth"].get<std::string>().find("Garg crop"), std::string::npos);
  // The written ground truth is the sparse velodyne map at the image's size (the projection itself is
  // checked against the renderer's depth in synth_tests).
  const GreyImage velodyne = ReadPfm(dir.File("gt1/000000.pfm"));
  EXPECT_EQ(velodyne.width(), 160);
  long points = 0;
  for (int i = 0; i < velodyne.width() * velodyne.height(); ++i) points += velodyne.data()[i] > 0;
  EXPECT_GT(points, 100);
  // Without the missing entry every scan exists: the second run is cached, the third reads the cache.
  const std::string complete = dir.Write("complete.txt",
                                         "2020_06_16/2020_06_16_drive_0001_sync 3 l\n"
                                         "2020_06_16/2020_06_16_drive_0001_sync 4 r\n");
  const std::string complete_args = "eval-depth " + dir.File("data") + " --split " + complete +
                                    " --set eval_depth.cache_dir=" + dir.File("cache") + " --write-gt ";
  const RunResult built = RunD3vo(complete_args + dir.File("gt2"));
  ASSERT_EQ(built.exit_code, 0) << built.output;
  EXPECT_NE(built.output.find("cached in"), std::string::npos) << built.output;
  const RunResult cached = RunD3vo(complete_args + dir.File("gt3"));
  ASSERT_EQ(cached.exit_code, 0) << cached.output;
  EXPECT_NE(cached.output.find("from the cache"), std::string::npos) << cached.output;
  EXPECT_EQ(FilesUnder(dir.File("gt2")), FilesUnder(dir.File("gt3")));
  EXPECT_EQ(FilesUnder(dir.File("gt2")).at("000000.pfm"), FilesUnder(dir.File("gt1")).at("000000.pfm"));

  // Maps against maps: a prediction at half the truth is 50% off metric and exact after median scaling.
  CreateDirectories(dir.File("half"));
  for (const char* name : {"000000", "000001"}) {
    GreyImage half = ReadPfm(dir.File(std::string("gt2/") + name + ".pfm"));
    for (int i = 0; i < half.width() * half.height(); ++i) half.data()[i] *= 0.5f;
    WritePfm(dir.File(std::string("half/") + name + ".pfm"), half);
  }
  const std::string maps_args = "eval-depth --gt " + dir.File("gt2") + " --pred " + dir.File("half");
  ASSERT_EQ(RunD3vo(maps_args + " --out " + dir.File("ev_metric")).exit_code, 0);
  const Json metric = LoadJsonFile(dir.File("ev_metric/metrics.json"));
  EXPECT_NEAR(metric["metrics"]["abs_rel"].get<double>(), 0.5, 1e-6);
  ASSERT_FALSE(metric["by_depth_range"].empty());  // Each range of the truth is 50% off too.
  long range_pixels = 0;
  for (const Json& r : metric["by_depth_range"]) {
    EXPECT_NEAR(r["abs_rel"].get<double>(), 0.5, 1e-6) << r.dump();
    range_pixels += r["pixels"].get<long>();
  }
  EXPECT_EQ(range_pixels, metric["metrics"]["pixels"].get<long>());
  const RunResult median = RunD3vo(maps_args + " --median-scaling --out " + dir.File("ev_median"));
  ASSERT_EQ(median.exit_code, 0) << median.output;
  EXPECT_NE(median.output.find("scaling ratios median 2.000"), std::string::npos) << median.output;
  const Json median_metrics = LoadJsonFile(dir.File("ev_median/metrics.json"));
  EXPECT_LT(median_metrics["metrics"]["abs_rel"].get<double>(), 1e-6);
  EXPECT_NEAR(median_metrics["median_scaling"]["median"].get<double>(), 2.0, 1e-6);

  // Bad input: clear errors, exit codes as documented.
  // Both a model and maps: which one to evaluate is unclear.
  EXPECT_EQ(RunD3vo("eval-depth " + drive + " --model " + dir.File("m.d3vo") + " --pred " + dir.File("inf") +
                    " --out " + dir.File("x"))
                .exit_code,
            2);
  const RunResult no_input =
      RunD3vo("infer --model " + dir.File("m.d3vo") + " " + dir.File("nothing") + " --out " + dir.File("y"));
  EXPECT_EQ(no_input.exit_code, 3) << no_input.output;
  EXPECT_NE(no_input.output.find("nothing"), std::string::npos) << no_input.output;
  const RunResult no_model =
      RunD3vo("infer --model " + dir.File("none.d3vo") + " " + drive + " --out " + dir.File("z"));
  EXPECT_EQ(no_model.exit_code, 3) << no_model.output;
  EXPECT_FALSE(fs::exists(dir.File("z")));  // Nothing created before the model loaded.
}

}  // namespace
}  // namespace d3vo
