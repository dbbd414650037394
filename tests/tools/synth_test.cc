// The renderer's ground truth is exact: geometry, photometry (with the exposure model), velodyne,
// the layouts the readers load, and determinism.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <memory>

#include "common/dataset.h"
#include "common/euroc.h"
#include "common/image_io.h"
#include "common/kitti.h"
#include "common/kitti_depth.h"
#include "common/trajectory.h"
#include "tests/test_util.h"
#include "tools/synth/intersect.h"
#include "tools/synth/layout_writer.h"
#include "tools/synth/renderer.h"
#include "tools/synth/sequence.h"
#include "tools/synth/texture.h"

namespace d3vo {
namespace {

namespace fs = std::filesystem;
using testing::TempDir;

double Quantile(std::vector<double> values, double q) {
  if (values.empty()) return 0;
  const size_t k = std::min(values.size() - 1, static_cast<size_t>(q * values.size()));
  std::nth_element(values.begin(), values.begin() + k, values.end());
  return values[k];
}

// Bilinear depth where the four neighbours agree within 2% (no depth edge), else 0.
float SmoothDepthAt(const GreyImage& depth, double x, double y) {
  const int x0 = static_cast<int>(std::floor(x)), y0 = static_cast<int>(std::floor(y));
  if (x0 < 0 || y0 < 0 || x0 + 1 >= depth.width() || y0 + 1 >= depth.height()) return 0;
  const float a = depth.at(x0, y0), b = depth.at(x0 + 1, y0), c = depth.at(x0, y0 + 1), d = depth.at(x0 + 1, y0 + 1);
  const float lo = std::min({a, b, c, d}), hi = std::max({a, b, c, d});
  if (lo <= 0 || hi > 1.02f * lo) return 0;
  float v = 0;
  SampleBilinear(depth, x, y, &v);
  return v;
}

struct WarpStats {
  std::vector<double> depth_error;        // |z_warped - z_target| / z_target.
  std::vector<double> photometric_error;  // Grey levels, exposure undone.
};

// Warps left pixels of `from` (every `step`-th) with its GT depth into the camera `target_from_source`
// and compares with the target's GT depth and (exposure-corrected) grey image.
WarpStats Warp(const PinholeCamera& camera, const GreyImage& depth, const GreyImage& grey, double gain, double bias,
               const SE3& target_from_source, const GreyImage& target_depth, const GreyImage& target_grey,
               double target_gain, double target_bias, int step = 3) {
  WarpStats stats;
  for (int y = 4; y < depth.height() - 4; y += step) {
    for (int x = 4; x < depth.width() - 4; x += step) {
      const float z = depth.at(x, y);
      if (z <= 0 || SmoothDepthAt(depth, x + 0.25, y + 0.25) <= 0) continue;
      const Vec3 p = target_from_source * camera.Unproject(Vec2(x, y), z);
      Vec2 uv;
      if (!camera.Project(p, &uv) || !camera.InImage(uv, 3)) continue;
      const float zt = SmoothDepthAt(target_depth, uv.x(), uv.y());
      if (zt <= 0) continue;
      const double rel = std::abs(p.z() - zt) / zt;
      stats.depth_error.push_back(rel);
      if (rel > 0.01) continue;  // Occluded in the target: no photometric comparison.
      const float a = grey.at(x, y);
      float b = 0;
      SampleBilinear(target_grey, uv.x(), uv.y(), &b);
      if (a <= 0 || a >= 255 || b <= 0 || b >= 255) continue;  // Clipped.
      stats.photometric_error.push_back(std::abs((a - bias) / gain - (b - target_bias) / target_gain));
    }
  }
  return stats;
}

SynthOptions SmallOptions(SynthScene scene) {
  SynthOptions o;
  o.scene = scene;
  o.frames = 12;
  o.phenomena = Phenomena::Preset("none");
  if (scene == SynthScene::kRoad) {
    o.width = 320, o.height = 128;
  } else {
    o.width = 240, o.height = 160;
  }
  return o;
}

// ---------------------------------------------------------------- textures and intersection

TEST(Texture, MipLevelsAverageAndSamplingInterpolates) {
  const Texture t = MakeTexture(Pattern::kBricks, 7, 64);
  ASSERT_EQ(t.num_levels(), 7);
  for (int y = 0; y < 32; y += 5) {
    for (int x = 0; x < 32; x += 3) {
      const float mean = 0.25f * (t.Texel(0, 2 * x, 2 * y).r + t.Texel(0, 2 * x + 1, 2 * y).r +
                                  t.Texel(0, 2 * x, 2 * y + 1).r + t.Texel(0, 2 * x + 1, 2 * y + 1).r);
      EXPECT_NEAR(t.Texel(1, x, y).r, mean, 1e-6);
    }
  }
  // At texel centres a magnified lookup returns the texel; halfway it is the mean; it wraps.
  EXPECT_NEAR(t.Sample(10.5f, 20.5f, 0.5f).g, t.Texel(0, 10, 20).g, 1e-6);
  EXPECT_NEAR(t.Sample(11.0f, 20.5f, 0.5f).g, 0.5f * (t.Texel(0, 10, 20).g + t.Texel(0, 11, 20).g), 1e-6);
  EXPECT_NEAR(t.Sample(64.0f, 0.5f, 0.5f).b, 0.5f * (t.Texel(0, 63, 0).b + t.Texel(0, 0, 0).b), 1e-6);
  // A footprint of 4 texels reads level 2.
  EXPECT_NEAR(t.Sample(8.0f * 4 + 2.0f, 4.0f * 4 + 2.0f, 4.0f).r, t.Texel(2, 8, 4).r, 1e-6);
}

TEST(Texture, EveryPatternHasGradientsAtSeveralScales) {
  for (int p = 0; p <= static_cast<int>(Pattern::kVariation); ++p) {
    const Pattern pattern = static_cast<Pattern>(p);
    if (pattern == Pattern::kSmooth || pattern == Pattern::kPaint || pattern == Pattern::kVariation) continue;
    const Texture t = MakeTexture(pattern, 3, 128);
    for (int level = 0; level <= 3; ++level) {
      const int n = 128 >> level;
      double sum = 0;
      for (int y = 0; y < n; ++y)
        for (int x = 0; x < n; ++x) sum += std::abs(t.Texel(level, x + 1, y).Luma() - t.Texel(level, x, y).Luma());
      // Glass is dark (its look comes from reflections); everything else has clear texture.
      EXPECT_GT(sum / (n * n), pattern == Pattern::kGlass ? 0.002 : 0.004)
          << PatternName(pattern) << " level " << level;
    }
  }
}

Primitive Make(Shape shape, const Vec3& origin, const Vec3& size) {
  Primitive p;
  p.shape = shape;
  p.origin = origin;
  p.size = size;
  p.ComputeBounds();
  return p;
}

// Intersect() takes the ray in the primitive's frame; these primitives are only translated.
bool HitsTranslated(const Primitive& p, const Vec3& o, const Vec3& d, double t_min, double t_max, Hit* hit) {
  return Intersect(p, o - p.origin, d, t_min, t_max, hit);
}

TEST(Intersect, AnalyticShapes) {
  Hit hit;
  const Vec3 o(0, 0, 10), down(0, 0, -2);  // Non-unit direction: t is in its units.
  EXPECT_TRUE(HitsTranslated(Make(Shape::kSphere, Vec3::Zero(), Vec3(1, 0, 0)), o, down, 0, 100, &hit));
  EXPECT_NEAR(hit.t, 4.5, 1e-12);
  EXPECT_TRUE(HitsTranslated(Make(Shape::kBox, Vec3::Zero(), Vec3(1, 2, 3)), o, down, 0, 100, &hit));
  EXPECT_NEAR(hit.t, 3.5, 1e-12);
  EXPECT_FALSE(HitsTranslated(Make(Shape::kBox, Vec3::Zero(), Vec3(1, 2, 3)), o, down, 0, 3.0, &hit));  // t_max.
  Primitive quad = Make(Shape::kQuad, Vec3(-1, -1, 0), Vec3(2, 2, 0));
  EXPECT_TRUE(HitsTranslated(quad, o, down, 0, 100, &hit));
  EXPECT_NEAR(hit.t, 5.0, 1e-12);
  EXPECT_FALSE(HitsTranslated(quad, Vec3(1.5, 0, 10), down, 0, 100, &hit));
  // A ring sector: radius 2..3, angles 0..90 degrees.
  Primitive ring = Make(Shape::kRing, Vec3::Zero(), Vec3(2, 3, 2.5));
  ring.angle0 = 0, ring.angle1 = M_PI / 2;
  ring.ComputeBounds();
  EXPECT_TRUE(HitsTranslated(ring, Vec3(1.7, 1.7, 5), down, 0, 100, &hit));
  EXPECT_FALSE(HitsTranslated(ring, Vec3(-1.7, 1.7, 5), down, 0, 100, &hit));
  EXPECT_FALSE(HitsTranslated(ring, Vec3(1.0, 1.0, 5), down, 0, 100, &hit));
  EXPECT_MATRIX_NEAR(ring.box_min, Vec3(0, 0, 0), 1e-12);
  EXPECT_MATRIX_NEAR(ring.box_max, Vec3(3, 3, 0), 1e-12);
  // A vertical cylinder of radius 1, height 2 seen from the side; from inside it hits the far wall.
  Primitive cylinder = Make(Shape::kCylinder, Vec3::Zero(), Vec3(1, 2, 0));
  EXPECT_TRUE(HitsTranslated(cylinder, Vec3(-5, 0, 1), Vec3(1, 0, 0), 0, 100, &hit));
  EXPECT_NEAR(hit.t, 4.0, 1e-12);
  EXPECT_TRUE(HitsTranslated(cylinder, Vec3(0, 0, 1), Vec3(1, 0, 0), 1e-6, 100, &hit));
  EXPECT_NEAR(hit.t, 1.0, 1e-12);
  EXPECT_FALSE(HitsTranslated(cylinder, Vec3(-5, 0, 2.5), Vec3(1, 0, 0), 0, 100, &hit));
}

TEST(PosedScene, BvhTraceEqualsBruteForce) {
  std::mt19937_64 rng = testing::SeededRng();
  std::uniform_real_distribution<double> u(-20, 20);
  std::vector<Primitive> prims;
  for (int i = 0; i < 300; ++i) {
    const Shape shape = static_cast<Shape>(i % 5);
    Primitive p = Make(shape, Vec3(u(rng), u(rng), u(rng) * 0.2), Vec3(1 + 0.05 * std::abs(u(rng)), 1.5, 1.2));
    p.rotation = RotationFromEuler(Vec3(u(rng), u(rng), u(rng)) * 0.1).matrix();
    p.ComputeBounds();
    prims.push_back(p);
  }
  const PosedScene scene(prims);
  int agree = 0, hits = 0;
  for (int k = 0; k < 500; ++k) {
    const Vec3 o(u(rng), u(rng), u(rng)), d = Vec3(u(rng), u(rng), u(rng)).normalized();
    double best = 1e9;
    int best_index = -1;
    for (size_t i = 0; i < prims.size(); ++i) {
      Hit h;
      const Vec3 lo = prims[i].rotation.transpose() * (o - prims[i].origin), ld = prims[i].rotation.transpose() * d;
      if (Intersect(prims[i], lo, ld, 1e-6, best, &h)) best = h.t, best_index = static_cast<int>(i);
    }
    int index = -1;
    Hit hit;
    const bool found = scene.Trace(o, d, 1e-6, 1e9, &index, &hit);
    EXPECT_EQ(found, best_index >= 0);
    if (found && best_index >= 0) {
      agree += std::abs(hit.t - best) < 1e-9;
      ++hits;
    }
  }
  EXPECT_GT(hits, 100);
  EXPECT_EQ(agree, hits);
}

TEST(Renderer, DepthOfAPlaneIsExact) {
  Scene scene;
  Material m;
  m.texture = scene.AddTexture(MakeTexture(Pattern::kConcrete, 1, 64));
  scene.AddMaterial(m);
  // A plane tilted about the camera's x axis: z = 6 + 0.5 y (camera frame, y down).
  Primitive plane;
  plane.shape = Shape::kQuad;
  const Vec3 normal = Vec3(0, -0.5, 1).normalized();
  const Vec3 ax = Vec3::UnitX(), ay = normal.cross(ax);
  plane.rotation.col(0) = ax, plane.rotation.col(1) = ay, plane.rotation.col(2) = normal;
  plane.origin = Vec3(0, 0, 6) - 50 * ax - 50 * ay;
  plane.size = Vec3(100, 100, 0);
  scene.Add(plane);
  scene.has_sky = false;
  scene.BuildIndex();
  const Renderer renderer(scene, 100.0);
  const PinholeCamera camera(100, 100, 31.5, 23.5, 64, 48);
  GreyImage depth;
  RgbImage radiance;
  renderer.Render(renderer.Pose(Vec3::Zero(), 0), camera, SE3(), &radiance, &depth);
  for (int y = 0; y < 48; y += 7) {
    for (int x = 0; x < 64; x += 9) {
      // Ray (a, b, 1) z: z = 6 + 0.5 * b * z  ->  z = 6 / (1 - 0.5 b).
      const double b = (y - 23.5) / 100.0;
      EXPECT_NEAR(depth.at(x, y), 6.0 / (1.0 - 0.5 * b), 1e-5);
      EXPECT_GT(radiance.at(x, y, 0), 0.0f);
    }
  }
}

// ---------------------------------------------------------------- sequences

class SynthSequences : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    SynthOptions road = SmallOptions(SynthScene::kRoad);
    road.phenomena.exposure = 1.0;  // The exposure model is part of the exact ground truth.
    road_ = new SyntheticSequence(road, 3);
    room_ = new SyntheticSequence(SmallOptions(SynthScene::kRoom), 3);
  }
  static void TearDownTestSuite() {
    delete road_;
    delete room_;
  }
  static SyntheticSequence* road_;
  static SyntheticSequence* room_;
};
SyntheticSequence* SynthSequences::road_ = nullptr;
SyntheticSequence* SynthSequences::room_ = nullptr;

