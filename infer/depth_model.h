// A trained model file (`d3vo export`) at run time: metric depth, right-image depth and
// uncertainty maps for images of any size, and PoseNet's relative pose and brightness for frame
// pairs. Torch-free header (the implementation holds the networks), so the command line and the VO
// tools include it without libtorch's compile cost.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "common/config.h"
#include "common/image.h"
#include "infer/precision.h"
#include "vo/predictor.h"

namespace d3vo {

// One image's maps at the image's own size.
struct DepthMaps {
  GreyImage depth;         // Metric z-depth (metres), of the left image.
  GreyImage right_depth;   // Metric z-depth of the virtual right image (the training baseline).
  GreyImage uncertainty;   // Sigma: the photometric-error scale the network predicts (loss units).
  double focal_scale = 1;  // The factor the depths were multiplied by for the camera (see Predict).
};

class DepthModel {
 public:
  // Loads `path` onto `device` ("cpu" | "cuda"). Throws IoError for a missing, truncated or foreign
  // file and DataError for an unsupported version or weights that do not fit.
  explicit DepthModel(const std::string& path, const std::string& device = "cpu");
  ~DepthModel();
  DepthModel(const DepthModel&) = delete;
  DepthModel& operator=(const DepthModel&) = delete;

  const Json& metadata() const;
  const std::string& path() const;
  int input_width() const;  // The networks' input size (the training size unless SetInputSize).
  int input_height() const;
  // Runs the networks at width x height (positive multiples of 32) instead of the training size
  // (both are fully convolutional); training_focal() is then the training camera's fx in pixels of
  // the new size, so the training camera's depth is the network's map as it comes. (Scaling it by
  // the size ratio, as if the network read the larger objects as nearer, measured worse: a road
  // model trained at 416x128 and run at 640x192 had abs_rel 0.57 scaled, 0.29 unscaled, 0.16 at its
  // own size. A network is only as good as at the size it was trained at.) Throws ConfigError.
  void SetInputSize(int width, int height);
  // The networks' arithmetic on the CPU: float (default) or bf16 (bfloat16 activations and
  // weights, float accumulation: DepthNet 2.8x faster at 512x256 on a CPU with AMX; the road model's depth
  // moved by 0.12% per pixel on average, 0.44% at the 99th percentile, abs_rel 0.15851 -> 0.15857;
  // docs/results/2026-12-20-inference.md). Throws ConfigError for bf16 on a CPU without its kernels
  // or a model on another device.
  void SetPrecision(Precision precision);
  Precision precision() const;
  double baseline() const;  // Metres, of the training rig.
  // fx of the training camera in pixels of the networks' input size (0 when the file lacks it).
  double training_focal() const;

  // Maps for a batch of RGB images ([0, 1], any sizes; each is resized to the input size as in
  // training, and the maps are resized back bilinearly). `focal_x[i]`, when given and > 0, is image
  // i's fx in its own pixels: the network learned depth for the training camera's focal length, so
  // the depths are multiplied by (fx_i * W_in / w_i) / training_focal() (1 for the training camera;
  // a camera with a wider field of view sees the same object smaller). Empty: no scaling.
  std::vector<DepthMaps> Predict(const std::vector<const RgbImage*>& images,
                                 const std::vector<double>& focal_x = {}) const;

  // PoseNet on (first, second) in temporal order: second_from_first, and a, b with
  // I_second ~ a I_first + b in grey levels [0, 255]. The information is the diagonal of a fixed
  // model: translation sigma `translation_sigma` metres, rotation sigma `rotation_sigma` radians.
  PairPrediction PredictPair(const RgbImage& first, const RgbImage& second, double translation_sigma = 0.05,
                             double rotation_sigma = 0.005) const;

  // The networks' input tensor for `image` as Predict and PredictPair build it ([3, H, W] at the
  // input size, row-major, RGB in [0, 1]): for tests that two paths feed the networks alike.
  std::vector<float> InputTensor(const RgbImage& image) const;
  // Whether the model's training trained the head (metadata loss_terms; files without them: true).
  bool TrainedRightDepth() const;
  bool TrainedUncertainty() const;

 private:
  struct State;
  std::unique_ptr<State> state_;
};

// The networks' inference time alone (eval mode, no gradients, weights untrained: the time does not
// depend on them) on `batch` images of width x height: the median of `runs` after one warm-up, ms.
struct InferenceTiming {
  double depth_ms = 0;  // DepthNet.
  double pose_ms = 0;   // PoseNet on `batch` pairs.
  // Convolution arithmetic of one forward (ConvolutionGflop): counted on at::conv2d calls, so 0 for
  // kOneDnn and kOneDnnDirect (they run the same convolutions as kFolded through oneDNN directly).
  double depth_gflop = 0, pose_gflop = 0;
};
// How the networks run: as in training (4 scales' heads, batch norm), or prepared for inference
// (scale 0 only, batch norms folded) in one of InferenceMode's ways (kOneDnn: what DepthModel runs).
enum class InferenceVariant { kAsTrained, kFolded, kChannelsLast, kOneDnnDirect, kOneDnn, kOneDnnBf16 };
bool Bfloat16InferenceOffered(std::string* why = nullptr);  // kOneDnnBf16 / SetPrecision(Precision::kBf16) works here.
// `scope`, when given, is called before the measured runs and its result released after them (a
// profiler, say).
InferenceTiming BenchmarkInference(int width, int height, int batch, int runs,
                                   InferenceVariant variant = InferenceVariant::kOneDnn,
                                   const std::function<std::shared_ptr<void>()>& scope = {});

}  // namespace d3vo
