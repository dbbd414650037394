// Options of `d3vo train` (torch-free, so the command and the tests read them cheaply): the data
// and augmentation, the loss terms, the optimizer and the schedule.
#pragma once

#include <string>
#include <vector>

#include "common/config.h"
#include "train/train_data.h"

namespace d3vo {

enum class AbPlacement { kTotal, kRegularizer };  // LossOptions::ab_placement.
constexpr std::array<EnumChoice<AbPlacement>, 2> EnumChoices(AbPlacement) {
  return {{{AbPlacement::kTotal, "total"}, {AbPlacement::kRegularizer, "regularizer"}}};
}
enum class PoseLoss { kMin, kPerSource };  // LossOptions::pose_loss.
constexpr std::array<EnumChoice<PoseLoss>, 2> EnumChoices(PoseLoss) {
  return {{{PoseLoss::kMin, "min"}, {PoseLoss::kPerSource, "per_source"}}};
}

struct LossOptions {
  bool automask = true;       // Monodepth2's auto-mask: a pixel whose unwarped source matches better is ignored.
  bool affine = true;         // Map each warped source a I + b (a, b from PoseNet) before the error.
  bool uncertainty = true;    // L = r / Sigma + log Sigma (else the plain min reprojection error).
  bool right_depth = true;    // Synthesize I_t^s from I_t with D_t^s and compare it with I_t^s.
  double ssim_weight = 0.85;  // alpha in r = alpha/2 (1 - SSIM) + (1 - alpha) |I - I'|_1.
  // lambda of the edge-aware smoothness at scale 0 (halved per scale). 1e-2, not the supplementary's
  // 1e-3: with the uncertainty term the photometric gradient is scaled by 1/Sigma (about 20-50), so
  // 1e-3 counts for far less than in a plain loss; 1e-2 measured better with lr 3e-4
  // (docs/results/2026-12-20-training.md; configs/train_kitti.json keeps the paper's 1e-3).
  double smoothness = 1e-2;
  // lambda of the second-order edge-aware smoothness (|d_xx|, |d_yy|; zero on any plane, whose
  // disparity is affine in the pixel coordinates), at scale 0, halved per scale; 0: off.
  double smoothness2 = 0.0;
  double ab_weight = 1e-2;  // beta of L_ab = sum (a - 1)^2 + b^2.
  // Where beta L_ab enters: "regularizer" (the supplementary's L_total = 1/s sum_s (L_self^s +
  // lambda^s (L_smooth^s + beta L_ab)): beta L_ab times the mean of the scales' smoothness weights
  // lambda / 2^s, 4.7e-6 with lambda 1e-3 and beta 1e-2) or "total" (beta L_ab added to the total
  // as it is: about 2000x the paper's weight, which holds a and b near 1 and 0). Measured with the
  // own-resolution recipe, one seed each (docs/trained_model_terms.md): depth
  // abs_rel 0.162 against 0.165, the VO worse (its depth 1.2% further in the median; every mode's
  // t_rel 2.3-3.0% against 0.8-1.8%), PoseNet's a, b no better: "total" stays the default until
  // more seeds say otherwise.
  AbPlacement ab_placement = AbPlacement::kTotal;
  // What trains PoseNet's motion: "min" (the paper's: the pose's gradient comes through the minimum
  // over the sources, so only from the pixels where a temporal source wins against the stereo one)
  // or "per_source" (the minimum's temporal warps use the pose detached; PoseNet is trained by each
  // temporal source's own auto-masked error, warped with the depth detached, over all its pixels).
  PoseLoss pose_loss = PoseLoss::kMin;
  double overexposed = 0.99;  // Target pixels with a channel at or above this are masked (>= 1: off).
  double min_depth = 0.1;     // Disparity 1 maps to this depth (metres) ...
  double max_depth = 100.0;   // ... and disparity 0 to this one.
  int scales = 4;             // Decoder scales in the loss (1..4).
  // Each scale's disparity upsampled to the input size and the loss computed there (Monodepth2's
  // way); false: each scale's loss at its own resolution, on area-averaged images with the
  // intrinsics scaled (Monodepth's way; a coarse scale sees disparity errors of several pixels).
  // Own resolution is the default: it measured better on the renderer in the same hour
  // (docs/training_loss.md); configs/train_kitti.json sets the paper's full-resolution way.
  bool full_resolution_scales = false;
  // The target's SSIM statistics once per batch and the fused photometric error (false: the plain
  // tensor-operation way, per source and scale; the same value).
  bool shared_target_statistics = true;
  // All sources warped in one pass per pixel with a hand-written backward (false: grid_sample and
  // the tensor operations of the projection; the same value).
  bool fused_warp = true;

