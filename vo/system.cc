#include "vo/system.h"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <tuple>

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
  CheckRange(prefix, "global_weight", global_weight, 0.0, 100.0);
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
  CheckRange(prefix, "degenerate_sigma", degenerate_sigma, 0.0, 1e6);
  CheckRange(prefix, "untracked_hold_weight", untracked_hold_weight, 0.0, 1e15);
  CheckRange(prefix, "pose_calibration_window", pose_calibration_window, 1, 1000000);
  CheckRange(prefix, "pose_calibration_min_samples", pose_calibration_min_samples, 1, 1000000);
  CheckRange(prefix, "max_prediction_sigmas", max_prediction_sigmas, 0.0, 1e6);
  CheckRange(prefix, "max_motion_jump", max_motion_jump, 0.0, 1e6);
  CheckRange(prefix, "min_motion_jump", min_motion_jump, 0.0, 1e6);
  CheckRange(prefix, "max_queued_frames", max_queued_frames, 1, 1000);
  selector.Check(sub("selector"));
  tracker.Check(sub("tracker"));
  CheckOption(pyramid_levels == 0 || tracker.levels <= pyramid_levels, sub("tracker"), "levels",
              std::to_string(tracker.levels) + " (pyramid_levels " + std::to_string(pyramid_levels) + ")",
              "at most pyramid_levels when both are set");
  immature.Check(sub("immature"));
  window.Check(sub("window"));
  step_check.Check(sub("step_check"));
  keyframes.Check(sub("keyframes"));
}

void VerifyTermsHaveInputs(const VoOptions& options, const PredictorCapabilities& predictor) {
  const auto refuse = [&](const std::string& term, const std::string& key, const std::string& off,
                          const std::string& needs, const std::string& why) {
    D3VO_THROW(ConfigError, term << " (" << key << ") needs " << needs << ", which " << predictor.name
                                 << " does not give" << (why.empty() ? "" : ": " + why)
                                 << "; it would act on nothing. Turn it off (--mode dso, or --set " << key << "=" << off
                                 << ") or use a predictor that gives it");
  };
  if (options.window.virtual_stereo_weight > 0 && !predictor.right_depth) {
    refuse("virtual stereo (Dd)", "vo.window.virtual_stereo_weight", "0", "a right-image depth",
           predictor.right_depth_missing);
  }
  if (options.window.uncertainty_alpha > 0 && !predictor.uncertainty) {
    refuse("uncertainty weighting (Du)", "vo.window.uncertainty_alpha", "0", "an uncertainty map",
           predictor.uncertainty_missing);
  }
  if (options.tracker.uncertainty_alpha > 0 && !predictor.uncertainty) {
    refuse("uncertainty weighting (Du)", "vo.tracker.uncertainty_alpha", "0", "an uncertainty map",
           predictor.uncertainty_missing);
  }
  if (options.tracker.pose_prior_weight > 0 && !predictor.pair) {
    refuse("the pose prior (Dp)", "vo.tracker.pose_prior_weight", "0", "relative-pose predictions", "");
  }
  if (options.window.pose_factor_weight > 0 && !predictor.pair) {
    refuse("the pose factors (Dp)", "vo.window.pose_factor_weight", "0", "relative-pose predictions", "");
  }
  if (options.pose_hypothesis && !predictor.pair) {
    refuse("the predicted pose hypothesis", "vo.pose_hypothesis", "false", "relative-pose predictions", "");
  }
}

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
  if (options.window.uncertainty_alpha > 0 || options.tracker.uncertainty_alpha > 0) {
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
  return out.tellp() > 0 ? out.str() : "none of D3VO's terms on";
}

VisualOdometry::VisualOdometry(const PinholeCamera& camera, const VoOptions& options, Predictor* predictor)
    : options_(options), predictor_(predictor), window_(options.window), tracker_(options.tracker),
      step_check_(options.step_check) {
  options_.Check("vo");
  D3VO_CHECK_AS(ConfigError, predictor != nullptr, "the VO needs a depth predictor");
  VerifyTermsHaveInputs(options_, predictor->Capabilities());
  int levels = options_.pyramid_levels;
  if (levels == 0) {
    levels = 1;
    while (levels < 6 && (camera.height() >> levels) >= 24 && (camera.width() >> levels) >= 24) ++levels;
  }
  cameras_ = CameraPyramid(camera, levels);
  pose_calibration_ = PoseErrorCalibration(options_.pose_calibration_window, options_.pose_calibration_min_samples);
  if (options_.threading == Threading::kSplit) mapper_ = std::thread(&VisualOdometry::MappingLoop, this);
}

VisualOdometry::~VisualOdometry() {
  if (!mapper_.joinable()) return;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  changed_.notify_all();
  mapper_.join();
}

// ------------------------------------------------------------------------------- mapper side

