// A synthetic stereo video with exact ground truth, rendered on demand (a pull API): options,
// camera rig, trajectory, per-image exposure and the rendered frames.
//
// Observed intensity = gain * scene radiance + bias (+ sensor noise), clamped to [0, 255] and
// rounded to 8 bits, per camera and frame (FrameExposure). With Phenomena::Preset("none") the
// images are noise-free and Lambertian, so a pixel warped with the ground-truth depth and poses
// lands on the same intensity after undoing the exposure.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "common/camera.h"
#include "common/config.h"
#include "common/dataset.h"
#include "common/image.h"
#include "tools/synth/renderer.h"
#include "tools/synth/worlds.h"

namespace d3vo {

struct SynthOptions {
  SynthScene scene = SynthScene::kRoad;            // road (KITTI-like) | room (EuRoC-like).
  SceneVariant variant = SceneVariant::kDefault;   // room: default | difficult.
  DatasetLayout layout = DatasetLayout::kAuto;     // auto: road kitti-raw, room euroc.
  int frames = 200;                 // Number of stereo frames.
  int width = 0, height = 0;        // Image size; 0: the scene's default (road 640x192, room 752x480).
  double fps = 0;                   // Frame rate; 0: road 10 Hz, room 20 Hz.
  double baseline = 0;              // Stereo baseline, metres; 0: road 0.54, room 0.11.
  double fov = 0;                   // Horizontal field of view, degrees; 0: road 82, room 79.
  double speed_min = 5.0;           // Road: vehicle speed range, m/s.
  double speed_max = 15.0;
  int supersample = 1;    // Rays per pixel along each axis (1: mip-mapped textures only).
  bool antialias = true;  // Four sub-pixel rays on geometric edges (partial pixel coverage).
  double blur = 0.0;      // Lens blur: Gaussian point-spread function, sigma in pixels (0: none).
  Phenomena phenomena = Phenomena::Preset("mild");
  bool right_depth = true;             // Also write ground-truth depth of the right images.
  bool velodyne = true;                // kitti-raw: write 64-beam velodyne scans.
  double velodyne_azimuth_step = 0.2;  // Degrees between velodyne firings.
  std::string date = "2020_06_16";     // kitti-raw: the DATE of DATE/DATE_drive_XXXX_sync.
  int drive = 1;                       // kitti-raw: the drive number XXXX.
  std::string sequence = "00";         // kitti-odometry: the sequence name.
  int png_compression = 1;             // PNG zlib level 0..9 (1: fast, files ~10% larger than 9).

  template <class V>
  void VisitFields(V& v) {
    v("scene", scene);
    v("variant", variant);
    v("layout", layout);
    v("frames", frames);
    v("width", width);
    v("height", height);
    v("fps", fps);
    v("baseline", baseline);
    v("fov", fov);
    v("speed_min", speed_min);
    v("speed_max", speed_max);
    v("supersample", supersample);
    v("antialias", antialias);
    v("blur", blur);
    v("phenomena", phenomena);
    v("right_depth", right_depth);
    v("velodyne", velodyne);
    v("velodyne_azimuth_step", velodyne_azimuth_step);
    v("date", date);
    v("drive", drive);
    v("sequence", sequence);
    v("png_compression", png_compression);
  }
  void Check(const std::string& prefix) const;

  // The option with scene defaults filled in.
  DatasetLayout ResolvedLayout() const;
  int ResolvedWidth() const;
  int ResolvedHeight() const;
  double ResolvedFps() const;
  double ResolvedBaseline() const;
  double ResolvedFov() const;
};

struct SyntheticFrame {
  size_t index = 0;
  double time = 0;  // Seconds since the first frame.
  SE3 world_from_left;
  FrameExposure exposure;
  RgbImage left_rgb, right_rgb;       // Observed colours in [0, 1] (8-bit values / 255).
  GreyImage left_grey, right_grey;    // Observed grey in [0, 255] (8-bit values), from the same radiance.
  GreyImage left_depth, right_depth;  // z-depth, metres, 0 where no surface (sky).
  GreyImage left_flags, right_flags;  // k*Flag bits of each pixel (common/dataset.h), with the depths.
};

class SyntheticSequence {
 public:
  // Builds the world (textures, geometry, trajectory). Throws ConfigError on bad options.
  SyntheticSequence(const SynthOptions& options, uint64_t seed);

  const SynthOptions& options() const { return options_; }
  uint64_t seed() const { return seed_; }
  size_t NumFrames() const { return static_cast<size_t>(options_.frames); }
  double Time(size_t frame) const { return static_cast<double>(frame) / fps_; }
  const StereoRig& rig() const { return rig_; }
  const World& world() const { return *world_; }

  // Scene-frame pose of the left camera at frame `frame` / at time t.
  SE3 WorldFromLeft(size_t frame) const { return world_->world_from_left(Time(frame)); }
  SE3 WorldFromLeftAt(double t) const { return world_->world_from_left(t); }
  FrameExposure Exposure(size_t frame) const;

  // Renders one frame (thread-safe; the same frame always gives the same bits). Depth of the
  // right image only when `with_right_depth`.
  SyntheticFrame Render(size_t frame, bool with_right_depth = true) const;

  // A 64-beam scan (x, y, z, reflectance per column) from a sensor at `world_from_sensor`, in the
  // sensor frame (x forward, y left, z up); elevations +2 to -24.9 degrees like an HDL-64E.
  Eigen::Matrix4Xf Scan(size_t frame, const SE3& world_from_sensor) const;

 private:
  // Radiance of one camera (supersampled and motion-blurred as configured); `depth` (may be null)
  // is filled only when it is exact (one centred ray per pixel at the frame time).
  void RenderRadiance(size_t frame, Side side, RgbImage* radiance, GreyImage* depth, GreyImage* flags) const;

  SynthOptions options_;
  uint64_t seed_;
  double fps_;
  StereoRig rig_;
  std::unique_ptr<World> world_;
  std::unique_ptr<Renderer> renderer_;
  struct ExposureModel;
  std::shared_ptr<const ExposureModel> exposure_model_;
};

}  // namespace d3vo
