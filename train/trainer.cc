#include "train/trainer.h"

#include <ATen/ATen.h>
#include <sys/resource.h>
#include <torch/optim/adam.h>
#include <torch/serialize/archive.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <csignal>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <limits>
#include <optional>
#include <sstream>

#include "common/depth_metrics.h"
#include "common/error.h"
#include "common/files.h"
#include "common/interrupt.h"
#include "common/logging.h"
#include "common/zip_check.h"
#include "infer/model_file.h"
#include "infer/networks.h"
#include "infer/torch_runtime.h"
#include "train/distributed.h"
#include "train/loss.h"
#include "train/train_data.h"

#ifndef D3VO_VERSION
#define D3VO_VERSION "unknown"
#endif

namespace d3vo {
namespace fs = std::filesystem;

void LossOptions::Check(const std::string& prefix) const {
  CheckRange(prefix, "ssim_weight", ssim_weight, 0.0, 1.0);
  CheckRange(prefix, "smoothness", smoothness, 0.0, 1.0);
  CheckRange(prefix, "smoothness2", smoothness2, 0.0, 1.0);
  CheckRange(prefix, "ab_weight", ab_weight, 0.0, 100.0);
  CheckRange(prefix, "overexposed", overexposed, 0.0, 2.0);
  CheckRange(prefix, "min_depth", min_depth, 1e-4, 1e4);
  CheckRange(prefix, "max_depth", max_depth, 1e-3, 1e5);
  CheckOption(max_depth > min_depth, prefix, "max_depth", Json(max_depth).dump(), "greater than min_depth");
  CheckRange(prefix, "scales", scales, 1, 4);
}

void TrainOptions::Check(const std::string& prefix) const {
  const auto sub = [&](const char* key) { return prefix.empty() ? std::string(key) : prefix + "." + key; };
  data.Check(sub("data"));
  loss.Check(sub("loss"));
  CheckRange(prefix, "batch_size", batch_size, 1, 1024);
  CheckRange(prefix, "micro_batches", micro_batches, 1, 1024);
  CheckOption(batch_size % micro_batches == 0, prefix, "micro_batches", std::to_string(micro_batches),
              "a divisor of batch_size (" + std::to_string(batch_size) + ")");
  CheckRange(sub("dist"), "timeout_s", dist.timeout_s, 1.0, 1e6);
  CheckRange(sub("dist"), "bucket_mb", dist.bucket_mb, 0.01, 1e5);
  CheckRange(prefix, "epochs", epochs, 1, 100000);
  CheckRange(prefix, "steps", steps, 0L, 1L << 40);
  CheckRange(prefix, "learning_rate", learning_rate, 1e-9, 1.0);
  CheckRange(prefix, "lr_drop_at", lr_drop_at, 0.0, 1.0);
  CheckRange(prefix, "checkpoint_every", checkpoint_every, 1L, 1L << 40);
  CheckRange(prefix, "validate_every", validate_every, 0L, 1L << 40);
  CheckRange(prefix, "val_frames", val_frames, 0, 1 << 20);
  CheckRange(prefix, "max_minutes", max_minutes, 0.0, 1e7);
  CheckRange(sub("posenet"), "rotation_scale", posenet.rotation_scale, 1e-6, 100.0);
  CheckRange(sub("posenet"), "translation_scale", posenet.translation_scale, 1e-6, 100.0);
}

namespace {

using Clock = std::chrono::steady_clock;
double Ms(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double, std::milli>(b - a).count(); }

LossBatch ToBatch(const std::vector<TrainingSample>& samples, const at::Device& device) {
  std::vector<const RgbImage*> target, prev, next, stereo;
  std::vector<float> k, baseline;
  for (const TrainingSample& s : samples) {
    target.push_back(&s.target), prev.push_back(&s.prev), next.push_back(&s.next), stereo.push_back(&s.stereo);
    const auto& i = s.intrinsics;
    const float m[9] = {float(i[0]), 0, float(i[2]), 0, float(i[1]), float(i[3]), 0, 0, 1};
    k.insert(k.end(), m, m + 9);
    baseline.push_back(static_cast<float>(s.baseline));
  }
  const int64_t b = static_cast<int64_t>(samples.size());
  LossBatch batch;
  batch.target = ImagesToTensor(target, device);
  batch.prev = ImagesToTensor(prev, device);
  batch.next = ImagesToTensor(next, device);
  batch.stereo = ImagesToTensor(stereo, device);
  batch.intrinsics = at::from_blob(k.data(), {b, 3, 3}, at::kFloat).clone().to(device);
  batch.baseline = at::from_blob(baseline.data(), {b}, at::kFloat).clone().to(device);
  return batch;
}

// DepthNet + PoseNet forward and the loss for one batch.
struct StepResult {
  LossTerms terms;
  double ms_networks = 0, ms_loss = 0;
};

// A step's loss values, averaged over its micro-batches (and, in a data-parallel job, over the
// ranks: they travel as one small all-reduce with the stop flags).
struct StepStats {
  static constexpr int kValues = 11;
  std::array<double, kValues> values{};  // total, photometric, ..., wins (the order of TermsJson).
  double ms_networks = 0, ms_loss = 0, ms_backward = 0;
  double total() const { return values[0]; }
  void Add(const LossTerms& t, double weight) {
    const double v[kValues] = {t.total.item<double>(), t.photometric, t.reprojection, t.right,
                               t.smoothness, t.ab, t.automasked, t.pose, t.source_wins[0], t.source_wins[1],
                               t.source_wins[2]};
    for (int k = 0; k < kValues; ++k) values[static_cast<size_t>(k)] += weight * v[k];
  }
};

// Rows k*n .. k*n+n-1 of every tensor of `batch`.
LossBatch Part(const LossBatch& batch, int64_t k, int64_t n) {
  LossBatch p;
  p.target = batch.target.narrow(0, k * n, n);
  p.prev = batch.prev.narrow(0, k * n, n);
  p.next = batch.next.narrow(0, k * n, n);
  p.stereo = batch.stereo.narrow(0, k * n, n);
  p.intrinsics = batch.intrinsics.narrow(0, k * n, n);
  p.baseline = batch.baseline.narrow(0, k * n, n);
  return p;
}

StepResult Forward(DepthNet& depth_net, PoseNet& pose_net, const LossOptions& options, const LossBatch& batch) {
  const auto t0 = Clock::now();
  const DepthOutput depth = depth_net->forward(batch.target);
  // The three pairs (prev, target), (target, next), (target, stereo) in one PoseNet batch.
  const PoseOutput pose = pose_net->forward(at::cat({batch.prev, batch.target, batch.target}, 0),
                                            at::cat({batch.target, batch.next, batch.stereo}, 0));
  const int64_t b = batch.target.size(0);
  const auto part = [&](int k) {
    PoseOutput p;
    p.axis_angle = pose.axis_angle.narrow(0, k * b, b);
    p.translation = pose.translation.narrow(0, k * b, b);
    p.a = pose.a.narrow(0, k * b, b);
    p.b = pose.b.narrow(0, k * b, b);
    return p;
  };
  const SourceMotion motion = MotionFromPoseNet(part(0), part(1), part(2));
  const auto t1 = Clock::now();
  StepResult r;
  r.terms = ComputeLoss(options, batch, depth, motion);
  r.ms_networks = Ms(t0, t1);
  r.ms_loss = Ms(t1, Clock::now());
  return r;
}

Json TermsJson(const StepStats& stats) {
  const auto& v = stats.values;
  return Json{{"total", v[0]},
              {"photometric", v[1]},
              {"reprojection", v[2]},
              {"right", v[3]},
              {"smoothness", v[4]},
              {"ab", v[5]},
              {"automasked", v[6]},
              {"pose", v[7]},
              {"wins", Json{{"prev", v[8]}, {"next", v[9]}, {"stereo", v[10]}}}};
}

// A collective of a data-parallel job failed (another rank is gone): said as IoError naming it.
class LostRankError : public IoError {
 public:
  using IoError::IoError;
};

// Runs `collective`; a failure becomes LostRankError saying which rank was lost (`step`: the steps
// this rank completed).
template <class F>
auto Collective(DistributedGroup& group, long step, F&& collective) -> decltype(collective()) {
  try {
    return collective();
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    throw LostRankError("train: " + group.DescribeFailure(e, step));
  }
}

class Training {
 public:
  Training(const TrainOptions& options, const TrainRun& run)
      : options_(options),
        run_(run),
        device_(run.device == "cuda" ? at::Device(at::kCUDA, static_cast<c10::DeviceIndex>(run.dist.local_rank))
                                     : at::Device(at::kCPU)) {
    torch::manual_seed(run.seed);
    depth_net_ = DepthNet();
    pose_net_ = PoseNet(options.posenet.rotation_scale, options.posenet.translation_scale);
    D3VO_CHECK_AS(ConfigError, options.encoder_weights.empty() || options.init.empty(),
                  "train.init and train.encoder_weights both give starting weights; choose one");
    // The other ranks of a job receive rank 0's starting weights (RunTraining).
    const bool starts = run.dist.rank == 0;
    if (!options.encoder_weights.empty() && starts) {
      const int n = ImportTorchvisionResNet18(options.encoder_weights, depth_net_->encoder());
      D3VO_LOG(Info) << "encoder: " << n << " tensors from " << options.encoder_weights;
    }
    // A resume loads its checkpoint.
    if (!options.init.empty() && !run.resume && starts) InitializeFrom(options.init);
    depth_net_->to(device_);
    pose_net_->to(device_);
    std::vector<at::Tensor> params = depth_net_->parameters();
    for (const at::Tensor& p : pose_net_->parameters()) params.push_back(p);
    optimizer_ = std::make_unique<torch::optim::Adam>(params, torch::optim::AdamOptions(options.learning_rate));
  }