void ExpectConsistent(const SyntheticSequence& seq, size_t frame, const std::string& what) {
  const SyntheticFrame a = seq.Render(frame), b = seq.Render(frame + 1);
  const PinholeCamera& cam = seq.rig().left();
  // Left -> right of the same frame.
  const WarpStats stereo =
      Warp(cam, a.left_depth, a.left_grey, a.exposure.left_gain, a.exposure.left_bias, seq.rig().right_from_left(),
           a.right_depth, a.right_grey, a.exposure.right_gain, a.exposure.right_bias);
  // Left of this frame -> left of the next with the ground-truth poses.
  const SE3 next_from_this = b.world_from_left.inverse() * a.world_from_left;
  const WarpStats temporal =
      Warp(cam, a.left_depth, a.left_grey, a.exposure.left_gain, a.exposure.left_bias, next_from_this, b.left_depth,
           b.left_grey, b.exposure.left_gain, b.exposure.left_bias);
  for (const auto& [name, s] : {std::pair<const char*, const WarpStats&>{"stereo", stereo}, {"temporal", temporal}}) {
    ASSERT_GT(s.depth_error.size(), 500u) << what << " " << name;
    // The same surface point: depth agrees to 0.1% at the median, 1% for 90% (the rest: occlusions).
    EXPECT_LT(Quantile(s.depth_error, 0.5), 1e-3) << what << " " << name;
    EXPECT_LT(Quantile(s.depth_error, 0.9), 1e-2) << what << " " << name;
    // The same intensity after undoing the exposure: rounding and bilinear resampling only.
    ASSERT_GT(s.photometric_error.size(), 400u) << what << " " << name;
    EXPECT_LT(Quantile(s.photometric_error, 0.5), 1.5) << what << " " << name;
    EXPECT_LT(Quantile(s.photometric_error, 0.9), 5.0) << what << " " << name;
  }
}

