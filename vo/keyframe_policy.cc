#include "vo/keyframe_policy.h"

#include <algorithm>
#include <cmath>

namespace d3vo {

void KeyframePolicyOptions::Check(const std::string& prefix) const {
  CheckRange(prefix, "global_weight", global_weight, 0.0, 100.0);
  CheckRange(prefix, "flow_translation_weight", flow_translation_weight, 0.0, 100.0);
  CheckRange(prefix, "flow_weight", flow_weight, 0.0, 100.0);
  CheckRange(prefix, "exposure_weight", exposure_weight, 0.0, 1000.0);
  CheckRange(prefix, "residual_growth", residual_growth, 1.0, 100.0);
  CheckRange(prefix, "max_interval", max_interval, 1, 100000);
}

double KeyframeScore(const PinholeCamera& cam, const std::vector<TrackPoint>& reference_points,
                     const SE3& cur_from_ref, const AffineBrightness& affine, const KeyframePolicyOptions& o) {
  // DSO's flow indicators: over the reference points that land inside the current image, the RMS
  // pixel shift of the translation alone and of the full motion, each taken with +t and -t (so
  // that forward and backward motion count alike). Points that left the image do not count.
  const double max_u = cam.width() - 3.0, max_v = cam.height() - 3.0;
  const Mat3 rotation = cur_from_ref.rotation().matrix();
  const Vec3 t = cur_from_ref.translation();
  double sum_t = 0, sum_full = 0;
  int n = 0;
  const auto shift = [&](const Vec3& x, const Vec2& from) {
    Vec2 uv;
    return cam.Project(x, &uv) ? (uv - from).squaredNorm() : -1.0;
  };
  for (size_t i = 0; i < reference_points.size(); i += 8) {
    const TrackPoint& p = reference_points[i];
    const Vec3 x = cam.Unproject(p.uv, 1.0 / p.idepth);
    const Vec3 rx = rotation * x;
    Vec2 uv;
    if (!cam.Project(rx + t, &uv) || !(uv.x() > 2.0 && uv.y() > 2.0 && uv.x() < max_u && uv.y() < max_v)) continue;
    const double s[4] = {(uv - p.uv).squaredNorm(), shift(rx - t, p.uv), shift(x + t, p.uv), shift(x - t, p.uv)};
    if (s[1] < 0 || s[2] < 0 || s[3] < 0) continue;  // Behind the camera with the mirrored motion.
    sum_full += s[0] + s[1];
    sum_t += s[2] + s[3];
    n += 2;
  }
  if (n == 0) return 1e9;
  const double scale = (640.0 + 480.0) / (cam.width() + cam.height());
  return o.global_weight * (o.flow_translation_weight * scale * std::sqrt(sum_t / n) +
                            o.flow_weight * scale * std::sqrt(sum_full / n) + o.exposure_weight * std::abs(affine.a));
}

bool NeedKeyframe(const KeyframeCandidate& f, const KeyframePolicyOptions& o) {
  if (!f.tracked) return true;
  if (f.pending) return false;
  return f.score > 1.0 || f.frames_since_keyframe >= o.max_interval ||
         (f.reference_rmse > 0 && f.rmse > o.residual_growth * f.reference_rmse);
}

int KeyframeToDrop(const WindowedBundleAdjustment& window, Marginalize rule, double min_visible_share,
                   double max_exposure_change) {
  if (rule == Marginalize::kOldest) return 0;
  const std::vector<WindowKeyframe>& keyframes = window.keyframes();
  const int nk = static_cast<int>(keyframes.size());
  if (nk <= 2) return 0;
  // DSO's first rules: a keyframe whose points are hardly visible in the newest one any more, or
  // whose exposure is far from the newest one's, goes first (the oldest such).
  const WindowKeyframe& newest_kf = keyframes.back();
  const PinholeCamera& cam = newest_kf.frame->camera(0);
  for (int i = 0; i < nk - 2; ++i) {
    if (std::abs(keyframes[i].a - newest_kf.a) > max_exposure_change) return i;
    const SE3 newest_from_host = newest_kf.cam_from_world * keyframes[i].cam_from_world.inverse();
    int hosted = 0, visible = 0;
    for (const WindowPoint& p : window.points()) {
      if (p.host_id != keyframes[i].id) continue;
      ++hosted;
      if (p.state != PointState::kActive) continue;
      const Vec3 x = newest_from_host * (p.rays[kPatternSize / 2] / std::max(p.idepth, 1e-9));
      Vec2 uv;
      visible += cam.Project(x, &uv) && cam.InImage(uv, kPatternRadius + 1);
    }
    if (hosted > 0 && visible < min_visible_share * hosted) return i;
  }
  // DSO's distance score: keep keyframes spread out and close to the newest one.
  //   s(i) = sqrt(d(i, newest)) * sum over j (not i, not newest) of 1 / (d(i, j) + eps).
  std::vector<Vec3> centre(nk);
  for (int k = 0; k < nk; ++k) centre[k] = keyframes[k].cam_from_world.inverse().translation();
  const int newest = nk - 1;
  double mean_step = 0;
  for (int k = 1; k < nk; ++k) mean_step += (centre[k] - centre[k - 1]).norm() / (nk - 1);
  const double eps = 1e-4 + 1e-2 * mean_step;
  int best = 0;
  double best_score = -1;
  for (int i = 0; i < newest - 1; ++i) {  // Never the newest two.
    double sum = 0;
    for (int j = 0; j < newest; ++j) {
      if (j != i) sum += 1.0 / ((centre[i] - centre[j]).norm() + eps);
    }
    const double score = std::sqrt((centre[i] - centre[newest]).norm() + eps) * sum;
    if (score > best_score) best_score = score, best = i;
  }
  return best;
}

}  // namespace d3vo
