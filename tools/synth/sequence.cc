#include "tools/synth/sequence.h"

#include <algorithm>
#include <cmath>

#include "common/error.h"
#include "common/random.h"

namespace d3vo {
namespace {

constexpr double kPi = 3.14159265358979323846;

bool IsRoad(const SynthOptions& o) { return o.scene == SynthScene::kRoad; }

// Box-filters an image rendered at `factor` times the size down to the target size.
RgbImage BoxDownsample(const RgbImage& big, int factor) {
  RgbImage out(big.width() / factor, big.height() / factor);
  const float norm = 1.0f / static_cast<float>(factor * factor);
  for (int y = 0; y < out.height(); ++y) {
    for (int x = 0; x < out.width(); ++x) {
      for (int c = 0; c < 3; ++c) {
        float sum = 0;
        for (int dy = 0; dy < factor; ++dy)
          for (int dx = 0; dx < factor; ++dx) sum += big.at(x * factor + dx, y * factor + dy, c);
        out.at(x, y, c) = sum * norm;
      }
    }
  }
  return out;
}

// Standard normal samples, drawn once: sensor noise reads them with random 16-bit indices (a
// Box-Muller draw per pixel and channel would cost more than shading the pixel).
const std::vector<float>& NormalTable() {
  static const std::vector<float> table = [] {
    std::vector<float> t(1 << 16);
    Rng rng(0x0015E);
    for (float& v : t) v = static_cast<float>(rng.Normal());
    return t;
  }();
  return table;
}

// The lens' point-spread function: a separable Gaussian blur of the radiance (sigma in pixels),
// edges clamped. Rows are convolved on the interleaved RGB array, columns as whole rows, so that
// both loops vectorise.
void BlurInPlace(RgbImage* image, double sigma) {
  if (sigma <= 0) return;
  const int radius = std::max(1, static_cast<int>(std::ceil(2.5 * sigma)));
  std::vector<float> kernel(2 * radius + 1);
  float sum = 0;
  for (int i = -radius; i <= radius; ++i) {
    sum += kernel[i + radius] = static_cast<float>(std::exp(-0.5 * i * i / (sigma * sigma)));
  }
  for (float& k : kernel) k /= sum;
  const int w = image->width(), h = image->height(), stride = 3 * w;
  // Horizontal: pad each row by `radius` clamped pixels.
  std::vector<float> padded(3 * (w + 2 * radius));
  RgbImage tmp(w, h);
  for (int y = 0; y < h; ++y) {
    const float* in = image->row(y);
    for (int x = -radius; x < w + radius; ++x) {
      const int src = std::clamp(x, 0, w - 1);
      for (int c = 0; c < 3; ++c) padded[3 * (x + radius) + c] = in[3 * src + c];
    }
    float* out = tmp.row(y);
    for (int i = 0; i < stride; ++i) out[i] = 0.0f;
    for (int j = 0; j <= 2 * radius; ++j) {
      const float k = kernel[j];
      const float* p = padded.data() + 3 * j;
      for (int i = 0; i < stride; ++i) out[i] += k * p[i];
    }
  }
  // Vertical: weighted sums of whole rows.
  for (int y = 0; y < h; ++y) {
    float* out = image->row(y);
    for (int i = 0; i < stride; ++i) out[i] = 0.0f;
    for (int j = -radius; j <= radius; ++j) {
      const float k = kernel[j + radius];
      const float* p = tmp.row(std::clamp(y + j, 0, h - 1));
      for (int i = 0; i < stride; ++i) out[i] += k * p[i];
    }
  }
}

}  // namespace

void SynthOptions::Check(const std::string& prefix) const {
  CheckOption(scene == SynthScene::kRoom || variant == SceneVariant::kDefault, prefix, "variant", EnumName(variant),
              "default for the road (difficult is the room's)");
  CheckRange(prefix, "frames", frames, 1, 1000000);
  CheckOption(width == 0 || (width >= 32 && width <= 8192), prefix, "width", Json(width).dump(),
              "0 (scene default) or in [32, 8192]");
  CheckOption(height == 0 || (height >= 32 && height <= 8192), prefix, "height", Json(height).dump(),
              "0 (scene default) or in [32, 8192]");
  CheckOption(fps == 0 || (fps > 0 && fps <= 1000), prefix, "fps", Json(fps).dump(),
              "0 (scene default) or in (0, 1000]");
  CheckOption(baseline == 0 || (baseline > 0 && baseline <= 10), prefix, "baseline", Json(baseline).dump(),
              "0 (scene default) or a positive length up to 10 m");
  CheckOption(fov == 0 || (fov >= 10 && fov <= 150), prefix, "fov", Json(fov).dump(),
              "0 (scene default) or in [10, 150] degrees");
  CheckRange(prefix, "speed_min", speed_min, 0.0, 60.0);
  CheckRange(prefix, "speed_max", speed_max, 0.1, 60.0);
  CheckOption(speed_min <= speed_max, prefix, "speed_min", Json(speed_min).dump(),
              "at most speed_max (" + Json(speed_max).dump() + ")");
  CheckRange(prefix, "supersample", supersample, 1, 4);
  CheckRange(prefix, "blur", blur, 0.0, 5.0);
  phenomena.Check(prefix.empty() ? "phenomena" : prefix + ".phenomena");
  CheckRange(prefix, "velodyne_azimuth_step", velodyne_azimuth_step, 0.05, 5.0);
  CheckOption(date.size() == 10 && date[4] == '_' && date[7] == '_' &&
                  std::all_of(date.begin(), date.end(), [](char c) { return (c >= '0' && c <= '9') || c == '_'; }),
              prefix, "date", Json(date).dump(), "a date like 2011_09_26");
  CheckRange(prefix, "drive", drive, 0, 9999);
  CheckOption(!sequence.empty() && sequence.find('/') == std::string::npos && sequence != "." && sequence != "..",
              prefix, "sequence", Json(sequence).dump(), "a folder name like 00");
  CheckRange(prefix, "png_compression", png_compression, 0, 9);
}

DatasetLayout SynthOptions::ResolvedLayout() const {
  if (layout != DatasetLayout::kAuto) return layout;
  return IsRoad(*this) ? DatasetLayout::kKittiRaw : DatasetLayout::kEuroc;
}
int SynthOptions::ResolvedWidth() const { return width > 0 ? width : (IsRoad(*this) ? 640 : 752); }
int SynthOptions::ResolvedHeight() const { return height > 0 ? height : (IsRoad(*this) ? 192 : 480); }
double SynthOptions::ResolvedFps() const { return fps > 0 ? fps : (IsRoad(*this) ? 10.0 : 20.0); }
double SynthOptions::ResolvedBaseline() const { return baseline > 0 ? baseline : (IsRoad(*this) ? 0.54 : 0.11); }
double SynthOptions::ResolvedFov() const { return fov > 0 ? fov : (IsRoad(*this) ? 82.0 : 79.0); }

// Per-camera affine exposure: smooth auto-gain drifts, different in the two cameras.
struct SyntheticSequence::ExposureModel {
  double strength;
  std::vector<double> amplitude;
  std::vector<std::vector<std::array<double, 3>>> terms;  // Per signal: (amplitude, omega, phase).