  void Save(const std::string& path, long step, const Json& dataset) {
    WriteFileAtomically(path, Serialize(step, dataset));
  }

  // The checkpoint's bytes: the networks, Adam's state, the step and the info record.
  std::string Serialize(long step, const Json& dataset) {
    torch::serialize::OutputArchive archive;
    torch::serialize::OutputArchive depth, pose, optimizer;
    depth_net_->save(depth);
    pose_net_->save(pose);
    optimizer_->save(optimizer);
    archive.write("depth_net", depth);
    archive.write("pose_net", pose);
    archive.write("optimizer", optimizer);
    archive.write("format", c10::IValue(std::string(kCheckpointFormat)));
    archive.write("step", c10::IValue(static_cast<int64_t>(step)));
    const Json info{{"options", OptionsToJson(options_)},
                    {"data", run_.data},
                    {"seed", run_.seed},
                    {"step", step},
                    {"dataset", dataset},
                    {"version", D3VO_VERSION}};
    archive.write("info", c10::IValue(DumpJson(info)));
    std::ostringstream bytes;
    archive.save_to(bytes);
    return bytes.str();
  }

  long Load(const std::string& path) {
    VerifyZipArchive(path, "checkpoint");
    torch::serialize::InputArchive archive;
    try {
      archive.load_from(path, device_);
    } catch (const std::exception& e) {
      D3VO_THROW(IoError, "cannot read checkpoint " << path << " (truncated or not a d3vo checkpoint): "
                                                    << BriefReason(e));
    }
    return Load(archive, path);
  }

