#include "vo/factors/pose_factors.h"

#include <algorithm>

namespace d3vo {

double PoseFactors::Evaluate(const WindowFactorContext& c, SchurSystem* system) const {
  const WindowOptions& options = *c.options;
  if (!(options.pose_factor_weight > 0) || factors_.empty()) return 0.0;
  const std::vector<WindowKeyframe>& keyframes = *c.keyframes;
  const double scale = options.pose_factor_weight;
  double energy = 0.0;
  for (const PoseFactor& f : factors_) {
    int first = -1, second = -1;
    for (int k = 0; k < static_cast<int>(keyframes.size()); ++k) {
      if (keyframes[k].id == f.first_id) first = k;
      if (keyframes[k].id == f.second_id) second = k;
    }
    if (first < 0 || second < 0) continue;
    if (c.only_frame >= 0 && first != c.only_frame && second != c.only_frame) continue;
    const SE3 relative = keyframes[second].cam_from_world * keyframes[first].cam_from_world.inverse();
    const Vec6 e = (relative * f.second_from_first.inverse()).Log();
    const Mat6 lambda = scale * f.information;
    energy += 0.5 * e.dot(lambda * e);
    if (!system) continue;
    // e(relative') ~ e + J_l(e)^-1 d(relative), and d(relative) = M_second d(second) + M_first
    // d(first) as for the photometric pairs (at the linearization points).
    const WindowKeyframe& lf = *c.linearize_at[first];
    const WindowKeyframe& ls = *c.linearize_at[second];
    Mat8 m_first, m_second;
    RelativeParameterMaps((ls.cam_from_world * lf.cam_from_world.inverse()).Adjoint(), 0.0, 0.0, &m_first, &m_second);
    m_first.bottomRows<2>().setZero(), m_second.bottomRows<2>().setZero();
    const Mat6 j = SE3::LeftJacobian(e).inverse();
    Mat8 h_rel = Mat8::Zero();
    Vec8 g_rel = Vec8::Zero();
    h_rel.topLeftCorner<6, 6>() = j.transpose() * lambda * j;
    g_rel.head<6>() = j.transpose() * lambda * e;
    system->AddRelativePairBlock(first, second, m_first, m_second, h_rel, g_rel);
  }
  return energy;
}

void PoseFactors::RemoveKeyframe(int id) {
  factors_.erase(std::remove_if(factors_.begin(), factors_.end(),
                                [&](const PoseFactor& f) { return f.first_id == id || f.second_id == id; }),
                 factors_.end());
}

}  // namespace d3vo