TEST_F(SynthSequences, RoadGroundTruthIsExact) { ExpectConsistent(*road_, 4, "road"); }
TEST_F(SynthSequences, RoomGroundTruthIsExact) { ExpectConsistent(*room_, 4, "room"); }

TEST_F(SynthSequences, ExposureIsAffineOnTheSameRadiance) {
  SynthOptions flat = road_->options();
  flat.phenomena.exposure = 0;
  const SyntheticSequence unexposed(flat, road_->seed());
  const SyntheticFrame a = road_->Render(7, false), b = unexposed.Render(7, false);
  EXPECT_EQ(a.left_depth, b.left_depth);
  EXPECT_NE(a.exposure.left_gain, a.exposure.right_gain);
  int checked = 0;
  for (int i = 0; i < a.left_grey.width() * a.left_grey.height(); i += 7) {
    const double expected = a.exposure.left_gain * b.left_grey.data()[i] + a.exposure.left_bias;
    if (expected < 1 || expected > 254) continue;
    EXPECT_NEAR(a.left_grey.data()[i], expected, 0.5 + 0.5 * a.exposure.left_gain + 1e-6);
    ++checked;
  }
  EXPECT_GT(checked, 1000);
}

TEST_F(SynthSequences, RenderingIsDeterministic) {
  const SyntheticFrame a = road_->Render(5), b = road_->Render(5);
  EXPECT_EQ(a.left_rgb, b.left_rgb);
  EXPECT_EQ(a.right_depth, b.right_depth);
  const SyntheticSequence again(road_->options(), road_->seed());
  EXPECT_EQ(again.Render(5).left_grey, a.left_grey);
  const SyntheticSequence other(road_->options(), road_->seed() + 1);
  EXPECT_FALSE(other.Render(5).left_grey == a.left_grey);
}