SE3 VisualOdometry::MapperCamFromWorld(int id) const {
  const int k = window_.KeyframeIndex(id);
  if (k >= 0) return window_.keyframes()[k].cam_from_world;
  for (auto it = final_keyframes_.rbegin(); it != final_keyframes_.rend(); ++it) {
    if (it->first == id) return it->second;
  }
  D3VO_THROW(InternalError, "keyframe " << id << " is unknown");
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
  if (candidates_host_ < 0 || window_.KeyframeIndex(candidates_host_) < 0) return 0;
  std::vector<const ImmaturePoint*> usable;
  for (const ImmaturePoint& p : candidates_) {
    if (CanActivate(p, options_.immature)) usable.push_back(&p);
  }
  // An even share of the usable candidates, starting from the predictor's inverse depth fused with
  // the traced one; the predictor's stays the prior.
  const double stride = std::max(1.0, static_cast<double>(usable.size()) / options_.points_per_keyframe);
  int added = 0;
  for (double s = 0; s < usable.size(); s += stride) {
    const ImmaturePoint& p = *usable[static_cast<size_t>(s)];
    added += window_.AddPoint(candidates_host_, p.uv, p.FusedIdepth(options_.window.depth_prior_sigma), p.idepth_prior,
                              &candidates_depth_, &candidates_uncertainty_);
  }
  candidates_.clear();
  const bool virtual_stereo = window_.keyframes()[window_.KeyframeIndex(candidates_host_)].virtual_stereo != nullptr;
  std::lock_guard<std::mutex> lock(mutex_);
  if (virtual_stereo && options_.window.virtual_stereo_weight > 0) mapper_usage_.virtual_stereo_points += added;
  if (options_.window.uncertainty_alpha > 0 && !candidates_uncertainty_.empty()) {
    mapper_usage_.uncertainty_points += added;
  }
  return added;
}

std::pair<int, int> VisualOdometry::TraceCandidates(const MappingJob& job) {
  std::pair<int, int> counts(0, 0);
  if (!job.tracked || !options_.immature.trace || candidates_.empty()) return counts;
  const int host_index = window_.KeyframeIndex(candidates_host_);
  const int ref_index = window_.KeyframeIndex(job.reference_id);
  if (host_index < 0 || ref_index < 0) return counts;
  // The frame relative to the candidates' host (the tracker's reference may be an older keyframe).
  const WindowKeyframe& host = window_.keyframes()[host_index];
  const WindowKeyframe& ref = window_.keyframes()[ref_index];
  const SE3 frame_from_host = job.cur_from_ref * ref.cam_from_world * host.cam_from_world.inverse();
  const double a = ref.a + job.affine.a, b = job.affine.b + std::exp(job.affine.a) * ref.b;
  const AffineBrightness affine = AffineBrightness::Relative(host.a, host.b, a, b).WithScale();
  for (ImmaturePoint& p : candidates_) {
    if (p.dropped) continue;
    const TraceStatus s =
        TraceImmaturePoint(job.frame->camera(0), job.frame->level(0), frame_from_host, affine, options_.immature, &p);
    counts.first += s == TraceStatus::kGood;
    counts.second += s == TraceStatus::kOutlier;
  }
  return counts;
}

std::pair<KeyframePrediction, double> VisualOdometry::PredictKeyframe(const Frame& frame, size_t source_index) const {
  const auto start = std::chrono::steady_clock::now();
  PredictorFrame input;
  input.index = source_index;
  input.timestamp = frame.timestamp();
  input.grey = &frame.image();
  input.rgb = frame.colour();
  KeyframePrediction prediction = predictor_->PredictKeyframe(input);
  return {std::move(prediction), Milliseconds(start, std::chrono::steady_clock::now())};
}