  template <class V>
  void VisitFields(V& v) {
    v("automask", automask);
    v("affine", affine);
    v("uncertainty", uncertainty);
    v("right_depth", right_depth);
    v("ssim_weight", ssim_weight);
    v("smoothness", smoothness);
    v("smoothness2", smoothness2);
    v("ab_weight", ab_weight);
    v("ab_placement", ab_placement);
    v("pose_loss", pose_loss);
    v("overexposed", overexposed);
    v("min_depth", min_depth);
    v("max_depth", max_depth);
    v("scales", scales);
    v("full_resolution_scales", full_resolution_scales);
    v("shared_target_statistics", shared_target_statistics);
    v("fused_warp", fused_warp);
  }
  void Check(const std::string& prefix) const;
  // "baseline" (Monodepth2-style: min reprojection, auto-mask, smoothness), "ab" (+ affine
  // brightness and L_ab), "uncer" (+ uncertainty), "full" (all: + right-depth term). Throws ConfigError.
  static LossOptions Preset(const std::string& name);
  static std::vector<std::string> PresetNames() { return {"baseline", "ab", "uncer", "full"}; }
  // The keys a preset sets (`d3vo train --loss NAME`); the weights stay as configured.
  static std::vector<const char*> PresetSwitches() { return {"automask", "affine", "uncertainty", "right_depth"}; }
  // The switches of the loss as JSON ({"automask": true, ...}): recorded in the model file.
  Json Terms() const;
};

// PoseNet's outputs are its 1x1 head times these: axis-angle radians and translation metres per unit
// (Monodepth2's 0.01 for both keeps the first warps near the identity). With 0.01 on the translation
// configs/train_synth.json's 1200-step recipe learns steps of 0.6% of the true ones; with 1.0 it learns the motion
// (docs/training_loss.md: what that does to the depth and the VO).
struct PoseHeadOptions {
  double rotation_scale = 0.01;
  double translation_scale = 0.01;
  static constexpr double kLegacyScale = 0.01;  // Both scales of files written before the option.

  template <class V>
  void VisitFields(V& v) {
    v("rotation_scale", rotation_scale);
    v("translation_scale", translation_scale);
  }
};

// Data-parallel training over processes and machines (`d3vo train --nproc N`, or --rank R
// --world-size W --master-addr HOST --master-port P on each machine): c10d's Gloo (CPU) or NCCL
// (a CUDA libtorch) all-reduce of the gradients (train/distributed.h).
struct DistOptions {
  // A rank that exits or is killed ends the job at once (its connections close); one that hangs or
  // does not join ends it after this many seconds. Rank 0 validates and writes checkpoints while the
  // others wait in the next step's all-reduce: those pauses must fit in it too.
  double timeout_s = 300;
  // The gradients travel in buckets of about this many megabytes, each sent as soon as the
  // backward pass has computed all of its gradients (overlapped with the rest of the pass).
  double bucket_mb = 25;

  template <class V>
  void VisitFields(V& v) {
    v("timeout_s", timeout_s);
    v("bucket_mb", bucket_mb);
  }
};

struct TrainOptions {
  TrainDataOptions data;
  LossOptions loss;
  PoseHeadOptions posenet;
  // Samples per step over all ranks (the global batch: each of W ranks computes batch_size / W of
  // them; the sample order and the schedule do not depend on W).
  int batch_size = 4;
  // Each rank's share of a step computed in this many parts, the gradients summed (gradient
  // accumulation: the step's arithmetic in a fraction of the memory; batch norm sees each part
  // alone, as it sees each rank's share alone). A single process with micro_batches W computes the
  // step of W ranks.
  int micro_batches = 1;
  int epochs = 20;              // Passes over the training frames (when steps is 0).
  long steps = 0;               // Total steps (0: epochs x steps per epoch).
  double learning_rate = 3e-4;  // Adam's step size (the paper's 1e-4: configs/train_kitti.json) ...
  double lr_drop_at = 0.75;     // ... divided by 10 after this fraction of the steps.
  std::string encoder_weights;  // A torchvision ResNet-18 state dict (scripts/export_torchvision_resnet18.py).
  // A model file (d3vo export) whose DepthNet and PoseNet weights the training starts from instead of
  // a fresh initialization: fine-tuning (`d3vo train DATA --init MODEL.d3vo`). Its depth range and
  // PoseNet output scales must be the run's (they give the weights their meaning).
  std::string init;
  long checkpoint_every = 500;  // Steps between checkpoints (also at the end of each epoch and of the run).
  long validate_every = 0;      // Steps between validations (0: at the end of each epoch).
  int val_frames = 100;         // Validation frames per validation (0: no validation).
  double max_minutes = 0;       // Stop (with a checkpoint) after this much training time (0: no limit).
  DistOptions dist;

  template <class V>
  void VisitFields(V& v) {
    v("data", data);
    v("loss", loss);
    v("posenet", posenet);
    v("batch_size", batch_size);
    v("micro_batches", micro_batches);
    v("epochs", epochs);
    v("steps", steps);
    v("learning_rate", learning_rate);
    v("lr_drop_at", lr_drop_at);
    v("encoder_weights", encoder_weights);
    v("init", init);
    v("checkpoint_every", checkpoint_every);
    v("validate_every", validate_every);
    v("val_frames", val_frames);
    v("max_minutes", max_minutes);
    v("dist", dist);
  }
  void Check(const std::string& prefix) const;
};

}  // namespace d3vo