TEST_F(SynthSequences, PhenomenaBreakPhotometricConsistency) {
  SynthOptions strong = road_->options();
  strong.phenomena = Phenomena::Preset("strong");
  strong.phenomena.noise = 0, strong.phenomena.motion_blur = 0, strong.phenomena.low_texture = 0;
  const SyntheticSequence seq(strong, road_->seed());
  const SyntheticFrame a = seq.Render(4);
  const WarpStats clean = [&] {
    const SyntheticFrame c = road_->Render(4);
    return Warp(road_->rig().left(), c.left_depth, c.left_grey, c.exposure.left_gain, c.exposure.left_bias,
                road_->rig().right_from_left(), c.right_depth, c.right_grey, c.exposure.right_gain,
                c.exposure.right_bias, 1);
  }();
  const WarpStats broken =
      Warp(seq.rig().left(), a.left_depth, a.left_grey, a.exposure.left_gain, a.exposure.left_bias,
           seq.rig().right_from_left(), a.right_depth, a.right_grey, a.exposure.right_gain, a.exposure.right_bias, 1);
  // Speculars and mirrors make some surfaces look different from the two cameras.
  EXPECT_GT(Quantile(broken.photometric_error, 0.98), 2.0 * Quantile(clean.photometric_error, 0.98));
}

