// Ray-primitive intersection, inlined per shape so that the renderer's pixel loops specialise.
#pragma once

#include <algorithm>
#include <cmath>

#include "tools/synth/scene.h"

namespace d3vo {

constexpr double kSceneTwoPi = 6.283185307179586;

// atan2(y, x) mapped into [angle0, angle0 + 2 pi).
inline double AngleFrom(double y, double x, double angle0) {
  double a = std::atan2(y, x);
  while (a < angle0) a += kSceneTwoPi;
  while (a >= angle0 + kSceneTwoPi) a -= kSceneTwoPi;
  return a;
}

inline bool InSector(const Primitive& p, double y, double x) {
  if (p.angle1 - p.angle0 >= kSceneTwoPi - 1e-12) return true;
  return AngleFrom(y, x, p.angle0) <= p.angle1;
}

template <Shape S>
inline bool IntersectShape(const Primitive& p, const Vec3& o, const Vec3& d, double t_min, double t_max, Hit* hit) {
  if constexpr (S == Shape::kQuad || S == Shape::kRing) {
    if (std::abs(d.z()) < 1e-12) return false;
    const double t = -o.z() / d.z();
    if (!(t > t_min && t < t_max)) return false;
    const double x = o.x() + t * d.x(), y = o.y() + t * d.y();
    if constexpr (S == Shape::kQuad) {
      if (x < 0 || y < 0 || x > p.size.x() || y > p.size.y()) return false;
    } else {
      const double r2 = x * x + y * y;
      if (r2 < p.size.x() * p.size.x() || r2 > p.size.y() * p.size.y() || !InSector(p, y, x)) return false;
    }
    hit->t = t;
    hit->local = Vec3(x, y, 0);
    return true;
  } else if constexpr (S == Shape::kBox) {
    double t0 = t_min, t1 = t_max;
    for (int a = 0; a < 3; ++a) {
      if (std::abs(d[a]) < 1e-15) {
        if (std::abs(o[a]) > p.size[a]) return false;
        continue;
      }
      const double inv = 1.0 / d[a];
      double ta = (-p.size[a] - o[a]) * inv, tb = (p.size[a] - o[a]) * inv;
      if (ta > tb) std::swap(ta, tb);
      t0 = std::max(t0, ta);
      t1 = std::min(t1, tb);
      if (t0 > t1) return false;
    }
    if (!(t0 > t_min)) return false;  // Origin inside the box: boxes are seen from outside only.
    hit->t = t0;
    hit->local = o + t0 * d;
    return true;
  } else if constexpr (S == Shape::kCylinder) {
    const double a = d.x() * d.x() + d.y() * d.y();
    if (a < 1e-18) return false;
    const double b = o.x() * d.x() + o.y() * d.y();
    const double c = o.x() * o.x() + o.y() * o.y() - p.size.x() * p.size.x();
    const double disc = b * b - a * c;
    if (disc < 0) return false;
    const double s = std::sqrt(disc);
    for (const double t : {(-b - s) / a, (-b + s) / a}) {
      if (!(t > t_min && t < t_max)) continue;
      const Vec3 q = o + t * d;
      if (q.z() < 0 || q.z() > p.size.y() || !InSector(p, q.y(), q.x())) continue;
      hit->t = t;
      hit->local = q;
      return true;
    }
    return false;
  } else {
    const double a = d.squaredNorm();
    const double b = o.dot(d);
    const double c = o.squaredNorm() - p.size.x() * p.size.x();
    const double disc = b * b - a * c;
    if (disc < 0) return false;
    const double t = (-b - std::sqrt(disc)) / a;
    if (!(t > t_min && t < t_max)) return false;
    hit->t = t;
    hit->local = o + t * d;
    return true;
  }
}

}  // namespace d3vo
