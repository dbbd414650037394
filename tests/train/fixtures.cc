#include "tests/train/fixtures.h"

#include "common/files.h"
#include "tools/synth/layout_writer.h"
#include "tools/synth/sequence.h"
#include "train/loss.h"
#include "infer/model_file.h"
#include "train/trainer.h"

namespace d3vo {

std::string RenderDrive(const testing::TempDir& dir, int frames, uint64_t seed) {
  SynthOptions options;
  options.frames = frames;
  options.width = 192;
  options.height = 96;
  options.velodyne = false;
  options.phenomena = Phenomena::Preset("none");
  options.phenomena.exposure = 1.0;
  const SyntheticSequence sequence(options, seed);
  const LayoutWriter writer(sequence, dir.File("data"));
  writer.WriteSequenceFiles();
  for (size_t i = 0; i < sequence.NumFrames(); ++i) writer.WriteFrame(sequence.Render(i, true));
  return writer.DatasetFolder();
}

TrainDataOptions TinyData() {
  TrainDataOptions o;
  o.width = 128;
  o.height = 64;
  o.loader_threads = 2;
  o.val_every = 5;
  return o;
}

TrainOptions TinyTraining() {
  TrainOptions o;
  o.data = TinyData();
  o.batch_size = 2;
  o.steps = 4;
  o.checkpoint_every = 100;
  o.val_frames = 1;
  o.learning_rate = 1e-3;
  return o;
}

std::string TinyModel(const testing::TempDir& dir, const std::string& drive, uint64_t seed,
                      const std::string& loss, const std::string& name) {
  TrainRun run;
  run.data = drive, run.out = dir.File(name == "model" ? "run" : name + "_run"), run.seed = seed;
  CreateDirectories(run.out);
  run.stop_at_step = 1;
  TrainOptions options = TinyTraining();
  if (!loss.empty()) options.loss = LossOptions::Preset(loss);
  RunTraining(options, run);
  const std::string path = dir.File(name + ".d3vo");
  ExportModel(run.out, path);
  return path;
}

}  // namespace d3vo