TEST_F(SynthSequences, SurfaceFlagsMarkMirrorsHighlightsMovingObjectsAndClipping) {
  // Without phenomena: no surface is flagged.
  const SyntheticFrame clean = road_->Render(4);
  ASSERT_EQ(clean.left_flags.width(), clean.left_depth.width());
  for (int i = 0; i < clean.left_flags.width() * clean.left_flags.height(); ++i) {
    ASSERT_EQ(static_cast<int>(clean.left_flags.data()[i]) & (kMirrorFlag | kSpecularFlag | kMovingFlag), 0);
  }
  SynthOptions strong = road_->options();
  strong.phenomena = Phenomena::Preset("strong");
  strong.phenomena.motion_blur = 0;
  strong.frames = 40;  // Long enough for the oncoming car to come into view.
  const SyntheticSequence seq(strong, road_->seed());
  std::map<int, long> counts;
  for (size_t frame = 0; frame < 40; frame += 4) {
    const SyntheticFrame f = seq.Render(frame);
    for (int i = 0; i < f.left_flags.width() * f.left_flags.height(); ++i) {
      const int flags = static_cast<int>(f.left_flags.data()[i]);
      for (int bit : {kMirrorFlag, kSpecularFlag, kMovingFlag, kSaturatedFlag}) counts[bit] += (flags & bit) != 0;
      // Surface properties only where there is a surface; clipping exactly where the grey is 255.
      if (f.left_depth.data()[i] == 0) EXPECT_EQ(flags & (kMirrorFlag | kSpecularFlag | kMovingFlag), 0);
      EXPECT_EQ((flags & kSaturatedFlag) != 0, f.left_grey.data()[i] >= 255.0f);
    }
  }
  for (int bit : {kMirrorFlag, kSpecularFlag, kMovingFlag, kSaturatedFlag}) EXPECT_GT(counts[bit], 50) << "flag " << bit;
  // Written beside the depth and read back.
  TempDir dir;
  const LayoutWriter writer(seq, dir.path());
  writer.WriteSequenceFiles();
  const SyntheticFrame f = seq.Render(0);
  writer.WriteFrame(f);
  const SyntheticGroundTruth gt((fs::path(writer.DatasetFolder()) / SyntheticGroundTruth::kFolder).string());
  EXPECT_EQ(gt.ReadFlags(0, Side::kLeft), f.left_flags);
  EXPECT_EQ(gt.ReadFlags(0, Side::kRight), f.right_flags);
  EXPECT_TRUE(gt.ReadFlags(1, Side::kLeft).empty());  // Not rendered (as in renders without flags).
}

