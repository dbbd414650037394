#include "tools/synth/renderer.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "tools/synth/intersect.h"

namespace d3vo {
namespace {

constexpr double kNear = 0.05;
// Mirrors reflect the scene within this distance and the sky beyond it.
constexpr double kReflectionRange = 40.0;

struct PixelBox {
  int x0 = 0, y0 = 0, x1 = -1, y1 = -1;  // Inclusive; empty when x1 < x0.
  bool empty() const { return x1 < x0 || y1 < y0; }
};

// Conservative bounds of the projection of the primitive's world box (near-plane clipped).
PixelBox ProjectedBox(const Primitive& p, const Mat3& cam_from_world_r, const Vec3& cam_from_world_t,
                      const PinholeCamera& camera, int width, int height) {
  Vec3 corners[8];
  int in_front = 0;
  for (int i = 0; i < 8; ++i) {
    const Vec3 w((i & 1) ? p.box_max.x() : p.box_min.x(), (i & 2) ? p.box_max.y() : p.box_min.y(),
                 (i & 4) ? p.box_max.z() : p.box_min.z());
    corners[i] = cam_from_world_r * w + cam_from_world_t;
    if (corners[i].z() > kNear) ++in_front;
  }
  PixelBox box;
  if (in_front == 0) return box;
  double u0 = 1e300, v0 = 1e300, u1 = -1e300, v1 = -1e300;
  const auto include = [&](const Vec3& c) {
    const double u = camera.fx() * c.x() / c.z() + camera.cx(), v = camera.fy() * c.y() / c.z() + camera.cy();
    u0 = std::min(u0, u), u1 = std::max(u1, u), v0 = std::min(v0, v), v1 = std::max(v1, v);
  };
  for (int i = 0; i < 8; ++i) {
    if (corners[i].z() > kNear) include(corners[i]);
    if (in_front == 8) continue;
    for (int bit = 1; bit < 8; bit <<= 1) {  // Edges to corners differing in one coordinate.
      const int j = i ^ bit;
      if (j < i) continue;
      const Vec3 &a = corners[i], &b = corners[j];
      if ((a.z() > kNear) == (b.z() > kNear)) continue;
      const double s = (kNear - a.z()) / (b.z() - a.z());
      include(a + s * (b - a));
    }
  }
  const double limit = 1e7;
  box.x0 = static_cast<int>(std::floor(std::clamp(u0, -limit, limit))) - 1;
  box.x1 = static_cast<int>(std::ceil(std::clamp(u1, -limit, limit))) + 1;
  box.y0 = static_cast<int>(std::floor(std::clamp(v0, -limit, limit))) - 1;
  box.y1 = static_cast<int>(std::ceil(std::clamp(v1, -limit, limit))) + 1;
  box.x0 = std::max(box.x0, 0), box.y0 = std::max(box.y0, 0);
  box.x1 = std::min(box.x1, width - 1), box.y1 = std::min(box.y1, height - 1);
  return box;
}

// Share of the footprint [x - w/2, x + w/2] that lies in [lo, hi].
double Coverage(double x, double w, double lo, double hi) {
  const double a = std::max(lo, x - 0.5 * w), b = std::min(hi, x + 0.5 * w);
  return std::clamp((b - a) / w, 0.0, 1.0);
}

double LaneMarkCoverage(double s, double d, double footprint, double half_width) {
  const double w = std::max(footprint, 1e-3);
  // Dashed centre line: 3 m of paint every 9 m, 12 cm wide.
  const double period = 9.0, dash = 3.0;
  const double phase = s - period * FloorFast(s / period);
  const double along = std::max(Coverage(phase, w, 0.0, dash), Coverage(phase, w, period, period + dash));
  double c = along * Coverage(d, w, -0.06, 0.06);
  // Solid edge lines, 15 cm wide, 25 cm inside the road's edge.
  const double edge = half_width - 0.25;
  c = std::max(c, Coverage(d, w, edge - 0.075, edge + 0.075));
  c = std::max(c, Coverage(d, w, -edge - 0.075, -edge + 0.075));
  return c;
}

struct DepthBuffers {
  std::vector<double> zbuffer;  // Nearest z-depth so far (max_depth where nothing).
  std::vector<int> owner;       // Index of the nearest primitive, -1 where none.
  std::vector<Vec3> local;      // Local hit point of the nearest primitive.
};

template <Shape S>
void DepthTest(const Primitive& p, int index, const PixelBox& box, const Mat3& m, const Vec3& o, int width,
               DepthBuffers* buffers) {
  for (int y = box.y0; y <= box.y1; ++y) {
    Vec3 d = m.col(0) * box.x0 + m.col(1) * y + m.col(2);
    const size_t row = static_cast<size_t>(y) * width;
    for (int x = box.x0; x <= box.x1; ++x, d += m.col(0)) {
      const size_t k = row + x;
      Hit hit;
      if (IntersectShape<S>(p, o, d, kNear, buffers->zbuffer[k], &hit)) {
        buffers->zbuffer[k] = hit.t;
        buffers->owner[k] = index;
        buffers->local[k] = hit.local;
      }
    }
  }
}

// Parent-frame ray into the primitive's local frame.
inline void ToLocal(const Primitive& p, const Vec3& o, const Vec3& d, Vec3* lo, Vec3* ld) {
  *lo = p.rotation.transpose() * (o - p.origin);
  *ld = p.rotation.transpose() * d;
}

}  // namespace

PosedScene::PosedScene(std::vector<Primitive> primitives, const std::function<bool(const Primitive&)>& traceable)
    : primitives_(std::move(primitives)) {
  for (size_t i = 0; i < primitives_.size(); ++i) {
    if (!traceable || traceable(primitives_[i])) order_.push_back(static_cast<int>(i));
  }
  nodes_.reserve(2 * order_.size() + 1);
  if (!order_.empty()) Build(0, static_cast<int>(order_.size()));
}

int PosedScene::Build(int first, int count) {
  const int index = static_cast<int>(nodes_.size());
  nodes_.emplace_back();
  Vec3 lo = Vec3::Constant(1e300), hi = Vec3::Constant(-1e300), clo = lo, chi = hi;
  for (int k = first; k < first + count; ++k) {
    const Primitive& p = primitives_[order_[k]];
    lo = lo.cwiseMin(p.box_min), hi = hi.cwiseMax(p.box_max);
    const Vec3 c = 0.5 * (p.box_min + p.box_max);
    clo = clo.cwiseMin(c), chi = chi.cwiseMax(c);
  }
  nodes_[index].lo = lo, nodes_[index].hi = hi;
  int axis = 0;
  const Vec3 extent = chi - clo;
  if (extent.y() > extent[axis]) axis = 1;
  if (extent.z() > extent[axis]) axis = 2;
  if (count <= 4 || extent[axis] <= 0) {
    nodes_[index].first = first, nodes_[index].count = count;
    return index;
  }
  // Median split on the widest axis of the centres.
  const int half = count / 2;
  std::nth_element(order_.begin() + first, order_.begin() + first + half, order_.begin() + first + count,
                   [&](int a, int b) {
                     return primitives_[a].box_min[axis] + primitives_[a].box_max[axis] <
                            primitives_[b].box_min[axis] + primitives_[b].box_max[axis];
                   });
  const int left = Build(first, half);
  const int right = Build(first + half, count - half);
  nodes_[index].left = left, nodes_[index].right = right;
  return index;
}

bool PosedScene::Trace(const Vec3& origin, const Vec3& ray, double t_min, double t_max, int* index, Hit* hit) const {
  *index = -1;
  if (nodes_.empty()) return false;
  const Vec3 inv(1.0 / ray.x(), 1.0 / ray.y(), 1.0 / ray.z());
  const auto box_entry = [&](const Node& n, double limit) {
    double t0 = t_min, t1 = limit;
    for (int a = 0; a < 3; ++a) {
      double ta = (n.lo[a] - origin[a]) * inv[a], tb = (n.hi[a] - origin[a]) * inv[a];
      if (ta > tb) std::swap(ta, tb);
      t0 = std::max(t0, ta), t1 = std::min(t1, tb);
    }
    return t0 <= t1 ? t0 : -1.0;
  };
  double best = t_max;
  int stack[64];
  int top = 0;
  stack[top++] = 0;
  while (top > 0) {
    const Node& n = nodes_[stack[--top]];
    if (box_entry(n, best) < 0) continue;
    if (n.left < 0) {
      for (int k = n.first; k < n.first + n.count; ++k) {
        const Primitive& p = primitives_[order_[k]];
        Vec3 lo, ld;
        ToLocal(p, origin, ray, &lo, &ld);
        Hit h;
        if (Intersect(p, lo, ld, t_min, best, &h)) best = h.t, *hit = h, *index = order_[k];
      }
      continue;
    }
    const double tl = box_entry(nodes_[n.left], best), tr = box_entry(nodes_[n.right], best);
    // Push the farther child first so the nearer one is searched first.
    if (tl >= 0 && tr >= 0) {
      if (tl < tr) {
        stack[top++] = n.right, stack[top++] = n.left;
      } else {
        stack[top++] = n.left, stack[top++] = n.right;
      }
    } else if (tl >= 0) {
      stack[top++] = n.left;
    } else if (tr >= 0) {
      stack[top++] = n.right;
    }
  }
  return *index >= 0;
}

PosedScene Renderer::Pose(const Vec3& centre, double t) const {
  // Reflections need not show other mirrors (windows are most of the primitives of a street).
  return PosedScene(scene_.PosedNear(centre, max_depth_ + 5.0, t),
                    [this](const Primitive& p) { return scene_.materials[p.material].mirror == 0.0f; });
}

Rgb Renderer::SkyRadiance(const Vec3& ray, double pixel_angle) const {
  const Sky& sky = scene_.sky;
  const Vec3 d = ray.normalized();
  const float elevation = static_cast<float>(std::max(d.z(), 0.0));
  Rgb colour = Mix(sky.horizon, sky.zenith, std::sqrt(elevation));
  if (sky.cloud_texture >= 0 && d.z() > 0.03) {
    const Texture& clouds = scene_.textures[sky.cloud_texture];
    const double scale = 40.0;  // Texels per unit of the cloud plane.
    const double u = scale * d.x() / d.z(), v = scale * d.y() / d.z();
    const double footprint = scale * pixel_angle / (d.z() * d.z());
    const float c = clouds
                        .Sample(static_cast<float>(std::fmod(u, 4096.0)), static_cast<float>(std::fmod(v, 4096.0)),
                                static_cast<float>(footprint))
                        .r;
    const float cover = std::clamp((c - (1.0f - sky.cloud_cover)) * 2.5f, 0.0f, 1.0f);
    colour = Mix(colour, Rgb(0.97f, 0.97f, 0.98f), cover);
  }
  return colour * (sky.brightness * scene_.light_intensity);
}

Renderer::Shading Renderer::Shade(const PosedScene& posed, const Primitive& prim, const Vec3& local, const Vec3& ray,
                                  double footprint, bool allow_reflection) const {
  const Material& m = scene_.materials[prim.material];
  Vec3 n_local;
  double u = 0, v = 0;
  SurfaceAt(prim, local, &n_local, &u, &v);
  Vec3 n = prim.rotation * n_local;
  const Vec3 view = ray.normalized();
  double cos_view = n.dot(view);
  if (cos_view > 0) n = -n, cos_view = -cos_view;  // Two-sided: face the viewer.
  const double grazing = std::max(std::sqrt(-cos_view), 0.05);
  const double fp_metres = footprint / grazing;

  // Multiplications by precomputed inverses only: divisions dominate this function otherwise.
  const Texture& texture = scene_.textures[m.texture];
  const double inv_texel = inv_texel_[prim.material];
  const double period = static_cast<double>(texture.size()), inv_period = 1.0 / period;  // Power of two: exact.
  double tu = u * inv_texel, tv = v * inv_texel;
  tu -= period * FloorFast(tu * inv_period);
  tv -= period * FloorFast(tv * inv_period);
  Rgb albedo =
      texture.Sample(static_cast<float>(tu), static_cast<float>(tv), static_cast<float>(fp_metres * inv_texel)) *
      m.tint;
  if (m.variation > 0 && scene_.variation_texture >= 0) {
    const Texture& var = scene_.textures[scene_.variation_texture];
    const double texels_per_metre = 2.0;  // The large-scale variation has 0.5 m texels.
    const double vp = static_cast<double>(var.size()), inv_vp = 1.0 / vp;
    double vu = u * texels_per_metre + 37.0 * prim.material, vv = v * texels_per_metre;
    vu -= vp * FloorFast(vu * inv_vp);
    vv -= vp * FloorFast(vv * inv_vp);
    const float f = var.SampleCoarse(static_cast<float>(vu), static_cast<float>(vv),
                                     static_cast<float>(fp_metres * texels_per_metre))
                        .r;
    albedo = albedo * (1.0f + m.variation * (f - 1.0f));
  }
  if (m.lane_marks) {
    const float c = static_cast<float>(LaneMarkCoverage(u, v, fp_metres, m.road_half_width));
    albedo = Mix(albedo, Rgb(0.85f, 0.85f, 0.82f), c);
  }

  const Vec3& l = scene_.light_direction;
  const float diffuse = static_cast<float>(std::max(0.0, n.dot(l)));
  const float shade = scene_.ambient + (1.0f - scene_.ambient) * diffuse;
  Rgb radiance = albedo * (shade * scene_.light_intensity);
  if (m.emission > 0) radiance += Rgb(m.emission * scene_.light_intensity);
  if (m.specular > 0) {
    const Vec3 h = (l - view).normalized();
    const double nh = std::max(0.0, n.dot(h));
    radiance += Rgb(static_cast<float>(m.specular * std::pow(nh, m.shininess)) * scene_.light_intensity * 1.5f);
  }
  if (m.mirror > 0 && allow_reflection) {
    // One bounce: the world point is recovered from the primitive's frame.
    const Vec3 world = prim.rotation * local + prim.origin;
    const Vec3 reflected = view - 2.0 * view.dot(n) * n;
    int index = -1;
    Hit hit;
    Rgb mirrored;
    if (posed.Trace(world + 1e-3 * n, reflected, 1e-4, kReflectionRange, &index, &hit)) {
      mirrored = Shade(posed, posed[index], hit.local, reflected, footprint + hit.t * 1e-3, false).radiance;
    } else {
      mirrored = scene_.has_sky ? SkyRadiance(reflected, 1e-3) : Rgb(0.0f);
    }
    radiance = Mix(radiance, mirrored, m.mirror);
  }
  return {radiance, albedo.Luma()};
}

void Renderer::Render(const PosedScene& posed, const PinholeCamera& camera, const SE3& world_from_cam,
                      RgbImage* radiance, GreyImage* depth, GreyImage* flags) const {
  const int w = camera.width(), h = camera.height();
  const Mat3 world_from_cam_r = world_from_cam.rotation().matrix();
  const Vec3 origin = world_from_cam.translation();
  const Mat3 cam_from_world_r = world_from_cam_r.transpose();
  const Vec3 cam_from_world_t = -(cam_from_world_r * origin);
  // Camera ray of pixel (x, y) with z = 1: K^-1 (x, y, 1) = A (x, y, 1).
  Mat3 k_inv;
  k_inv << 1.0 / camera.fx(), 0, -camera.cx() / camera.fx(), 0, 1.0 / camera.fy(), -camera.cy() / camera.fy(), 0, 0, 1;

  DepthBuffers buffers;
  buffers.zbuffer.assign(static_cast<size_t>(w) * h, max_depth_);
  buffers.owner.assign(static_cast<size_t>(w) * h, -1);
  buffers.local.resize(static_cast<size_t>(w) * h);
  for (int i = 0; i < static_cast<int>(posed.size()); ++i) {
    const Primitive& p = posed[i];
    const PixelBox box = ProjectedBox(p, cam_from_world_r, cam_from_world_t, camera, w, h);
    if (box.empty()) continue;
    // Local ray of pixel (x, y): M (x, y, 1) with M = R_local_from_world R_world_from_cam K^-1; since
    // the camera ray has z = 1, the ray parameter t is the pixel's z-depth.
    const Mat3 m = p.rotation.transpose() * world_from_cam_r * k_inv;
    const Vec3 o = p.rotation.transpose() * (origin - p.origin);
    switch (p.shape) {
      case Shape::kQuad:
        DepthTest<Shape::kQuad>(p, i, box, m, o, w, &buffers);
        break;
      case Shape::kRing:
        DepthTest<Shape::kRing>(p, i, box, m, o, w, &buffers);
        break;
      case Shape::kBox:
        DepthTest<Shape::kBox>(p, i, box, m, o, w, &buffers);
        break;
      case Shape::kCylinder:
        DepthTest<Shape::kCylinder>(p, i, box, m, o, w, &buffers);
        break;
      case Shape::kSphere:
        DepthTest<Shape::kSphere>(p, i, box, m, o, w, &buffers);
        break;
    }
  }
  const std::vector<double>& zbuffer = buffers.zbuffer;
  const std::vector<int>& owner = buffers.owner;
  const std::vector<Vec3>& local = buffers.local;

  if (depth != nullptr) {
    *depth = GreyImage(w, h);
    for (size_t k = 0; k < zbuffer.size(); ++k)
      depth->data()[k] = owner[k] >= 0 ? static_cast<float>(zbuffer[k]) : 0.0f;
  }
  if (flags != nullptr) {
    *flags = GreyImage(w, h);
    for (size_t k = 0; k < owner.size(); ++k) {
      if (owner[k] < 0) continue;
      const Primitive& p = posed[owner[k]];
      const Material& m = scene_.materials[static_cast<size_t>(p.material)];
      int f = 0;
      if (m.mirror > 0) f |= kMirrorFlag;
      if (m.specular > 0) f |= kSpecularFlag;
      if (p.body >= 0) f |= kMovingFlag;
      flags->data()[k] = static_cast<float>(f);
    }
  }
  if (radiance == nullptr) return;
  *radiance = RgbImage(w, h);
  const double pixel_angle = 1.0 / camera.fx();
  // Pixels whose 4-neighbours see another primitive (or the sky) lie on a geometric edge; there
  // four sub-pixel rays, tested against the primitives seen in the 3x3 neighbourhood, give the
  // edge its partial coverage, as a real camera's pixel area would.
  // Seams between pieces of one surface (same material, continuous depth) are not edges.
  const auto owner_at = [&](int x, int y) { return owner[static_cast<size_t>(y) * w + x]; };
  const auto differs = [&](size_t a, size_t b) {
    if (owner[a] == owner[b]) return false;
    if (owner[a] < 0 || owner[b] < 0) return true;
    if (posed[owner[a]].material != posed[owner[b]].material) return true;
    return std::abs(zbuffer[a] - zbuffer[b]) > 0.02 * std::min(zbuffer[a], zbuffer[b]);
  };
  const auto on_edge = [&](int x, int y) {
    const size_t k = static_cast<size_t>(y) * w + x;
    return (x > 0 && differs(k, k - 1)) || (x + 1 < w && differs(k, k + 1)) || (y > 0 && differs(k, k - w)) ||
           (y + 1 < h && differs(k, k + w));
  };
  const auto shade_ray = [&](int index, const Vec3& local_hit, double depth_z, const Vec3& ray) {
    if (index >= 0)
      return Shade(posed, posed[index], local_hit, ray, depth_z * pixel_angle * ray.norm(), true).radiance;
    return scene_.has_sky ? SkyRadiance(ray, pixel_angle) : Rgb(0.0f);
  };
  static constexpr double kSubPixel[4][2] = {{-0.25, -0.25}, {0.25, -0.25}, {-0.25, 0.25}, {0.25, 0.25}};
  // World ray of pixel (x, y): A (x, y, 1) with A = R_world_from_cam K^-1, stepped along the row.
  const Mat3 pixel_to_ray = world_from_cam_r * k_inv;
  for (int y = 0; y < h; ++y) {
    float* out = radiance->row(y);
    Vec3 row_ray = pixel_to_ray.col(1) * y + pixel_to_ray.col(2);
    for (int x = 0; x < w; ++x, row_ray += pixel_to_ray.col(0)) {
      const size_t k = static_cast<size_t>(y) * w + x;
      Rgb c;
      if (!edge_antialiasing_ || !on_edge(x, y)) {
        c = shade_ray(owner[k], local[k], zbuffer[k], row_ray);
      } else {
        int candidates[9], count = 0;
        for (int dy = -1; dy <= 1; ++dy) {
          for (int dx = -1; dx <= 1; ++dx) {
            if (x + dx < 0 || y + dy < 0 || x + dx >= w || y + dy >= h) continue;
            const int o = owner_at(x + dx, y + dy);
            if (o >= 0 && std::find(candidates, candidates + count, o) == candidates + count) candidates[count++] = o;
          }
        }
        // Coverage per surface from the four sub-rays; each surface is shaded once (at its first
        // sub-ray) and weighted by its share.
        int hit_index[4];
        Hit hit_local[4];
        double hit_t[4];
        Vec3 hit_ray[4];
        for (int s = 0; s < 4; ++s) {
          const Vec3 cam_ray = k_inv * Vec3(x + kSubPixel[s][0], y + kSubPixel[s][1], 1.0);  // z = 1: t is depth.
          hit_ray[s] = world_from_cam_r * cam_ray;
          hit_index[s] = -1;
          hit_t[s] = max_depth_;
          for (int i = 0; i < count; ++i) {
            const Primitive& p = posed[candidates[i]];
            const Vec3 o = p.rotation.transpose() * (origin - p.origin);
            const Vec3 d = p.rotation.transpose() * hit_ray[s];
            Hit hit;
            if (Intersect(p, o, d, kNear, hit_t[s], &hit))
              hit_t[s] = hit.t, hit_index[s] = candidates[i], hit_local[s] = hit;
          }
        }
        bool done[4] = {false, false, false, false};
        for (int s = 0; s < 4; ++s) {
          if (done[s]) continue;
          int share = 0;
          for (int q = s; q < 4; ++q) {
            if (!done[q] && hit_index[q] == hit_index[s]) done[q] = true, ++share;
          }
          c += shade_ray(hit_index[s], hit_local[s].local, hit_t[s], hit_ray[s]) * (0.25f * static_cast<float>(share));
        }
      }
      out[3 * x] = c.r, out[3 * x + 1] = c.g, out[3 * x + 2] = c.b;
    }
  }
}

void Renderer::CastRays(const PosedScene& posed, const Vec3& origin, const std::vector<Vec3>& directions,
                        double max_range, std::vector<float>* range, std::vector<float>* albedo) const {
  range->assign(directions.size(), 0.0f);
  albedo->assign(directions.size(), 0.0f);
  // Rays are binned into the tiles of four 90-degree pinhole views around the world z axis, so that
  // each primitive is tested only against the rays of the tiles its projection covers.
  constexpr int kTile = 8;
  const double f = 128.0;
  const int size = 2 * 128 + 2 * kTile;
  const PinholeCamera view(f, f, size / 2.0, size / 2.0, size, size);
  const int tiles = size / kTile;
  std::vector<double> best(directions.size(), max_range);
  std::vector<int> owner(directions.size(), -1);
  std::vector<Vec3> local(directions.size());
  for (int sector = 0; sector < 4; ++sector) {
    const double yaw = sector * 1.5707963267948966;
    const Vec3 forward(std::cos(yaw), std::sin(yaw), 0), right(std::sin(yaw), -std::cos(yaw), 0), down(0, 0, -1);
    Mat3 cam_from_world_r;
    cam_from_world_r.row(0) = right.transpose();
    cam_from_world_r.row(1) = down.transpose();
    cam_from_world_r.row(2) = forward.transpose();
    const Vec3 cam_from_world_t = -(cam_from_world_r * origin);
    std::vector<std::vector<int>> bins(static_cast<size_t>(tiles) * tiles);
    for (size_t r = 0; r < directions.size(); ++r) {
      const Vec3 c = cam_from_world_r * directions[r];
      if (c.z() <= 0 || std::abs(c.x()) > c.z() || (std::abs(c.x()) == c.z() && c.x() < 0)) continue;
      const double u = f * c.x() / c.z() + view.cx(), v = f * c.y() / c.z() + view.cy();
      const int tx = static_cast<int>(u) / kTile, ty = static_cast<int>(v) / kTile;
      if (tx < 0 || ty < 0 || tx >= tiles || ty >= tiles) continue;  // Steeper than 45 degrees up or down.
      bins[static_cast<size_t>(ty) * tiles + tx].push_back(static_cast<int>(r));
    }
    for (const Primitive& p : posed) {
      const PixelBox box = ProjectedBox(p, cam_from_world_r, cam_from_world_t, view, size, size);
      if (box.empty()) continue;
      Vec3 o, unused;
      ToLocal(p, origin, Vec3::Zero(), &o, &unused);
      const Mat3 rt = p.rotation.transpose();
      for (int ty = box.y0 / kTile; ty <= box.y1 / kTile; ++ty) {
        for (int tx = box.x0 / kTile; tx <= box.x1 / kTile; ++tx) {
          for (int r : bins[static_cast<size_t>(ty) * tiles + tx]) {
            Hit hit;
            if (Intersect(p, o, rt * directions[r], kNear, best[r], &hit)) {
              best[r] = hit.t;
              owner[r] = static_cast<int>(&p - posed.data());
              local[r] = hit.local;
            }
          }
        }
      }
    }
  }
  for (size_t r = 0; r < directions.size(); ++r) {
    if (owner[r] < 0) continue;
    (*range)[r] = static_cast<float>(best[r]);
    (*albedo)[r] = Shade(posed, posed[owner[r]], local[r], directions[r], best[r] * 0.003, false).albedo_luma;
  }
}

}  // namespace d3vo
