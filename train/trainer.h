// `d3vo train` and `d3vo export` as a torch-free interface for the command line: the trainer
// (Adam, schedule, checkpoints, resume, validation, per-step log) and the model export.
#pragma once

#include <functional>
#include <string>

#include "common/config.h"
#include "train/train_options.h"

namespace d3vo {

// Where this process stands in a data-parallel job (train/distributed.h). world_size 1: alone.
struct DistributedRun {
  int rank = 0;
  int world_size = 1;
  std::string master_addr = "127.0.0.1";  // Rank 0's host, where the rendezvous (a TCP store) listens ...
  int master_port = 29500;                // ... on this port.
  int local_rank = 0;                     // This rank's GPU on its machine (--device cuda).
};

struct TrainRun {
  std::string data;   // Dataset folder (or the root of a split file's folders).
  std::string out;    // Run folder: checkpoint.pt, train.jsonl, val.jsonl.
  uint64_t seed = 1;  // Initialization, sample order and augmentation.
  std::string device = "cpu";
  bool resume = false;    // Continue from out/checkpoint.pt (exactly as an uninterrupted run would).
  long stop_at_step = 0;  // Stop (with a checkpoint) once this step is done (0: run to the end).
  // Called once the training data is open, before anything is written to `out` (the command
  // prepares the folder there, so that bad data leaves an earlier run in it untouched).
  std::function<void()> prepare_out;
  // Called after every validation with the run folder (the command draws the loss curves).
  std::function<void(const std::string& out)> on_validation;
  // A rank other than 0 takes rank 0's options, seed, data (unless it names its own), resume and
  // stop step, and writes nothing: rank 0 alone writes the logs, validations, checkpoints.
  DistributedRun dist;
};

struct TrainSummary {
  long steps = 0;       // Steps done in total (after resuming, including the earlier ones).
  long first_step = 0;  // The step this process started at (the checkpoint's when resuming).
  double seconds = 0;  // Training time of this process.
  double samples_per_second = 0;
  double last_loss = 0;
  Json last_validation;    // The last validation record ({} when none ran).
  std::string checkpoint;  // The last checkpoint written.
};

// Trains DepthNet and PoseNet (with dist.world_size > 1 as one rank of a data-parallel job: the
// gradients averaged over the ranks before each Adam step; a rank that is lost ends the job with an
// IoError naming it, after rank 0 saved the steps every rank completed). Writes out/checkpoint.pt (atomically) every checkpoint_every steps,
// at each epoch's end and at the end; out/train.jsonl (a line per step: losses, learning rate,
// samples/s, ms per part) and out/val.jsonl (a line per validation: loss and depth metrics against
// the synthetic ground truth where the data has it). SIGINT/SIGTERM write a checkpoint and throw
// InterruptedError. A NaN/Inf loss is not applied and throws DataError naming the step and the last
// good checkpoint; weights are checked finite before every checkpoint (never saved otherwise). Any
// other error (a damaged image, a full disk, out of memory: ConfigError naming the size) first
// writes a checkpoint of the steps done. Stale temporary checkpoints of killed runs are removed.
TrainSummary RunTraining(const TrainOptions& options, const TrainRun& run);

// The options and progress recorded in a checkpoint (without loading the weights).
struct CheckpointInfo {
  TrainOptions options;
  std::string data;
  uint64_t seed = 1;
  long step = 0;
  Json dataset;  // baseline, layout, ... of the training data.
};
CheckpointInfo ReadCheckpointInfo(const std::string& path);

// Writes the model file: DepthNet and PoseNet weights and a JSON metadata record (format version,
// input size, depth range, baseline, normalization, the loss terms trained, steps). `checkpoint` is
// a checkpoint.pt or a run folder holding one. Throws IoError (unreadable, truncated, foreign file)
// and ConfigError for a bad ExportOptions.
struct ExportOptions {
  // "float32" stores the weights as trained, "float16" in half precision (half the file; the
  // networks still run in float32 after loading; the metadata's "weights" says which).
  std::string weights = "float32";
  // A JSON object stored as the metadata's "about" (how the data was made, what the model measured).
  Json about;
};
Json ExportModel(const std::string& checkpoint, const std::string& model_path,
                 const ExportOptions& export_options = {});

// One full training step (DepthNet, PoseNet for the 3 pairs, every enabled loss term, backward,
// Adam) on synthetic inputs, timed per part: the median over `steps` after 2 warm-up steps.
struct StepTiming {
  double networks_ms = 0, loss_ms = 0, backward_ms = 0, optimizer_ms = 0, total_ms = 0;
  double peak_rss_mb = 0;  // Of the whole process, after the steps.
  // Convolution arithmetic of the step's forward pass (ConvolutionGflop: DepthNet and PoseNet); the
  // backward pass does about twice as much (the gradients of inputs and of weights).
  double forward_conv_gflop = 0;
};
// `scope`, when given, is called before the measured steps and its result released after them
// (a profiler, say).
// `count_arithmetic`: one more step under ConvolutionGflop fills forward_conv_gflop (the same for
// every loss variant: count it once).
StepTiming BenchmarkTrainingStep(int width, int height, int batch, int steps, const LossOptions& loss,
                                 const std::function<std::shared_ptr<void>()>& scope = {},
                                 bool count_arithmetic = false);

// Checkpoint format (the model file's: infer/model_file.h).
constexpr const char* kCheckpointFormat = "d3vo-checkpoint";

}  // namespace d3vo