TEST_F(SynthSequences, VelodynePointsLieOnTheDepthMaps) {
  TempDir dir;
  const LayoutWriter writer(*road_, dir.path());
  const KittiRawCalibration& calib = writer.kitti_calibration();
  const Mat34 velo_to_image = calib.VeloToImage(2);
  for (const size_t frame : {size_t{0}, size_t{6}}) {
    const Eigen::Matrix4Xf scan = writer.Scan(frame);
    ASSERT_GT(scan.cols(), 20000);
    const GreyImage depth = road_->Render(frame, false).left_depth;
    std::vector<double> errors;
    for (int i = 0; i < scan.cols(); ++i) {
      const Vec3 h = velo_to_image * Vec4(scan(0, i), scan(1, i), scan(2, i), 1.0);
      if (h.z() <= 0.5) continue;
      const double u = h.x() / h.z(), v = h.y() / h.z();
      const float z = SmoothDepthAt(depth, u, v);
      if (z <= 0) continue;
      errors.push_back(std::abs(h.z() - z) / z);
    }
    ASSERT_GT(errors.size(), 1000u);
    EXPECT_LT(Quantile(errors, 0.5), 1e-3);
    EXPECT_LT(Quantile(errors, 0.95), 1e-2);
  }
}

TEST_F(SynthSequences, VelodyneGroundTruthMapsMatchTheRenderedDepth) {
  // The benchmark's ground truth (velodyne x at pixel round(u) - 1) against the renderer's exact
  // depth: the map's pixel (x, y) holds a point seen near (x + 1, y + 1), and velodyne x is the
  // camera depth up to the sensors' forward offset and the small rotation between them.
  TempDir dir;
  const LayoutWriter writer(*road_, dir.path());
  writer.WriteSequenceFiles();
  // The calibration as a reader of the written files sees it.
  const KittiRawCalibration calib =
      KittiRawCalibration::Read(fs::path(writer.DatasetFolder()).parent_path().string());
  const double forward_offset = calib.RectCamFromVelo(2).translation().z();
  for (const size_t frame : {size_t{0}, size_t{6}}) {
    const GreyImage truth = road_->Render(frame, false).left_depth;
    const GreyImage map = VelodyneDepthMap(writer.Scan(frame), calib, 2);
    ASSERT_EQ(map.width(), truth.width());
    ASSERT_EQ(map.height(), truth.height());
    std::vector<double> at_shift, unshifted;
    for (int y = 1; y + 2 < map.height(); ++y) {
      for (int x = 1; x + 2 < map.width(); ++x) {
        const float d = map.at(x, y);
        if (d <= 0) continue;
        const float z = SmoothDepthAt(truth, x + 1, y + 1), z0 = SmoothDepthAt(truth, x, y);
        if (z <= 0 || z0 <= 0) continue;
        at_shift.push_back(std::abs(d + forward_offset - z) / z);
        unshifted.push_back(std::abs(d + forward_offset - z0) / z0);
      }
    }
    ASSERT_GT(at_shift.size(), 1000u);
    const double median = Quantile(at_shift, 0.5);
    EXPECT_LT(median, 5e-3);
    EXPECT_LT(Quantile(at_shift, 0.9), 2e-2);
    // Without the -1 the maps would be a pixel off: measurably worse.
    EXPECT_GT(Quantile(unshifted, 0.5), 3 * median);
  }
}

