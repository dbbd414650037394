#include "infer/depth_model.h"

#include <ATen/ATen.h>
#include <torch/nn/module.h>
#include <torch/utils.h>

#include <algorithm>
#include <chrono>
#include <cmath>

#include "common/error.h"
#include "infer/model_file.h"
#include "infer/networks.h"
#include "infer/onednn_depth.h"
#include "infer/torch_runtime.h"


namespace d3vo {

// The fastest of the three in build/infer/infer_bench on this kind of machine (docs/results/2026-12-20-inference.md).
constexpr InferenceMode kInferenceMode = InferenceMode::kOneDnn;

struct DepthModel::State {
  std::string path;
  LoadedModel model;
  at::Device device{at::kCPU};
  int width = 0, height = 0;
  double min_depth = 0.1, max_depth = 100, baseline = 0, focal = 0;
  Precision precision = Precision::kFloat;
};

DepthModel::DepthModel(const std::string& path, const std::string& device) : state_(std::make_unique<State>()) {
  State& s = *state_;
  s.path = path;
  s.model = LoadModel(path, device);
  s.device = at::Device(device == "cuda" ? at::kCUDA : at::kCPU);
  if (s.device.is_cpu()) {  // oneDNN is a CPU library; on CUDA the folded networks run as they are.
    s.model.depth_net->PrepareForInference(kInferenceMode);
    s.model.pose_net->PrepareForInference(kInferenceMode);
  } else {
    s.model.depth_net->PrepareForInference(InferenceMode::kFolded);
    s.model.pose_net->PrepareForInference(InferenceMode::kFolded);
  }
  const Json& m = s.model.metadata;
  try {
    s.width = m.at("input_size").at(0).get<int>();
    s.height = m.at("input_size").at(1).get<int>();
    s.min_depth = m.at("depth_range").at(0).get<double>();
    s.max_depth = m.at("depth_range").at(1).get<double>();
    s.baseline = m.value("baseline", 0.0);
    // fx of the training images, scaled to the input width (training scales it so, train_data.cc).
    const Json camera = m.value("training_camera", Json::object());
    const Json size = m.value("training_image_size", Json::array());
    if (camera.contains("fx") && size.size() == 2 && size[0].get<double>() > 0) {
      s.focal = camera["fx"].get<double>() * s.width / size[0].get<double>();
    }
  } catch (const Json::exception& e) {
    D3VO_THROW(DataError, path << ": the model's metadata lacks its input size or depth range (" << e.what() << ")");
  }
  D3VO_CHECK_AS(DataError, s.width > 0 && s.height > 0 && s.width % 32 == 0 && s.height % 32 == 0,
                path << ": input size " << s.width << "x" << s.height << " is not a positive multiple of 32");
  D3VO_CHECK_AS(DataError, s.min_depth > 0 && s.max_depth > s.min_depth,
                path << ": bad depth range " << s.min_depth << ".." << s.max_depth);
}

DepthModel::~DepthModel() = default;

const Json& DepthModel::metadata() const { return state_->model.metadata; }
const std::string& DepthModel::path() const { return state_->path; }
int DepthModel::input_width() const { return state_->width; }
int DepthModel::input_height() const { return state_->height; }
void DepthModel::SetInputSize(int width, int height) {
  D3VO_CHECK_AS(ConfigError, width > 0 && height > 0 && width % 32 == 0 && height % 32 == 0,
                state_->path << ": the networks' input size " << width << "x" << height
                             << " is not a positive multiple of 32 in both directions");
  // fx of the training camera in pixels of the new input: the training camera's depth as the
  // network gives it at this size (scaling it by the size ratio measured worse, see the header).
  state_->focal *= static_cast<double>(width) / state_->width;
  state_->width = width, state_->height = height;
}

void DepthModel::SetPrecision(Precision precision) {
  State& s = *state_;
  if (precision == s.precision) return;
  D3VO_CHECK_AS(ConfigError, s.device.is_cpu(), "precision bf16 is a CPU mode (the model runs on " << s.device << ")");
  const InferenceMode mode = precision == Precision::kBf16 ? InferenceMode::kOneDnnBf16 : kInferenceMode;
  s.model.depth_net->PrepareForInference(mode);
  s.model.pose_net->PrepareForInference(mode);
  s.precision = precision;
}
Precision DepthModel::precision() const { return state_->precision; }

bool Bfloat16InferenceOffered(std::string* why) { return OneDnnDepthNet::Bfloat16Offered(why); }

double DepthModel::baseline() const { return state_->baseline; }
double DepthModel::training_focal() const { return state_->focal; }

std::vector<DepthMaps> DepthModel::Predict(const std::vector<const RgbImage*>& images,
                                           const std::vector<double>& focal_x) const {
  State& s = *state_;  // The modules are not const-callable; inference changes nothing.
  D3VO_CHECK_AS(DataError, focal_x.empty() || focal_x.size() == images.size(),
                "DepthModel::Predict: " << focal_x.size() << " focal lengths for " << images.size() << " images");
  std::vector<DepthMaps> maps(images.size());
  if (images.empty()) return maps;
  std::vector<RgbImage> resized;
  resized.reserve(images.size());
  std::vector<const RgbImage*> inputs;
  for (const RgbImage* image : images) {
    D3VO_CHECK_AS(DataError, image != nullptr && image->width() > 0 && image->height() > 0,
                  "DepthModel::Predict: an empty image");
    resized.push_back(ResizeRgb(*image, s.width, s.height));
    inputs.push_back(&resized.back());
  }
  at::NoGradGuard no_grad;
  const DepthOutput out = s.model.depth_net->forward(ImagesToTensor(inputs, s.device), /*scales=*/1);
  const at::Tensor left = DisparityToDepth(out.disparity[0], s.min_depth, s.max_depth);
  const at::Tensor right = DisparityToDepth(out.right_disparity[0], s.min_depth, s.max_depth);
  const at::Tensor all = at::cat({left, right, out.uncertainty[0]}, 1).to(at::kCPU);  // [B, 3, H, W]
  // Finite weights (checked on load) can still give NaN on a hostile input: never hand it on.
  D3VO_CHECK_AS(DataError, at::isfinite(all).all().item<bool>(),
                s.path << ": the model gives NaN or infinite depth or uncertainty for this image");
  for (size_t i = 0; i < images.size(); ++i) {
    const int64_t k = static_cast<int64_t>(i);
    const at::Tensor item = ResizeMaps(all.narrow(0, k, 1), images[i]->height(), images[i]->width());
    DepthMaps& m = maps[i];
    m.depth = MapToImage(item, 0, 0);
    m.right_depth = MapToImage(item, 0, 1);
    m.uncertainty = MapToImage(item, 0, 2);
    if (!focal_x.empty() && focal_x[i] > 0 && s.focal > 0) {
      const double f = focal_x[i] * s.width / images[i]->width();
      // The training camera itself: exactly 1 (no rounding noise in the metric comparison).
      m.focal_scale = std::abs(f - s.focal) <= 1e-9 * s.focal ? 1.0 : f / s.focal;
    }
    if (m.focal_scale != 1.0) {
      const float scale = static_cast<float>(m.focal_scale);
      for (GreyImage* d : {&m.depth, &m.right_depth}) {
        float* p = d->data();
        for (size_t j = 0, n = static_cast<size_t>(d->width()) * d->height(); j < n; ++j) p[j] *= scale;
      }
    }
  }
  return maps;
}

PairPrediction DepthModel::PredictPair(const RgbImage& first, const RgbImage& second, double translation_sigma,
                                       double rotation_sigma) const {
  State& s = *state_;  // The modules are not const-callable; inference changes nothing.
  const RgbImage a = ResizeRgb(first, s.width, s.height);
  const RgbImage b = ResizeRgb(second, s.width, s.height);
  at::NoGradGuard no_grad;
  const PoseOutput out = s.model.pose_net->forward(ImagesToTensor({&a}, s.device), ImagesToTensor({&b}, s.device));
  const at::Tensor m = PoseMatrix(out.axis_angle, out.translation).to(at::kCPU, at::kDouble).contiguous();
  D3VO_CHECK_AS(DataError,
                at::isfinite(m).all().item<bool>() && std::isfinite(out.a.item<double>()) &&
                    std::isfinite(out.b.item<double>()),
                s.path << ": the model's PoseNet gives a NaN or infinite pose or brightness for this pair");
  const auto values = m.accessor<double, 3>();
  Mat4 matrix;
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) matrix(r, c) = values[0][r][c];
  }
  PairPrediction p;
  p.second_from_first = SE3::FromMatrix(matrix);
  p.a = out.a.item<double>();
  p.b = 255.0 * out.b.item<double>();
  Vec6 diagonal;
  diagonal << Vec3::Constant(1.0 / (translation_sigma * translation_sigma)),
      Vec3::Constant(1.0 / (rotation_sigma * rotation_sigma));
  p.information = diagonal.asDiagonal();
  p.nominal_information = true;  // A fixed model, not the network's own uncertainty.
  return p;
}