  // From Serialize's bytes (rank 0's state on the other ranks of a job).
  long LoadBytes(const std::string& bytes) {
    torch::serialize::InputArchive archive;
    archive.load_from(bytes.data(), bytes.size(), device_);
    return Load(archive, "rank 0's training state");
  }

  long Load(torch::serialize::InputArchive& archive, const std::string& path) {
    try {
      torch::serialize::InputArchive depth, pose, optimizer;
      archive.read("depth_net", depth);
      archive.read("pose_net", pose);
      archive.read("optimizer", optimizer);
      depth_net_->load(depth);
      pose_net_->load(pose);
      optimizer_->load(optimizer);
      c10::IValue step;
      archive.read("step", step);
      return step.toInt();
    } catch (const Error&) {
      throw;
    } catch (const std::exception& e) {
      D3VO_THROW(DataError, path << ": the checkpoint's records do not fit this version of d3vo's networks and "
                                    "optimizer (damaged, or written by another program): "
                                 << BriefReason(e));
    }
  }

  // Every weight of both networks from the model file `path` (fine-tuning).
  void InitializeFrom(const std::string& path) {
    const LoadedModel model = LoadModel(path);
    const Json& m = model.metadata;
    const Json range = m.value("depth_range", Json::array());
    D3VO_CHECK_AS(ConfigError,
                  range.size() == 2 && range[0].is_number() && range[1].is_number() &&
                      std::abs(range[0].get<double>() - options_.loss.min_depth) <= 1e-9 &&
                      std::abs(range[1].get<double>() - options_.loss.max_depth) <= 1e-9,
                  "train.init " << path << " predicts depth in " << range.dump() << " m; this run's range is ["
                                << options_.loss.min_depth << ", " << options_.loss.max_depth
                                << "] (set train.loss.min_depth / max_depth to the model's)");
    D3VO_CHECK_AS(ConfigError,
                  model.pose_net->rotation_scale() == options_.posenet.rotation_scale &&
                      model.pose_net->translation_scale() == options_.posenet.translation_scale,
                  "train.init " << path << " has PoseNet output scales " << model.pose_net->rotation_scale() << " / "
                                << model.pose_net->translation_scale() << "; this run's are "
                                << options_.posenet.rotation_scale << " / " << options_.posenet.translation_scale
                                << " (set train.posenet to the model's)");
    at::NoGradGuard no_grad;
    const auto copy = [&](torch::nn::Module& into, const torch::nn::Module& from) {
      auto params = into.named_parameters();
      for (const auto& p : from.named_parameters()) params[p.key()].copy_(p.value());
      auto buffers = into.named_buffers();
      for (const auto& b : from.named_buffers()) buffers[b.key()].copy_(b.value());
    };
    copy(*depth_net_, *model.depth_net);
    copy(*pose_net_, *model.pose_net);
    const Json steps = m.value("trained_steps", Json()), data = m.value("training_data", Json());
    D3VO_LOG(Info) << "train: starting from the weights of " << path << " (" << (steps.is_number() ? steps.dump() : "?")
                   << " steps on " << (data.is_string() ? data.get<std::string>() : std::string("?")) << ")";
  }

  // Why these weights could not serve as a model ("" when they can): a weight that is NaN or
  // infinite, or networks that give NaN or Inf in evaluation mode (as a model file runs them) on
  // `batch` (finite weights that grew huge do).
  std::string Unusable(const LossBatch* batch) {
    const std::string name = FirstNonFiniteWeight(*depth_net_, *pose_net_);
    if (!name.empty()) return name + " holds NaN or Inf";
    if (batch == nullptr) return "";
    at::NoGradGuard no_grad;
    depth_net_->eval();
    pose_net_->eval();
    const DepthOutput d = depth_net_->forward(batch->target, 1);
    const PoseOutput p = pose_net_->forward(batch->target, batch->next);
    depth_net_->train();
    pose_net_->train();
    for (const at::Tensor& t : {d.disparity[0], d.right_disparity[0], d.uncertainty[0], p.axis_angle, p.translation,
                                p.a, p.b}) {
      if (!at::isfinite(t).all().item<bool>()) return "the networks give NaN or Inf in evaluation mode";
    }
    return "";
  }

  const at::Device& device() const { return device_; }

  void SetLearningRate(double lr) {
    for (auto& group : optimizer_->param_groups()) {
      static_cast<torch::optim::AdamOptions&>(group.options()).lr(lr);
    }
  }

  std::vector<at::Tensor> Parameters() const {
    std::vector<at::Tensor> params = depth_net_->parameters();
    for (const at::Tensor& p : pose_net_->parameters()) params.push_back(p);
    return params;
  }

  // The gradients of this rank's share of a step: `batch` in options().micro_batches parts, each
  // part's loss divided by their number (the gradients are those of the mean). With `reducer`, the
  // last part's backward pass sends them to the other ranks as they come (GradientReducer::Finish
  // completes the average). A part whose loss is not finite ends the backward passes: the step will
  // not be applied (a NaN gradient would make every weight NaN).
  StepStats Gradients(const LossBatch& batch, GradientReducer* reducer) {
    depth_net_->train();
    pose_net_->train();
    optimizer_->zero_grad();
    const int64_t parts = options_.micro_batches;
    const int64_t n = batch.target.size(0) / parts;
    StepStats stats;
    bool finite = true;
    for (int64_t k = 0; k < parts; ++k) {
      StepResult r = Forward(depth_net_, pose_net_, options_.loss, parts == 1 ? batch : Part(batch, k, n));
      stats.Add(r.terms, 1.0 / static_cast<double>(parts));
      stats.ms_networks += r.ms_networks;
      stats.ms_loss += r.ms_loss;
      finite = finite && std::isfinite(r.terms.total.item<double>());
      if (!finite) continue;
      const auto t0 = Clock::now();
      if (reducer != nullptr && k == parts - 1) reducer->Arm();
      (parts == 1 ? r.terms.total : r.terms.total / static_cast<double>(parts)).backward();
      stats.ms_backward += Ms(t0, Clock::now());
    }
    if (!finite) stats.values[0] = std::numeric_limits<double>::quiet_NaN();
    return stats;
  }