// ---------------------------------------------------------------- layouts

void WriteAll(const SyntheticSequence& seq, const LayoutWriter& writer) {
  writer.WriteSequenceFiles();
  for (size_t i = 0; i < seq.NumFrames(); ++i) writer.WriteFrame(seq.Render(i));
}

void ExpectPosesMatch(const Trajectory& read, const Trajectory& expected, double tolerance) {
  ASSERT_EQ(read.size(), expected.size());
  const SE3 read_first_inv = read.front().world_from_cam.inverse();
  for (size_t i = 0; i < read.size(); ++i) {
    EXPECT_NEAR(read[i].timestamp, expected[i].timestamp, 1e-6);
    const SE3 rel = read_first_inv * read[i].world_from_cam;
    EXPECT_MATRIX_NEAR(rel.matrix(), expected[i].world_from_cam.matrix(), tolerance) << "frame " << i;
  }
}

TEST(SynthLayouts, SplitEntriesOfAKittiRawRenderGiveItsVelodyneGroundTruth) {
  SynthOptions o = SmallOptions(SynthScene::kRoad);
  o.frames = 4;
  o.layout = DatasetLayout::kKittiRaw;
  const SyntheticSequence seq(o, 11);
  TempDir dir;
  const LayoutWriter writer(seq, dir.path());
  WriteAll(seq, writer);
  const std::vector<SplitEntry> entries = ReadSplitFile(writer.SplitsFolder() + "/test_files.txt");
  ASSERT_FALSE(entries.empty());
  std::map<std::string, KittiRawCalibration> calibrations;
  for (const SplitEntry& e : entries) {
    SCOPED_TRACE(e.folder + " " + std::to_string(e.frame));
    const GreyImage map = SplitEntryGroundTruth(dir.path(), e, &calibrations);
    const SyntheticFrame f = seq.Render(static_cast<size_t>(e.frame), false);
    const GreyImage& truth = e.side == Side::kLeft ? f.left_depth : f.right_depth;
    ASSERT_EQ(map.width(), truth.width());
    std::vector<double> errors;
    for (int y = 1; y + 2 < map.height(); ++y) {
      for (int x = 1; x + 2 < map.width(); ++x) {
        const float z = SmoothDepthAt(truth, x + 1, y + 1);
        if (map.at(x, y) > 0 && z > 0) errors.push_back(std::abs(map.at(x, y) - 0.27 - z) / z);
      }
    }
    ASSERT_GT(errors.size(), 500u);
    EXPECT_LT(Quantile(errors, 0.5), 5e-3);
  }
  EXPECT_EQ(calibrations.size(), 1u);  // One date folder, read once.
  // A listed frame without its scan is an error naming the entry and the file.
  SplitEntry missing = entries.front();
  missing.frame = 999;
  try {
    SplitEntryGroundTruth(dir.path(), missing, &calibrations);
    FAIL() << "expected IoError";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("0000000999.bin"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(missing.folder + " 999 "), std::string::npos) << e.what();
  }
}

