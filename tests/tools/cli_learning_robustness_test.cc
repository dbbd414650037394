// The learning half (train, export, model files, infer, eval-depth, vo --model) when things go
// wrong around it: diverging training, damaged model files and checkpoints, bad images mid-run,
// signals, out of memory, untrained heads. No exit 0 with a wrong result, no exit 1 for bad input,
// no lost training work.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "common/config.h"
#include "common/files.h"
#include "common/image_io.h"
#include "common/zip_check.h"
#include "tests/test_util.h"
#include "tests/tools/cli_util.h"

namespace d3vo {
namespace {
namespace fs = std::filesystem;
using testing::BackgroundD3vo;
using testing::CountLinesIn;
using testing::RunD3vo;
using testing::RunResult;

const char* kTiny =
    " --set train.data.width=128 --set train.data.height=64 --set train.batch_size=2 --set train.val_frames=0";
const char* kDrive = "data/2020_06_16/2020_06_16_drive_0001_sync";

bool Has(const RunResult& r, const std::string& text) { return r.output.find(text) != std::string::npos; }

// A rendered KITTI raw drive (dir/data), a 2-step run (dir/run) and its model (dir/m.d3vo).
void TrainTinyModel(const testing::TempDir& dir, int frames = 10, const std::string& loss = "full") {
  const RunResult synth = RunD3vo("synth --frames " + std::to_string(frames) +
                                  " --set width=160 --set height=96 --set velodyne=false --out " + dir.File("data"));
  ASSERT_EQ(synth.exit_code, 0) << synth.output;
  const RunResult train =
      RunD3vo("train " + dir.File("data") + kTiny + " --set train.steps=2 --loss " + loss + " --out " + dir.File("run"));
  ASSERT_EQ(train.exit_code, 0) << train.output;
  const RunResult exported = RunD3vo("export " + dir.File("run") + " --out " + dir.File("m.d3vo"));
  ASSERT_EQ(exported.exit_code, 0) << exported.output;
}

std::string ReadBytes(const std::string& path) { return ReadTextFile(path); }
void WriteBytes(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

// A copy of `from` with the byte at `offset` flipped.
std::string FlippedCopy(const std::string& from, const std::string& to, size_t offset) {
  std::string bytes = ReadBytes(from);
  bytes.at(offset) = static_cast<char>(bytes.at(offset) ^ 0x10);
  WriteBytes(to, bytes);
  return to;
}

// A copy of the zip archive `from` with `find` replaced by `replace` (same length) inside one entry,
// and that entry's CRC32 recomputed: damage that the archive's own checksums cannot see.
std::string EditedArchive(const std::string& from, const std::string& to, const std::string& find,
                          const std::string& replace) {
  EXPECT_EQ(find.size(), replace.size());
  std::string bytes = ReadBytes(from);
  const size_t at = bytes.find(find);
  EXPECT_NE(at, std::string::npos) << find << " not in " << from;
  if (at == std::string::npos) return to;
  bytes.replace(at, find.size(), replace);
  for (const ZipEntry& e : ReadZipDirectory(from, "archive")) {
    if (at < e.data_offset || at >= e.data_offset + e.compressed) continue;
    EXPECT_EQ(e.method, 0) << "the test edits stored entries only";
    const uint32_t crc = Crc32(bytes.data() + e.data_offset, e.compressed);
    for (const uint64_t field : {e.local_header + 14, e.directory_header + 16}) {
      for (int k = 0; k < 4; ++k) bytes[field + k] = static_cast<char>((crc >> (8 * k)) & 0xff);
    }
  }
  WriteBytes(to, bytes);
  return to;
}

// Every value of a PFM map is finite.
bool AllFinite(const std::string& pfm) {
  const GreyImage map = ReadPfm(pfm);
  for (int i = 0; i < map.width() * map.height(); ++i) {
    if (!std::isfinite(map.data()[i])) return false;
  }
  return map.width() > 0;
}

// 1. A diverging training never leaves NaN weights in a checkpoint called good: from scratch it
// says no checkpoint was written; resumed from a good one (step 2) with a learning rate that
// diverges, it names that one, which exports to a model with finite depth.
TEST(CliLearningHardening, ADivergingTrainingNeverSavesNonFiniteWeights) {
  testing::TempDir dir;
  ASSERT_NO_FATAL_FAILURE(TrainTinyModel(dir));
  const std::string diverging = " --set train.steps=40 --set train.learning_rate=1 --set train.checkpoint_every=1";
  const RunResult fresh = RunD3vo("train " + dir.File("data") + kTiny + diverging + " --out " + dir.File("fresh"));
  ASSERT_EQ(fresh.exit_code, 3) << fresh.output;
  EXPECT_TRUE(Has(fresh, "no checkpoint was written yet")) << fresh.output;
  EXPECT_TRUE(Has(fresh, "train.learning_rate")) << fresh.output;
  EXPECT_FALSE(fs::exists(dir.File("fresh/checkpoint.pt")));

  const std::string run = dir.File("run");
  const RunResult resumed = RunD3vo("train --resume " + run + diverging);
  ASSERT_EQ(resumed.exit_code, 3) << resumed.output;
  ASSERT_TRUE(Has(resumed, "the last good checkpoint is " + run + "/checkpoint.pt (step 2")) << resumed.output;
  const RunResult exported = RunD3vo("export " + run + " --out " + dir.File("good.d3vo"));
  ASSERT_EQ(exported.exit_code, 0) << exported.output;
  EXPECT_TRUE(Has(exported, "2 steps")) << exported.output;
  const RunResult infer = RunD3vo("infer " + dir.File(kDrive) + "/image_02/data/0000000003.png --model " +
                                  dir.File("good.d3vo") + " --out " + dir.File("maps"));
  ASSERT_EQ(infer.exit_code, 0) << infer.output;
  EXPECT_TRUE(AllFinite(dir.File("maps/depth/0000000003.pfm")));
  EXPECT_TRUE(AllFinite(dir.File("maps/uncertainty/0000000003.pfm")));
  // Predicted maps holding NaN, from wherever they came, are refused by eval-depth, not scored.
  ASSERT_EQ(RunD3vo("infer " + dir.File(kDrive) + " --model " + dir.File("good.d3vo") + " --out " + dir.File("all"))
                .exit_code,
            0);
  GreyImage map = ReadPfm(dir.File("all/depth/000003.pfm"));
  map.data()[100] = std::nanf("");
  WritePfm(dir.File("all/depth/000003.pfm"), map);
  const RunResult scored = RunD3vo("eval-depth " + dir.File(kDrive) + " --pred " + dir.File("all") + " --out " +
                                   dir.File("ev"));
  EXPECT_EQ(scored.exit_code, 3) << scored.output;
  EXPECT_TRUE(Has(scored, "000003.pfm: 1 of")) << scored.output;
}

// 2 and 5. Model files and checkpoints are verified on load: a flipped bit anywhere (a weight, the
// pickled records) is a named exit-3 error in every command that reads them, and so is damage that
// keeps the archive's checksums (a renamed record, a number out of range in the metadata).
TEST(CliLearningHardening, DamagedModelFilesAndCheckpointsAreNamedErrors) {
  testing::TempDir dir;
  ASSERT_NO_FATAL_FAILURE(TrainTinyModel(dir));
  const std::string model = dir.File("m.d3vo");
  const std::string image = dir.File(kDrive) + "/image_02/data/0000000003.png";
  const size_t size = fs::file_size(model);
  const std::string in_weights = FlippedCopy(model, dir.File("weights.d3vo"), size / 2);
  const std::string in_pickle =
      FlippedCopy(model, dir.File("pickle.d3vo"), ReadBytes(model).find("depth_range") + 2);
  const std::string renamed = EditedArchive(model, dir.File("renamed.d3vo"), "depth_net", "depth_nex");
  const std::string overflow = EditedArchive(model, dir.File("overflow.d3vo"), "100.0]", "1e999]");
  const std::string truncated = dir.File("truncated.d3vo");
  WriteBytes(truncated, ReadBytes(model).substr(0, size - 100));
  struct Case {
    std::string file, says;
  };
  for (const Case& c : {Case{in_weights, "CRC32"}, Case{in_pickle, "CRC32"}, Case{renamed, "renamed.d3vo"},
                        Case{overflow, "metadata"}, Case{truncated, "not a whole model file"}}) {
    for (const std::string& command :
         {"infer " + image + " --model " + c.file + " --out " + dir.File("maps"),
          "eval-depth " + dir.File(kDrive) + " --model " + c.file + " --out " + dir.File("ev"),
          "vo " + dir.File(kDrive) + " --model " + c.file + " --set max_frames=3 --out " + dir.File("vo")}) {
      const RunResult r = RunD3vo(command + " --force");
      EXPECT_EQ(r.exit_code, 3) << command << "\n" << r.output;
      EXPECT_TRUE(Has(r, c.file)) << command << "\n" << r.output;
      EXPECT_TRUE(Has(r, c.says)) << command << "\n" << r.output;
      EXPECT_FALSE(Has(r, "internal error")) << r.output;
    }
  }
  // A checkpoint with a flipped bit: resume and export say so and change nothing.
  const std::string checkpoint = dir.File("run/checkpoint.pt");
  const std::string good = ReadBytes(checkpoint);
  FlippedCopy(checkpoint, checkpoint, good.size() / 2);
  const RunResult resumed = RunD3vo("train --resume " + dir.File("run") + " --set train.steps=3");
  EXPECT_EQ(resumed.exit_code, 3) << resumed.output;
  EXPECT_TRUE(Has(resumed, "checkpoint.pt is damaged")) << resumed.output;
  EXPECT_EQ(CountLinesIn(dir.File("run/train.jsonl")), 2u);
  const RunResult exported = RunD3vo("export " + dir.File("run") + " --out " + dir.File("x.d3vo"));
  EXPECT_EQ(exported.exit_code, 3) << exported.output;
  EXPECT_TRUE(Has(exported, "CRC32")) << exported.output;
  EXPECT_FALSE(fs::exists(dir.File("x.d3vo")));
}

// 3. Training keeps its work: a damaged image reached mid-run leaves a checkpoint of the steps done
// (the run resumes once the image is fixed); a killed writer's temporary checkpoint is removed by the
// next run (a live one's stays); --force never mixes an old checkpoint with a new run's logs, and
// bad data leaves the old run untouched; --seed on --resume is refused unless it is the run's own.
TEST(CliLearningHardening, TrainingKeepsItsWorkOnErrors) {
  testing::TempDir dir;
  ASSERT_NO_FATAL_FAILURE(TrainTinyModel(dir, 30));
  const std::string images = dir.File(kDrive) + "/image_02/data";
  const std::string kept = dir.File("kept");
  fs::copy(images, kept);
  const std::string out = dir.File("long");
  {
    BackgroundD3vo train("train " + dir.File("data") + kTiny + " --set train.steps=400 --out " + out, out + ".log");
    ASSERT_TRUE(train.WaitUntil([&] { return CountLinesIn(out + "/train.jsonl") >= 2; }));
    for (const std::string& file : ListFiles(images, ".png")) WriteBytes(file, "not a png");
    const RunResult r = train.Wait();
    EXPECT_EQ(r.exit_code, 3) << r.output;
    EXPECT_TRUE(Has(r, "is corrupt")) << r.output;
    EXPECT_TRUE(Has(r, "--resume " + out)) << r.output;
  }
  const size_t steps = CountLinesIn(out + "/train.jsonl");
  ASSERT_GE(steps, 2u);
  for (const std::string& file : ListFiles(kept, ".png")) fs::copy_file(file, images + "/" + fs::path(file).filename().string(), fs::copy_options::overwrite_existing);
  // Stale temporaries: a dead process's is removed, a live one's (this test's) stays.
  const pid_t child = fork();
  if (child == 0) _exit(0);
  ASSERT_GT(child, 0);
  waitpid(child, nullptr, 0);
  const std::string dead = dir.Write("long/.checkpoint.pt.tmp" + std::to_string(child), "half a checkpoint");
  const std::string live = dir.Write("long/.checkpoint.pt.tmp" + std::to_string(getpid()), "being written");
  const RunResult resumed = RunD3vo("train --resume " + out + " --set train.steps=" + std::to_string(steps + 1));
  ASSERT_EQ(resumed.exit_code, 0) << resumed.output;
  EXPECT_TRUE(Has(resumed, "at step " + std::to_string(steps))) << resumed.output;
  EXPECT_EQ(CountLinesIn(out + "/train.jsonl"), steps + 1);
  EXPECT_FALSE(fs::exists(dead));
  EXPECT_TRUE(fs::exists(live));
  fs::remove(live);
  // Nothing left to do: said, with no made-up loss.
  const RunResult done = RunD3vo("train --resume " + out);
  EXPECT_EQ(done.exit_code, 0) << done.output;
  EXPECT_TRUE(Has(done, "nothing to do")) << done.output;
  EXPECT_FALSE(Has(done, "last loss")) << done.output;
  // --seed on --resume: another seed is refused, the run's own is fine.
  const RunResult seeded = RunD3vo("train --resume " + out + " --seed 7");
  EXPECT_EQ(seeded.exit_code, 2) << seeded.output;
  EXPECT_TRUE(Has(seeded, "--seed 7")) << seeded.output;
  EXPECT_EQ(RunD3vo("train --resume " + out + " --seed 1").exit_code, 0);
  // --force over a run with data that cannot be read: the old run is untouched.
  const std::map<std::string, std::string> before = testing::FilesUnder(out);
  const RunResult bad = RunD3vo("train " + dir.File("nothing") + kTiny + " --force --out " + out);
  EXPECT_EQ(bad.exit_code, 3) << bad.output;
  EXPECT_EQ(testing::FilesUnder(out), before);
  // --force with a new run that then diverges: the old checkpoint went with the old logs.
  const RunResult diverged = RunD3vo("train " + dir.File("data") + kTiny +
                                     " --set train.steps=40 --set train.learning_rate=1 --set train.checkpoint_every=1000"
                                     " --force --out " + out);
  EXPECT_EQ(diverged.exit_code, 3) << diverged.output;
  EXPECT_FALSE(fs::exists(out + "/checkpoint.pt")) << diverged.output;
  EXPECT_EQ(RunD3vo("train --resume " + out).exit_code, 3);
}

// 3. Ctrl-C during training is answered at once with what the run waits for; the run then stops
// with a checkpoint, the message said once.
TEST(CliLearningHardening, CtrlCDuringTrainingSaysAtOnceWhatItWaitsFor) {
  testing::TempDir dir;
  ASSERT_NO_FATAL_FAILURE(TrainTinyModel(dir));
  const std::string out = dir.File("run2");
  BackgroundD3vo train("train " + dir.File("data") + kTiny + " --set train.steps=400 --out " + out, out + ".log");
  ASSERT_TRUE(train.WaitUntil([&] { return CountLinesIn(out + "/train.jsonl") >= 1; }));
  train.Signal(SIGINT);
  const RunResult r = train.Wait();
  EXPECT_EQ(r.exit_code, 130) << r.output;
  const size_t notice = r.output.find("finishing this step, then writing the checkpoint");
  const size_t stopped = r.output.find("interrupted at step");
  ASSERT_NE(notice, std::string::npos) << r.output;
  ASSERT_NE(stopped, std::string::npos) << r.output;
  EXPECT_LT(notice, stopped);
  EXPECT_FALSE(Has(r, "train: train:")) << r.output;
  EXPECT_TRUE(fs::exists(out + "/checkpoint.pt"));
}

// 4. A model trained without the right-depth and uncertainty terms: the modes that need them are
// refused naming the term, and infer writes only the maps the model has.
TEST(CliLearningHardening, AModelWithoutAHeadRefusesItsTermsAndWritesNoMapForIt) {
  testing::TempDir dir;
  ASSERT_NO_FATAL_FAILURE(TrainTinyModel(dir, 10, "baseline"));
  for (const char* mode : {"dd", "dd+du", "full"}) {
    const RunResult r = RunD3vo("vo " + dir.File(kDrive) + " --model " + dir.File("m.d3vo") + " --mode " + mode +
                                " --set max_frames=3 --force --out " + dir.File("vo"));
    EXPECT_EQ(r.exit_code, 2) << mode << "\n" << r.output;
    EXPECT_TRUE(Has(r, "trained without")) << mode << "\n" << r.output;
  }
  const RunResult infer =
      RunD3vo("infer " + dir.File(kDrive) + " --model " + dir.File("m.d3vo") + " --out " + dir.File("maps"));
  ASSERT_EQ(infer.exit_code, 0) << infer.output;
  EXPECT_TRUE(fs::is_directory(dir.File("maps/depth")));
  EXPECT_FALSE(fs::exists(dir.File("maps/right_depth")));
  EXPECT_FALSE(fs::exists(dir.File("maps/uncertainty")));
  EXPECT_TRUE(Has(infer, "trained without that term")) << infer.output;
  const Json summary = LoadJsonFile(dir.File("maps/infer.json"));
  EXPECT_EQ(summary["untrained_heads_not_written"], Json({"right_depth", "uncertainty"}));
}

// 5. Out of memory (here under a 4 GB address-space limit) is a clear error naming the size asked
// for and the option to lower; training keeps a checkpoint of what it did.
TEST(CliLearningHardening, OutOfMemoryNamesTheSizeAndTheOptionToLower) {
  testing::TempDir dir;
  ASSERT_NO_FATAL_FAILURE(TrainTinyModel(dir));
  const std::string limit = "ulimit -v 4000000;";
  const RunResult train =
      RunD3vo("train " + dir.File("data") +
                  " --set train.data.width=1024 --set train.data.height=512 --set train.batch_size=8"
                  " --set train.val_frames=0 --set train.steps=2 --out " + dir.File("big"),
              limit);
  EXPECT_EQ(train.exit_code, 2) << train.output;
  EXPECT_TRUE(Has(train, "out of memory")) << train.output;
  EXPECT_TRUE(Has(train, "1024x512, batch 8")) << train.output;
  EXPECT_TRUE(Has(train, "lower train.batch_size")) << train.output;
  const RunResult vo = RunD3vo("vo " + dir.File(kDrive) + " --model " + dir.File("m.d3vo") +
                                   " --set model_input_size=[8192,4096] --set max_frames=3 --out " + dir.File("vo"),
                               limit);
  EXPECT_EQ(vo.exit_code, 2) << vo.output;
  EXPECT_TRUE(Has(vo, "out of memory running the model")) << vo.output;
  EXPECT_TRUE(Has(vo, "model_input_size")) << vo.output;
  EXPECT_FALSE(Has(vo, "check failed")) << vo.output;
}

// 6. The first frame's depth unreadable (a PFM header claiming 999999x999999) is an input error
// naming the file, not an internal one.
TEST(CliLearningHardening, AnUnreadableFirstDepthMapIsAnInputErrorNamingIt) {
  testing::TempDir dir;
  testing::RenderTinyDrive(dir, 6);
  const std::string pfm = dir.File("data/sequences/00/ground_truth/depth_left/000000.pfm");
  ASSERT_TRUE(fs::exists(pfm));
  WriteBytes(pfm, "Pf\n999999 999999\n-1.0\n");
  const RunResult r = RunD3vo("vo " + dir.File("data/sequences/00") + " --out " + dir.File("vo"));
  EXPECT_EQ(r.exit_code, 3) << r.output;
  EXPECT_TRUE(Has(r, "000000.pfm")) << r.output;
  EXPECT_FALSE(Has(r, "check failed")) << r.output;
}

// 7. The smaller ones: paths that are not UTF-8, a forged PNG header, a damaged PNG, the source
// location in user errors, the cache message, the system's word for a failed write, and a left-only
// KITTI raw drive without timestamps.
TEST(CliLearningHardening, PathsMessagesAndLeftOnlyDrives) {
  testing::TempDir dir;
  ASSERT_NO_FATAL_FAILURE(TrainTinyModel(dir));
  const std::string drive = dir.File(kDrive);
  // Not UTF-8: the commands run; their records carry U+FFFD.
  const std::string odd = dir.File("n\xff");
  CreateDirectories(odd);
  fs::copy_file(dir.File("m.d3vo"), odd + "/m.d3vo");
  for (const std::string& command :
       {"infer " + drive + "/image_02/data/0000000003.png --model " + odd + "/m.d3vo --out " + odd + "/maps",
        "eval-depth " + drive + " --model " + odd + "/m.d3vo --out " + odd + "/ev",
        "vo " + drive + " --model " + odd + "/m.d3vo --set max_frames=3 --out " + odd + "/vo"}) {
    const RunResult r = RunD3vo(command);
    EXPECT_EQ(r.exit_code, 0) << command << "\n" << r.output;
  }
  EXPECT_NE(ReadTextFile(odd + "/maps/infer.json").find("\xef\xbf\xbd"), std::string::npos);
  EXPECT_NE(ReadTextFile(odd + "/vo/config.json").find("\xef\xbf\xbd"), std::string::npos);

  // A 67-byte PNG whose header claims 16000x16000 pixels: refused before anything is allocated.
  const auto chunk = [](const std::string& type, const std::string& data) {
    const auto big_endian = [](uint32_t v) {
      return std::string{static_cast<char>(v >> 24), static_cast<char>(v >> 16), static_cast<char>(v >> 8),
                         static_cast<char>(v)};
    };
    const std::string body = type + data;
    return big_endian(static_cast<uint32_t>(data.size())) + body + big_endian(Crc32(body.data(), body.size()));
  };
  const std::string size_16000("\x00\x00\x3e\x80", 4);
  const std::string forged = dir.File("forged.png");
  WriteBytes(forged, std::string("\x89PNG\r\n\x1a\n", 8) +
                         chunk("IHDR", size_16000 + size_16000 + std::string("\x08\x00\x00\x00\x00", 5)) +
                         chunk("IDAT", "0123456789") + chunk("IEND", ""));
  const std::string png = ReadBytes(drive + "/image_02/data/0000000003.png");
  const RunResult big = RunD3vo("infer " + forged + " --model " + dir.File("m.d3vo") + " --out " + dir.File("m1"));
  EXPECT_EQ(big.exit_code, 3) << big.output;
  EXPECT_TRUE(Has(big, "16000x16000")) << big.output;
  EXPECT_TRUE(Has(big, "more than its")) << big.output;
  // A damaged PNG: d3vo's own message only, no libpng lines, no source location (unless --verbose).
  const std::string damaged = FlippedCopy(drive + "/image_02/data/0000000003.png", dir.File("damaged.png"), png.size() / 2);
  const RunResult bad = RunD3vo("infer " + damaged + " --model " + dir.File("m.d3vo") + " --out " + dir.File("m2"));
  EXPECT_EQ(bad.exit_code, 3) << bad.output;
  EXPECT_TRUE(Has(bad, "damaged.png is corrupt")) << bad.output;
  EXPECT_FALSE(Has(bad, "libpng")) << bad.output;
  EXPECT_FALSE(Has(bad, ".cc:")) << bad.output;
  const RunResult verbose =
      RunD3vo("infer " + damaged + " --model " + dir.File("m.d3vo") + " --out " + dir.File("m3") + " --verbose");
  EXPECT_TRUE(Has(verbose, "[common/image_io.cc:")) << verbose.output;

  // A write that fails says the system's reason.
  const RunResult full = RunD3vo("export " + dir.File("run") + " --out " + dir.File("limited.d3vo"),
                                 "trap '' XFSZ; ulimit -f 100;");
  EXPECT_EQ(full.exit_code, 3) << full.output;
  EXPECT_TRUE(Has(full, "File too large")) << full.output;
  EXPECT_FALSE(Has(full, "disk full?")) << full.output;
  EXPECT_FALSE(fs::exists(dir.File("limited.d3vo")));

  // A left-only drive with velodyne scans and no timestamps: the ground truth is written; a cache
  // that cannot be written is said once, never followed by "cached in".
  ASSERT_EQ(RunD3vo("synth --frames 6 --set width=160 --set height=96 --out " + dir.File("raw")).exit_code, 0);
  const std::string raw = dir.File("raw/2020_06_16/2020_06_16_drive_0001_sync");
  fs::remove_all(raw + "/image_03");
  fs::remove(raw + "/image_02/timestamps.txt");
  const std::string split = dir.Write("split.txt", "2020_06_16/2020_06_16_drive_0001_sync 3 l\n");
  const std::string not_a_folder = dir.Write("plain_file", "x");
  const RunResult gt = RunD3vo("eval-depth " + dir.File("raw") + " --split " + split + " --write-gt " + dir.File("gt") +
                               " --set eval_depth.cache_dir=" + not_a_folder + "/cache");
  ASSERT_EQ(gt.exit_code, 0) << gt.output;
  EXPECT_TRUE(fs::exists(dir.File("gt/000000.pfm")));
  EXPECT_TRUE(Has(gt, "could not be cached")) << gt.output;
  EXPECT_FALSE(Has(gt, "cached in")) << gt.output;
  const RunResult depth =
      RunD3vo("eval-depth " + raw + " --model " + dir.File("m.d3vo") + " --out " + dir.File("ev_left"));
  EXPECT_EQ(depth.exit_code, 0) << depth.output;
}

}  // namespace
}  // namespace d3vo