  // Adam's step with the gradients in place. `*consistent` turns false when the update is cut short
  // by an exception inside it (some weights updated, others not).
  double Apply(bool* consistent = nullptr) {
    const auto t0 = Clock::now();
    if (consistent != nullptr) *consistent = false;
    optimizer_->step();
    if (consistent != nullptr) *consistent = true;
    return Ms(t0, Clock::now());
  }

  // One whole step in one process (no reducer); a loss that is not finite is not applied.
  StepStats Step(const LossBatch& batch, double* ms_optimizer, bool* consistent = nullptr) {
    StepStats stats = Gradients(batch, nullptr);
    *ms_optimizer = std::isfinite(stats.total()) ? Apply(consistent) : 0.0;
    return stats;
  }

  Json Validate(const TrainingSet& set) {
    depth_net_->eval();
    pose_net_->eval();
    at::NoGradGuard no_grad;
    const std::vector<TrainingItem>& items = set.val_items();
    const size_t n = std::min(items.size(), static_cast<size_t>(options_.val_frames));
    if (n == 0) return Json::object();
    double loss = 0, reprojection = 0;
    std::vector<DepthMetrics> metrics;
    std::vector<double> scales;  // median(truth) / median(prediction) per image.
    for (size_t k = 0; k < n; ++k) {
      // Evenly spread over the validation frames.
      const TrainingItem& item = items[k * items.size() / n];
      const TrainingSample sample = set.Load(item, std::nullopt);
      const LossBatch batch = ToBatch({sample}, device_);
      const StepResult r = Forward(depth_net_, pose_net_, options_.loss, batch);
      loss += r.terms.total.item<double>() / n;
      reprojection += r.terms.reprojection / n;
      const std::optional<GreyImage> truth = set.GroundTruthDepth(item);
      if (!truth) continue;
      const DepthOutput out = depth_net_->forward(batch.target);
      const at::Tensor depth = DisparityToDepth(out.disparity[0], options_.loss.min_depth, options_.loss.max_depth);
      const GreyImage predicted = MapToImage(ResizeMaps(depth, truth->height(), truth->width()), 0);
      const double cap = std::min(80.0, options_.loss.max_depth);
      metrics.push_back(ComputeDepthMetrics(predicted, *truth, 1e-3, cap));
      scales.push_back(MedianScale(predicted, *truth, 1e-3, cap));
    }
    Json record{{"loss", loss}, {"reprojection", reprojection}, {"frames", n}};
    if (!metrics.empty()) {
      record["depth"] = MeanDepthMetrics(metrics).ToJson();
      record["depth"]["frames"] = metrics.size();
      std::nth_element(scales.begin(), scales.begin() + scales.size() / 2, scales.end());
      record["depth"]["median_scale"] = scales[scales.size() / 2];  // 1: metric scale exact.
      record["depth"]["source"] = "synthetic ground truth, metric (no median scaling), cap 80 m";
    }
    return record;
  }