int VisualOdometry::MakeKeyframe(const MappingJob& job, double* ms_predict, double* ms_waited) {
  const std::shared_ptr<Frame>& frame = job.frame;
  const int id = static_cast<int>(job.index);
  // The pose and brightness from tracking, on the reference's latest estimate.
  SE3 cam_from_world;
  double a = 0.0, b = 0.0;
  if (job.reference_id >= 0) {
    const int k = window_.KeyframeIndex(job.reference_id);
    cam_from_world = job.cur_from_ref * MapperCamFromWorld(job.reference_id);
    if (k >= 0) {
      const WindowKeyframe& ref = window_.keyframes()[k];
      a = ref.a + job.affine.a, b = job.affine.b + std::exp(job.affine.a) * ref.b;
    }
  }
  window_.AddKeyframe(frame, id, cam_from_world, a, b);
  if (!job.tracked && job.reference_id >= 0 && options_.untracked_hold_weight > 0) {
    window_.HoldKeyframe(id, options_.untracked_hold_weight);
  }
  if (job.pose_factor && window_.KeyframeIndex(job.pose_factor->first_id) >= 0) {
    window_.AddPoseFactor(*job.pose_factor);
    std::lock_guard<std::mutex> lock(mutex_);
    ++mapper_usage_.pose_factor_keyframes;
  }
  const int activated = ActivateCandidates();
  const auto wait_start = std::chrono::steady_clock::now();
  std::pair<KeyframePrediction, double> timed =
      job.prediction.valid() ? job.prediction.get() : PredictKeyframe(*frame, job.source_index);
  *ms_waited = Milliseconds(wait_start, std::chrono::steady_clock::now());
  *ms_predict = timed.second;
  KeyframePrediction prediction = std::move(timed.first);
  GreyImage depth = std::move(prediction.depth);
  if (depth.empty()) depth = GreyImage(frame->camera(0).width(), frame->camera(0).height(), 0.0f);  // None: inherited.
  GreyImage uncertainty = std::move(prediction.uncertainty);
  if (!uncertainty.empty())
    CheckImageSize(uncertainty, frame->camera(0).width(), frame->camera(0).height(), "predicted uncertainty");
  CheckImageSize(depth, frame->camera(0).width(), frame->camera(0).height(), "predicted depth");
  if (options_.window.virtual_stereo_weight > 0 && !prediction.right_depth.empty()) {
    D3VO_CHECK_AS(DataError, prediction.baseline > 0,
                  "the predictor gave a right depth without its baseline (needed for virtual stereo)");
    CheckImageSize(prediction.right_depth, frame->camera(0).width(), frame->camera(0).height(),
                   "predicted right depth");
    double scale = 1.0;
    if (options_.virtual_stereo_scale == VirtualStereoScale::kLeft) {
      const double k = RightToLeftDepthScale(depth, prediction.right_depth, frame->camera(0).fx(), prediction.baseline);
      if (k > 0 && std::isfinite(k)) scale = k;
      float* z = prediction.right_depth.data();
      for (size_t i = 0, n = static_cast<size_t>(prediction.right_depth.width()) * prediction.right_depth.height();
           i < n; ++i) {
        z[i] *= static_cast<float>(scale);
      }
    }
    window_.SetVirtualStereo(id, MakeVirtualStereoImage(frame->level(0), prediction.right_depth, frame->camera(0).fx(),
                                                        prediction.baseline));
    std::lock_guard<std::mutex> lock(mutex_);
    ++mapper_usage_.virtual_stereo_keyframes;
    mapper_usage_.virtual_stereo_scale_sum += scale;
  }
  InheritWindowDepth(frame->camera(0), cam_from_world, id, &depth);
  const std::vector<SelectedPixel> pixels = SelectPixels(*frame, options_.selector);
  std::vector<TrackPoint> points;
  std::vector<const SelectedPixel*> with_depth;
  for (const SelectedPixel& p : pixels) {
    const float z = depth.at(static_cast<int>(p.uv.x()), static_cast<int>(p.uv.y()));
    if (!(z > 0) || !std::isfinite(z)) continue;
    const float sigma =
        uncertainty.empty() ? -1.0f : uncertainty.at(static_cast<int>(p.uv.x()), static_cast<int>(p.uv.y()));
    points.push_back({p.uv, 1.0 / z, sigma});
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
  candidates_host_ = id;
  candidates_depth_ = std::move(depth);
  candidates_uncertainty_ = std::move(uncertainty);
  // The tracker can go on with the new reference while the window is optimized.
  const bool from_window = options_.track_against != TrackAgainst::kPrediction;
  const std::vector<TrackPoint> predicted = from_window ? points : std::vector<TrackPoint>();
  Publish(frame, std::move(points), {});
  if (window_.keyframes().size() >= 2) window_.Optimize();
  if (from_window && window_.keyframes().size() >= 2) {
    std::vector<TrackPoint> reference =
        WindowReference(options_.track_against == TrackAgainst::kBoth ? predicted : std::vector<TrackPoint>());
    // Too few window points (the start): the prediction stays the reference.
    if (reference.size() >= 200) Publish(frame, std::move(reference), {});
  }
  std::vector<std::pair<int, SE3>> marginalized;
  while (static_cast<int>(window_.keyframes().size()) > options_.window.max_keyframes) {
    std::vector<WindowPoint> gone;
    const int index = options_.marginalize == Marginalize::kOldest ? 0 : window_.ChooseKeyframeToMarginalize();
    const WindowKeyframe removed = window_.MarginalizeKeyframe(index, &gone);
    final_keyframes_.push_back({removed.id, removed.cam_from_world});
    marginalized.push_back(final_keyframes_.back());
    for (VoObserver* o : observers_) o->OnKeyframeMarginalized(removed, gone);
  }
  Publish(nullptr, {}, std::move(marginalized));
  return activated;
}

std::vector<TrackPoint> VisualOdometry::WindowReference(const std::vector<TrackPoint>& fill) const {
  const WindowKeyframe& newest = window_.keyframes().back();
  const PinholeCamera& cam = newest.frame->camera(0);
  const int w = cam.width(), h = cam.height();
  std::map<int, TrackPoint> by_pixel;  // Key y * w + x: one point per pixel, the nearest.
  for (const WindowPoint& p : window_.points()) {
    if (p.state != PointState::kActive || !(p.idepth > 0)) continue;
    const int k = window_.KeyframeIndex(p.host_id);
    if (k < 0) continue;
    const WindowKeyframe& host = window_.keyframes()[k];
    const Vec3 x_host = host.frame->camera(0).Ray(p.uv) / p.idepth;
    const Vec3 x_new = newest.cam_from_world * (host.cam_from_world.inverse() * x_host);
    Vec2 uv;
    if (!(x_new.z() > 1e-3) || !cam.Project(x_new, &uv)) continue;
    const int x = static_cast<int>(std::lround(uv.x())), y = static_cast<int>(std::lround(uv.y()));
    if (x < 0 || y < 0 || x >= w || y >= h) continue;
    TrackPoint t{uv, 1.0 / x_new.z(), -1.0f};
    if (!candidates_uncertainty_.empty() && p.host_id == newest.id) t.uncertainty = candidates_uncertainty_.at(x, y);
    const auto [it, inserted] = by_pixel.emplace(y * w + x, t);
    if (!inserted && t.idepth > it->second.idepth) it->second = t;
  }
  std::vector<TrackPoint> out;
  out.reserve(by_pixel.size() + fill.size());
  for (const auto& [key, t] : by_pixel) out.push_back(t);
  if (!fill.empty()) {
    // The prediction where no window point lies within 2 pixels.
    std::vector<char> covered(static_cast<size_t>(w) * h, 0);
    for (const auto& [key, t] : by_pixel) {
      const int x0 = key % w, y0 = key / w;
      for (int y = std::max(0, y0 - 2); y <= std::min(h - 1, y0 + 2); ++y) {
        for (int x = std::max(0, x0 - 2); x <= std::min(w - 1, x0 + 2); ++x)
          covered[static_cast<size_t>(y) * w + x] = 1;
      }
    }
    for (const TrackPoint& t : fill) {
      const int x = static_cast<int>(std::lround(t.uv.x())), y = static_cast<int>(std::lround(t.uv.y()));
      if (x >= 0 && y >= 0 && x < w && y < h && !covered[static_cast<size_t>(y) * w + x]) out.push_back(t);
    }
  }
  return out;
}

void VisualOdometry::Publish(const std::shared_ptr<const Frame>& reference, std::vector<TrackPoint> points,
                             std::vector<std::pair<int, SE3>> marginalized) {
  std::vector<std::pair<int, SE3>> poses = std::move(marginalized);
  for (const WindowKeyframe& kf : window_.keyframes()) poses.push_back({kf.id, kf.cam_from_world});
  {
    // Merged into what the tracker has not adopted yet; later poses win.
    std::lock_guard<std::mutex> lock(mutex_);
    if (!publication_) publication_ = std::make_unique<Publication>();
    if (reference) {
      publication_->frame = reference;
      publication_->reference_id = reference->id();
      publication_->points = std::move(points);
    }
    publication_->poses.insert(publication_->poses.end(), poses.begin(), poses.end());
  }
  changed_.notify_all();
}

void VisualOdometry::RunJob(const MappingJob& job) {
  const auto start = std::chrono::steady_clock::now();
  MappingStats stats;
  std::tie(stats.traced_good, stats.traced_outliers) = TraceCandidates(job);
  const auto traced = std::chrono::steady_clock::now();
  stats.ms_trace = Milliseconds(start, traced);
  if (job.keyframe) {
    double waited = 0.0;
    stats.activated_points = MakeKeyframe(job, &stats.ms_predict, &waited);
    stats.ms_backend = Milliseconds(traced, std::chrono::steady_clock::now()) - waited;
  }
  stats.active_points = window_.num_active_points();
  stats.immature_points = static_cast<int>(
      std::count_if(candidates_.begin(), candidates_.end(), [](const ImmaturePoint& c) { return !c.dropped; }));
  // Summed until a frame reports them (split: the tracker may not look after every job).
  std::lock_guard<std::mutex> lock(mutex_);
  mapping_stats_.traced_good += stats.traced_good;
  mapping_stats_.traced_outliers += stats.traced_outliers;
  mapping_stats_.activated_points += stats.activated_points;
  mapping_stats_.ms_trace += stats.ms_trace;
  mapping_stats_.ms_predict += stats.ms_predict;
  mapping_stats_.ms_backend += stats.ms_backend;
  mapping_stats_.active_points = stats.active_points;
  mapping_stats_.immature_points = stats.immature_points;
}

void VisualOdometry::MappingLoop() {
  for (;;) {
    MappingJob job;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      changed_.wait(lock, [&] { return stop_ || !queue_.empty(); });
      if (queue_.empty()) return;  // Stopped with nothing left.
      job = std::move(queue_.front());
      queue_.pop_front();
      busy_ = true;
    }
    try {
      RunJob(job);
    } catch (...) {
      std::lock_guard<std::mutex> lock(mutex_);
      if (!mapping_error_) mapping_error_ = std::current_exception();
      queue_.clear();
    }
    {
      std::lock_guard<std::mutex> lock(mutex_);
      busy_ = false;
    }
    changed_.notify_all();
  }
}

