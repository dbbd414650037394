#include "vo/factors/frame_priors.h"

namespace d3vo {

void FramePriors::SetGaugeIfNone(const WindowKeyframe& keyframe) {
  if (gauge_id_ >= 0) return;
  gauge_id_ = keyframe.id;
  gauge_at_ = keyframe;
}

void FramePriors::RemoveKeyframe(int id) {
  if (id == gauge_id_) gauge_id_ = -1;
}

double FramePriors::Evaluate(const WindowFactorContext& c, SchurSystem* system) const {
  const WindowOptions& options = *c.options;
  const std::vector<WindowKeyframe>& keyframes = *c.keyframes;
  double energy = 0.0;
  for (int k = 0; k < static_cast<int>(keyframes.size()); ++k) {
    if (c.only_frame >= 0 && k != c.only_frame) continue;
    const WindowKeyframe& kf = keyframes[k];
    if (kf.id == gauge_id_ && options.gauge_weight > 0) {
      const Vec8 d = KeyframeDelta(kf, gauge_at_);
      energy += 0.5 * options.gauge_weight * d.squaredNorm();
      if (system) system->AddFrameDiagonalPrior(k, Vec8::Constant(options.gauge_weight), d);
    }
    if (kf.hold_weight > 0) {
      WindowKeyframe at = kf;
      at.cam_from_world = kf.hold_pose;
      const Vec8 d = KeyframeDelta(kf, at);  // Affine part 0: only the pose is held.
      Vec8 w = Vec8::Zero();
      w.head<6>().setConstant(kf.hold_weight);
      energy += 0.5 * kf.hold_weight * d.head<6>().squaredNorm();
      if (system) system->AddFrameDiagonalPrior(k, w, d);
    }
    if (options.affine_prior_weight > 0) {
      Vec8 w = Vec8::Zero();
      w(6) = options.affine_prior_weight, w(7) = options.affine_prior_weight * 1e-4;
      Vec8 d = Vec8::Zero();
      d(6) = kf.a, d(7) = kf.b;
      energy += 0.5 * (w(6) * d(6) * d(6) + w(7) * d(7) * d(7));
      if (system) system->AddFrameDiagonalPrior(k, w, d);
    }
  }
  return energy;
}

}  // namespace d3vo
