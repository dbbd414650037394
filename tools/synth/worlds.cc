#include "tools/synth/worlds.h"

#include <algorithm>
#include <cmath>
#include <memory>
#include <sstream>

#include "common/error.h"
#include "common/random.h"

namespace d3vo {
namespace {

constexpr double kPi = 3.14159265358979323846;

Vec2 Normal2(double heading) { return Vec2(-std::sin(heading), std::cos(heading)); }
Vec2 Tangent2(double heading) { return Vec2(std::cos(heading), std::sin(heading)); }

Mat3 Columns(const Vec3& x, const Vec3& y, const Vec3& z) {
  Mat3 m;
  m.col(0) = x, m.col(1) = y, m.col(2) = z;
  return m;
}
Mat3 Yaw(double yaw) { return RotationFromEuler(Vec3(0, 0, yaw)).matrix(); }

// Vehicle / body frame (x forward, y left, z up) from camera frame (x right, y down, z forward).
Mat3 BodyFromCamera() { return Columns(Vec3(0, -1, 0), Vec3(0, 0, -1), Vec3(1, 0, 0)); }

Primitive MakePrimitive(Shape shape, const Mat3& rotation, const Vec3& origin, const Vec3& size, int material) {
  Primitive p;
  p.shape = shape;
  p.rotation = rotation;
  p.origin = origin;
  p.size = size;
  p.material = material;
  return p;
}

// A smooth random signal in [-1, 1]: a normalised sum of sines.
class SmoothSignal {
 public:
  SmoothSignal(Rng* rng, double min_hz, double max_hz, int terms = 3) {
    for (int i = 0; i < terms; ++i) {
      const double amplitude = rng->Uniform(0.5, 1.0);
      terms_.push_back({amplitude, 2 * kPi * rng->Uniform(min_hz, max_hz), rng->Uniform(0, 2 * kPi)});
      norm_ += amplitude;
    }
  }
  double operator()(double t) const {
    double sum = 0;
    for (const Term& term : terms_) sum += term.amplitude * std::sin(term.omega * t + term.phase);
    return sum / norm_;
  }

 private:
  struct Term {
    double amplitude, omega, phase;
  };
  std::vector<Term> terms_;
  double norm_ = 0;
};

// ---------------------------------------------------------------- road

struct PathSegment {
  double s0 = 0, length = 0;
  Vec2 start = Vec2::Zero();
  double heading0 = 0;
  double radius = 0;  // 0: straight.
  int turn = 0;       // +1 left, -1 right.
  Vec2 centre = Vec2::Zero();
};

class RoadPath {
 public:
  void AddStraight(double length) { Add(length, 0.0, 0); }
  void AddArc(double radius, double angle, int turn) { Add(radius * angle, radius, turn); }
  double length() const { return segments_.empty() ? 0 : segments_.back().s0 + segments_.back().length; }
  const std::vector<PathSegment>& segments() const { return segments_; }

  const PathSegment& SegmentAt(double s) const {
    auto it = std::upper_bound(segments_.begin(), segments_.end(), s,
                               [](double value, const PathSegment& seg) { return value < seg.s0; });
    return it == segments_.begin() ? segments_.front() : *(it - 1);
  }
  // Position and heading at arc length s (clamped to the path).
  void At(double s, Vec2* position, double* heading) const {
    s = std::clamp(s, 0.0, length());
    const PathSegment& seg = SegmentAt(s);
    const double ds = s - seg.s0;
    if (seg.radius == 0) {
      *heading = seg.heading0;
      *position = seg.start + ds * Tangent2(seg.heading0);
    } else {
      *heading = seg.heading0 + seg.turn * ds / seg.radius;
      *position = seg.centre - seg.turn * seg.radius * Normal2(*heading);
    }
  }
  Vec2 Point(double s, double lateral) const {
    Vec2 p;
    double h;
    At(s, &p, &h);
    return p + lateral * Normal2(h);
  }
  double Heading(double s) const {
    Vec2 p;
    double h;
    At(s, &p, &h);
    return h;
  }
  // Lowest curvature radius within [s - margin, s + margin] (infinity on straights).
  double MinRadiusNear(double s, double margin) const {
    double r = 1e9;
    for (const PathSegment& seg : segments_) {
      if (seg.s0 > s + margin || seg.s0 + seg.length < s - margin) continue;
      if (seg.radius > 0) r = std::min(r, seg.radius);
    }
    return r;
  }

  // Distance from a point to the path (from samples every metre, indexed on a grid).
  void BuildIndex() {
    for (double s = 0; s <= length(); s += 1.0) {
      const Vec2 p = Point(s, 0);
      samples_[Key(p)].push_back(p);
    }
  }
  double Distance(const Vec2& q) const {
    double best = 1e9;
    const long long cx = static_cast<long long>(std::floor(q.x() / kCell)),
                    cy = static_cast<long long>(std::floor(q.y() / kCell));
    for (long long ix = cx - 2; ix <= cx + 2; ++ix) {
      for (long long iy = cy - 2; iy <= cy + 2; ++iy) {
        const auto it = samples_.find(ix * 1000003LL + iy);
        if (it == samples_.end()) continue;
        for (const Vec2& p : it->second) best = std::min(best, (p - q).norm());
      }
    }
    return best;
  }