TEST(SynthLayouts, ReadersLoadEveryLayout) {
  for (const DatasetLayout layout_value : {DatasetLayout::kKittiRaw, DatasetLayout::kKittiOdometry, DatasetLayout::kEuroc}) {
    const std::string layout = EnumName(layout_value);
    SCOPED_TRACE(layout);
    SynthOptions o = SmallOptions(layout == "euroc" ? SynthScene::kRoom : SynthScene::kRoad);
    o.frames = 4;
    o.width = 96, o.height = 64;
    o.layout = layout_value;
    o.phenomena = Phenomena::Preset("mild");
    const SyntheticSequence seq(o, 11);
    TempDir dir;
    const LayoutWriter writer(seq, dir.path());
    WriteAll(seq, writer);
    const std::unique_ptr<StereoDataset> data = OpenDataset(writer.DatasetFolder());
    ASSERT_EQ(data->layout(), layout);
    ASSERT_EQ(data->NumFrames(), 4u);
    EXPECT_NEAR(data->Rig().baseline(), seq.rig().baseline(), 1e-9);
    EXPECT_NEAR(data->Rig().left().fx(), seq.rig().left().fx(), 1e-6);
    EXPECT_NEAR(data->Rig().left().cy(), seq.rig().left().cy(), 1e-6);
    const SyntheticFrame f = seq.Render(2);
    if (layout == "euroc") {
      EXPECT_EQ(data->ReadGrey(2, Side::kRight), f.right_grey);
    } else {
      const RgbImage read = data->ReadRgb(2, Side::kRight);
      ASSERT_EQ(read.width(), f.right_rgb.width());
      for (int i = 0; i < read.width() * read.height() * 3; ++i) {
        ASSERT_EQ(std::lround(255 * read.data()[i]), std::lround(255 * f.right_rgb.data()[i])) << i;
      }
    }
    const std::optional<SyntheticGroundTruth> gt = OpenSyntheticGroundTruth(*data);
    ASSERT_TRUE(gt.has_value());
    EXPECT_EQ(gt->ReadDepth(2, Side::kLeft), f.left_depth);
    EXPECT_EQ(gt->ReadDepth(2, Side::kRight), f.right_depth);
    EXPECT_NEAR(gt->exposures()[2].right_gain, f.exposure.right_gain, 1e-7);
    for (size_t i = 0; i < 4; ++i) EXPECT_NEAR(data->Timestamp(i), writer.Timestamp(i), 1e-6);
    ExpectPosesMatch(*data->GroundTruth(), writer.LeftPoses(), 1e-9);

    // Without the synthetic folder, the layout's own ground truth (odometry poses, EuRoC state
    // estimate through T_BS) gives the same left-camera motion.
    fs::remove_all(writer.GroundTruthFolder());
    const std::unique_ptr<StereoDataset> plain = OpenDataset(writer.DatasetFolder());
    if (layout == "kitti-raw") {
      EXPECT_FALSE(plain->GroundTruth().has_value());
      auto& drive = dynamic_cast<KittiRawDrive&>(*plain);
      EXPECT_TRUE(drive.HasVelodyne(3));
      EXPECT_GT(ReadVelodyneScan(drive.VelodynePath(3)).cols(), 1000);
      for (const char* split : {"train_files.txt", "val_files.txt", "test_files.txt"}) {
        for (const SplitEntry& e : ReadSplitFile((fs::path(writer.SplitsFolder()) / split).string())) {
          EXPECT_TRUE(fs::is_directory(fs::path(dir.path()) / e.folder)) << e.folder;
          EXPECT_GE(e.frame, 1);
          EXPECT_LE(e.frame, 2);
        }
      }
    } else {
      ExpectPosesMatch(*plain->GroundTruth(), writer.LeftPoses(), 1e-6);
    }
  }
}

TEST(SynthOptions, BadOptionsAreClearErrors) {
  EXPECT_THROW_WITH(ResolveOptions<SynthOptions>("", {"scene=\"forest\""}), ConfigError, "road|room");
  SynthOptions o;
  o.frames = 0;
  EXPECT_THROW_WITH(o.Check(""), ConfigError, "frames");
  o = SynthOptions();
  o.baseline = -0.5;
  EXPECT_THROW_WITH(o.Check(""), ConfigError, "baseline");
  o = SynthOptions();
  o.scene = SynthScene::kRoad;
  o.variant = SceneVariant::kDifficult;
  EXPECT_THROW_WITH(o.Check(""), ConfigError, "variant");
  o = SynthOptions();
  o.phenomena.exposure = 2;
  EXPECT_THROW_WITH(o.Check(""), ConfigError, "phenomena.exposure");
  o = SynthOptions();
  o.speed_min = 20;
  EXPECT_THROW_WITH(o.Check(""), ConfigError, "speed_min");
  EXPECT_THROW_WITH(Phenomena::Preset("wild"), ConfigError, "none|mild|strong");
}

}  // namespace
}  // namespace d3vo
