#include "tools/synth/scene.h"

#include <algorithm>
#include <cmath>

#include "common/error.h"
#include "tools/synth/intersect.h"

namespace d3vo {
namespace {

constexpr double kTwoPi = kSceneTwoPi;

}  // namespace

void Primitive::ComputeBounds() {
  Vec3 lo, hi;
  // Local bounds of a sector between radii r0 and r1: its end points and the axis crossings inside it.
  const auto sector_bounds = [&](double r0, double r1, double z1) {
    lo = Vec3(1e300, 1e300, 0), hi = Vec3(-1e300, -1e300, z1);
    const auto include = [&](double angle) {
      for (const double r : {r0, r1}) {
        const Vec2 q(r * std::cos(angle), r * std::sin(angle));
        lo.x() = std::min(lo.x(), q.x()), lo.y() = std::min(lo.y(), q.y());
        hi.x() = std::max(hi.x(), q.x()), hi.y() = std::max(hi.y(), q.y());
      }
    };
    include(angle0);
    include(angle1);
    for (double a = std::ceil(angle0 / (kTwoPi / 4)) * (kTwoPi / 4); a < angle1; a += kTwoPi / 4) include(a);
  };
  switch (shape) {
    case Shape::kQuad:
      lo = Vec3::Zero(), hi = Vec3(size.x(), size.y(), 0);
      break;
    case Shape::kRing:
      sector_bounds(size.x(), size.y(), 0.0);
      break;
    case Shape::kBox:
      lo = -size, hi = size;
      break;
    case Shape::kCylinder:
      sector_bounds(size.x(), size.x(), size.y());
      break;
    case Shape::kSphere:
      lo = Vec3::Constant(-size.x()), hi = Vec3::Constant(size.x());
      break;
  }
  box_min = Vec3::Constant(1e300);
  box_max = Vec3::Constant(-1e300);
  for (int i = 0; i < 8; ++i) {
    const Vec3 corner((i & 1) ? hi.x() : lo.x(), (i & 2) ? hi.y() : lo.y(), (i & 4) ? hi.z() : lo.z());
    const Vec3 w = rotation * corner + origin;
    box_min = box_min.cwiseMin(w);
    box_max = box_max.cwiseMax(w);
  }
}

bool Intersect(const Primitive& p, const Vec3& o, const Vec3& d, double t_min, double t_max, Hit* hit) {
  switch (p.shape) {
    case Shape::kQuad:
      return IntersectShape<Shape::kQuad>(p, o, d, t_min, t_max, hit);
    case Shape::kRing:
      return IntersectShape<Shape::kRing>(p, o, d, t_min, t_max, hit);
    case Shape::kBox:
      return IntersectShape<Shape::kBox>(p, o, d, t_min, t_max, hit);
    case Shape::kCylinder:
      return IntersectShape<Shape::kCylinder>(p, o, d, t_min, t_max, hit);
    case Shape::kSphere:
      return IntersectShape<Shape::kSphere>(p, o, d, t_min, t_max, hit);
  }
  return false;
}

void SurfaceAt(const Primitive& p, const Vec3& q, Vec3* normal, double* u, double* v) {
  double along = 0, across = 0;
  switch (p.shape) {
    case Shape::kQuad:
      *normal = Vec3::UnitZ();
      along = q.x(), across = q.y();
      break;
    case Shape::kRing: {
      *normal = Vec3::UnitZ();
      const double r = std::hypot(q.x(), q.y());
      along = p.size.z() * (AngleFrom(q.y(), q.x(), p.angle0) - p.angle0);
      across = r - p.size.z();
      break;
    }
    case Shape::kBox: {
      const Vec3 rel = q.cwiseQuotient(p.size).cwiseAbs();
      int axis = 0;
      if (rel.y() > rel[axis]) axis = 1;
      if (rel.z() > rel[axis]) axis = 2;
      *normal = Vec3::Zero();
      (*normal)[axis] = q[axis] > 0 ? 1.0 : -1.0;
      // Faces are unwrapped so that textures continue around vertical edges.
      const Vec3 c = q + p.size;
      if (axis == 0) along = (q.x() > 0 ? c.y() : -c.y()), across = c.z();
      if (axis == 1) along = (q.y() > 0 ? -c.x() : c.x()), across = c.z();
      if (axis == 2) along = c.x(), across = c.y();
      break;
    }
    case Shape::kCylinder:
      *normal = Vec3(q.x(), q.y(), 0) / p.size.x();
      along = p.size.x() * AngleFrom(q.y(), q.x(), p.angle0);
      across = q.z();
      break;
    case Shape::kSphere: {
      *normal = q / p.size.x();
      along = p.size.x() * std::atan2(q.y(), q.x());
      across = p.size.x() * std::asin(std::clamp(q.z() / p.size.x(), -1.0, 1.0));
      break;
    }
  }
  *u = p.u_offset + p.u_sign * along;
  *v = p.v_offset + p.v_sign * across;
}

int Scene::AddTexture(Texture texture) {
  textures.push_back(std::move(texture));
  return static_cast<int>(textures.size()) - 1;
}

int Scene::AddMaterial(const Material& material) {
  D3VO_CHECK(material.texture >= 0 && material.texture < static_cast<int>(textures.size()),
             "material texture " << material.texture << " of " << textures.size());
  materials.push_back(material);
  return static_cast<int>(materials.size()) - 1;
}

int Scene::Add(Primitive primitive) {
  D3VO_CHECK(primitive.material >= 0 && primitive.material < static_cast<int>(materials.size()),
             "primitive material " << primitive.material << " of " << materials.size());
  D3VO_CHECK(primitive.body < static_cast<int>(bodies.size()), "primitive body " << primitive.body);
  primitive.ComputeBounds();
  primitives.push_back(primitive);
  return static_cast<int>(primitives.size()) - 1;
}

void Scene::BuildIndex(double cell_size) {
  cell_size_ = cell_size;
  cells_.clear();
  unbounded_.clear();
  moving_.clear();
  for (int i = 0; i < static_cast<int>(primitives.size()); ++i) {
    const Primitive& p = primitives[i];
    if (p.body >= 0) {
      moving_.push_back(i);
      continue;
    }
    const long long x0 = static_cast<long long>(std::floor(p.box_min.x() / cell_size));
    const long long x1 = static_cast<long long>(std::floor(p.box_max.x() / cell_size));
    const long long y0 = static_cast<long long>(std::floor(p.box_min.y() / cell_size));
    const long long y1 = static_cast<long long>(std::floor(p.box_max.y() / cell_size));
    if ((x1 - x0 + 1) * (y1 - y0 + 1) > 64) {
      unbounded_.push_back(i);
      continue;
    }
    for (long long ix = x0; ix <= x1; ++ix)
      for (long long iy = y0; iy <= y1; ++iy) cells_[CellKey(ix, iy)].push_back(i);
  }
}

std::vector<Primitive> Scene::PosedNear(const Vec3& centre, double radius, double t) const {
  std::vector<int> ids = unbounded_;
  const long long x0 = static_cast<long long>(std::floor((centre.x() - radius) / cell_size_));
  const long long x1 = static_cast<long long>(std::floor((centre.x() + radius) / cell_size_));
  const long long y0 = static_cast<long long>(std::floor((centre.y() - radius) / cell_size_));
  const long long y1 = static_cast<long long>(std::floor((centre.y() + radius) / cell_size_));
  for (long long ix = x0; ix <= x1; ++ix) {
    for (long long iy = y0; iy <= y1; ++iy) {
      const auto it = cells_.find(CellKey(ix, iy));
      if (it != cells_.end()) ids.insert(ids.end(), it->second.begin(), it->second.end());
    }
  }
  std::sort(ids.begin(), ids.end());
  ids.erase(std::unique(ids.begin(), ids.end()), ids.end());
  std::vector<Primitive> out;
  out.reserve(ids.size() + moving_.size());
  const auto near = [&](const Primitive& p) {
    const Vec3 closest = centre.cwiseMax(p.box_min).cwiseMin(p.box_max);
    return (closest - centre).squaredNorm() <= radius * radius;
  };
  for (int id : ids) {
    if (near(primitives[id])) out.push_back(primitives[id]);
  }
  std::vector<SE3> posed(bodies.size());
  std::vector<bool> done(bodies.size(), false);
  for (int id : moving_) {
    Primitive p = primitives[id];
    if (!done[p.body]) posed[p.body] = bodies[p.body](t), done[p.body] = true;
    const SE3& world_from_body = posed[p.body];
    const Mat3 r = world_from_body.rotation().matrix();
    p.rotation = r * p.rotation;
    p.origin = r * p.origin + world_from_body.translation();
    // Posed: world coordinates; `body` still names the moving body (the renderer flags its pixels).
    p.ComputeBounds();
    if (near(p)) out.push_back(p);
  }
  return out;
}

}  // namespace d3vo