 private:
  static constexpr double kCell = 10.0;
  long long Key(const Vec2& p) const {
    return static_cast<long long>(std::floor(p.x() / kCell)) * 1000003LL +
           static_cast<long long>(std::floor(p.y() / kCell));
  }
  void Add(double length, double radius, int turn) {
    PathSegment seg;
    seg.s0 = this->length();
    seg.length = length;
    seg.radius = radius;
    seg.turn = turn;
    if (segments_.empty()) {
      seg.start = Vec2::Zero(), seg.heading0 = 0;
    } else {
      At(seg.s0, &seg.start, &seg.heading0);
    }
    if (radius > 0) seg.centre = seg.start + turn * radius * Normal2(seg.heading0);
    segments_.push_back(seg);
  }
  std::vector<PathSegment> segments_;
  std::unordered_map<long long, std::vector<Vec2>> samples_;
};

// An oriented rectangle on the ground (a building's footprint) for overlap tests.
struct Footprint {
  Vec2 centre;
  double heading, half_length, half_width;
  std::array<Vec2, 4> Corners() const {
    const Vec2 t = Tangent2(heading) * half_length, n = Normal2(heading) * half_width;
    return {centre + t + n, centre + t - n, centre - t - n, centre - t + n};
  }
  bool Overlaps(const Footprint& o) const {
    const auto a = Corners(), b = o.Corners();
    for (const double h : {heading, heading + kPi / 2, o.heading, o.heading + kPi / 2}) {
      const Vec2 axis = Tangent2(h);
      double a0 = 1e300, a1 = -1e300, b0 = 1e300, b1 = -1e300;
      for (const Vec2& c : a) a0 = std::min(a0, c.dot(axis)), a1 = std::max(a1, c.dot(axis));
      for (const Vec2& c : b) b0 = std::min(b0, c.dot(axis)), b1 = std::max(b1, c.dot(axis));
      if (a1 < b0 || b1 < a0) return false;
    }
    return true;
  }
  // Smallest distance from the rectangle's outline (sampled every metre) to the path.
  double Clearance(const RoadPath& path) const {
    const auto c = Corners();
    double best = 1e9;
    for (int e = 0; e < 4; ++e) {
      const Vec2 a = c[e], b = c[(e + 1) % 4];
      const int steps = std::max(1, static_cast<int>(std::ceil((b - a).norm())));
      for (int k = 0; k <= steps; ++k) best = std::min(best, path.Distance(a + (b - a) * (double(k) / steps)));
    }
    return best;
  }
};

struct RoadMaterials {
  int asphalt, asphalt_plain, sidewalk, curb, grass, glass, car_glass, bark, foliage, metal, lamp, plain_wall;
  std::vector<int> facades;
  std::vector<int> car_paints;
};

constexpr double kRoadHalfWidth = 5.5;  // Two 3.5 m lanes and two parking strips.
constexpr double kLaneCentre = 1.75;    // The ego car drives at -kLaneCentre (right lane).
constexpr double kSidewalkOuter = 8.0;  // Sidewalk from the curb to here, raised kCurbHeight.
constexpr double kCurbHeight = 0.12;
constexpr double kCameraHeight = 1.65;

RoadMaterials AddRoadMaterials(Scene* scene, uint64_t seed, const Phenomena& ph) {
  RoadMaterials m;
  const auto material = [&](Pattern pattern, uint64_t s, double texel, int size = 256) {
    Material mat;
    mat.texture = scene->AddTexture(MakeTexture(pattern, Hash(seed, s), size));
    mat.texel_size = texel;
    mat.variation = 0.5f;
    return mat;
  };
  Material asphalt = material(Pattern::kAsphalt, 1, 0.006, 512);
  asphalt.lane_marks = true;
  asphalt.road_half_width = 3.75;
  m.asphalt = scene->AddMaterial(asphalt);
  Material plain = material(Pattern::kSmooth, 2, 0.02);
  plain.tint = Rgb(0.45f);
  plain.variation = 0.05f;
  m.asphalt_plain = scene->AddMaterial(plain);
  m.sidewalk = scene->AddMaterial(material(Pattern::kTiles, 3, 0.005));
  m.curb = scene->AddMaterial(material(Pattern::kConcrete, 4, 0.004));
  m.grass = scene->AddMaterial(material(Pattern::kGrass, 5, 0.008, 512));
  Material glass = material(Pattern::kGlass, 6, 0.01);
  glass.variation = 0.2f;
  glass.specular = static_cast<float>(0.9 * ph.specular);
  glass.shininess = 80.0f;
  glass.mirror = static_cast<float>(0.75 * ph.mirrors);
  m.glass = scene->AddMaterial(glass);
  glass.mirror = static_cast<float>(0.5 * ph.mirrors);
  m.car_glass = scene->AddMaterial(glass);
  m.bark = scene->AddMaterial(material(Pattern::kBark, 7, 0.004));
  Material foliage = material(Pattern::kFoliage, 8, 0.006);
  m.foliage = scene->AddMaterial(foliage);
  m.metal = scene->AddMaterial(material(Pattern::kMetal, 9, 0.003));
  Material lamp = material(Pattern::kPaint, 10, 0.01);
  lamp.emission = static_cast<float>(1.6 * ph.saturation);
  m.lamp = scene->AddMaterial(lamp);
  Material wall = material(Pattern::kSmooth, 11, 0.02);
  wall.variation = 0.05f;
  m.plain_wall = scene->AddMaterial(wall);
  m.facades.push_back(scene->AddMaterial(material(Pattern::kBricks, 12, 0.0045)));
  m.facades.push_back(scene->AddMaterial(material(Pattern::kBricks, 13, 0.005)));
  m.facades.push_back(scene->AddMaterial(material(Pattern::kPlaster, 14, 0.015)));
  m.facades.push_back(scene->AddMaterial(material(Pattern::kPlaster, 15, 0.02)));
  m.facades.push_back(scene->AddMaterial(material(Pattern::kConcrete, 16, 0.012)));
  const Rgb paints[] = {{0.75f, 0.1f, 0.1f},   {0.1f, 0.2f, 0.6f},  {0.85f, 0.85f, 0.85f},
                        {0.15f, 0.15f, 0.15f}, {0.5f, 0.55f, 0.6f}, {0.2f, 0.45f, 0.25f}};
  for (const Rgb& paint : paints) {
    Material car = material(Pattern::kPaint, 17, 0.01);
    car.tint = paint;
    car.variation = 0.1f;
    car.specular = static_cast<float>(0.7 * ph.specular);
    car.shininess = 30.0f;
    m.car_paints.push_back(scene->AddMaterial(car));
  }
  return m;
}

// Adds a car (body and cabin) in the frame `parent_from_car` (x forward, z up, on the ground).
void AddCar(Scene* scene, const Mat3& rotation, const Vec3& origin, int paint, int glass, int body) {
  const auto add = [&](const Vec3& centre, const Vec3& half, int material) {
    Primitive p = MakePrimitive(Shape::kBox, rotation, origin + rotation * centre, half, material);
    p.body = body;
    scene->Add(p);
  };
  add(Vec3(0, 0, 0.75), Vec3(2.15, 0.88, 0.42), paint);
  add(Vec3(-0.3, 0, 1.45), Vec3(1.15, 0.78, 0.28), glass);
}

World BuildRoad(const WorldSpec& spec) {
  World world;
  Scene& scene = world.scene;
  Rng rng(Hash(spec.seed, 0x70AD));
  const Phenomena& ph = spec.phenomena;
  const RoadMaterials mat = AddRoadMaterials(&scene, spec.seed, ph);
  scene.variation_texture = scene.AddTexture(MakeTexture(Pattern::kVariation, Hash(spec.seed, 90), 256));
  scene.sky.cloud_texture = scene.AddTexture(MakeTexture(Pattern::kVariation, Hash(spec.seed, 91), 256));
  scene.light_direction = Vec3(0.35, -0.45, 0.82).normalized();
  scene.light_intensity = 200.0f;
  scene.ambient = 0.45f;
  scene.sky.brightness = static_cast<float>(1.0 + 0.6 * ph.saturation);
  scene.sky.cloud_cover = 0.45f;

  // The route: straights and turns, long enough for the whole drive plus the view ahead.
  const double start_s = 30.0;
  const double needed = start_s + spec.speed_max * spec.duration + 200.0;
  auto path = std::make_shared<RoadPath>();
  path->AddStraight(rng.Uniform(80, 160));
  while (path->length() < needed) {
    const int turn = rng.Chance(0.5) ? 1 : -1;
    if (rng.Chance(0.4)) {
      path->AddArc(rng.Uniform(15, 25), kPi / 2, turn);  // A corner.
    } else {
      path->AddArc(rng.Uniform(80, 300), rng.Uniform(15, 50) * kPi / 180, turn);  // A bend.
    }
    path->AddStraight(rng.Uniform(50, 200));
  }
  path->BuildIndex();
  const double length = path->length();

  // Low-texture stretches: plain walls and plain asphalt.
  std::vector<std::pair<double, double>> plain;
  if (ph.low_texture > 0) {
    const int count = std::max(1, static_cast<int>(std::lround(ph.low_texture * length / 300.0)));
    for (int i = 0; i < count; ++i) {
      const double s0 = rng.Uniform(start_s + 40, std::max(start_s + 41, length - 150));
      plain.push_back({s0, s0 + rng.Uniform(50, 110)});
    }
  }
  const auto is_plain = [&](double s) {
    return std::any_of(plain.begin(), plain.end(), [&](const auto& r) { return s >= r.first && s <= r.second; });
  };

  // Terrain under everything.
  Primitive terrain =
      MakePrimitive(Shape::kQuad, Mat3::Identity(), Vec3(-5000, -5000, -0.02), Vec3(10000, 10000, 0), mat.grass);
  scene.Add(terrain);

  // Road, curbs and sidewalks in pieces (quads on straights, ring sectors on arcs).
  const auto add_band = [&](const PathSegment& seg, double s_a, double s_b, double d0, double d1, double z,
                            int material) {
    if (seg.radius == 0) {
      const Vec2 t = Tangent2(seg.heading0), n = Normal2(seg.heading0);
      const Vec2 o = path->Point(s_a, d0);
      Primitive p = MakePrimitive(Shape::kQuad, Columns(Vec3(t.x(), t.y(), 0), Vec3(n.x(), n.y(), 0), Vec3::UnitZ()),
                                  Vec3(o.x(), o.y(), z), Vec3(s_b - s_a, d1 - d0, 0), material);
      p.u_offset = s_a, p.v_offset = d0;
      scene.Add(p);
      return;
    }
    const double r_a = seg.radius - seg.turn * d0, r_b = seg.radius - seg.turn * d1;
    const double ang_a = path->Heading(s_a) - seg.turn * kPi / 2, ang_b = path->Heading(s_b) - seg.turn * kPi / 2;
    Primitive p = MakePrimitive(Shape::kRing, Mat3::Identity(), Vec3(seg.centre.x(), seg.centre.y(), z),
                                Vec3(std::min(r_a, r_b), std::max(r_a, r_b), seg.radius), material);
    p.angle0 = std::min(ang_a, ang_b), p.angle1 = std::max(ang_a, ang_b);
    p.v_sign = -seg.turn;
    p.u_sign = seg.turn;
    p.u_offset = seg.turn > 0 ? s_a : s_b;
    scene.Add(p);
  };
  const auto add_curb = [&](const PathSegment& seg, double s_a, double s_b, double d) {
    if (seg.radius == 0) {
      const Vec2 t = Tangent2(seg.heading0), n = Normal2(seg.heading0);
      const Vec2 o = path->Point(s_a, d);
      const Vec3 t3(t.x(), t.y(), 0);
      scene.Add(MakePrimitive(Shape::kQuad, Columns(t3, Vec3::UnitZ(), t3.cross(Vec3::UnitZ())), Vec3(o.x(), o.y(), 0),
                              Vec3(s_b - s_a, kCurbHeight, 0), mat.curb));
      (void)n;
      return;
    }
    const double ang_a = path->Heading(s_a) - seg.turn * kPi / 2, ang_b = path->Heading(s_b) - seg.turn * kPi / 2;
    Primitive p = MakePrimitive(Shape::kCylinder, Mat3::Identity(), Vec3(seg.centre.x(), seg.centre.y(), 0),
                                Vec3(seg.radius - seg.turn * d, kCurbHeight, 0), mat.curb);
    p.angle0 = std::min(ang_a, ang_b), p.angle1 = std::max(ang_a, ang_b);
    scene.Add(p);
  };
  for (const PathSegment& seg : path->segments()) {
    const double piece = seg.radius == 0 ? 10.0 : 5.0;
    const int count = std::max(1, static_cast<int>(std::ceil(seg.length / piece)));
    for (int k = 0; k < count; ++k) {
      const double s_a = seg.s0 + seg.length * k / count, s_b = seg.s0 + seg.length * (k + 1) / count;
      add_band(seg, s_a, s_b, -kRoadHalfWidth, kRoadHalfWidth, 0.0,
               is_plain(0.5 * (s_a + s_b)) ? mat.asphalt_plain : mat.asphalt);
      for (const int side : {-1, 1}) {
        const double d0 = side * kRoadHalfWidth, d1 = side * kSidewalkOuter;
        add_band(seg, s_a, s_b, std::min(d0, d1), std::max(d0, d1), kCurbHeight, mat.sidewalk);
        add_curb(seg, s_a, s_b, d0);
      }
    }
  }

  // Buildings with windows, trees, poles and parked cars along both sides.
  std::vector<Footprint> placed;
  const auto free_of = [&](const Footprint& f, double clearance) {
    if (f.Clearance(*path) < clearance) return false;
    for (const Footprint& other : placed) {
      if ((other.centre - f.centre).norm() < 60 && other.Overlaps(f)) return false;
    }
    return true;
  };
  const auto add_tree = [&](double s, int side) {
    const double d = side * rng.Uniform(7.0, 7.6);
    const Vec2 p = path->Point(s, d);
    const double crown = rng.Uniform(1.2, 2.1), trunk_h = rng.Uniform(2.2, 3.2);
    if (path->Distance(p) < 6.8) return;
    Footprint f{p, path->Heading(s), 0.3, 0.3};
    if (!free_of(f, 6.5)) return;
    placed.push_back(f);
    scene.Add(MakePrimitive(Shape::kCylinder, Mat3::Identity(), Vec3(p.x(), p.y(), 0),
                            Vec3(rng.Uniform(0.14, 0.24), trunk_h + crown * 0.5, 0), mat.bark));
    scene.Add(MakePrimitive(Shape::kSphere, Yaw(rng.Uniform(0, 2 * kPi)), Vec3(p.x(), p.y(), trunk_h + crown * 0.7),
                            Vec3(crown, 0, 0), mat.foliage));
  };
  for (const int side : {-1, 1}) {
    double s = 0;
    while (s < length) {
      const double heading = path->Heading(s);
      if (is_plain(s)) {  // A long, plain wall.
        const double w = 12.0;
        const Vec2 c = path->Point(s + w / 2, side * (kSidewalkOuter + 0.8));
        Footprint f{c, path->Heading(s + w / 2), w / 2, 0.6};
        if (free_of(f, kSidewalkOuter)) {
          placed.push_back(f);
          scene.Add(MakePrimitive(Shape::kBox, Yaw(f.heading), Vec3(c.x(), c.y(), 2.5), Vec3(w / 2, 0.6, 2.5),
                                  mat.plain_wall));
        }
        s += w;
        continue;
      }
      if (rng.Chance(0.22)) {  // A gap with a tree or two and a row of bushes.
        const double gap = rng.Uniform(6, 16);
        add_tree(s + gap * 0.3, side);
        if (gap > 10) add_tree(s + gap * 0.75, side);
        for (double b = s + 1.0; b < s + gap - 1.0; b += rng.Uniform(1.2, 2.2)) {
          const double r = rng.Uniform(0.45, 0.85);
          const Vec2 p = path->Point(b, side * (kSidewalkOuter + 0.6 + r));
          if (path->Distance(p) < kSidewalkOuter + 0.2) continue;
          scene.Add(MakePrimitive(Shape::kSphere, Yaw(rng.Uniform(0, 2 * kPi)), Vec3(p.x(), p.y(), 0.55 * r),
                                  Vec3(r, 0, 0), mat.foliage));
        }
        s += gap;
        continue;
      }
      const double width = rng.Uniform(8, 22), depth = rng.Uniform(8, 14), height = rng.Uniform(5, 16);
      const double front = kSidewalkOuter + rng.Uniform(0.3, 4.0);
      const Vec2 c = path->Point(s + width / 2, side * (front + depth / 2));
      Footprint f{c, path->Heading(s + width / 2), width / 2, depth / 2};
      if (!free_of(f, kSidewalkOuter + 0.2)) {
        s += 3.0;
        continue;
      }
      placed.push_back(f);
      const Mat3 r = Yaw(f.heading);
      const int facade = mat.facades[rng.Index(static_cast<int>(mat.facades.size()))];
      scene.Add(MakePrimitive(Shape::kBox, r, Vec3(c.x(), c.y(), height / 2), Vec3(width / 2, depth / 2, height / 2),
                              facade));
      // Windows on the road-facing side, 2 cm proud of the wall.
      const Vec3 t3 = r.col(0), toward_road = -side * r.col(1);
      const Vec3 face_centre = Vec3(c.x(), c.y(), 0) + toward_road * (depth / 2 + 0.02);
      const int columns = static_cast<int>((width - 2.0) / 3.0);
      for (double z = 1.2; z + 1.6 < height - 0.5; z += 3.0) {
        for (int k = 0; k < columns; ++k) {
          const double x = -0.5 * (columns - 1) * 3.0 + 3.0 * k;
          const Vec3 corner = face_centre + t3 * (x - 0.6) + Vec3::UnitZ() * z;
          scene.Add(MakePrimitive(Shape::kQuad, Columns(t3, Vec3::UnitZ(), t3.cross(Vec3::UnitZ())), corner,
                                  Vec3(1.2, 1.6, 0), mat.glass));
        }
      }
      if (rng.Chance(0.35)) add_tree(s + width + 1.0, side);
      s += width + rng.Uniform(0.5, 3.0);
      (void)heading;
    }
    // Street lamps.
    for (double sp = rng.Uniform(5, 30); sp < length; sp += rng.Uniform(25, 45)) {
      const Vec2 p = path->Point(sp, side * 6.0);
      if (path->Distance(p) < 5.9) continue;
      const double h = 6.5;
      scene.Add(MakePrimitive(Shape::kCylinder, Mat3::Identity(), Vec3(p.x(), p.y(), 0), Vec3(0.08, h, 0), mat.metal));
      const Vec2 toward = path->Point(sp, side * 5.2);
      const Mat3 r = Yaw(path->Heading(sp));
      scene.Add(MakePrimitive(Shape::kBox, r, Vec3(toward.x(), toward.y(), h - 0.1), Vec3(0.25, 0.6, 0.08), mat.lamp));
    }
    // Parked cars on the straights.
    for (const PathSegment& seg : path->segments()) {
      if (seg.radius != 0) continue;
      for (double sp = seg.s0 + 8; sp + 8 < seg.s0 + seg.length; sp += rng.Uniform(5.5, 9.0)) {
        if (!rng.Chance(0.45) || (sp > start_s - 10 && sp < start_s + 10)) continue;
        const Vec2 p = path->Point(sp, side * 4.5);
        const double yaw = seg.heading0 + (side > 0 ? kPi : 0.0);
        AddCar(&scene, Yaw(yaw), Vec3(p.x(), p.y(), 0),
               mat.car_paints[rng.Index(static_cast<int>(mat.car_paints.size()))], mat.car_glass, -1);
      }
    }
  }

  // The ego car's speed along the route: a smooth target between the limits, slower in corners.
  SmoothSignal speed_signal(&rng, 0.02, 0.08);
  const double dt = 0.002;
  const int steps = static_cast<int>(std::ceil(spec.duration / dt)) + 2;
  auto s_of_t = std::make_shared<std::vector<double>>();
  s_of_t->reserve(steps + 1);
  double s = start_s, v = 0;
  for (int k = 0; k <= steps; ++k) {
    const double t = k * dt;
    const double target = spec.speed_min + (spec.speed_max - spec.speed_min) * (0.5 + 0.5 * speed_signal(t));
    // Look 40 m ahead: v^2 <= 2.5 m/s^2 * radius at the corner plus braking room.
    double limit = 1e9;
    for (double ahead = 0; ahead <= 40; ahead += 5) {
      const double r = path->MinRadiusNear(s + ahead, 0.0);
      if (r < 1e8) limit = std::min(limit, std::sqrt(2.5 * r + 2.0 * 1.5 * ahead));
    }
    const double desired = std::max(std::min(target, limit), std::min(spec.speed_min, limit));
    v = k == 0 ? desired : std::clamp(desired, v - 3.0 * dt, v + 2.0 * dt);
    s_of_t->push_back(s);
    s += v * dt;
  }
  const auto ego_s = [s_of_t, dt](double t) {
    const double x = std::max(t, 0.0) / dt;
    const size_t k = std::min(static_cast<size_t>(x), s_of_t->size() - 2);
    const double a = std::min(x - static_cast<double>(k), 1.0);
    return (*s_of_t)[k] * (1 - a) + (*s_of_t)[k + 1] * a;
  };

  // Independently moving cars in the opposite lane, meeting the ego car during the drive.
  if (ph.moving_objects > 0) {
    const int count = std::max(1, static_cast<int>(std::lround(ph.moving_objects * spec.duration / 5.0)));
    for (int i = 0; i < count; ++i) {
      const double meet = spec.duration * rng.Uniform(0.1, 0.95), speed = rng.Uniform(7, 14);
      const double s_start = ego_s(meet) + speed * meet;
      const int body = static_cast<int>(scene.bodies.size());
      scene.bodies.push_back([path, s_start, speed](double t) {
        const double sc = std::clamp(s_start - speed * t, 0.0, path->length());
        const Vec2 p = path->Point(sc, kLaneCentre);
        return SE3(RotationFromEuler(Vec3(0, 0, path->Heading(sc) + kPi)), Vec3(p.x(), p.y(), 0));
      });
      AddCar(&scene, Mat3::Identity(), Vec3::Zero(), mat.car_paints[rng.Index(static_cast<int>(mat.car_paints.size()))],
             mat.car_glass, body);
    }
  }
  scene.BuildIndex();

  const double roll_phase = rng.Uniform(0, 2 * kPi), pitch_phase = rng.Uniform(0, 2 * kPi);
  const Mat3 body_from_cam = BodyFromCamera();
  world.world_from_left = [path, ego_s, roll_phase, pitch_phase, body_from_cam](double t) {
    const double sc = ego_s(t);
    const Vec2 p = path->Point(sc, -kLaneCentre);
    const double yaw = path->Heading(sc) + 0.003 * std::sin(0.7 * t);
    const double roll = 0.004 * std::sin(1.3 * t + roll_phase), pitch = 0.004 * std::sin(2.1 * t + pitch_phase);
    const SE3 world_from_body(RotationFromEuler(Vec3(roll, pitch, yaw)),
                              Vec3(p.x(), p.y(), 0.01 * std::sin(3.0 * t + pitch_phase)));
    return world_from_body * SE3(SO3::FromMatrix(body_from_cam), Vec3(0, 0, kCameraHeight));
  };
  std::ostringstream summary;
  summary << "road: " << std::lround(length) << " m route, " << path->segments().size() << " segments, "
          << scene.primitives.size() << " primitives, " << scene.bodies.size() << " moving cars, " << plain.size()
          << " low-texture stretches";
  world.summary = summary.str();
  return world;
}

// ---------------------------------------------------------------- room

World BuildRoom(const WorldSpec& spec) {
  World world;
  Scene& scene = world.scene;
  Rng rng(Hash(spec.seed, 0x800A));
  const Phenomena& ph = spec.phenomena;
  const bool difficult = spec.variant == SceneVariant::kDifficult;
  const double hx = 5.0, hy = 4.0, hz = 3.5;  // Half length, half width, height.
  scene.has_sky = false;
  scene.light_direction = Vec3(0.25, 0.35, 0.9).normalized();
  scene.light_intensity = difficult ? 150.0f : 185.0f;
  scene.ambient = 0.6f;
  scene.variation_texture = scene.AddTexture(MakeTexture(Pattern::kVariation, Hash(spec.seed, 90), 256));

  const auto material = [&](Pattern pattern, uint64_t s, double texel) {
    Material mat;
    mat.texture = scene.AddTexture(MakeTexture(pattern, Hash(spec.seed, s), 256));
    mat.texel_size = texel;
    mat.variation = 0.4f;
    return mat;
  };
  Material floor = material(Pattern::kTiles, 1, 0.004);
  floor.specular = static_cast<float>(0.5 * ph.specular);
  floor.shininess = 60.0f;
  floor.mirror = static_cast<float>(0.25 * ph.mirrors);
  const int floor_mat = scene.AddMaterial(floor);
  const int ceiling_mat = scene.AddMaterial(material(Pattern::kPlaster, 2, 0.02));
  std::vector<int> wall_mats = {scene.AddMaterial(material(Pattern::kBricks, 3, 0.004)),
                                scene.AddMaterial(material(Pattern::kConcrete, 4, 0.01)),
                                scene.AddMaterial(material(Pattern::kPlaster, 5, 0.012)),
                                scene.AddMaterial(material(Pattern::kBricks, 6, 0.005))};
  const int plain_mat = scene.AddMaterial(material(Pattern::kSmooth, 7, 0.02));
  const int wood = scene.AddMaterial(material(Pattern::kWood, 8, 0.004));
  std::vector<int> posters;
  for (int i = 0; i < 6; ++i) posters.push_back(scene.AddMaterial(material(Pattern::kPoster, 20 + i, 0.004)));
  std::vector<int> boxes;
  for (const Rgb tint : {Rgb(1.0f), Rgb(0.8f, 0.85f, 1.0f), Rgb(1.0f, 0.9f, 0.75f)}) {
    Material box = material(Pattern::kCardboard, 9, 0.003);
    box.tint = tint;
    boxes.push_back(scene.AddMaterial(box));
  }
  Material light = material(Pattern::kPaint, 10, 0.01);
  light.emission = static_cast<float>(0.25 + 1.5 * ph.saturation);
  const int light_mat = scene.AddMaterial(light);
  Material mirror = material(Pattern::kGlass, 11, 0.01);
  mirror.mirror = static_cast<float>(0.9 * ph.mirrors);
  const int mirror_mat = scene.AddMaterial(mirror);
  Material ball = material(Pattern::kPaint, 12, 0.005);
  ball.specular = static_cast<float>(0.8 * ph.specular);
  ball.tint = Rgb(0.9f, 0.3f, 0.2f);
  const int ball_mat = scene.AddMaterial(ball);
  const int pillar_mat = scene.AddMaterial(material(Pattern::kConcrete, 13, 0.006));

  // Floor, ceiling and four walls (quads; inward faces are what the camera sees).
  scene.Add(MakePrimitive(Shape::kQuad, Mat3::Identity(), Vec3(-hx, -hy, 0), Vec3(2 * hx, 2 * hy, 0), floor_mat));
  scene.Add(MakePrimitive(Shape::kQuad, Mat3::Identity(), Vec3(-hx, -hy, hz), Vec3(2 * hx, 2 * hy, 0), ceiling_mat));
  const int plain_wall = ph.low_texture > 0 ? rng.Index(4) : -1;
  struct Wall {
    Vec3 corner, along;
    double length;
  };
  const Wall walls[4] = {{Vec3(-hx, -hy, 0), Vec3::UnitX(), 2 * hx},
                         {Vec3(hx, -hy, 0), Vec3::UnitY(), 2 * hy},
                         {Vec3(hx, hy, 0), -Vec3::UnitX(), 2 * hx},
                         {Vec3(-hx, hy, 0), -Vec3::UnitY(), 2 * hy}};
  for (int w = 0; w < 4; ++w) {
    const Wall& wall = walls[w];
    const Vec3 inward = Vec3::UnitZ().cross(wall.along);
    const Mat3 r = Columns(wall.along, Vec3::UnitZ(), wall.along.cross(Vec3::UnitZ()));
    const bool plain = w == plain_wall;
    scene.Add(MakePrimitive(Shape::kQuad, r, wall.corner, Vec3(wall.length, hz, 0), plain ? plain_mat : wall_mats[w]));
    // Posters 1 cm off the wall.
    const int count = plain ? static_cast<int>(std::lround(3 * (1 - ph.low_texture))) : 5;
    for (int k = 0; k < count; ++k) {
      const double pw = rng.Uniform(0.6, 1.4), ph_ = rng.Uniform(0.5, 1.1);
      const double x = rng.Uniform(0.3, wall.length - pw - 0.3), z = rng.Uniform(0.4, hz - ph_ - 0.4);
      scene.Add(MakePrimitive(Shape::kQuad, r, wall.corner + wall.along * x + Vec3::UnitZ() * z + inward * 0.01,
                              Vec3(pw, ph_, 0), posters[rng.Index(static_cast<int>(posters.size()))]));
    }
    // Shelves against the wall with boxes on them.
    if (!plain) {
      for (int k = 0; k < 2; ++k) {
        const double x = wall.length * (0.2 + 0.45 * k) + rng.Uniform(-0.3, 0.3), width = 1.8, depth = 0.45;
        const Vec3 base = wall.corner + wall.along * x + inward * (depth / 2 + 0.05);
        const Mat3 rs = Columns(wall.along, inward, Vec3::UnitZ());
        for (const double side : {-1.0, 1.0}) {
          scene.Add(MakePrimitive(Shape::kBox, rs, base + wall.along * (side * width / 2) + Vec3::UnitZ() * 1.0,
                                  Vec3(0.02, depth / 2, 1.0), wood));
        }
        for (double z = 0.15; z < 2.0; z += 0.6) {
          scene.Add(MakePrimitive(Shape::kBox, rs, base + Vec3::UnitZ() * z, Vec3(width / 2, depth / 2, 0.02), wood));
          for (double bx = -width / 2 + 0.25; bx < width / 2 - 0.2; bx += rng.Uniform(0.35, 0.6)) {
            const double bh = rng.Uniform(0.12, 0.25);
            scene.Add(MakePrimitive(Shape::kBox, rs * Yaw(rng.Uniform(-0.2, 0.2)),
                                    base + wall.along * bx + Vec3::UnitZ() * (z + 0.02 + bh), Vec3(0.12, 0.15, bh),
                                    boxes[rng.Index(3)]));
          }
        }
      }
    }
  }
  // A wall mirror.
  if (ph.mirrors > 0) {
    scene.Add(MakePrimitive(Shape::kQuad, Columns(Vec3::UnitY(), Vec3::UnitZ(), Vec3::UnitY().cross(Vec3::UnitZ())),
                            Vec3(hx - 0.01, -0.9, 0.5), Vec3(1.8, 1.8, 0), mirror_mat));
  }
  // Light panels on the ceiling.
  for (double x = -hx + 1.5; x < hx - 1.0; x += 3.0)
    for (double y = -hy + 1.5; y < hy - 1.0; y += 2.5)
      scene.Add(MakePrimitive(Shape::kQuad, Mat3::Identity(), Vec3(x, y, hz - 0.01), Vec3(1.2, 0.6, 0), light_mat));
  // Box stacks in the corners and pillars.
  for (const Vec2& corner : {Vec2(-hx + 0.8, -hy + 0.8), Vec2(hx - 0.8, hy - 0.8), Vec2(hx - 0.9, -hy + 0.9)}) {
    double z = 0;
    for (int k = 0; k < 3; ++k) {
      const double half = rng.Uniform(0.25, 0.4);
      scene.Add(MakePrimitive(Shape::kBox, Yaw(rng.Uniform(0, 1)), Vec3(corner.x(), corner.y(), z + half),
                              Vec3::Constant(half), boxes[rng.Index(3)]));
      z += 2 * half;
    }
  }
  for (const Vec2& p : {Vec2(-3.3, 2.6), Vec2(3.3, -2.6)}) {
    scene.Add(MakePrimitive(Shape::kCylinder, Mat3::Identity(), Vec3(p.x(), p.y(), 0), Vec3(0.3, hz, 0), pillar_mat));
  }
  // Moving objects: balls and boxes sliding along the walls.
  if (ph.moving_objects > 0) {
    const int count = std::max(1, static_cast<int>(std::lround(ph.moving_objects * 4)));
    for (int i = 0; i < count; ++i) {
      const double y = (i % 2 == 0 ? 1 : -1) * rng.Uniform(2.6, 3.2), z = rng.Uniform(0.3, 1.5);
      const double amplitude = rng.Uniform(1.5, 3.0), omega = rng.Uniform(0.5, 1.2), phase = rng.Uniform(0, 2 * kPi);
      const int body = static_cast<int>(scene.bodies.size());
      scene.bodies.push_back([=](double t) {
        return SE3(RotationFromEuler(Vec3(0, 0, 0.5 * t)), Vec3(amplitude * std::sin(omega * t + phase), y, z));
      });
      Primitive p = i % 2 == 0
                        ? MakePrimitive(Shape::kSphere, Mat3::Identity(), Vec3::Zero(), Vec3(0.3, 0, 0), ball_mat)
                        : MakePrimitive(Shape::kBox, Mat3::Identity(), Vec3::Zero(), Vec3::Constant(0.25), boxes[0]);
      p.body = body;
      scene.Add(p);
    }
  }
  scene.BuildIndex(4.0);

  // The drone: smooth 6-DoF motion in the free middle of the room; the difficult variant moves
  // and turns about twice as fast, with larger tilts.
  const double rate = difficult ? 2.2 : 1.0;
  auto px = std::make_shared<SmoothSignal>(&rng, 0.03 * rate, 0.09 * rate);
  auto py = std::make_shared<SmoothSignal>(&rng, 0.03 * rate, 0.09 * rate);
  auto pz = std::make_shared<SmoothSignal>(&rng, 0.05 * rate, 0.15 * rate);
  auto yaw = std::make_shared<SmoothSignal>(&rng, 0.02 * rate, 0.08 * rate);
  auto pitch = std::make_shared<SmoothSignal>(&rng, 0.05 * rate, 0.2 * rate);
  auto roll = std::make_shared<SmoothSignal>(&rng, 0.05 * rate, 0.2 * rate);
  const double yaw0 = rng.Uniform(0, 2 * kPi);
  const double yaw_amplitude = difficult ? 3.0 : 1.8, tilt = difficult ? 0.35 : 0.15;
  const Mat3 body_from_cam = BodyFromCamera();
  world.world_from_left = [=](double t) {
    const Vec3 position(2.0 * (*px)(t), 1.4 * (*py)(t), 1.4 + 0.6 * (*pz)(t));
    const SO3 r = RotationFromEuler(Vec3(tilt * (*roll)(t), tilt * (*pitch)(t), yaw0 + yaw_amplitude * (*yaw)(t)));
    return SE3(r, position) * SE3(SO3::FromMatrix(body_from_cam), Vec3::Zero());
  };
  std::ostringstream summary;
  summary << "room" << (difficult ? " (difficult)" : "") << ": " << 2 * hx << " x " << 2 * hy << " x " << hz << " m, "
          << scene.primitives.size() << " primitives, " << scene.bodies.size() << " moving objects";
  world.summary = summary.str();
  return world;
}

}  // namespace

void Phenomena::Check(const std::string& prefix) const {
  CheckRange(prefix, "exposure", exposure, 0.0, 1.0);
  CheckRange(prefix, "saturation", saturation, 0.0, 1.0);
  CheckRange(prefix, "specular", specular, 0.0, 1.0);
  CheckRange(prefix, "mirrors", mirrors, 0.0, 1.0);
  CheckRange(prefix, "moving_objects", moving_objects, 0.0, 1.0);
  CheckRange(prefix, "low_texture", low_texture, 0.0, 1.0);
  CheckRange(prefix, "noise", noise, 0.0, 50.0);
  CheckRange(prefix, "motion_blur", motion_blur, 0.0, 1.0);
}

Phenomena Phenomena::Preset(const std::string& name) {
  Phenomena p;
  if (name == "none") return p;
  if (name == "mild") {
    p.exposure = 0.3, p.saturation = 0.3, p.specular = 0.4, p.mirrors = 0.4, p.moving_objects = 0.4;
    p.low_texture = 0.2, p.noise = 1.0, p.motion_blur = 0.0;
    return p;
  }
  if (name == "strong") {
    p.exposure = 1.0, p.saturation = 1.0, p.specular = 1.0, p.mirrors = 1.0, p.moving_objects = 1.0;
    p.low_texture = 0.6, p.noise = 2.5, p.motion_blur = 0.5;
    return p;
  }
  D3VO_THROW(ConfigError, "unknown phenomena preset '" << name << "': expected none|mild|strong");
}

World BuildWorld(const WorldSpec& spec) {
  spec.phenomena.Check("phenomena");
  if (spec.scene == SynthScene::kRoad) {
    D3VO_CHECK_AS(ConfigError, spec.variant == SceneVariant::kDefault,
                  "scene road has no variant '" << EnumName(spec.variant) << "'");
    return BuildRoad(spec);
  }
  return BuildRoom(spec);
}

}  // namespace d3vo
