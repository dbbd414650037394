#include "vo/system.h"

#include <algorithm>
#include <cmath>

#include "common/config.h"
#include "common/error.h"
#include "common/image_io.h"

namespace d3vo {
namespace {

double Milliseconds(std::chrono::steady_clock::time_point a, std::chrono::steady_clock::time_point b) {
  return std::chrono::duration<double, std::milli>(b - a).count();
}

}  // namespace

void KeyframePolicyOptions::Check(const std::string& prefix) const {
  CheckRange(prefix, "flow_translation_weight", flow_translation_weight, 0.0, 100.0);
  CheckRange(prefix, "flow_weight", flow_weight, 0.0, 100.0);
  CheckRange(prefix, "exposure_weight", exposure_weight, 0.0, 1000.0);
  CheckRange(prefix, "residual_growth", residual_growth, 1.0, 100.0);
  CheckRange(prefix, "max_interval", max_interval, 1, 100000);
}

void VoOptions::Check(const std::string& prefix) const {
  const auto sub = [&](const char* key) { return prefix.empty() ? std::string(key) : prefix + "." + key; };
  CheckRange(prefix, "pyramid_levels", pyramid_levels, 0, 10);
  CheckRange(prefix, "points_per_keyframe", points_per_keyframe, 1, 100000);
  CheckRange(prefix, "candidates_factor", candidates_factor, 1.0, 100.0);
  CheckRange(prefix, "hypothesis_rmse_ratio", hypothesis_rmse_ratio, 0.0, 100.0);
  CheckOneOf(prefix, "marginalize", marginalize, {"oldest", "distance"});
  selector.Check(sub("selector"));
  tracker.Check(sub("tracker"));
  immature.Check(sub("immature"));
  window.Check(sub("window"));
  keyframes.Check(sub("keyframes"));
}

VisualOdometry::VisualOdometry(const PinholeCamera& camera, const VoOptions& options, DepthPredictor* predictor)
    : options_(options), predictor_(predictor), tracker_(options.tracker), window_(options.window) {
  options_.Check("vo");
  D3VO_CHECK_AS(ConfigError, predictor != nullptr, "the VO needs a depth predictor");
  int levels = options_.pyramid_levels;
  if (levels == 0) {
    levels = 1;
    while (levels < 6 && (camera.height() >> levels) >= 24 && (camera.width() >> levels) >= 24) ++levels;
  }
  cameras_ = CameraPyramid(camera, levels);
}

SE3 VisualOdometry::KeyframeCamFromWorld(int id) const {
  const int k = window_.KeyframeIndex(id);
  if (k >= 0) return window_.keyframes()[k].cam_from_world;
  for (const auto& [kf_id, pose] : final_keyframes_) {
    if (kf_id == id) return pose;
  }
  D3VO_THROW(InternalError, "keyframe " << id << " is unknown");
}

double VisualOdometry::KeyframeScore(const SE3& cur_from_ref, const AffineBrightness& affine) const {
  const PinholeCamera& cam = cameras_[0];
  double sum_t = 0, sum_full = 0;
  int n = 0;
  for (size_t i = 0; i < reference_points_.size(); i += 8) {
    const TrackPoint& p = reference_points_[i];
    const Vec3 x = cam.Unproject(p.uv, 1.0 / p.idepth);
    Vec2 full, translated;
    if (!cam.Project(cur_from_ref * x, &full) || !cam.Project(x + cur_from_ref.translation(), &translated)) continue;
    sum_full += (full - p.uv).squaredNorm();
    sum_t += (translated - p.uv).squaredNorm();
    ++n;
  }
  if (n == 0) return 1e9;
  const double scale = (640.0 + 480.0) / (cam.width() + cam.height());
  const KeyframePolicyOptions& o = options_.keyframes;
  return o.flow_translation_weight * scale * std::sqrt(sum_t / n) + o.flow_weight * scale * std::sqrt(sum_full / n) +
         o.exposure_weight * std::abs(affine.a);
}

// Where the predictor has no depth (e.g. a stereo stand-in without a right image), pixels take the
// inverse depth of the window's active points projected into the new keyframe (3x3 splats).
void VisualOdometry::InheritWindowDepth(const PinholeCamera& cam, const SE3& cam_from_world, int new_id,
                                        GreyImage* depth) const {
  size_t valid = 0;
  for (int i = 0; i < depth->width() * depth->height(); ++i) valid += depth->data()[i] > 0;
  if (valid > static_cast<size_t>(depth->width()) * depth->height() / 20) return;
  GreyImage splat(depth->width(), depth->height());
  for (const WindowPoint& p : window_.points()) {
    if (p.state != PointState::kActive || p.host_id == new_id || !(p.idepth > 0)) continue;
    const int k = window_.KeyframeIndex(p.host_id);
    if (k < 0) continue;
    const WindowKeyframe& host = window_.keyframes()[k];
    const Vec3 x =
        cam_from_world * (host.cam_from_world.inverse() * host.frame->camera(0).Unproject(p.uv, 1.0 / p.idepth));
    Vec2 uv;
    if (!cam.Project(x, &uv, nullptr, 0.05) || !cam.InImage(uv, 1)) continue;
    const int cx = static_cast<int>(std::lround(uv.x())), cy = static_cast<int>(std::lround(uv.y()));
    for (int dy = -1; dy <= 1; ++dy) {
      for (int dx = -1; dx <= 1; ++dx) {
        const int xx = cx + dx, yy = cy + dy;
        if (xx < 0 || yy < 0 || xx >= splat.width() || yy >= splat.height()) continue;
        float& z = splat.at(xx, yy);
        if (z == 0 || x.z() < z) z = static_cast<float>(x.z());  // The nearest surface wins.
      }
    }
  }
  for (int i = 0; i < depth->width() * depth->height(); ++i) {
    if (!(depth->data()[i] > 0)) depth->data()[i] = splat.data()[i];
  }
}

int VisualOdometry::ActivateCandidates() {
  if (reference_id_ < 0 || window_.KeyframeIndex(reference_id_) < 0) return 0;
  std::vector<const ImmaturePoint*> usable;
  for (const ImmaturePoint& p : candidates_) {
    if (!p.dropped && p.status != TraceStatus::kOutlier) usable.push_back(&p);
  }
  // An even share of the usable candidates, starting from the predictor's inverse depth fused with
  // the traced one; the predictor's stays the prior.
  const double stride = std::max(1.0, static_cast<double>(usable.size()) / options_.points_per_keyframe);
  int added = 0;
  for (double s = 0; s < usable.size(); s += stride) {
    const ImmaturePoint& p = *usable[static_cast<size_t>(s)];
    added += window_.AddPoint(reference_id_, p.uv, p.FusedIdepth(options_.window.depth_prior_sigma), p.idepth_prior,
                              &reference_depth_);
  }
  candidates_.clear();
  return added;
}

void VisualOdometry::TraceCandidates(const Frame& frame, const SE3& cur_from_ref, const AffineBrightness& affine,
                                     FrameStats* stats) {
  for (ImmaturePoint& p : candidates_) {
    if (p.dropped) continue;
    const TraceStatus s =
        TraceImmaturePoint(frame.camera(0), frame.level(0), cur_from_ref, affine.WithScale(), options_.immature, &p);
    stats->traced_good += s == TraceStatus::kGood;
    stats->traced_outliers += s == TraceStatus::kOutlier;
  }
}

int VisualOdometry::MakeKeyframe(const std::shared_ptr<Frame>& frame, size_t index, const SE3& cam_from_world, double a,
                                 double b) {
  const int id = static_cast<int>(index);
  window_.AddKeyframe(frame, id, cam_from_world, a, b);
  const int activated = ActivateCandidates();
  GreyImage depth = predictor_->PredictDepth(index, frame->image());
  CheckImageSize(depth, frame->camera(0).width(), frame->camera(0).height(), "predicted depth");
  InheritWindowDepth(frame->camera(0), cam_from_world, id, &depth);
  const std::vector<SelectedPixel> pixels = SelectPixels(*frame, options_.selector);
  reference_points_.clear();
  std::vector<const SelectedPixel*> with_depth;
  for (const SelectedPixel& p : pixels) {
    const float z = depth.at(static_cast<int>(p.uv.x()), static_cast<int>(p.uv.y()));
    if (!(z > 0) || !std::isfinite(z)) continue;
    reference_points_.push_back({p.uv, 1.0 / z});
    with_depth.push_back(&p);
  }
  // The tracker uses every pixel with depth; an even share of them become candidates for the
  // bundle adjustment.
  const double stride = std::max(
      1.0, static_cast<double>(with_depth.size()) / (options_.candidates_factor * options_.points_per_keyframe));
  for (double s = 0; s < with_depth.size(); s += stride) {
    const SelectedPixel& p = *with_depth[static_cast<size_t>(s)];
    ImmaturePoint candidate;
    const double idepth = 1.0 / depth.at(static_cast<int>(p.uv.x()), static_cast<int>(p.uv.y()));
    if (MakeImmaturePoint(*frame, p.uv, idepth, options_.immature, &candidate)) candidates_.push_back(candidate);
  }
  reference_depth_ = std::move(depth);
  if (window_.keyframes().size() >= 2) window_.Optimize();
  while (static_cast<int>(window_.keyframes().size()) > options_.window.max_keyframes) {
    std::vector<WindowPoint> points;
    const int index = options_.marginalize == "oldest" ? 0 : window_.ChooseKeyframeToMarginalize();
    const WindowKeyframe removed = window_.MarginalizeKeyframe(index, &points);
    final_keyframes_.push_back({removed.id, removed.cam_from_world});
    for (VoObserver* o : observers_) o->OnKeyframeMarginalized(removed, points);
  }
  tracker_.SetReference(frame, reference_points_);
  reference_id_ = id;
  reference_rmse_ = -1;
  frames_since_keyframe_ = 0;
  return activated;
}

FrameStats VisualOdometry::AddFrame(const GreyImage& image, double timestamp) {
  const auto start = std::chrono::steady_clock::now();
  FrameStats stats;
  stats.index = records_.size();
  stats.timestamp = timestamp;
  CheckImageSize(image, cameras_[0].width(), cameras_[0].height(), "VO frame " + std::to_string(stats.index));
  auto frame = std::make_shared<Frame>(static_cast<int>(stats.index), timestamp, image, cameras_);
  if (stats.index == 0) {
    records_.push_back({timestamp, 0, SE3()});
    stats.activated_points = MakeKeyframe(frame, 0, SE3(), 0.0, 0.0);
    stats.keyframe = true;
    stats.status = "first";
  } else {
    const SE3 ref_cw = KeyframeCamFromWorld(reference_id_);
    const FrameRecord& last = records_.back();
    const SE3 last_cw = last.cur_from_ref * KeyframeCamFromWorld(last.reference_id);
    SE3 velocity;  // cur_from_last under constant velocity.
    if (records_.size() >= 2) {
      const FrameRecord& prev = records_[records_.size() - 2];
      velocity = last_cw * (prev.cur_from_ref * KeyframeCamFromWorld(prev.reference_id)).inverse();
    }
    const std::vector<SE3> hypotheses = {velocity * last_cw * ref_cw.inverse(), last_cw * ref_cw.inverse()};
    const double good_enough = last_rmse_ > 0 ? options_.hypothesis_rmse_ratio * last_rmse_ : 0.0;
    const TrackResult r = tracker_.Track(*frame, hypotheses, AffineBrightness(), good_enough);
    const auto tracked = std::chrono::steady_clock::now();
    stats.ms_tracking = Milliseconds(start, tracked);
    stats.status = StatusName(r.status);
    stats.rmse = r.rmse;
    stats.residuals = r.residuals;
    stats.inlier_ratio = r.inlier_ratio;
    stats.tracker_iterations = r.iterations;
    stats.hypotheses_tried = r.hypotheses_tried;
    stats.affine_a = r.affine.a, stats.affine_b = r.affine.b;
    const bool ok = r.status == TrackResult::Status::kOk;
    last_rmse_ = ok ? r.rmse : -1;
    const SE3 cur_from_ref = ok ? r.cur_from_ref : hypotheses[0];
    if (ok && options_.immature.trace) {
      TraceCandidates(*frame, cur_from_ref, r.affine, &stats);
      stats.ms_trace = Milliseconds(tracked, std::chrono::steady_clock::now());
    }
    records_.push_back({timestamp, reference_id_, cur_from_ref});
    ++frames_since_keyframe_;
    stats.keyframe_score = KeyframeScore(cur_from_ref, r.affine);
    if (ok && reference_rmse_ < 0) reference_rmse_ = r.rmse;
    const bool need = !ok || stats.keyframe_score > 1.0 || frames_since_keyframe_ >= options_.keyframes.max_interval ||
                      (reference_rmse_ > 0 && r.rmse > options_.keyframes.residual_growth * reference_rmse_);
    if (need) {
      const WindowKeyframe& ref = window_.keyframes()[window_.KeyframeIndex(reference_id_)];
      const AffineBrightness affine = ok ? r.affine : AffineBrightness();
      const double a = ref.a + affine.a, b = affine.b + std::exp(affine.a) * ref.b;
      records_.back() = {timestamp, static_cast<int>(stats.index), SE3()};
      const auto backend_start = std::chrono::steady_clock::now();
      stats.activated_points = MakeKeyframe(frame, stats.index, cur_from_ref * ref_cw, a, b);
      stats.keyframe = true;
      stats.ms_backend = Milliseconds(backend_start, std::chrono::steady_clock::now());
    }
  }
  stats.active_points = window_.num_active_points();
  stats.immature_points = static_cast<int>(
      std::count_if(candidates_.begin(), candidates_.end(), [](const ImmaturePoint& p) { return !p.dropped; }));
  stats.ms_total = Milliseconds(start, std::chrono::steady_clock::now());
  if (!observers_.empty()) {
    const FrameRecord& rec = records_.back();
    const SE3 world_from_cam = (rec.cur_from_ref * KeyframeCamFromWorld(rec.reference_id)).inverse();
    for (VoObserver* o : observers_) o->OnFrame(stats, world_from_cam);
  }
  return stats;
}

Trajectory VisualOdometry::Poses() const {
  Trajectory poses;
  for (const FrameRecord& r : records_) {
    poses.push_back({r.timestamp, (r.cur_from_ref * KeyframeCamFromWorld(r.reference_id)).inverse()});
  }
  return poses;
}

void VisualOdometry::Finish() {
  for (const WindowKeyframe& kf : window_.keyframes()) {
    std::vector<WindowPoint> points;
    for (const WindowPoint& p : window_.points()) {
      if (p.host_id == kf.id && p.state == PointState::kActive) points.push_back(p);
    }
    for (VoObserver* o : observers_) o->OnKeyframeMarginalized(kf, points);
  }
}

}  // namespace d3vo
