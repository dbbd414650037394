#include "predictors/oracle_predictor.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <vector>

#include "common/config.h"
#include "common/error.h"
#include "common/random.h"

namespace d3vo {

void OracleOptions::Check(const std::string& prefix) const {
  CheckRange(prefix, "noise", noise, 0.0, 2.0);
  CheckRange(prefix, "bias", bias, 0.0, 2.0);
  CheckRange(prefix, "bias_wavelength", bias_wavelength, 0.01, 100.0);
  CheckRange(prefix, "scale", scale, 0.01, 100.0);
  CheckRange(prefix, "holes", holes, 0.0, 1.0);
  CheckRange(prefix, "flagged_error", flagged_error, -0.99, 100.0);
  CheckRange(prefix, "uncertainty_gain", uncertainty_gain, 0.0, 1e6);
  CheckRange(prefix, "uncertainty_floor", uncertainty_floor, 0.0, 1e6);
  CheckRange(prefix, "pose_translation_noise", pose_translation_noise, 0.0, 100.0);
  CheckRange(prefix, "pose_rotation_noise", pose_rotation_noise, 0.0, 3.0);
  CheckRange(prefix, "pose_scale", pose_scale, 0.1, 10.0);
}

OracleOptions OracleOptions::Preset(const std::string& name) {
  OracleOptions o;
  if (name == "exact") return o;
  D3VO_CHECK_AS(ConfigError, name == "network", "oracle preset '" << name << "': expected exact or network");
  o.noise = 0.10, o.bias = 0.10, o.scale = 1.03, o.holes = 0.03, o.flagged_error = 0.5;
  o.pose_translation_noise = 0.02, o.pose_rotation_noise = 0.2 * 3.14159265358979 / 180.0;
  return o;
}

namespace {

// A smooth field in [-1, 1]: six plane waves of random direction and phase, wavelengths between
// `wavelength` and 4 x `wavelength` (in pixels), amplitudes falling with frequency.
std::vector<float> SmoothField(int width, int height, double wavelength, Rng* draws) {
  struct Wave {
    double kx, ky, phase, amplitude;
  };
  std::vector<Wave> waves;
  double total = 0;
  for (int k = 0; k < 6; ++k) {
    const double lambda = wavelength * std::pow(4.0, draws->Uniform());
    const double angle = 2 * M_PI * draws->Uniform();
    waves.push_back({2 * M_PI / lambda * std::cos(angle), 2 * M_PI / lambda * std::sin(angle),
                     2 * M_PI * draws->Uniform(), lambda});
    total += lambda;
  }
  std::vector<float> field(static_cast<size_t>(width) * height);
  for (int y = 0; y < height; ++y) {
    for (int x = 0; x < width; ++x) {
      double v = 0;
      for (const Wave& w : waves) v += w.amplitude * std::cos(w.kx * x + w.ky * y + w.phase);
      field[static_cast<size_t>(y) * width + x] = static_cast<float>(v / total);
    }
  }
  return field;
}

}  // namespace

OraclePredictor::OraclePredictor(SyntheticGroundTruth gt, double baseline, const OracleOptions& options)
    : gt_(std::move(gt)), baseline_(baseline), options_(options) {
  options_.Check("oracle");
}

PredictorCapabilities OraclePredictor::Capabilities() const {
  PredictorCapabilities c;
  c.name = "the oracle (degraded ground truth)";
  std::error_code ec;
  c.right_depth = gt_.NumFrames() > 0 && std::filesystem::is_regular_file(gt_.DepthPath(0, Side::kRight, ".pfm"), ec);
  if (!c.right_depth) c.right_depth_missing = "the render has no right-image depth";
  c.uncertainty = c.pair = true;
  return c;
}

void OraclePredictor::Degrade(const GreyImage& truth, const GreyImage& flags, size_t frame, int stream,
                              GreyImage* depth, GreyImage* uncertainty) const {
  const OracleOptions& o = options_;
  const int w = truth.width(), h = truth.height();
  const size_t n = static_cast<size_t>(w) * h;
  D3VO_CHECK_AS(DataError, flags.empty() || (flags.width() == w && flags.height() == h),
                "surface flags of frame " << frame << " are " << flags.width() << "x" << flags.height()
                                          << ", its depth " << w << "x" << h);
  // Every draw is a function of (seed, frame, stream): independent of call order.
  Rng pixel_draws(Hash(o.seed, frame, 4 * static_cast<uint64_t>(stream)));
  Rng bias_draws(Hash(o.seed, frame, 4 * static_cast<uint64_t>(o.right_shares_bias ? 0 : stream) + 1));
  Rng hole_draws(Hash(o.seed, frame, 4 * static_cast<uint64_t>(stream) + 2));
  std::vector<float> bias, holes;
  if (o.bias > 0) bias = SmoothField(w, h, o.bias_wavelength * w, &bias_draws);
  float hole_threshold = 2.0f;  // Above every field value: no holes.
  if (o.holes > 0) {
    holes = SmoothField(w, h, 0.1 * w, &hole_draws);
    std::vector<float> sorted = holes;
    const size_t k = std::min(n - 1, static_cast<size_t>((1.0 - o.holes) * static_cast<double>(n)));
    std::nth_element(sorted.begin(), sorted.begin() + static_cast<long>(k), sorted.end());
    hole_threshold = sorted[k];
  }
  constexpr int kWrongSurfaces = kMirrorFlag | kSpecularFlag | kMovingFlag;
  *depth = GreyImage(w, h);
  *uncertainty = GreyImage(w, h);
  for (size_t i = 0; i < n; ++i) {
    const double noise = o.noise > 0 ? o.noise * pixel_draws.Normal() : 0.0;  // Drawn for every pixel.
    const double d = truth.data()[i];
    if (!(d > 0)) continue;  // Sky: no depth, and no uncertainty to speak of.
    if (!holes.empty() && holes[i] > hole_threshold) {
      uncertainty->data()[i] = static_cast<float>(o.uncertainty_gain + o.uncertainty_floor);
      continue;
    }
    double log_ratio = std::log(o.scale) + noise + (bias.empty() ? 0.0 : o.bias * bias[i]);
    if (!flags.empty() && (static_cast<int>(flags.data()[i]) & kWrongSurfaces) != 0) {
      log_ratio += std::log1p(o.flagged_error);
    }
    depth->data()[i] = static_cast<float>(d * std::exp(log_ratio));
    uncertainty->data()[i] = static_cast<float>(o.uncertainty_gain * std::abs(log_ratio) + o.uncertainty_floor);
  }
}

KeyframePrediction OraclePredictor::PredictKeyframe(const PredictorFrame& frame) {
  D3VO_CHECK_AS(DataError, frame.index < gt_.NumFrames(),
                "the oracle has ground truth for " << gt_.NumFrames() << " frames, asked for frame " << frame.index);
  KeyframePrediction p;
  GreyImage right_uncertainty;
  Degrade(gt_.ReadDepth(frame.index, Side::kLeft), gt_.ReadFlags(frame.index, Side::kLeft), frame.index, 0, &p.depth,
          &p.uncertainty);
  const GreyImage right = gt_.ReadDepth(frame.index, Side::kRight);
  if (!right.empty()) {
    Degrade(right, gt_.ReadFlags(frame.index, Side::kRight), frame.index, 1, &p.right_depth, &right_uncertainty);
    p.baseline = baseline_;
  }
  return p;
}

std::optional<PairPrediction> OraclePredictor::PredictPair(const PredictorFrame& first, const PredictorFrame& second) {
  const size_t n = gt_.NumFrames();
  D3VO_CHECK_AS(
      DataError, first.index < n && second.index < n,
      "the oracle has ground truth for " << n << " frames, asked for frames " << first.index << ", " << second.index);
  SE3 truth = gt_.poses()[second.index].world_from_cam.inverse() * gt_.poses()[first.index].world_from_cam;
  truth.translation() *= options_.pose_scale;
  Rng draws(Hash(options_.seed, first.index * 1000003ull + second.index, 7));
  Vec6 xi;
  for (int k = 0; k < 3; ++k) xi[k] = options_.pose_translation_noise * draws.Normal();
  for (int k = 3; k < 6; ++k) xi[k] = options_.pose_rotation_noise * draws.Normal();
  PairPrediction p;
  p.second_from_first = SE3::Exp(xi) * truth;
  // Observed = gain * scene + bias in both: I_2 = (g2 / g1) (I_1 - b1) + b2.
  const FrameExposure& e1 = gt_.exposures()[first.index];
  const FrameExposure& e2 = gt_.exposures()[second.index];
  p.a = e2.left_gain / e1.left_gain;
  p.b = e2.left_bias - p.a * e1.left_bias;
  const double st = std::max(options_.pose_translation_noise, 1e-3);
  const double sr = std::max(options_.pose_rotation_noise, 0.01 * M_PI / 180.0);
  Vec6 diagonal;
  diagonal << Vec3::Constant(1.0 / (st * st)), Vec3::Constant(1.0 / (sr * sr));
  p.information = diagonal.asDiagonal();
  return p;
}

}  // namespace d3vo