 private:
  TrainOptions options_;
  TrainRun run_;
  at::Device device_;
  DepthNet depth_net_{nullptr};
  PoseNet pose_net_{nullptr};
  std::unique_ptr<torch::optim::Adam> optimizer_;
};

Json DatasetRecord(const TrainingSet& set) {
  const StereoDataset& d = set.dataset(0);
  const StereoRig rig = d.Rig();
  return Json{
      {"layout", d.layout()},
      {"root", d.root()},
      {"baseline", rig.baseline()},
      {"image_size", {rig.left().width(), rig.left().height()}},
      {"camera", {{"fx", rig.left().fx()}, {"fy", rig.left().fy()}, {"cx", rig.left().cx()}, {"cy", rig.left().cy()}}},
      {"disparity_offset", set.disparity_offset(0)},  // Pixels added to the stereo pair's disparities.
      {"train_frames", set.train_items().size()},
      {"val_frames", set.val_items().size()}};
}


// Logs continue after a resume (lines of later steps than `first_step` are dropped). `last_kept`,
// when given, receives the last line kept.
LineFile OpenLog(const TrainRun& run, const std::string& name, long first_step, Json* last_kept) {
  const std::string path = (fs::path(run.out) / name).string();
  std::string kept;
  std::error_code ec;
  if (run.resume && fs::exists(path, ec)) {
    for (const TextLine& line : ReadTextLines(path)) {
      try {
        Json j = Json::parse(line.text);
        if (j.value("step", 0L) > first_step) continue;
        kept += line.text + "\n";
        if (last_kept) *last_kept = std::move(j);
      } catch (const std::exception&) {
        break;  // A line cut by a killed process: the rest is dropped.
      }
    }
  }
  LineFile file(path);
  if (!kept.empty()) file.AppendLine(kept);
  return file;
}

// The job of a data-parallel run as rank 0 has it: its options, seed, data, resume and stop step
// replace the other ranks' own (a rank that names its own data folder keeps it: on another machine
// the same drives may live elsewhere).
void ShareJob(DistributedGroup& group, TrainOptions* options, TrainRun* run) {
  const Json mine{{"options", OptionsToJson(*options)},
                  {"seed", run->seed},
                  {"data", run->data},
                  {"resume", run->resume},
                  {"stop_at_step", run->stop_at_step},
                  {"device", run->device}};
  const Json job = Json::parse(group.ShareFromRankZero("job", group.rank() == 0 ? mine.dump() : std::string()));
  if (group.rank() != 0) {
    *options = TrainOptions();
    OptionsFromJson(job["options"], options);
    run->seed = job["seed"].get<uint64_t>();
    if (run->data.empty()) run->data = job["data"].get<std::string>();
    run->resume = job["resume"].get<bool>();
    run->stop_at_step = job["stop_at_step"].get<long>();
    D3VO_CHECK_AS(ConfigError, job["device"].get<std::string>() == run->device,
                  "rank " << group.rank() << " runs on --device " << run->device << ", rank 0 on "
                          << job["device"].get<std::string>() << ": every rank of a job uses the same device kind");
  }
  const int parts = group.size() * options->micro_batches;
  D3VO_CHECK_AS(ConfigError, options->batch_size % parts == 0,
                "train.batch_size " << options->batch_size << " (the batch of a step over all ranks) does not split "
                                    << "over " << group.size() << " ranks x " << options->micro_batches
                                    << " micro-batches: make it a multiple of " << parts);
}

// The stop flags that travel with a step's loss values: every rank stops at the same step.
enum StepFlag { kInterrupted = StepStats::kValues, kOutOfTime, kSignal, kFlagCount };

TrainSummary Train(const TrainOptions& options, const TrainRun& run, DistributedGroup* group);

}  // namespace

TrainSummary RunTraining(const TrainOptions& given_options, const TrainRun& given_run) {
  if (given_run.dist.world_size <= 1) return Train(given_options, given_run, nullptr);
  TrainOptions options = given_options;
  TrainRun run = given_run;
  DistributedGroup group(run.dist, options.dist.timeout_s, run.device);
  try {
    Collective(group, 0, [&] { ShareJob(group, &options, &run); });
    if (group.rank() == 0) {
      D3VO_LOG(Info) << "train: " << group.Describe() << ": " << group.size() << " ranks x "
                     << options.batch_size / group.size() << " samples = a global batch of " << options.batch_size;
    }
    return Train(options, run, &group);
  } catch (const LostRankError&) {
    throw;
  } catch (const InterruptedError&) {
    throw;
  } catch (const std::exception& e) {
    // This rank's own failure: the others hear of it and stop now instead of at the timeout.
    group.Leave(WithoutLocation(e));
    throw;
  }
}

namespace {

TrainSummary Train(const TrainOptions& options, const TrainRun& run, DistributedGroup* group) {
  const bool writer = group == nullptr || group->rank() == 0;  // Rank 0 alone writes.
  const int world = group == nullptr ? 1 : group->size();
  const int rank = group == nullptr ? 0 : group->rank();
  const TrainingSet set(run.data, options.data);
  if (writer) D3VO_LOG(Info) << "train: " << set.Describe();
  if (run.prepare_out && writer) run.prepare_out();
  Training training(options, run);
  const std::string checkpoint = (fs::path(run.out) / "checkpoint.pt").string();
  // What a process killed while writing its checkpoint left behind (the checkpoint itself is whole).
  if (writer) {
    if (const int stale = RemoveStaleTemporaries(checkpoint); stale > 0) {
      D3VO_LOG(Info) << "train: removed " << stale << " unfinished checkpoint file(s) left by a killed run";
    }
  }
  long first_step = 0;
  if (run.resume && writer) {
    RequireFile(checkpoint, "checkpoint");
    first_step = training.Load(checkpoint);
    D3VO_LOG(Info) << "resuming " << checkpoint << " at step " << first_step;
  }
  std::unique_ptr<GradientReducer> reducer;
  if (group != nullptr) {
    // Rank 0's weights and optimizer state (fresh, fine-tuned or resumed) on every rank.
    const Json none = Json::object();
    const std::string state =
        Collective(*group, 0, [&] { return group->Broadcast(writer ? training.Serialize(first_step, none) : ""); });
    if (!writer) first_step = training.LoadBytes(state);
    reducer = std::make_unique<GradientReducer>(*group, training.Parameters(), options.dist.bucket_mb);
    if (writer) {
      D3VO_LOG(Info) << "train: gradients of " << reducer->megabytes() * 1e6 / sizeof(float) / 1e6 << " M parameters ("
                     << FormatBytes(reducer->megabytes() * 1e6) << ") per step in " << reducer->buckets()
                     << (reducer->buckets() == 1 ? " bucket" : " buckets") << " of up to "
                     << options.dist.bucket_mb << " MB";
    }
  }
  BatchLoader loader(set, options.batch_size, run.seed, first_step, rank, world);
  const long total = options.steps > 0 ? options.steps : options.epochs * loader.steps_per_epoch();
  const long drop_at = static_cast<long>(std::llround(options.lr_drop_at * static_cast<double>(total)));
  const Json dataset = DatasetRecord(set);
  // elapsed_s counts on from the training time of the last step kept from before a resume.
  Json last_train_line;
  std::optional<LineFile> train_log, val_log;
  if (writer) {
    train_log.emplace(OpenLog(run, "train.jsonl", first_step, &last_train_line));
    val_log.emplace(OpenLog(run, "val.jsonl", first_step, nullptr));
  }
  const double elapsed_before = last_train_line.is_object() ? last_train_line.value("elapsed_s", 0.0) : 0.0;

  InstallInterruptHandler();
  if (writer) {
    SetInterruptNotice("\ntrain: stopping: finishing this step, then writing the checkpoint (a second Ctrl-C quits "
                       "at once; the checkpoint on disk stays whole)\n");
  }
  TrainSummary summary;
  summary.checkpoint = checkpoint;
  summary.first_step = first_step;
  std::optional<ProgressBar> progress;
  if (writer) progress.emplace("train", total - first_step);
  const auto start = Clock::now();
  long step = first_step;
  const auto validate = [&] {
    if (!writer) return;
    const Json record = training.Validate(set);
    if (record.empty()) return;
    Json line{{"step", step}, {"epoch", static_cast<double>(step) / loader.steps_per_epoch()}};
    line.update(record);
    val_log->AppendLine(line.dump() + "\n");
    summary.last_validation = line;
    D3VO_LOG(Info) << "validation at step " << step << ": loss " << record["loss"].get<double>()
                   << (record.contains("depth")
                           ? ", abs_rel " + std::to_string(record["depth"]["abs_rel"].get<double>())
                           : std::string());
    if (run.on_validation) run.on_validation(run.out);
  };
  // The step of the checkpoint on disk (-1: none written yet), and whether the weights in memory are
  // those after `step` whole steps (false once the run diverged or an update was cut short).
  long saved_step = run.resume ? first_step : -1;
  bool consistent = true;
  const auto last_good = [&] {
    return saved_step >= 0 ? "the last good checkpoint is " + checkpoint + " (step " + std::to_string(saved_step) +
                                 "; continue from it with --resume " + run.out + ")"
                           : std::string("no checkpoint was written yet");
  };
  // Only usable weights are ever saved: the checkpoint on disk is always one a resume and a model
  // can use. `last_batch`: the latest batch, on which the networks are checked.
  std::optional<LossBatch> last_batch;
  const auto save = [&] {
    if (!writer) return;
    const std::string bad = training.Unusable(last_batch ? &*last_batch : nullptr);
    if (!bad.empty()) {
      consistent = false;
      D3VO_THROW(DataError, "train: the training diverged by step "
                                << step << " (" << bad << "); nothing was saved over the checkpoint: " << last_good()
                                << ". Lower train.learning_rate, or check the data");
    }
    training.Save(checkpoint, step, dataset);
    saved_step = step;
  };
  const std::string resume_hint = writer ? "; checkpoint " + checkpoint + " (continue with --resume " + run.out + ")"
                                        : " with the job (rank 0 wrote the checkpoint)";
  try {
    while (step < total) {
      if (group == nullptr && PendingInterrupt() != 0) {
        save();
        ThrowIfInterrupted("train: interrupted at step " + std::to_string(step) + resume_hint);
      }
      const auto t0 = Clock::now();
      const std::vector<TrainingSample> samples = loader.Next();
      const auto t1 = Clock::now();
      const double lr = step < drop_at ? options.learning_rate : options.learning_rate * 0.1;
      training.SetLearningRate(lr);
      const LossBatch batch = ToBatch(samples, training.device());
      StepStats stats = training.Gradients(batch, reducer.get());
      last_batch = batch;
      double ms_allreduce = 0, ms_optimizer = 0;
      std::array<double, kFlagCount> flags{};
      if (group != nullptr) {
        // The gradients' mean over the ranks, then the step's loss values and stop flags: every rank
        // applies the same update and stops at the same step.
        const auto t_reduce = Clock::now();
        Collective(*group, step, [&] { reducer->Finish(world); });
        std::copy(stats.values.begin(), stats.values.end(), flags.begin());
        flags[kInterrupted] = PendingInterrupt() != 0 ? 1.0 : 0.0;
        flags[kSignal] = static_cast<double>(PendingInterrupt());
        flags[kOutOfTime] = writer && options.max_minutes > 0 &&
                                    std::chrono::duration<double>(Clock::now() - start).count() >
                                        options.max_minutes * 60
                                ? 1.0
                                : 0.0;
        at::Tensor shared = at::from_blob(flags.data(), {kFlagCount}, at::kDouble).clone().to(training.device());
        Collective(*group, step, [&] { group->AllReduceSum(shared); });
        shared = shared.cpu();
        std::copy(shared.data_ptr<double>(), shared.data_ptr<double>() + kFlagCount, flags.begin());
        for (int k = 0; k < StepStats::kValues; ++k) stats.values[static_cast<size_t>(k)] = flags[k] / world;
        ms_allreduce = Ms(t_reduce, Clock::now());
      }
      const double loss = stats.total();
      if (std::isfinite(loss)) ms_optimizer = training.Apply(&consistent);
      const auto t2 = Clock::now();
      if (!std::isfinite(loss)) {
        // Not applied: the weights are still those after `step` steps, but they lead to a NaN; they
        // are not saved over a good checkpoint.
        consistent = false;
        D3VO_THROW(DataError, "train: the loss became " << loss << " at step " << step + 1 << " (not applied"
                                                        << (world > 1 ? " on any rank" : "") << "); " << last_good()
                                                        << ". Lower train.learning_rate, or check the data");
      }
      ++step;
      if (group != nullptr) group->Heartbeat(step);
      const double step_s = std::chrono::duration<double>(t2 - t0).count();
      const bool epoch_end = step % loader.steps_per_epoch() == 0;
      const bool out_of_time =
          group != nullptr ? flags[kOutOfTime] > 0
                           : options.max_minutes > 0 &&
                                 std::chrono::duration<double>(Clock::now() - start).count() > options.max_minutes * 60;
      if (writer) {
        Json ms{{"data_wait", Ms(t0, t1)}, {"networks", stats.ms_networks}, {"loss", stats.ms_loss},
                {"backward", stats.ms_backward}, {"optimizer", ms_optimizer}, {"step", step_s * 1000}};
        if (group != nullptr) ms["allreduce_wait"] = ms_allreduce;  // Not hidden behind the backward pass.
        Json line{{"step", step},
                  {"epoch", static_cast<double>(step) / loader.steps_per_epoch()},
                  {"lr", lr},
                  {"loss", TermsJson(stats)},
                  {"samples_per_s", options.batch_size / std::max(step_s, 1e-9)},
                  {"ms", ms},
                  {"elapsed_s", elapsed_before + std::chrono::duration<double>(t2 - start).count()}};
        if (group != nullptr) line["world_size"] = world, line["global_batch"] = options.batch_size;
        train_log->AppendLine(line.dump() + "\n");
        std::ostringstream status;
        status << std::fixed << std::setprecision(4) << "loss " << loss << " photo " << stats.values[2]
               << std::setprecision(1) << ", " << options.batch_size / std::max(step_s, 1e-9) << " samples/s";
        progress->SetStatus(status.str());
        progress->Advance();
      }
      summary.last_loss = loss;
      const bool stop_here = run.stop_at_step > 0 && step >= run.stop_at_step;
      const bool interrupted = group != nullptr && flags[kInterrupted] > 0;
      if (step % options.checkpoint_every == 0 || epoch_end || step == total || out_of_time ||
          (stop_here || interrupted)) {
        save();
      }
      if (interrupted) {
        // Another rank (or this one) was asked to stop: all stop here, with rank 0's checkpoint.
        const int signal = PendingInterrupt() != 0 ? PendingInterrupt() : SIGINT;
        throw InterruptedError("train: interrupted at step " + std::to_string(step) + resume_hint, signal);
      }
      const bool validation_due = options.validate_every > 0 ? step % options.validate_every == 0 : epoch_end;
      if (options.val_frames > 0 && (validation_due || step == total || out_of_time)) validate();
      if (stop_here) break;
      if (out_of_time) {
        if (writer) {
          D3VO_LOG(Info) << "train: stopping after " << options.max_minutes
                         << " minutes (train.max_minutes) at step " << step;
        }
        break;
      }
    }
  } catch (const InterruptedError&) {
    throw;
  } catch (const std::exception& e) {
    // A data, disk or library error between or inside steps, or a lost rank: the steps done so far
    // are kept.
    if (consistent && step > 0 && step > saved_step && writer) {
      try {
        save();
        D3VO_LOG(Warning) << "train: stopped by an error after step " << step << "; the checkpoint " << checkpoint
                          << " holds the steps done (continue with --resume " << run.out
                          << " once the cause is fixed)";
      } catch (const std::exception& again) {
        D3VO_LOG(Warning) << "train: no checkpoint could be written after the error (" << WithoutLocation(again)
                          << ")";
      }
    }
    if (dynamic_cast<const LostRankError*>(&e) != nullptr) {
      throw LostRankError(std::string(WithoutLocation(e)) + "; the job stopped" +
                          (writer ? "; " + last_good() : std::string()));
    }
    double bytes = 0;
    if (IsOutOfMemory(e, &bytes)) {
      D3VO_THROW(ConfigError, "train: out of memory at step "
                                  << step + 1 << (bytes > 0 ? " (an allocation of " + FormatBytes(bytes) + ")" : "")
                                  << " training at " << options.data.width << "x" << options.data.height
                                  << ", batch " << options.batch_size / world
                                  << (world > 1 ? " on this rank" : "")
                                  << ": lower train.batch_size (or raise train.micro_batches) or "
                                     "train.data.width / train.data.height"
                                  << (saved_step >= 0 ? "; " + last_good() : std::string()));
    }
    throw;
  }
  if (progress) progress->Finish();
  summary.steps = step;
  summary.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  summary.samples_per_second = (step - first_step) * options.batch_size / std::max(summary.seconds, 1e-9);
  if (loader.static_skipped() > 0 && writer) {
    D3VO_LOG(Info) << "train: " << loader.static_skipped() << " static samples skipped";
  }
  return summary;
}

}  // namespace

// ---------------------------------------------------------------- checkpoint info, export

namespace {
std::string CheckpointPath(const std::string& path) {
  std::error_code ec;
  return fs::is_directory(path, ec) ? (fs::path(path) / "checkpoint.pt").string() : path;
}

CheckpointInfo InfoFromArchive(torch::serialize::InputArchive& archive, const std::string& path) {
  D3VO_CHECK_AS(IoError, ReadArchiveString(archive, "format", path, "checkpoint") == kCheckpointFormat,
                path << " is not a d3vo checkpoint");
  Json info;
  try {
    info = Json::parse(ReadArchiveString(archive, "info", path, "checkpoint"));
  } catch (const Json::exception& e) {
    D3VO_THROW(DataError, path << ": the checkpoint's info record is not readable JSON (" << BriefReason(e) << ")");
  }
  D3VO_CHECK_AS(DataError, info.is_object() && info.contains("options") && info["options"].is_object(),
                path << ": the checkpoint's info record has no options");
  CheckpointInfo result;
  OptionsFromJson(info["options"], &result.options);
  if (!info["options"].contains("posenet")) {  // Written before the scales were options.
    result.options.posenet.rotation_scale = PoseHeadOptions::kLegacyScale;
    result.options.posenet.translation_scale = PoseHeadOptions::kLegacyScale;
  }
  result.data = info.value("data", "");
  result.seed = info.value("seed", uint64_t{1});
  result.step = info.value("step", 0L);
  result.dataset = info.value("dataset", Json::object());
  return result;
}
}  // namespace

CheckpointInfo ReadCheckpointInfo(const std::string& path_or_run) {
  const std::string path = CheckpointPath(path_or_run);
  torch::serialize::InputArchive archive = OpenArchive(path, "checkpoint");
  return InfoFromArchive(archive, path);
}

Json ExportModel(const std::string& checkpoint_or_run, const std::string& model_path,
                 const ExportOptions& export_options) {
  const std::string& weights = export_options.weights;
  D3VO_CHECK_AS(ConfigError, weights == "float32" || weights == "float16",
                "model weights '" << weights << "': expected float32 or float16");
  D3VO_CHECK_AS(ConfigError, export_options.about.is_null() || export_options.about.is_object(),
                "the model's \"about\" record must be a JSON object, not " << export_options.about.type_name());
  const std::string path = CheckpointPath(checkpoint_or_run);
  torch::serialize::InputArchive archive = OpenArchive(path, "checkpoint");
  const CheckpointInfo info = InfoFromArchive(archive, path);
  torch::serialize::InputArchive depth_in, pose_in;
  const TrainOptions& o = info.options;
  DepthNet depth_net;
  PoseNet pose_net(o.posenet.rotation_scale, o.posenet.translation_scale);
  try {
    archive.read("depth_net", depth_in);
    archive.read("pose_net", pose_in);
    depth_net->load(depth_in);
    pose_net->load(pose_in);
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    D3VO_THROW(DataError, path << ": the networks do not match this version of d3vo: " << BriefReason(e));
  }
  const std::string bad = FirstNonFiniteWeight(*depth_net, *pose_net);
  D3VO_CHECK_AS(DataError, bad.empty(),
                path << " holds NaN or infinite weights (" << bad
                     << "): the training diverged before it was written; a model from it would give no depth");
  Json metadata{
      {"d3vo_version", D3VO_VERSION},
      {"input_size", {o.data.width, o.data.height}},
      {"depth_range", {o.loss.min_depth, o.loss.max_depth}},
      {"baseline", info.dataset.value("baseline", 0.0)},
      {"training_camera", info.dataset.value("camera", Json::object())},
      {"training_image_size", info.dataset.value("image_size", Json::array())},
      {"normalization", {{"mean", kImageMean}, {"std", kImageStd}, {"input", "RGB in [0, 1]"}}},
      {"outputs", {"left disparity", "right disparity", "uncertainty"}},
      {"loss_terms", o.loss.Terms()},
      {"pose_output_scale", {{"rotation", o.posenet.rotation_scale}, {"translation", o.posenet.translation_scale}}},
      {"trained_steps", info.step},
      {"training_data", info.dataset.value("root", info.data)},
      {"seed", info.seed},
      {"weights", weights}};
  if (!o.init.empty()) metadata["initialized_from"] = o.init;  // Fine-tuned from this model file.
  if (export_options.about.is_object()) metadata["about"] = export_options.about;
  return WriteModelFile(model_path, depth_net, pose_net, std::move(metadata), weights == "float16");
}

}  // namespace d3vo