// ------------------------------------------------------------------------------ tracker side

void VisualOdometry::RethrowMappingError() {
  std::exception_ptr error;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    error = mapping_error_;
  }
  if (error) std::rethrow_exception(error);
}

void VisualOdometry::Submit(MappingJob job) {
  if (!mapper_.joinable()) {
    RunJob(job);
    return;
  }
  // The keyframe's prediction does not need the window: start it now, beside whatever the mapper
  // has still to finish (the previous keyframe's optimization, queued traces), so that the mapper
  // rarely waits for it and the tracker, waiting for the new reference, waits less. (Predictors
  // are called from several threads: vo/predictor.h.)
  if (job.keyframe) {
    job.prediction = std::async(std::launch::async, [this, frame = job.frame, index = job.source_index] {
                       return PredictKeyframe(*frame, index);
                     }).share();
  }
  std::unique_lock<std::mutex> lock(mutex_);
  // Tracking may run ahead of the mapping by a few frames, not more.
  changed_.wait(lock, [&] { return mapping_error_ || static_cast<int>(queue_.size()) < options_.max_queued_frames; });
  if (mapping_error_) return;
  queue_.push_back(std::move(job));
  lock.unlock();
  changed_.notify_all();
}

void VisualOdometry::WaitForMapping(bool rethrow) {
  if (mapper_.joinable()) {
    std::unique_lock<std::mutex> lock(mutex_);
    changed_.wait(lock, [&] { return queue_.empty() && !busy_; });
  }
  if (rethrow) RethrowMappingError();
  AdoptPublication();
}

