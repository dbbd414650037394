#include "vo/factors/factor.h"

namespace d3vo {

Vec8 KeyframeDelta(const WindowKeyframe& now, const WindowKeyframe& at) {
  Vec8 d;
  d.head<6>() = (now.cam_from_world * at.cam_from_world.inverse()).Log();
  d(6) = now.a - at.a;
  d(7) = now.b - at.b;
  return d;
}

}  // namespace d3vo