namespace d3vo {

StepTiming BenchmarkTrainingStep(int width, int height, int batch, int steps, const LossOptions& loss,
                                 const std::function<std::shared_ptr<void>()>& scope, bool count_arithmetic) {
  TrainOptions options;
  options.loss = loss;
  TrainRun run;
  Training training(options, run);
  // Smooth random images (a blurred noise field) and a plausible camera: the cost does not depend on
  // the content, but saturated or constant images would skip work in masks.
  at::manual_seed(1);
  const auto image = [&] {
    return at::avg_pool2d(at::rand({batch, 3, height + 4, width + 4}), {5, 5}, {1, 1}).clamp(0, 0.95);
  };
  LossBatch b;
  b.target = image(), b.prev = image(), b.next = image(), b.stereo = image();
  b.intrinsics = at::zeros({batch, 3, 3});
  b.intrinsics.select(1, 0).select(1, 0).fill_(0.58 * width);
  b.intrinsics.select(1, 1).select(1, 1).fill_(1.92 * height);
  b.intrinsics.select(1, 0).select(1, 2).fill_(0.5 * width);
  b.intrinsics.select(1, 1).select(1, 2).fill_(0.5 * height);
  b.intrinsics.select(1, 2).select(1, 2).fill_(1.0);
  b.baseline = at::full({batch}, 0.54);
  std::vector<std::array<double, 5>> times;
  std::shared_ptr<void> scoped;
  for (int i = 0; i < steps + 2; ++i) {
    if (i == 2 && scope) scoped = scope();
    const auto t0 = Clock::now();
    double optimizer = 0;
    const StepStats r = training.Step(b, &optimizer);
    const double total = Ms(t0, Clock::now());
    if (i >= 2) times.push_back({r.ms_networks, r.ms_loss, r.ms_backward, optimizer, total});
  }
  scoped.reset();
  StepTiming t;
  if (count_arithmetic) {
    double unused_optimizer = 0;
    t.forward_conv_gflop = ConvolutionGflop([&] { (void)training.Step(b, &unused_optimizer); });
  }
  const auto median = [&](int k) {
    std::vector<double> v;
    for (const auto& t : times) v.push_back(t[static_cast<size_t>(k)]);
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    return v[v.size() / 2];
  };
  t.networks_ms = median(0), t.loss_ms = median(1), t.backward_ms = median(2), t.optimizer_ms = median(3);
  t.total_ms = median(4);
  struct rusage usage {};
  getrusage(RUSAGE_SELF, &usage);
  t.peak_rss_mb = static_cast<double>(usage.ru_maxrss) / 1024.0;
  return t;
}

}  // namespace d3vo