void VisualOdometry::WaitForReference(int id) {
  if (mapper_.joinable()) {
    std::unique_lock<std::mutex> lock(mutex_);
    changed_.wait(lock, [&] {
      return mapping_error_ || reference_id_ == id || (publication_ && publication_->reference_id == id);
    });
  }
  RethrowMappingError();
  AdoptPublication();
}

void VisualOdometry::AdoptPublication() {
  std::unique_ptr<Publication> p;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    p = std::move(publication_);
  }
  if (!p) return;
  for (const auto& [id, pose] : p->poses) keyframe_poses_[id] = pose;
  // A new reference, or new points for the same one (the window's after an optimization).
  if (p->frame) {
    tracker_.SetReference(p->frame, p->points);
    reference_has_sigma_ =
        std::any_of(p->points.begin(), p->points.end(), [](const TrackPoint& t) { return t.uncertainty > 0; });
    reference_points_ = std::move(p->points);
    if (p->reference_id != reference_id_) reference_rmse_ = -1;
    reference_id_ = p->reference_id;
    if (reference_id_ >= pending_keyframe_) pending_keyframe_ = -1;
  }
}

SE3 VisualOdometry::KeyframeCamFromWorld(int id) const {
  const auto it = keyframe_poses_.find(id);
  D3VO_CHECK_AS(InternalError, it != keyframe_poses_.end(), "keyframe " << id << " is unknown");
  return it->second;
}

