// Ray casting of a Scene: radiance and exact z-depth images of pinhole views, and range scans
// (the velodyne). Primitives are culled by their projected bounds, so each pixel only tests the
// primitives that can cover it; textures are mip-mapped against aliasing.
#pragma once

#include <functional>
#include <vector>

#include "common/camera.h"
#include "common/dataset.h"
#include "common/image.h"
#include "tools/synth/scene.h"

namespace d3vo {

// The primitives of one instant in world coordinates, with a bounding-volume hierarchy for rays
// that do not start at a camera (mirror reflections).
class PosedScene {
 public:
  PosedScene() = default;
  // `traceable`: which primitives the hierarchy (and so Trace) includes; all when empty.
  explicit PosedScene(std::vector<Primitive> primitives, const std::function<bool(const Primitive&)>& traceable = {});

  size_t size() const { return primitives_.size(); }
  const Primitive& operator[](size_t i) const { return primitives_[i]; }
  const Primitive* data() const { return primitives_.data(); }
  std::vector<Primitive>::const_iterator begin() const { return primitives_.begin(); }
  std::vector<Primitive>::const_iterator end() const { return primitives_.end(); }

  // Nearest hit along origin + t * ray, t in (t_min, t_max), among the traceable primitives.
  bool Trace(const Vec3& origin, const Vec3& ray, double t_min, double t_max, int* index, Hit* hit) const;

 private:
  struct Node {
    Vec3 lo, hi;
    int first = 0, count = 0;   // Leaf: primitives order_[first, first + count).
    int left = -1, right = -1;  // Inner node children.
  };
  int Build(int first, int count);
  std::vector<Primitive> primitives_;
  std::vector<int> order_;
  std::vector<Node> nodes_;
};

class Renderer {
 public:
  // Surfaces farther than `max_depth` metres are not drawn (sky shows instead).
  explicit Renderer(const Scene& scene, double max_depth = 150.0) : scene_(scene), max_depth_(max_depth) {
    for (const Material& m : scene.materials) inv_texel_.push_back(1.0 / m.texel_size);
  }

  double max_depth() const { return max_depth_; }
  // Four sub-pixel rays on geometric edges (on by default); off gives one ray per pixel.
  void set_edge_antialiasing(bool on) { edge_antialiasing_ = on; }
  // The scene posed at time t around `centre` (shared by all views of that instant).
  PosedScene Pose(const Vec3& centre, double t) const;

  // Radiance (intensity units, not clamped: light sources and bright sky may exceed 255) and
  // z-depth in metres (0 where no surface: sky) of the view, and the surface flags of each pixel's
  // centre ray (kMirrorFlag | kSpecularFlag | kMovingFlag; 0: none or sky). Any output may be null.
  void Render(const PosedScene& posed, const PinholeCamera& camera, const SE3& world_from_cam, RgbImage* radiance,
              GreyImage* depth, GreyImage* flags = nullptr) const;

  // Ranges (0: no return within max_range) and surface albedo luma of rays from `origin` along
  // unit `directions` (world frame).
  void CastRays(const PosedScene& posed, const Vec3& origin, const std::vector<Vec3>& directions, double max_range,
                std::vector<float>* range, std::vector<float>* albedo) const;

  struct Shading {
    Rgb radiance;
    float albedo_luma = 0.0f;
  };
  // Radiance leaving `prim` at local hit `local` towards the viewer along `ray` (world, any
  // length), for a surface footprint of `footprint` metres per pixel.
  Shading Shade(const PosedScene& posed, const Primitive& prim, const Vec3& local, const Vec3& ray, double footprint,
                bool allow_reflection) const;
  // Radiance of the sky along world direction `ray` (pixel angle `pixel_angle` radians).
  Rgb SkyRadiance(const Vec3& ray, double pixel_angle) const;

 private:
  const Scene& scene_;
  double max_depth_;
  std::vector<double> inv_texel_;  // Per material: texels per metre.
  bool edge_antialiasing_ = true;
};

}  // namespace d3vo
