// The two built-in worlds: `road` (KITTI-like street with buildings, trees, parked and moving cars)
// and `room` (EuRoC-like indoor hall flown by a drone), each with its camera trajectory.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <string>

#include "common/config.h"
#include "tools/synth/scene.h"

namespace d3vo {

// The phenomena the paper is about, each with a strength (0 = off).
struct Phenomena {
  double exposure = 0.0;        // Auto-gain changes, different in the left and right cameras (0..1).
  double saturation = 0.0;      // Over-exposed regions: bright sky, lamps, light panels (0..1).
  double specular = 0.0;        // View-dependent highlights on cars, glass and floors (0..1).
  double mirrors = 0.0;         // Mirror-like windows, car glass, a wall mirror (0..1).
  double moving_objects = 0.0;  // Density of independently moving cars / objects (0..1).
  double low_texture = 0.0;     // Share of plain, almost textureless stretches (0..1).
  double noise = 0.0;           // Sensor noise standard deviation, grey levels.
  double motion_blur = 0.0;     // Shutter open time as a fraction of the frame interval (0..1).

  template <class V>
  void VisitFields(V& v) {
    v("exposure", exposure);
    v("saturation", saturation);
    v("specular", specular);
    v("mirrors", mirrors);
    v("moving_objects", moving_objects);
    v("low_texture", low_texture);
    v("noise", noise);
    v("motion_blur", motion_blur);
  }
  void Check(const std::string& prefix) const;
  // "none" (everything off: the exact-ground-truth setting), "mild" or "strong".
  static Phenomena Preset(const std::string& name);
  bool AnyViewDependent() const { return specular > 0 || mirrors > 0; }
};

// The renderer's scenes and the room's variants.
enum class SynthScene { kRoad, kRoom };  // road (KITTI-like) | room (EuRoC-like)
constexpr std::array<EnumChoice<SynthScene>, 2> EnumChoices(SynthScene) {
  return {{{SynthScene::kRoad, "road"}, {SynthScene::kRoom, "room"}}};
}
enum class SceneVariant { kDefault, kDifficult };  // difficult: the room only
constexpr std::array<EnumChoice<SceneVariant>, 2> EnumChoices(SceneVariant) {
  return {{{SceneVariant::kDefault, "default"}, {SceneVariant::kDifficult, "difficult"}}};
}

struct WorldSpec {
  SynthScene scene = SynthScene::kRoad;
  SceneVariant variant = SceneVariant::kDefault;
  double duration = 10.0;                    // Seconds of trajectory needed.
  double speed_min = 5.0, speed_max = 15.0;  // Road: vehicle speed range, m/s.
  uint64_t seed = 1;
  Phenomena phenomena;
};

struct World {
  Scene scene;
  // Scene-frame pose of the left camera at time t (camera convention: x right, y down, z forward).
  std::function<SE3(double)> world_from_left;
  std::string summary;  // One line for the log.
};

// Throws ConfigError for a variant the scene does not have.
World BuildWorld(const WorldSpec& spec);

}  // namespace d3vo