double VisualOdometry::KeyframeScore(const SE3& cur_from_ref, const AffineBrightness& affine) const {
  // DSO's flow indicators: over the reference points that land inside the current image, the RMS
  // pixel shift of the translation alone and of the full motion, each taken with +t and -t (so
  // that forward and backward motion count alike). Points that left the image do not count.
  const PinholeCamera& cam = cameras_[0];
  const double max_u = cam.width() - 3.0, max_v = cam.height() - 3.0;
  const Mat3 rotation = cur_from_ref.rotation().matrix();
  const Vec3 t = cur_from_ref.translation();
  double sum_t = 0, sum_full = 0;
  int n = 0;
  const auto shift = [&](const Vec3& x, const Vec2& from) {
    Vec2 uv;
    return cam.Project(x, &uv) ? (uv - from).squaredNorm() : -1.0;
  };
  for (size_t i = 0; i < reference_points_.size(); i += 8) {
    const TrackPoint& p = reference_points_[i];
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
  const KeyframePolicyOptions& o = options_.keyframes;
  return o.global_weight * (o.flow_translation_weight * scale * std::sqrt(sum_t / n) +
                            o.flow_weight * scale * std::sqrt(sum_full / n) + o.exposure_weight * std::abs(affine.a));
}

FrameStats VisualOdometry::AddFrame(const GreyImage& image, double timestamp, size_t source_index,
                                    const RgbImage* colour) {
  const auto start = std::chrono::steady_clock::now();
  RethrowMappingError();
  AdoptPublication();
  FrameStats stats;
  stats.index = records_.size();
  stats.source_index = source_index;
  stats.timestamp = timestamp;
  CheckImageSize(image, cameras_[0].width(), cameras_[0].height(), "VO frame " + std::to_string(stats.index));
  auto frame = std::make_shared<Frame>(static_cast<int>(stats.index), timestamp, image, cameras_, 1.0, colour);
  MappingJob job;
  job.frame = frame;
  job.index = stats.index;
  job.source_index = source_index;
  if (stats.index == 0) {
    records_.push_back({timestamp, 0, SE3()});
    keyframe_poses_[0] = SE3();
    last_was_keyframe_ = true;
    chain_valid_ = true, chain_ = SE3(), chain_information_.setZero();
    job.keyframe = true;
    stats.keyframe = true;
    stats.status = FrameStatus::kFirst;
    Submit(std::move(job));
    WaitForReference(0);  // The first keyframe is the reference of the second frame.
  } else {
    const SE3 ref_cw = KeyframeCamFromWorld(reference_id_);
    const FrameRecord& last = records_.back();
    const SE3 last_cw = last.cur_from_ref * KeyframeCamFromWorld(last.reference_id);
    SE3 velocity;  // cur_from_last under constant velocity.
    if (records_.size() >= 2) {
      const FrameRecord& prev = records_[records_.size() - 2];
      velocity = last_cw * (prev.cur_from_ref * KeyframeCamFromWorld(prev.reference_id)).inverse();
    }
    std::vector<SE3> hypotheses = {velocity * last_cw * ref_cw.inverse(), last_cw * ref_cw.inverse()};
    std::optional<PairPrediction> pair;
    bool calibrate = false;  // The prediction's information is learned online (calibrate_pose_information).
    if (UsesPredictedPoses() && !last_image_.empty()) {
      PredictorFrame previous, current;
      previous.index = last_source_index_, previous.timestamp = last_timestamp_, previous.grey = &last_image_;
      previous.rgb = last_colour_.empty() ? nullptr : &last_colour_;
      current.index = source_index, current.timestamp = timestamp, current.grey = &image, current.rgb = colour;
      const auto pose_start = std::chrono::steady_clock::now();
      pair = predictor_->PredictPair(previous, current);
      stats.ms_pose = Milliseconds(pose_start, std::chrono::steady_clock::now());
      calibrate = pair && (options_.calibrate_pose_information == PoseCalibration::kOn ||
                           (options_.calibrate_pose_information == PoseCalibration::kAuto && pair->nominal_information));
      if (calibrate && pose_calibration_.ready()) {
        pair->information = pose_calibration_.Information(pair->information);
        stats.pose_calibrated = true;
        stats.calibrated_translation_sigma = pose_calibration_.sigma().head<3>().norm() / std::sqrt(3.0);
      }
    }
    if (pair && chain_valid_) {
      const TrackPrior composed =
          ComposePosePrior(chain_, chain_information_, pair->second_from_first, pair->information);
      chain_ = composed.cur_from_ref, chain_information_ = composed.information;
    } else {
      chain_valid_ = false;
    }
    if (pair && options_.pose_hypothesis) {
      hypotheses.insert(hypotheses.begin(), pair->second_from_first * last_cw * ref_cw.inverse());
      stats.pose_predicted = true;
    }
    // Good enough: within the ratio of the previous frame's RMSE and of the latest first RMSE on a
    // keyframe (frames far from their keyframe track with larger residuals, and a wrong motion
    // hypothesis must not pass against those).
    const double rmse_bound = first_rmse_ > 0 && last_rmse_ > 0 ? std::min(last_rmse_, first_rmse_) : last_rmse_;
    const double good_enough = rmse_bound > 0 ? options_.hypothesis_rmse_ratio * rmse_bound : 0.0;
    // Brightness starts where the previous frame ended when it was tracked against the same keyframe
    // (the keyframe itself: no change), then the predicted a, b on top (I_cur ~ a I_last + b).
    const bool last_on_reference =
        last_was_keyframe_ ? last.reference_id == reference_id_ : last_affine_reference_ == reference_id_;
    AffineBrightness start_affine = last_affine_reference_ == reference_id_ ? last_affine_ : AffineBrightness();
    if (pair && last_on_reference && pair->a > 0) {
      const AffineBrightness last_affine = last_was_keyframe_ ? AffineBrightness() : last_affine_;
      start_affine.a = last_affine.a + std::log(pair->a);
      start_affine.b = pair->a * last_affine.b + pair->b;
    }
    // The deep-pose prior: the previous frame's estimate (exact when it is the reference keyframe)
    // composed with the predicted motion; none when the previous frame's pose is not known against
    // this keyframe.
    std::optional<TrackPrior> prior;
    if (pair && last_on_reference && options_.tracker.pose_prior_weight > 0) {
      prior = ComposePosePrior(last_cw * ref_cw.inverse(), last_was_keyframe_ ? Mat6::Zero() : last_information_,
                               pair->second_from_first, pair->information);
      stats.pose_prior = true;
    }
    const TrackResult r = tracker_.Track(*frame, hypotheses, start_affine, good_enough, prior ? &*prior : nullptr);
    tracker_usage_.pose_prior_frames += stats.pose_prior;
    tracker_usage_.pose_hypothesis_frames += stats.pose_predicted;
    tracker_usage_.uncertainty_tracked_frames += options_.tracker.uncertainty_alpha > 0 && reference_has_sigma_;
    stats.ms_tracking = Milliseconds(start, std::chrono::steady_clock::now()) - stats.ms_pose;
    stats.status = r.status == TrackResult::Status::kOk     ? FrameStatus::kOk
                   : r.status == TrackResult::Status::kLost ? FrameStatus::kLost
                                                            : FrameStatus::kDiverged;
    stats.rmse = r.rmse;
    stats.reason = r.reason;
    stats.weakest_sigma = r.weakest_sigma;
    stats.residuals = r.residuals;
    stats.inlier_ratio = r.inlier_ratio;
    stats.tracker_iterations = r.iterations;
    stats.hypotheses_tried = r.hypotheses_tried;
    stats.hypothesis = r.hypothesis;
    stats.affine_a = r.affine.a, stats.affine_b = r.affine.b;
    bool ok = r.status == TrackResult::Status::kOk;
    // The motion prior: the predicted relative pose, else constant velocity (from the last two
    // poses, from the third frame on).
    const bool have_velocity = records_.size() >= 2;
    std::optional<SE3> expected_motion;
    if (pair) {
      expected_motion = pair->second_from_first;
    } else if (have_velocity) {
      expected_motion = velocity;
    }
    if (ok) {
      const double depth = tracker_.reference_median_depth();
      const auto displacement = [&](const SE3& m) {
        return m.translation().norm() + depth * RotationAngle(m.rotation());
      };
      std::ostringstream why;
      // Implausible only when the tracked motion disagrees with every motion prior there is: a
      // network's pose may be poor where tracking is fine, and constant velocity fails on sharp
      // turns, but a track that slides away disagrees with both.
      const SE3 tracked_motion = r.cur_from_ref * (last_cw * ref_cw.inverse()).inverse();
      bool implausible = true;  // By every prior consulted (constant velocity always among them).
      std::ostringstream against;
      if (pair && options_.max_prediction_sigmas > 0) {
        const SE3 off = tracked_motion * pair->second_from_first.inverse();
        const Vec6 e = off.Log();
        stats.prediction_sigmas = std::sqrt(std::max(0.0, e.dot(pair->information * e)));
        stats.motion_jump = displacement(off);
        implausible = implausible && stats.prediction_sigmas > options_.max_prediction_sigmas;
        against << stats.motion_jump << " m (" << stats.prediction_sigmas
                << " standard deviations) from the predicted pose (limit " << options_.max_prediction_sigmas << ")";
      }
      if (have_velocity && options_.max_motion_jump > 0) {
        const double jump = displacement(tracked_motion * velocity.inverse());
        const double limit = options_.max_motion_jump * displacement(velocity) + options_.min_motion_jump;
        if (!pair) stats.motion_jump = jump;
        implausible = implausible && jump > limit;
        against << (against.tellp() > 0 ? " and " : "") << jump << " m from constant velocity (limit " << limit
                << " m)";
      }
      // Constant velocity must be among them (from the third frame on): a poor pose network alone
      // never marks a frame.
      if (implausible && have_velocity && options_.max_motion_jump > 0) {
        why << "tracked motion " << against.str();
      }
      if (options_.degenerate_sigma > 0 && r.weakest_sigma > options_.degenerate_sigma) {
        why << (why.tellp() > 0 ? "; " : "") << "the image constrains the pose to " << r.weakest_sigma
            << " m along its weakest direction (limit " << options_.degenerate_sigma << " m)";
      }
      if (why.tellp() > 0) {
        ok = false;
        stats.status = FrameStatus::kDegenerate;
        stats.reason = why.str();
      } else {
        stats.reason = step_check_.Add(tracked_motion.translation().norm(), r.rmse);
        stats.trusted = stats.reason.empty();
      }
    }
    // The prediction's error as this frame's image alone sees it, for the calibration.
    if (ok && calibrate && last_on_reference) {
      // (Without a prior, r.information is the photometric one and this is the plain offset.)
      const SE3 mean = prior ? prior->cur_from_ref : pair->second_from_first * last_cw * ref_cw.inverse();
      pose_calibration_.Add(
          PoseErrorCalibration::ImageOnlyError(r.cur_from_ref, mean, r.information, r.photometric_information));
    }
    // A frame that did not track takes the motion prior's pose.
    if (!ok && expected_motion) {
      hypotheses[0] = *expected_motion * last_cw * ref_cw.inverse();
    }
    last_rmse_ = ok ? r.rmse : -1;
    last_affine_ = r.affine;
    last_affine_reference_ = ok ? reference_id_ : -1;
    last_information_ = r.information;
    const SE3 cur_from_ref = ok ? r.cur_from_ref : hypotheses[0];
    records_.push_back({timestamp, reference_id_, cur_from_ref});
    ++frames_since_keyframe_;
    stats.keyframe_score = KeyframeScore(cur_from_ref, r.affine);
    if (ok && reference_rmse_ < 0) reference_rmse_ = first_rmse_ = r.rmse;
    // While a keyframe awaits publication (split, not waiting for it) the criteria would measure
    // against the previous reference: only a frame that did not track makes another.
    const bool pending = pending_keyframe_ >= 0;
    const bool need =
        !ok || (!pending && (stats.keyframe_score > 1.0 || frames_since_keyframe_ >= options_.keyframes.max_interval ||
                             (reference_rmse_ > 0 && r.rmse > options_.keyframes.residual_growth * reference_rmse_)));
    job.tracked = ok;
    job.reference_id = reference_id_;
    job.cur_from_ref = cur_from_ref;
    job.affine = ok ? r.affine : AffineBrightness();
    job.keyframe = need;
    last_was_keyframe_ = job.keyframe;
    if (job.keyframe && chain_valid_ && options_.window.pose_factor_weight > 0) {
      PoseFactor f;
      // The chain starts at the latest keyframe decided (not yet the reference while pending).
      f.first_id = pending ? pending_keyframe_ : reference_id_, f.second_id = static_cast<int>(stats.index);
      f.second_from_first = chain_, f.information = chain_information_;
      job.pose_factor = f;
      stats.pose_factor = true;
    }
    if (job.keyframe) {
      chain_valid_ = true, chain_ = SE3(), chain_information_.setZero();
      stats.keyframe = true;
      frames_since_keyframe_ = 0;
      reference_rmse_ = -1;
      records_.back() = {timestamp, static_cast<int>(stats.index), SE3()};
      keyframe_poses_[static_cast<int>(stats.index)] = cur_from_ref * ref_cw;  // Until the mapper's estimate.
    }
    const bool keyframe = job.keyframe;
    Submit(std::move(job));
    // The next frame is tracked against this keyframe: wait until the mapper has published it (its
    // depth and points; the optimization runs on in the background). Split without waiting: the
    // next frames track against the previous reference until then (not after a failed frame: that
    // reference did not hold).
    const bool wait = keyframe && (!mapper_.joinable() || options_.wait_for_keyframe || !ok);
    if (wait) {
      WaitForReference(static_cast<int>(stats.index));
    } else {
      if (keyframe) pending_keyframe_ = static_cast<int>(stats.index);
      RethrowMappingError();
      AdoptPublication();
    }
  }
  MappingStats mapping;
  {
    // Each job's work is reported once (split: with the frame that finds it done).
    std::lock_guard<std::mutex> lock(mutex_);
    mapping = mapping_stats_;
    mapping_stats_.traced_good = mapping_stats_.traced_outliers = mapping_stats_.activated_points = 0;
    mapping_stats_.ms_trace = mapping_stats_.ms_predict = mapping_stats_.ms_backend = 0.0;
  }
  stats.ms_trace = mapping.ms_trace;
  stats.ms_predict = mapping.ms_predict;
  stats.ms_backend = mapping.ms_backend;
  stats.active_points = mapping.active_points;
  stats.immature_points = mapping.immature_points;
  stats.traced_good = mapping.traced_good;
  stats.traced_outliers = mapping.traced_outliers;
  stats.activated_points = mapping.activated_points;
  if (UsesPredictedPoses()) {
    last_image_ = image;
    last_colour_ = colour != nullptr ? *colour : RgbImage();
    last_source_index_ = source_index;
    last_timestamp_ = timestamp;
  }
  ++tracker_usage_.frames;
  tracker_usage_.keyframes += stats.keyframe;
  stats.ms_total = Milliseconds(start, std::chrono::steady_clock::now());
  if (!observers_.empty()) {
    const FrameRecord& rec = records_.back();
    const SE3 world_from_cam = (rec.cur_from_ref * KeyframeCamFromWorld(rec.reference_id)).inverse();
    for (VoObserver* o : observers_) o->OnFrame(stats, world_from_cam);
  }
  return stats;
}

Trajectory VisualOdometry::Poses() {
  WaitForMapping(false);  // After a mapping error too: the poses so far.
  Trajectory poses;
  for (const FrameRecord& r : records_) {
    poses.push_back({r.timestamp, (r.cur_from_ref * KeyframeCamFromWorld(r.reference_id)).inverse()});
  }
  return poses;
}

TermUsage VisualOdometry::Usage() {
  WaitForMapping(false);
  TermUsage u = tracker_usage_;
  std::lock_guard<std::mutex> lock(mutex_);
  u.virtual_stereo_keyframes = mapper_usage_.virtual_stereo_keyframes;
  u.virtual_stereo_points = mapper_usage_.virtual_stereo_points;
  u.virtual_stereo_scale_sum = mapper_usage_.virtual_stereo_scale_sum;
  u.uncertainty_points = mapper_usage_.uncertainty_points;
  u.pose_factor_keyframes = mapper_usage_.pose_factor_keyframes;
  return u;
}

void VisualOdometry::Finish() {
  WaitForMapping(true);
  for (const WindowKeyframe& kf : window_.keyframes()) {
    std::vector<WindowPoint> points;
    for (const WindowPoint& p : window_.points()) {
      if (p.host_id == kf.id && p.state == PointState::kActive) points.push_back(p);
    }
    for (VoObserver* o : observers_) o->OnKeyframeMarginalized(kf, points);
  }
}

}  // namespace d3vo