  ExposureModel(double s, uint64_t seed) : strength(s) {
    Rng rng(Hash(seed, 0xE790));
    for (int k = 0; k < 4; ++k) {
      std::vector<std::array<double, 3>> signal;
      for (int i = 0; i < 3; ++i)
        signal.push_back({rng.Uniform(0.5, 1.0), 2 * kPi * rng.Uniform(0.03, 0.3), rng.Uniform(0, 2 * kPi)});
      terms.push_back(signal);
    }
  }
  double Signal(int k, double t) const {
    double sum = 0, norm = 0;
    for (const auto& term : terms[k]) sum += term[0] * std::sin(term[1] * t + term[2]), norm += term[0];
    return sum / norm;
  }
  FrameExposure At(double t) const {
    FrameExposure e;
    if (strength <= 0) return e;
    const double log_gain = 0.5 * strength * Signal(0, t);
    e.left_gain = std::exp(log_gain);
    e.left_bias = 12.0 * strength * Signal(1, t);
    e.right_gain = std::exp(log_gain + 0.15 * strength * Signal(2, t));
    e.right_bias = e.left_bias + 5.0 * strength * Signal(3, t);
    return e;
  }
};

SyntheticSequence::SyntheticSequence(const SynthOptions& options, uint64_t seed) : options_(options), seed_(seed) {
  options_.Check("");
  fps_ = options_.ResolvedFps();
  const int w = options_.ResolvedWidth(), h = options_.ResolvedHeight();
  const double fx = 0.5 * w / std::tan(0.5 * options_.ResolvedFov() * kPi / 180.0);
  rig_ = StereoRig(PinholeCamera(fx, fx, 0.5 * (w - 1), 0.5 * (h - 1), w, h), options_.ResolvedBaseline());
  WorldSpec spec;
  spec.scene = options_.scene;
  spec.variant = options_.variant;
  spec.duration = static_cast<double>(options_.frames) / fps_ + 1.0;
  spec.speed_min = options_.speed_min;
  spec.speed_max = options_.speed_max;
  spec.seed = seed;
  spec.phenomena = options_.phenomena;
  world_ = std::make_unique<World>(BuildWorld(spec));
  renderer_ = std::make_unique<Renderer>(world_->scene, IsRoad(options_) ? 150.0 : 40.0);
  renderer_->set_edge_antialiasing(options_.antialias && options_.supersample == 1);
  exposure_model_ = std::make_shared<ExposureModel>(options_.phenomena.exposure, seed);
}

FrameExposure SyntheticSequence::Exposure(size_t frame) const { return exposure_model_->At(Time(frame)); }

void SyntheticSequence::RenderRadiance(size_t frame, Side side, RgbImage* radiance, GreyImage* depth,
                                       GreyImage* flags) const {
  const int ss = options_.supersample;
  const PinholeCamera camera =
      ss == 1 ? rig_.left() : rig_.left().Scaled(rig_.left().width() * ss, rig_.left().height() * ss);
  const SE3 left_from_cam = side == Side::kLeft ? SE3() : rig_.right_from_left().inverse();
  const double t = Time(frame);
  const double shutter = options_.phenomena.motion_blur / fps_;
  const int samples = shutter > 0 ? std::max(2, static_cast<int>(std::ceil(8 * options_.phenomena.motion_blur))) : 1;
  RgbImage sum;
  for (int k = 0; k < samples; ++k) {
    const double ts = samples == 1 ? t : t + shutter * ((k + 0.5) / samples - 0.5);
    const SE3 world_from_cam = world_->world_from_left(ts) * left_from_cam;
    const PosedScene posed = renderer_->Pose(world_from_cam.translation(), ts);
    RgbImage image;
    // The depth comes with the radiance when one centred ray per pixel at the frame time is cast.
    const bool exact_depth = ss == 1 && samples == 1 && depth != nullptr;
    renderer_->Render(posed, camera, world_from_cam, &image, exact_depth ? depth : nullptr,
                      exact_depth ? flags : nullptr);
    if (ss > 1) image = BoxDownsample(image, ss);
    if (k == 0) {
      sum = std::move(image);
    } else {
      for (size_t i = 0; i < static_cast<size_t>(sum.width()) * sum.height() * 3; ++i) sum.data()[i] += image.data()[i];
    }
  }
  if (samples > 1) {
    for (size_t i = 0; i < static_cast<size_t>(sum.width()) * sum.height() * 3; ++i) sum.data()[i] /= samples;
  }
  *radiance = std::move(sum);
}

SyntheticFrame SyntheticSequence::Render(size_t frame, bool with_right_depth) const {
  D3VO_CHECK_AS(DataError, frame < NumFrames(), "frame " << frame << " of a " << NumFrames() << "-frame sequence");
  SyntheticFrame out;
  out.index = frame;
  out.time = Time(frame);
  out.world_from_left = WorldFromLeft(frame);
  out.exposure = Exposure(frame);
  const SE3 world_from_right = out.world_from_left * rig_.right_from_left().inverse();
  const bool depth_separately = options_.supersample > 1 || options_.phenomena.motion_blur > 0;
  if (depth_separately) {
    const PosedScene posed = renderer_->Pose(out.world_from_left.translation(), out.time);
    renderer_->Render(posed, rig_.left(), out.world_from_left, nullptr, &out.left_depth, &out.left_flags);
    if (with_right_depth) {
      renderer_->Render(posed, rig_.left(), world_from_right, nullptr, &out.right_depth, &out.right_flags);
    }
  }
  for (const Side side : {Side::kLeft, Side::kRight}) {
    RgbImage radiance;
    GreyImage* depth = side == Side::kLeft ? &out.left_depth : (with_right_depth ? &out.right_depth : nullptr);
    GreyImage* flags = side == Side::kLeft ? &out.left_flags : (with_right_depth ? &out.right_flags : nullptr);
    RenderRadiance(frame, side, &radiance, depth_separately ? nullptr : depth, depth_separately ? nullptr : flags);
    BlurInPlace(&radiance, options_.blur);
    const double gain = side == Side::kLeft ? out.exposure.left_gain : out.exposure.right_gain;
    const double bias = side == Side::kLeft ? out.exposure.left_bias : out.exposure.right_bias;
    Rng noise(Hash(seed_, frame, side == Side::kLeft ? 0x1EF7 : 0x5167));
    const double sigma = options_.phenomena.noise;
    RgbImage& rgb = side == Side::kLeft ? out.left_rgb : out.right_rgb;
    GreyImage& grey = side == Side::kLeft ? out.left_grey : out.right_grey;
    rgb = RgbImage(radiance.width(), radiance.height());
    grey = GreyImage(radiance.width(), radiance.height());
    const std::vector<float>& normal = NormalTable();
    const auto observe = [&](double value, uint64_t bits, int channel) {
      double v = gain * value + bias;
      if (sigma > 0) v += sigma * normal[(bits >> (16 * channel)) & 0xFFFF];
      return static_cast<float>(static_cast<int>(std::clamp(v, 0.0, 255.0) + 0.5));  // Round half up.
    };
    for (int y = 0; y < radiance.height(); ++y) {
      for (int x = 0; x < radiance.width(); ++x) {
        const Rgb c(radiance.at(x, y, 0), radiance.at(x, y, 1), radiance.at(x, y, 2));
        const uint64_t bits = sigma > 0 ? noise.Next() : 0;
        rgb.at(x, y, 0) = observe(c.r, bits, 0) / 255.0f;
        rgb.at(x, y, 1) = observe(c.g, bits, 1) / 255.0f;
        rgb.at(x, y, 2) = observe(c.b, bits, 2) / 255.0f;
        grey.at(x, y) = observe(c.Luma(), bits, 3);
      }
    }
    if (flags != nullptr && !flags->empty()) {  // Clipped observations.
      for (size_t i = 0; i < static_cast<size_t>(grey.width()) * grey.height(); ++i) {
        if (grey.data()[i] >= 255.0f) flags->data()[i] = static_cast<float>(static_cast<int>(flags->data()[i]) | kSaturatedFlag);
      }
    }
  }
  return out;
}

Eigen::Matrix4Xf SyntheticSequence::Scan(size_t frame, const SE3& world_from_sensor) const {
  const double t = Time(frame);
  const int beams = 64;
  const int firings = static_cast<int>(std::lround(360.0 / options_.velodyne_azimuth_step));
  const Mat3 r = world_from_sensor.rotation().matrix();
  std::vector<Vec3> directions;
  directions.reserve(static_cast<size_t>(beams) * firings);
  for (int b = 0; b < beams; ++b) {
    const double elevation = (2.0 - 26.9 * b / (beams - 1)) * kPi / 180.0;
    for (int a = 0; a < firings; ++a) {
      const double azimuth = (180.0 - 360.0 * a / firings) * kPi / 180.0;
      directions.push_back(r * Vec3(std::cos(elevation) * std::cos(azimuth), std::cos(elevation) * std::sin(azimuth),
                                    std::sin(elevation)));
    }
  }
  const PosedScene posed = renderer_->Pose(world_from_sensor.translation(), t);
  std::vector<float> range, albedo;
  renderer_->CastRays(posed, world_from_sensor.translation(), directions, 120.0, &range, &albedo);
  size_t count = 0;
  for (float v : range) count += v > 0;
  Eigen::Matrix4Xf points(4, count);
  const Mat3 rt = r.transpose();
  size_t k = 0;
  for (size_t i = 0; i < directions.size(); ++i) {
    if (range[i] <= 0) continue;
    const Vec3 p = rt * directions[i] * range[i];
    points.col(k++) << static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z()),
        std::clamp(albedo[i], 0.0f, 1.0f);
  }
  return points;
}

}  // namespace d3vo