std::vector<float> DepthModel::InputTensor(const RgbImage& image) const {
  const State& s = *state_;
  const RgbImage resized = ResizeRgb(image, s.width, s.height);
  const at::Tensor t = ImagesToTensor({&resized}, at::kCPU).contiguous();
  return std::vector<float>(t.data_ptr<float>(), t.data_ptr<float>() + t.numel());
}

namespace {
bool TrainedTerm(const Json& metadata, const char* term) {
  const Json terms = metadata.value("loss_terms", Json::object());
  return !terms.is_object() || !terms.contains(term) || !terms[term].is_boolean() || terms[term].get<bool>();
}
}  // namespace

bool DepthModel::TrainedRightDepth() const { return TrainedTerm(metadata(), "right_depth"); }
bool DepthModel::TrainedUncertainty() const { return TrainedTerm(metadata(), "uncertainty"); }

InferenceTiming BenchmarkInference(int width, int height, int batch, int runs, InferenceVariant variant,
                                   const std::function<std::shared_ptr<void>()>& scope) {
  DepthNet depth_net;
  PoseNet pose_net;
  depth_net->eval();
  pose_net->eval();
  int scales = 4;
  if (variant != InferenceVariant::kAsTrained) {
    const InferenceMode mode = variant == InferenceVariant::kFolded         ? InferenceMode::kFolded
                               : variant == InferenceVariant::kChannelsLast ? InferenceMode::kChannelsLast
                               : variant == InferenceVariant::kOneDnnDirect ? InferenceMode::kOneDnnDirect
                               : variant == InferenceVariant::kOneDnnBf16   ? InferenceMode::kOneDnnBf16
                                                                            : InferenceMode::kOneDnn;
    depth_net->PrepareForInference(mode);
    pose_net->PrepareForInference(mode);
    scales = 1;
  }
  at::NoGradGuard no_grad;
  at::manual_seed(1);
  const at::Tensor images = at::rand({batch, 3, height, width});
  const at::Tensor others = at::rand({batch, 3, height, width});
  using Clock = std::chrono::steady_clock;
  std::vector<double> depth_ms, pose_ms;
  std::shared_ptr<void> scoped;
  for (int i = 0; i < runs + 1; ++i) {
    if (i == 1 && scope) scoped = scope();
    const auto t0 = Clock::now();
    const DepthOutput d = depth_net->forward(images, scales);
    (void)d.disparity[0].sum().item<float>();
    const auto t1 = Clock::now();
    const PoseOutput p = pose_net->forward(images, others);
    (void)p.a.sum().item<float>();
    const auto t2 = Clock::now();
    if (i == 0) continue;  // Warm-up (oneDNN picks its kernels on the first call).
    depth_ms.push_back(std::chrono::duration<double, std::milli>(t1 - t0).count());
    pose_ms.push_back(std::chrono::duration<double, std::milli>(t2 - t1).count());
  }
  scoped.reset();
  const auto median = [](std::vector<double> v) {
    std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
    return v[v.size() / 2];
  };
  InferenceTiming t;
  t.depth_ms = median(depth_ms);
  t.pose_ms = median(pose_ms);
  if (variant == InferenceVariant::kAsTrained || variant == InferenceVariant::kFolded ||
      variant == InferenceVariant::kChannelsLast) {
    // Counted on at::conv2d calls, which the oneDNN variants bypass (nothing to count there).
    t.depth_gflop = ConvolutionGflop([&] { (void)depth_net->forward(images, scales); });
    t.pose_gflop = ConvolutionGflop([&] { (void)pose_net->forward(images, others); });
  }
  return t;
}

}  // namespace d3vo
