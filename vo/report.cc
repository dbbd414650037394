#include "vo/report.h"

#include <sstream>

namespace d3vo {

std::string TermUsage::Summary(const VoOptions& options) const {
  std::ostringstream out;
  const auto sep = [&] { return out.tellp() > 0 ? "; " : ""; };
  if (options.window.virtual_stereo_weight > 0) {
    out << sep() << "virtual stereo on " << virtual_stereo_keyframes << " of " << keyframes << " keyframes ("
        << virtual_stereo_points << " points";
    if (options.virtual_stereo_scale == VirtualStereoScale::kLeft && virtual_stereo_keyframes > 0) {
      out << "; right depth scaled by " << virtual_stereo_scale_sum / virtual_stereo_keyframes << " on average";
    }
    out << ")";
  }
  if (UsesUncertainty(options)) {
    out << sep() << "uncertainty weights on " << uncertainty_points << " points, " << uncertainty_tracked_frames
        << " of " << frames << " tracked frames";
  }
  if (options.tracker.pose_prior_weight > 0) {
    out << sep() << "pose prior on " << pose_prior_frames << " of " << frames << " frames";
  }
  if (options.window.pose_factor_weight > 0) {
    out << sep() << "pose factors on " << pose_factor_keyframes << " of " << keyframes << " keyframes";
  }
  if (options.pose_hypothesis) out << sep() << "predicted pose first on " << pose_hypothesis_frames << " frames";
  if (options.free_space_margin > 0) {
    out << sep() << "free space: " << moved_points << " points in front of a new keyframe's surface ("
        << moved_window_points << " window points made outliers)";
  }
  return out.tellp() > 0 ? out.str() : "none of D3VO's terms on";
}

}  // namespace d3vo
