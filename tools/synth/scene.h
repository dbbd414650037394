// The renderer's world: analytic primitives with materials, moving bodies, a sky and a light,
// and a coarse grid that finds the primitives near a point.
//
// Frames: the scene frame is right-handed with z up (ground at z = 0 for the road). Cameras use
// the project's convention (x right, y down, z forward); see sequence.h for how they are placed.
#pragma once

#include <functional>
#include <unordered_map>
#include <vector>

#include "common/lie.h"
#include "tools/synth/texture.h"

namespace d3vo {

struct Material {
  int texture = 0;               // Index into Scene::textures.
  double texel_size = 0.01;      // Metres per texel.
  Rgb tint{1, 1, 1};             // Multiplied onto the texture.
  float variation = 0.0f;        // Strength of the scene's large-scale brightness variation (0..1).
  float specular = 0.0f;         // Blinn-Phong highlight strength (view dependent; 0 = Lambertian).
  float shininess = 40.0f;       // Blinn-Phong exponent.
  float mirror = 0.0f;           // Share of the radiance reflected like a mirror (view dependent).
  float emission = 0.0f;         // Radiance added regardless of light, in units of the light's intensity.
  bool lane_marks = false;       // Road surface: paint lane marks from (u = arc length, v = lateral offset).
  double road_half_width = 4.0;  // Lateral offset of the edge lines (with lane_marks).
};

enum class Shape {
  kQuad,      // Local x in [0, size.x], y in [0, size.y], z = 0; two-sided.
  kRing,      // Flat annulus sector: radius in [size.x, size.y], angle in [angle0, angle1], z = 0.
  kBox,       // Centred, half extents size; outward faces.
  kCylinder,  // Open side surface about local z: radius size.x, z in [0, size.y], angle sector; two-sided.
  kSphere,    // Centred, radius size.x.
};

struct Primitive {
  Shape shape = Shape::kQuad;
  Mat3 rotation = Mat3::Identity();  // parent_from_local (parent: the scene, or the primitive's body).
  Vec3 origin = Vec3::Zero();
  Vec3 size = Vec3::Ones();
  double angle0 = 0.0, angle1 = 6.283185307179586;  // Sector (ring, cylinder); angle of atan2(y, x).
  int material = 0;
  int body = -1;  // Index into Scene::bodies for moving objects, -1 for static ones.
  // Texture coordinates in metres: (u, v) = (u_offset + u_sign * along, v_offset + v_sign * across), where
  // along/across are the shape's natural surface coordinates (x, y for quads; arc length at radius
  // size.z and radius - size.z for rings; arc length and height for cylinders).
  double u_offset = 0.0, v_offset = 0.0, u_sign = 1.0, v_sign = 1.0;

  // Axis-aligned bounds in the parent frame (ComputeBounds()).
  Vec3 box_min = Vec3::Zero(), box_max = Vec3::Zero();
  void ComputeBounds();
};

// A ray hit, in the primitive's local frame.
struct Hit {
  double t = 0.0;
  Vec3 local = Vec3::Zero();
};

// Ray o + t d (local frame, d need not be unit) against the primitive for t in (t_min, t_max).
bool Intersect(const Primitive& p, const Vec3& o, const Vec3& d, double t_min, double t_max, Hit* hit);
// Local unit normal (outward / +z) and texture coordinates (metres) at a local hit point.
void SurfaceAt(const Primitive& p, const Vec3& local, Vec3* normal, double* u, double* v);

struct Sky {
  Rgb horizon{0.86f, 0.90f, 0.95f};
  Rgb zenith{0.45f, 0.62f, 0.86f};
  float brightness = 1.0f;  // Multiplies the light's intensity.
  int cloud_texture = -1;   // Index into Scene::textures; -1: no clouds.
  float cloud_cover = 0.5f;
};

struct Scene {
  std::vector<Texture> textures;
  int variation_texture = -1;
  std::vector<Material> materials;
  std::vector<Primitive> primitives;
  // world_from_body(t) of each moving body.
  std::vector<std::function<SE3(double)>> bodies;
  Vec3 light_direction = Vec3(0.3, -0.4, 0.866);  // Unit vector towards a distant light.
  float light_intensity = 200.0f;                 // Radiance of a white surface facing the light.
  float ambient = 0.35f;                          // Share of light reaching surfaces facing away.
  bool has_sky = true;
  Sky sky;

  int AddTexture(Texture texture);
  int AddMaterial(const Material& material);
  // Adds a primitive (computing its bounds) and returns its index.
  int Add(Primitive primitive);

  // Builds the spatial index of static primitives; call after the last Add().
  void BuildIndex(double cell_size = 16.0);
  // The primitives of the scene at time t whose bounds come within `radius` of `centre` (moving
  // bodies posed at t), in world coordinates.
  std::vector<Primitive> PosedNear(const Vec3& centre, double radius, double t) const;

 private:
  double cell_size_ = 16.0;
  std::unordered_map<long long, std::vector<int>> cells_;
  std::vector<int> unbounded_;  // Static primitives too large for the grid.
  std::vector<int> moving_;
  long long CellKey(long long ix, long long iy) const { return ix * 1000003LL + iy; }
};

}  // namespace d3vo
