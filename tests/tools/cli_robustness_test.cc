// The d3vo binary when things go wrong around it: signals, a killed process, a full disk, and
// `--force` over folders it must not touch. Nothing computed is lost; nothing outside --out is removed.
#include <gtest/gtest.h>
#include <signal.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>

#include "common/config.h"
#include "common/files.h"
#include "common/image_io.h"
#include "common/trajectory.h"
#include "tests/test_util.h"
#include "tests/tools/cli_util.h"

namespace d3vo {
namespace {
namespace fs = std::filesystem;
using testing::BackgroundD3vo;
using testing::CountLinesIn;
using testing::RunD3vo;
using testing::RunResult;

// A clean 160x96 drive (KITTI odometry layout) long enough to be signalled in the middle.
void RenderDrive(const testing::TempDir& dir, int frames) {
  const RunResult r = RunD3vo("synth --layout kitti-odometry --phenomena none --frames " + std::to_string(frames) +
                              " --set width=160 --set height=96 --set velodyne=false --out " + dir.File("data"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
}

// Every line of the file is whole: `fields` numbers (KITTI 12, TUM 8) or a JSON object.
void ExpectWholeLines(const std::string& path, int fields) {
  for (const TextLine& line : ReadTextLines(path)) {
    if (fields == 0) {
      EXPECT_NO_THROW(Json::parse(line.text)) << path << " line " << line.number << ": " << line.text;
    } else {
      EXPECT_EQ(SplitFields(line.text).size(), static_cast<size_t>(fields)) << path << " line " << line.number;
    }
  }
  const std::string text = ReadTextFile(path);
  EXPECT_TRUE(text.empty() || text.back() == '\n') << path << " ends in half a line";
}

TEST(CliSignals, VoStopsOnSigintOrSigtermAndWritesEverythingSoFar) {
  testing::TempDir dir;
  ASSERT_NO_FATAL_FAILURE(RenderDrive(dir, 150));
  for (const int signal : {SIGINT, SIGTERM}) {
    const std::string out = dir.File("vo_" + std::to_string(signal));
    BackgroundD3vo vo("vo " + dir.File("data") + " --out " + out, out + ".log");
    ASSERT_TRUE(vo.WaitUntil([&] { return CountLinesIn(out + "/frames.jsonl") >= 5; }));
    vo.Signal(signal);
    const RunResult r = vo.Wait();
    EXPECT_EQ(r.exit_code, 128 + signal) << r.output;
    EXPECT_NE(r.output.find(signal == SIGINT ? "SIGINT" : "SIGTERM"), std::string::npos) << r.output;
    const size_t frames = CountLinesIn(out + "/frames.jsonl");
    EXPECT_GE(frames, 5u);
    EXPECT_LT(frames, 150u) << "the run was not stopped";
    EXPECT_EQ(CountLinesIn(out + "/poses.txt"), frames);
    EXPECT_EQ(CountLinesIn(out + "/poses_tum.txt"), frames);
    EXPECT_TRUE(fs::is_regular_file(out + "/points.ply"));
    ExpectWholeLines(out + "/poses.txt", 12);
    ExpectWholeLines(out + "/frames.jsonl", 0);
    EXPECT_EQ(ReadTumTrajectory(out + "/poses_tum.txt").size(), frames);
  }
}

TEST(CliSignals, VoKilledLeavesAValidPrefixOfWholeLines) {
  testing::TempDir dir;
  ASSERT_NO_FATAL_FAILURE(RenderDrive(dir, 150));
  const std::string out = dir.File("vo");
  BackgroundD3vo vo("vo " + dir.File("data") + " --out " + out, out + ".log");
  ASSERT_TRUE(vo.WaitUntil([&] { return CountLinesIn(out + "/poses.txt") >= 8; }));
  vo.Signal(SIGKILL);
  EXPECT_EQ(vo.Wait().exit_code, 128 + SIGKILL);
  const size_t poses = CountLinesIn(out + "/poses.txt");
  EXPECT_GE(poses, 8u);
  EXPECT_LT(poses, 150u);
  EXPECT_GE(CountLinesIn(out + "/frames.jsonl"), poses - 1);
  ExpectWholeLines(out + "/poses.txt", 12);
  ExpectWholeLines(out + "/poses_tum.txt", 8);
  ExpectWholeLines(out + "/frames.jsonl", 0);
  // The prefix is a trajectory the evaluation reads.
  const Trajectory prefix = ReadKittiTrajectory(out + "/poses.txt");
  EXPECT_GE(prefix.size(), 8u);
}

TEST(CliSignals, VoOnAFullDiskSaysSoAndKeepsWholeLines) {
  if (!fs::exists("/dev/full")) GTEST_SKIP() << "no /dev/full on this system";
  testing::TempDir dir;
  ASSERT_NO_FATAL_FAILURE(RenderDrive(dir, 6));
  const std::string out = dir.File("vo");
  CreateDirectories(out);
  fs::create_symlink("/dev/full", out + "/frames.jsonl");  // Every write there fails with ENOSPC.
  const RunResult r = RunD3vo("vo " + dir.File("data") + " --out " + out + " --force");
  EXPECT_EQ(r.exit_code, 3) << r.output;
  EXPECT_NE(r.output.find("frames.jsonl"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("No space left on device"), std::string::npos) << r.output;
  EXPECT_TRUE(fs::is_regular_file(out + "/poses.txt"));  // What was computed is still written.
  // The line writer itself: a failed write is an error naming the file.
  LineFile full("/dev/full");
  EXPECT_THROW_WITH(full.AppendLine("1 2 3\n"), IoError, "/dev/full");
}

TEST(CliSignals, TrainingStopsOnSigintWithACheckpointAndResumes) {
  testing::TempDir dir;
  ASSERT_NO_FATAL_FAILURE(RenderDrive(dir, 10));
  const std::string out = dir.File("run");
  BackgroundD3vo train("train " + dir.File("data") +
                           " --set train.data.width=128 --set train.data.height=64 --set train.batch_size=2"
                           " --set train.steps=200 --set train.val_frames=0 --out " +
                           out,
                       out + ".log");
  ASSERT_TRUE(train.WaitUntil([&] { return CountLinesIn(out + "/train.jsonl") >= 2; }));
  train.Signal(SIGINT);
  const RunResult r = train.Wait();
  EXPECT_EQ(r.exit_code, 130) << r.output;
  EXPECT_NE(r.output.find("--resume"), std::string::npos) << r.output;
  const size_t steps = CountLinesIn(out + "/train.jsonl");
  EXPECT_LT(steps, 200u);
  const RunResult resumed = RunD3vo("train --resume " + out + " --set train.steps=" + std::to_string(steps + 1));
  EXPECT_EQ(resumed.exit_code, 0) << resumed.output;
  EXPECT_EQ(CountLinesIn(out + "/train.jsonl"), steps + 1);
}

TEST(CliSynthForce, NeverRemovesTheOutputFolderItselfOrAnythingOutsideIt) {
  testing::TempDir dir;
  const std::string out = dir.File("run");
  const std::string outside = dir.Write("outside/keep.txt", "precious");
  ASSERT_EQ(RunD3vo("synth --frames 2 --set width=96 --set height=48 --out " + out).exit_code, 0);
  const std::string mine = dir.Write("run/notes.txt", "mine");
  fs::create_directory_symlink(dir.File("outside"), out + "/escape");
  const Json good = LoadJsonFile(out + "/manifest.json");
  const std::vector<std::string> bad_paths = {".",      "./",        "x/..",       "sub/../.",
                                              "escape", "escape/..", "../outside", dir.File("outside")};
  for (const std::string& bad : bad_paths) {
    Json manifest = good;
    manifest["paths"]["dataset"] = bad;
    manifest["paths"]["preview"] = bad;
    WriteFileAtomically(out + "/manifest.json", manifest.dump(2));
    const RunResult r = RunD3vo("synth --frames 2 --set width=96 --set height=48 --out " + out + " --force");
    EXPECT_EQ(r.exit_code, 0) << bad << ": " << r.output;
    ASSERT_TRUE(fs::exists(mine)) << "'" << bad << "' removed the output folder";
    ASSERT_TRUE(fs::exists(outside)) << "'" << bad << "' removed a folder outside --out";
    EXPECT_EQ(ReadTextFile(outside), "precious");
  }
  EXPECT_EQ(RunD3vo("info " + out).exit_code, 0);
}

TEST(CliSynthForce, AnInterruptedRenderIsMarkedRefusedAndCleanedByTheNextForce) {
  testing::TempDir dir;
  const std::string out = dir.File("run");
  const std::string args = "synth --layout kitti-odometry --set width=160 --set height=96 --out " + out;
  ASSERT_EQ(RunD3vo(args + " --frames 3").exit_code, 0);
  ASSERT_TRUE(fs::exists(out + "/manifest.json"));
  // A longer render over it, interrupted: the old manifest is gone, the marker says what happened.
  for (const int signal : {SIGINT, SIGKILL}) {
    BackgroundD3vo synth(args + " --frames 400 --force", dir.File("synth.log"));
    ASSERT_TRUE(synth.WaitUntil([&] { return fs::exists(out + "/sequences/00/image_2/000005.png"); }));
    synth.Signal(signal);
    const RunResult r = synth.Wait();
    EXPECT_EQ(r.exit_code, 128 + signal) << r.output;
    if (signal == SIGINT) {
      EXPECT_NE(r.output.find("incomplete render"), std::string::npos) << r.output;
    }
    EXPECT_TRUE(fs::exists(out + "/RENDER_IN_PROGRESS.json"));
    EXPECT_FALSE(fs::exists(out + "/manifest.json")) << "an old manifest beside a partial render";
    for (const std::string command : {"info ", "vo "}) {
      const RunResult refused = RunD3vo(command + out + "/sequences/00 --out " + dir.File("x") + " --force");
      EXPECT_EQ(refused.exit_code, 3) << refused.output;
      EXPECT_NE(refused.output.find("incomplete render"), std::string::npos) << refused.output;
    }
    EXPECT_EQ(RunD3vo("info " + out).exit_code, 3);  // From the folder above too.
  }
  // The next --force run cleans what the marker names: no stale frames, a complete dataset.
  const RunResult again = RunD3vo(args + " --frames 3 --force");
  ASSERT_EQ(again.exit_code, 0) << again.output;
  EXPECT_FALSE(fs::exists(out + "/sequences/00/image_2/000005.png"));
  EXPECT_FALSE(fs::exists(out + "/RENDER_IN_PROGRESS.json"));
  EXPECT_FALSE(fs::exists(out + "/sequences/00/RENDER_IN_PROGRESS.json"));
  const RunResult info = RunD3vo("info " + out);
  EXPECT_EQ(info.exit_code, 0) << info.output;
  EXPECT_NE(info.output.find("3 poses"), std::string::npos) << info.output;
}

TEST(CliBadInput, FlagsOutOfRangeAreUsageErrorsNamingTheFlag) {
  testing::TempDir dir;
  const auto expect = [&](const std::string& args, const std::string& message) {
    const RunResult r = RunD3vo(args);
    EXPECT_EQ(r.exit_code, 2) << args << ": " << r.output;
    EXPECT_NE(r.output.find(message), std::string::npos) << args << ": " << r.output;
  };
  expect("synth --frames -1 --out " + dir.File("a"), "--frames");
  expect("eval-odom --max-dt -5 --est a --gt b", "--max-dt");
  expect("eval-odom --max-dt nan --est a --gt b", "--max-dt");
  expect("eval-odom --align-first -7 --est a --gt b", "--align-first");
  expect("synth --seed 18446744073709551616 --out " + dir.File("a"), "--seed");
  expect("synth --seed -1 --out " + dir.File("a"), "--seed");
  // Flags that would do nothing are refused where they do nothing.
  expect("eval-odom --seed 3 --est a --gt b", "--seed has no effect");
  expect("info " + dir.path() + " --threads 2", "--threads has no effect");
  // Numbers beyond a double, in --set and in a config file: the key (and the file) are named.
  expect("synth --set fps=1e400 --out " + dir.File("a"), "fps=1e400");
  const std::string config = dir.Write("fps.json", "{\"frames\": 2, \"fps\": 1e400}");
  expect("synth --config " + config + " --out " + dir.File("a"), "key 'fps' is out of range");
  EXPECT_FALSE(fs::exists(dir.File("a")));
}

TEST(CliBadInput, VoWithoutADepthSourceOrWithAbsurdIntrinsicsIsAnInputError) {
  testing::TempDir dir;
  ASSERT_NO_FATAL_FAILURE(RenderDrive(dir, 6));
  const std::string seq = dir.File("data/sequences/00");
  // --seed does what it says: it seeds the pixel selection (recorded in the resolved config).
  const RunResult seeded = RunD3vo("vo " + seq + " --seed 7 --set max_frames=2 --out " + dir.File("seeded"));
  ASSERT_EQ(seeded.exit_code, 0) << seeded.output;
  EXPECT_EQ(LoadJsonFile(dir.File("seeded/config.json"))["vo"]["selector"]["seed"], 7);
  EXPECT_EQ(RunD3vo("vo " + seq + " --threads 2 --out " + dir.File("threads")).exit_code, 2);
  // Each --mode switches exactly its terms (virtual stereo, uncertainty weights, predicted pose
  // priors and factors; with the oracle, which feeds them all, and the summary says how often each acted);
  // --set after it still changes a value; an unknown mode is a usage error naming it.
  struct Mode {
    const char* name;
    bool vs, du, dp;
  };
  for (const Mode& m :
       {Mode{"dso", false, false, false}, Mode{"dd", true, false, false}, Mode{"dd+dp", true, false, true},
        Mode{"dd+du", true, true, false}, Mode{"full", true, true, true}}) {
    const std::string out = dir.File(std::string("mode_") + m.name);
    const RunResult r =
        RunD3vo("vo " + seq + " --mode " + m.name + " --set depth=oracle --set max_frames=2 --out " + out);
    ASSERT_EQ(r.exit_code, 0) << r.output;
    EXPECT_EQ(r.output.find("virtual stereo on 1 of 1 keyframes") != std::string::npos, m.vs) << r.output;
    EXPECT_EQ(r.output.find("pose prior on 1 of 2 frames") != std::string::npos, m.dp) << r.output;
    EXPECT_EQ(r.output.find("uncertainty weights on 0 points, 1 of 2 tracked frames") != std::string::npos, m.du)
        << r.output;
    const Json vo = LoadJsonFile(out + "/config.json")["vo"];
    EXPECT_EQ(vo["window"]["virtual_stereo_weight"].get<double>() > 0, m.vs) << m.name;
    EXPECT_EQ(vo["photometric"]["uncertainty_alpha"].get<double>() > 0, m.du) << m.name;
    EXPECT_TRUE(vo["window"]["uncertainty_weights"].get<bool>() && vo["tracker"]["uncertainty_weights"].get<bool>());
    EXPECT_FALSE(vo["pose_hypothesis"].get<bool>()) << m.name;  // Measured worse with a trained PoseNet.
    EXPECT_EQ(vo["calibrate_pose_information"], "auto") << m.name;
    EXPECT_EQ(vo["tracker"]["pose_prior_weight"].get<double>() > 0, m.dp) << m.name;
    EXPECT_EQ(vo["window"]["pose_factor_weight"].get<double>() > 0, m.dp) << m.name;
  }
  const RunResult changed = RunD3vo("vo " + seq +
                                    " --mode full --set depth=oracle --set vo.window.virtual_stereo_weight=3 "
                                    "--set max_frames=2 --out " +
                                    dir.File("mode_changed"));
  ASSERT_EQ(changed.exit_code, 0) << changed.output;
  EXPECT_EQ(LoadJsonFile(dir.File("mode_changed/config.json"))["vo"]["window"]["virtual_stereo_weight"], 3.0);
  const RunResult unknown = RunD3vo("vo " + seq + " --mode d3vo --out " + dir.File("mode_unknown"));
  EXPECT_EQ(unknown.exit_code, 2) << unknown.output;
  EXPECT_NE(unknown.output.find("--mode 'd3vo'"), std::string::npos) << unknown.output;
  // A mode is a file a user can copy: a path to one works like a name.
  dir.Write("mine.json", R"({"vo": {"window": {"virtual_stereo_weight": 2.5}}})");
  const RunResult own = RunD3vo("vo " + seq + " --mode " + dir.File("mine.json") +
                                " --set depth=oracle --set max_frames=2 --out " + dir.File("mode_own"));
  ASSERT_EQ(own.exit_code, 0) << own.output;
  EXPECT_EQ(LoadJsonFile(dir.File("mode_own/config.json"))["vo"]["window"]["virtual_stereo_weight"], 2.5);
  dir.Write("bad.json", R"({"vo": {"window": {"virtual_stereo_wieght": 1}}})");
  const RunResult bad = RunD3vo("vo " + seq + " --mode " + dir.File("bad.json") + " --out " + dir.File("mode_bad"));
  EXPECT_EQ(bad.exit_code, 2) << bad.output;
  EXPECT_NE(bad.output.find("virtual_stereo_wieght"), std::string::npos) << bad.output;
  EXPECT_NE(bad.output.find("bad.json"), std::string::npos) << bad.output;
  // A term the depth source cannot feed is refused before anything is written: the renderer's
  // exact depth has no right-image depth and no uncertainty.
  for (const std::string mode : {"dd", "dd+du", "full"}) {
    const RunResult refused =
        RunD3vo("vo " + seq + " --mode " + mode + " --set depth=ground-truth --out " + dir.File("refused_" + mode));
    EXPECT_EQ(refused.exit_code, 2) << refused.output;
    EXPECT_NE(refused.output.find("virtual stereo (Dd) (vo.window.virtual_stereo_weight) needs a right-image depth"),
              std::string::npos)
        << refused.output;
    EXPECT_NE(refused.output.find("ground-truth depth"), std::string::npos) << refused.output;
    EXPECT_FALSE(fs::exists(dir.File("refused_" + mode))) << mode;
  }
  const RunResult du_only = RunD3vo(
      "vo " + seq + " --set vo.photometric.uncertainty_alpha=0.1 --set depth=ground-truth --out " + dir.File("du_only"));
  EXPECT_EQ(du_only.exit_code, 2) << du_only.output;
  EXPECT_NE(du_only.output.find("uncertainty weighting (Du) (vo.photometric.uncertainty_alpha) needs an uncertainty map"),
            std::string::npos)
      << du_only.output;
  // Without a depth source named, a mode whose terms need the network takes the default model (here
  // one that is not there: named, with how to give one, nothing written).
  setenv("D3VO_MODEL", dir.File("no_such_model.d3vo").c_str(), 1);
  const RunResult no_default = RunD3vo("vo " + seq + " --mode full --out " + dir.File("no_default"));
  unsetenv("D3VO_MODEL");
  EXPECT_EQ(no_default.exit_code, 3) << no_default.output;
  EXPECT_NE(no_default.output.find("no --model given and the default model " + dir.File("no_such_model.d3vo")),
            std::string::npos)
      << no_default.output;
  EXPECT_FALSE(fs::exists(dir.File("no_default")));
  // No ground truth and no right image: nothing gives the points a depth.
  fs::remove_all(seq + "/ground_truth");
  for (const auto& e : fs::directory_iterator(seq + "/image_3")) fs::remove(e.path());
  const RunResult none = RunD3vo("vo " + seq + " --out " + dir.File("none"));
  EXPECT_EQ(none.exit_code, 3) << none.output;
  EXPECT_NE(none.output.find("no depth source"), std::string::npos) << none.output;
  // fx = 1e300.
  std::string calib = ReadTextFile(seq + "/calib.txt");
  for (const char* row : {"P0: ", "P1: ", "P2: ", "P3: "}) {
    const size_t at = calib.find(row) + 4;
    calib.replace(at, calib.find(' ', at) - at, "1e300");
  }
  WriteFileAtomically(seq + "/calib.txt", calib);
  const RunResult absurd = RunD3vo("vo " + seq + " --out " + dir.File("absurd"));
  EXPECT_EQ(absurd.exit_code, 3) << absurd.output;
  EXPECT_NE(absurd.output.find("at most 1e6"), std::string::npos) << absurd.output;
}

TEST(CliBadInput, EurocCalibrationWithAZeroBaselineIsACalibrationError) {
  testing::TempDir dir;
  const RunResult r = RunD3vo("synth --scene room --frames 2 --set width=96 --set height=64 --out " + dir.File("room"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  fs::copy_file(dir.File("room/mav0/cam0/sensor.yaml"), dir.File("room/mav0/cam1/sensor.yaml"),
                fs::copy_options::overwrite_existing);
  const RunResult info = RunD3vo("info " + dir.File("room"));
  EXPECT_EQ(info.exit_code, 3) << info.output;
  EXPECT_NE(info.output.find("baseline"), std::string::npos) << info.output;
}

TEST(CliBadInput, PathsThatAreNotUtf8AreWrittenToJson) {
  testing::TempDir dir;
  ASSERT_NO_FATAL_FAILURE(RenderDrive(dir, 3));
  const std::string odd = dir.File("out_\xff\xfe");
  const RunResult info = RunD3vo("info " + dir.File("data") + " --out '" + odd + "'");
  EXPECT_EQ(info.exit_code, 0) << info.output;
  EXPECT_TRUE(fs::is_regular_file(odd + "/info.json"));
  EXPECT_NO_THROW(LoadJsonFile(odd + "/info.json"));
  EXPECT_NO_THROW(LoadJsonFile(odd + "/run.json"));
}

TEST(CliVoFailure, ARunThatLosesMostFramesSaysSoAndExitsWith5) {
  testing::TempDir dir;
  ASSERT_NO_FATAL_FAILURE(RenderDrive(dir, 12));
  // Frames 2..11 are blank (a covered lens): nothing can be tracked in them.
  for (int i = 2; i < 12; ++i) {
    char name[16];
    std::snprintf(name, sizeof(name), "%06d.png", i);
    WriteRgb(dir.File("data/sequences/00/image_2/") + name, RgbImage(160, 96, 0.5f));
  }
  const RunResult r = RunD3vo("vo " + dir.File("data") + " --out " + dir.File("vo"));
  size_t lost = 0;
  for (const TextLine& line : ReadTextLines(dir.File("vo/frames.jsonl"))) {
    const std::string status = Json::parse(line.text)["status"];
    lost += status == "lost" || status == "diverged";
  }
  ASSERT_GT(2 * lost, 12u) << "blank frames should not track: " << r.output;
  EXPECT_EQ(r.exit_code, 5) << r.output;
  EXPECT_NE(r.output.find("FAILED"), std::string::npos) << r.output;
  EXPECT_EQ(CountLinesIn(dir.File("vo/poses.txt")), 12u);  // Written either way.
}

}  // namespace
}  // namespace d3vo
