#include "vo/mapper.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <tuple>

#include "common/error.h"
#include "common/image_io.h"
#include "vo/keyframe_policy.h"
#include "vo/pixel_selector.h"
#include "vo/virtual_stereo.h"

namespace d3vo {
Mapper::Mapper(const VoOptions& options, Predictor* predictor, const std::vector<VoObserver*>* observers,
               bool threaded)
    : options_(options), predictor_(predictor), observers_(observers), window_(options.window) {
  if (threaded) thread_ = std::thread(&Mapper::Loop, this);
}

Mapper::~Mapper() {
  if (!thread_.joinable()) return;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  changed_.notify_all();
  thread_.join();
}

// --------------------------------------------------------------------------- the mapping work

SE3 Mapper::CamFromWorld(int id) const {
  const int k = window_.KeyframeIndex(id);
  if (k >= 0) return window_.keyframes()[k].cam_from_world;
  for (auto it = final_keyframes_.rbegin(); it != final_keyframes_.rend(); ++it) {
    if (it->first == id) return it->second;
  }
  D3VO_THROW(InternalError, "keyframe " << id << " is unknown");
}

// Where the predictor has no depth (e.g. a stereo stand-in without a right image), pixels take the
// inverse depth of the window's active points projected into the new keyframe (3x3 splats).
void Mapper::InheritWindowDepth(const PinholeCamera& cam, const SE3& cam_from_world, int new_id,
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

int MaskMovedObjects(const std::vector<Vec3>& points, const PinholeCamera& camera, double margin, int radius,
                     GreyImage* depth, std::vector<char>* moved) {
  moved->assign(points.size(), 0);
  struct Found {
    int x, y;
    double z;
  };
  std::vector<Found> found;
  for (size_t i = 0; i < points.size(); ++i) {
    const Vec3& x = points[i];
    Vec2 uv;
    if (!(x.z() > 1e-3) || !camera.Project(x, &uv) || !camera.InImage(uv, 1)) continue;
    const int u = static_cast<int>(std::lround(uv.x())), v = static_cast<int>(std::lround(uv.y()));
    const float seen = depth->at(u, v);
    if (!(seen > 0) || !(x.z() < (1.0 - margin) * seen)) continue;
    (*moved)[i] = 1;
    found.push_back({u, v, x.z()});
  }
  // (Clearing in place: a cleared pixel is 0 and stays so; the others keep their depth.)
  for (const Found& f : found) {
    for (int y = std::max(0, f.y - radius); y <= std::min(depth->height() - 1, f.y + radius); ++y) {
      for (int x = std::max(0, f.x - radius); x <= std::min(depth->width() - 1, f.x + radius); ++x) {
        float& z = depth->at(x, y);
        if (z > 0 && std::abs(z - f.z) < margin * f.z) z = 0.0f;
      }
    }
  }
  return static_cast<int>(found.size());
}

void Mapper::DropMovedObjects(const PinholeCamera& cam, const SE3& cam_from_world, int new_id, GreyImage* depth) {
  const double margin = options_.free_space_margin;
  if (!(margin > 0)) return;
  std::vector<Vec3> points;
  std::vector<size_t> window_index;  // Of the first window_index.size() points.
  const std::vector<WindowPoint>& active = window_.points();
  for (size_t i = 0; i < active.size(); ++i) {
    const WindowPoint& p = active[i];
    if (p.state != PointState::kActive || p.host_id == new_id || !(p.idepth > 0)) continue;
    const int k = window_.KeyframeIndex(p.host_id);
    if (k < 0) continue;
    const WindowKeyframe& host = window_.keyframes()[k];
    points.push_back(cam_from_world * (host.cam_from_world.inverse() * (host.frame->camera(0).Ray(p.uv) / p.idepth)));
    window_index.push_back(i);
  }
  // The previous keyframe's depth map (every second pixel), as it was kept for its candidates.
  const int previous = window_.KeyframeIndex(candidates_host_);
  if (previous >= 0 && candidates_host_ != new_id && !candidates_depth_.empty()) {
    const WindowKeyframe& prev = window_.keyframes()[previous];
    const PinholeCamera& pc = prev.frame->camera(0);
    const SE3 new_from_prev = cam_from_world * prev.cam_from_world.inverse();
    for (int y = 0; y < candidates_depth_.height(); y += 2) {
      for (int x = 0; x < candidates_depth_.width(); x += 2) {
        const float z = candidates_depth_.at(x, y);
        if (z > 0) points.push_back(new_from_prev * (pc.Ray(Vec2(x, y)) * z));
      }
    }
  }
  std::vector<char> moved;
  const int found = MaskMovedObjects(points, cam, margin, options_.free_space_radius, depth, &moved);
  int dropped = 0;
  for (size_t j = 0; j < window_index.size(); ++j) {
    if (moved[j]) window_.MarkOutlier(window_index[j]), ++dropped;
  }
  std::lock_guard<std::mutex> lock(mutex_);
  usage_.moved_points += found;
  usage_.moved_window_points += dropped;
}

int Mapper::ActivateCandidates() {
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
  if (virtual_stereo && options_.window.virtual_stereo_weight > 0) usage_.virtual_stereo_points += added;
  if (options_.window.uncertainty_alpha > 0 && !candidates_uncertainty_.empty()) usage_.uncertainty_points += added;
  return added;
}

std::pair<int, int> Mapper::TraceCandidates(const MappingJob& job) {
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

std::pair<KeyframePrediction, double> Mapper::PredictKeyframe(const Frame& frame, size_t source_index) const {
  const auto start = std::chrono::steady_clock::now();
  PredictorFrame input;
  input.index = source_index;
  input.timestamp = frame.timestamp();
  input.grey = &frame.image();
  input.rgb = frame.colour();
  KeyframePrediction prediction = predictor_->PredictKeyframe(input);
  return {std::move(prediction), Milliseconds(start, std::chrono::steady_clock::now())};
}

void Mapper::AdoptPrediction(int id, const Frame& frame, KeyframePrediction prediction, GreyImage* depth,
                             GreyImage* uncertainty) {
  const PinholeCamera& cam = frame.camera(0);
  *depth = std::move(prediction.depth);
  if (depth->empty()) *depth = GreyImage(cam.width(), cam.height(), 0.0f);  // None: inherited.
  *uncertainty = std::move(prediction.uncertainty);
  if (!uncertainty->empty()) CheckImageSize(*uncertainty, cam.width(), cam.height(), "predicted uncertainty");
  CheckImageSize(*depth, cam.width(), cam.height(), "predicted depth");
  if (!(options_.window.virtual_stereo_weight > 0) || prediction.right_depth.empty()) return;
  D3VO_CHECK_AS(DataError, prediction.baseline > 0,
                "the predictor gave a right depth without its baseline (needed for virtual stereo)");
  CheckImageSize(prediction.right_depth, cam.width(), cam.height(), "predicted right depth");
  double scale = 1.0;
  if (options_.virtual_stereo_scale == VirtualStereoScale::kLeft) {
    const double k = RightToLeftDepthScale(*depth, prediction.right_depth, cam.fx(), prediction.baseline);
    if (k > 0 && std::isfinite(k)) scale = k;
    float* z = prediction.right_depth.data();
    for (size_t i = 0, n = static_cast<size_t>(prediction.right_depth.width()) * prediction.right_depth.height(); i < n;
         ++i) {
      z[i] *= static_cast<float>(scale);
    }
  }
  window_.SetVirtualStereo(id, MakeVirtualStereoImage(frame.level(0), prediction.right_depth, cam.fx(),
                                                      prediction.baseline));
  std::lock_guard<std::mutex> lock(mutex_);
  ++usage_.virtual_stereo_keyframes;
  usage_.virtual_stereo_scale_sum += scale;
}

std::vector<TrackPoint> Mapper::SelectReferenceAndCandidates(int id, const Frame& frame, const GreyImage& depth,
                                                             const GreyImage& uncertainty) {
  const std::vector<SelectedPixel> pixels = SelectPixels(frame, options_.selector);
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
    if (MakeImmaturePoint(frame, p.uv, idepth, options_.immature, &candidate)) candidates_.push_back(candidate);
  }
  candidates_host_ = id;
  return points;
}

std::vector<std::pair<int, SE3>> Mapper::ShrinkWindow() {
  std::vector<std::pair<int, SE3>> marginalized;
  while (static_cast<int>(window_.keyframes().size()) > options_.window.max_keyframes) {
    std::vector<WindowPoint> gone;
    const WindowKeyframe removed =
        window_.MarginalizeKeyframe(KeyframeToDrop(window_, options_.marginalize), &gone);
    final_keyframes_.push_back({removed.id, removed.cam_from_world});
    marginalized.push_back(final_keyframes_.back());
    for (VoObserver* o : *observers_) o->OnKeyframeMarginalized(removed, gone);
  }
  return marginalized;
}

int Mapper::MakeKeyframe(const MappingJob& job, double* ms_predict, double* ms_waited) {
  const std::shared_ptr<Frame>& frame = job.frame;
  const int id = static_cast<int>(job.index);
  // The pose and brightness from tracking, on the reference's latest estimate.
  SE3 cam_from_world;
  double a = 0.0, b = 0.0;
  if (job.reference_id >= 0) {
    const int k = window_.KeyframeIndex(job.reference_id);
    cam_from_world = job.cur_from_ref * CamFromWorld(job.reference_id);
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
    ++usage_.pose_factor_keyframes;
  }
  const int activated = ActivateCandidates();
  const auto wait_start = std::chrono::steady_clock::now();
  std::pair<KeyframePrediction, double> timed =
      job.prediction.valid() ? job.prediction.get() : PredictKeyframe(*frame, job.source_index);
  *ms_waited = Milliseconds(wait_start, std::chrono::steady_clock::now());
  *ms_predict = timed.second;
  GreyImage depth, uncertainty;
  AdoptPrediction(id, *frame, std::move(timed.first), &depth, &uncertainty);
  InheritWindowDepth(frame->camera(0), cam_from_world, id, &depth);
  DropMovedObjects(frame->camera(0), cam_from_world, id, &depth);
  std::vector<TrackPoint> points = SelectReferenceAndCandidates(id, *frame, depth, uncertainty);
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
  Publish(nullptr, {}, ShrinkWindow());
  return activated;
}

std::vector<TrackPoint> Mapper::WindowReference(const std::vector<TrackPoint>& fill) const {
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

void Mapper::Publish(const std::shared_ptr<const Frame>& reference, std::vector<TrackPoint> points,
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

void Mapper::RunJob(const MappingJob& job) {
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
  // Summed until a frame reports them (threaded: the tracker may not look after every job).
  std::lock_guard<std::mutex> lock(mutex_);
  stats_.traced_good += stats.traced_good;
  stats_.traced_outliers += stats.traced_outliers;
  stats_.activated_points += stats.activated_points;
  stats_.ms_trace += stats.ms_trace;
  stats_.ms_predict += stats.ms_predict;
  stats_.ms_backend += stats.ms_backend;
  stats_.active_points = stats.active_points;
  stats_.immature_points = stats.immature_points;
}

void Mapper::ReportWindow() const {
  for (const WindowKeyframe& kf : window_.keyframes()) {
    std::vector<WindowPoint> points;
    for (const WindowPoint& p : window_.points()) {
      if (p.host_id == kf.id && p.state == PointState::kActive) points.push_back(p);
    }
    for (VoObserver* o : *observers_) o->OnKeyframeMarginalized(kf, points);
  }
}

// ------------------------------------------------------------------ the thread and the caller

void Mapper::Loop() {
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
      if (!error_) error_ = std::current_exception();
      queue_.clear();
    }
    {
      std::lock_guard<std::mutex> lock(mutex_);
      busy_ = false;
    }
    changed_.notify_all();
  }
}

void Mapper::Submit(MappingJob job) {
  if (!thread_.joinable()) {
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
  changed_.wait(lock, [&] { return error_ || static_cast<int>(queue_.size()) < options_.max_queued_frames; });
  if (error_) return;
  queue_.push_back(std::move(job));
  lock.unlock();
  changed_.notify_all();
}

void Mapper::WaitForReference(int id) {
  if (!thread_.joinable()) return;
  std::unique_lock<std::mutex> lock(mutex_);
  changed_.wait(lock, [&] { return error_ || (publication_ && publication_->reference_id == id); });
}

void Mapper::WaitUntilIdle() {
  if (!thread_.joinable()) return;
  std::unique_lock<std::mutex> lock(mutex_);
  changed_.wait(lock, [&] { return queue_.empty() && !busy_; });
}

void Mapper::RethrowError() {
  std::exception_ptr error;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    error = error_;
  }
  if (error) std::rethrow_exception(error);
}

std::unique_ptr<Publication> Mapper::TakePublication() {
  std::lock_guard<std::mutex> lock(mutex_);
  return std::move(publication_);
}

MappingStats Mapper::TakeStats() {
  std::lock_guard<std::mutex> lock(mutex_);
  const MappingStats taken = stats_;
  stats_.traced_good = stats_.traced_outliers = stats_.activated_points = 0;
  stats_.ms_trace = stats_.ms_predict = stats_.ms_backend = 0.0;
  return taken;
}

TermUsage Mapper::Usage() {
  std::lock_guard<std::mutex> lock(mutex_);
  return usage_;
}

}  // namespace d3vo
