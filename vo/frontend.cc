#include "vo/frontend.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <sstream>
#include <utility>

#include "common/error.h"
#include "common/image_io.h"
#include "vo/keyframe_policy.h"

namespace d3vo {
namespace {

FrameStatus StatusOf(TrackResult::Status s) {
  return s == TrackResult::Status::kOk     ? FrameStatus::kOk
         : s == TrackResult::Status::kLost ? FrameStatus::kLost
                                           : FrameStatus::kDiverged;
}

}  // namespace

Frontend::Frontend(const std::vector<PinholeCamera>& cameras, const VoOptions& options, Predictor* predictor,
                   Mapper* mapper)
    : cameras_(cameras), options_(options), predictor_(predictor), mapper_(mapper), tracker_(options.tracker),
      pose_calibration_(options.pose_calibration_window, options.pose_calibration_min_samples),
      step_check_(options.step_check) {}

void Frontend::AdoptPublication() {
  std::unique_ptr<Publication> p = mapper_->TakePublication();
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

SE3 Frontend::KeyframeCamFromWorld(int id) const {
  const auto it = keyframe_poses_.find(id);
  D3VO_CHECK_AS(InternalError, it != keyframe_poses_.end(), "keyframe " << id << " is unknown");
  return it->second;
}

SE3 Frontend::RecordCamFromWorld(const FrameRecord& record) const {
  return record.cur_from_ref * KeyframeCamFromWorld(record.reference_id);
}

SE3 Frontend::MedoidMotion(int steps) const {
  std::vector<SE3> motions;
  for (size_t k = records_.size() - 1; k >= 1 && static_cast<int>(motions.size()) < steps; --k) {
    motions.push_back(RecordCamFromWorld(records_[k]) * RecordCamFromWorld(records_[k - 1]).inverse());
  }
  size_t best = 0;
  double best_sum = 1e300;
  for (size_t i = 0; i < motions.size(); ++i) {
    double sum = 0;
    for (const SE3& other : motions) sum += tracker_.Displacement(motions[i] * other.inverse());
    if (sum < best_sum) best = i, best_sum = sum;  // Ties: the most recent.
  }
  return motions[best];
}

Trajectory Frontend::Poses() const {
  Trajectory poses;
  for (const FrameRecord& r : records_) poses.push_back({r.timestamp, RecordCamFromWorld(r).inverse()});
  return poses;
}

SE3 Frontend::LatestWorldFromCam() const { return RecordCamFromWorld(records_.back()).inverse(); }

void Frontend::ResetChain() { chain_valid_ = true, chain_ = SE3(), chain_information_.setZero(); }

void Frontend::ExtendChain(const std::optional<PairPrediction>& pair) {
  if (pair && chain_valid_) {
    const TrackPrior composed = ComposePosePrior(chain_, chain_information_, pair->second_from_first, pair->information);
    chain_ = composed.cur_from_ref, chain_information_ = composed.information;
  } else {
    chain_valid_ = false;
  }
}

double Frontend::DriftSigmas(const SE3& cur_cw) const {
  const size_t n = static_cast<size_t>(options_.drift_check_frames);
  if (predicted_steps_.size() < n || records_.size() < n) return -1.0;
  // The same frames' predictions composed, oldest first (exact at the start): to first order
  // Sigma = Sigma_step + Ad(step) Sigma Ad(step)^T, as ComposePosePrior.
  SE3 predicted;
  Mat6 covariance = Mat6::Zero();
  for (const PredictedStep& step : predicted_steps_) {
    const Mat6 adjoint = step.cur_from_last.Adjoint();
    covariance = step.covariance + adjoint * covariance * adjoint.transpose();
    predicted = step.cur_from_last * predicted;
  }
  const SE3 tracked = cur_cw * RecordCamFromWorld(records_[records_.size() - n]).inverse();
  const Vec6 e = (tracked * predicted.inverse()).Log();
  const Eigen::LDLT<Mat6> solver(covariance);
  if (solver.info() != Eigen::Success) return -1.0;
  return std::sqrt(std::max(0.0, e.dot(solver.solve(e))));
}

std::optional<PairPrediction> Frontend::PredictPair(const GreyImage& image, const RgbImage* colour, double timestamp,
                                                    size_t source_index, FrameStats* stats, bool* calibrate) {
  *calibrate = false;
  if (!UsesPredictedPoses() || last_image_.empty()) return std::nullopt;
  PredictorFrame previous, current;
  previous.index = last_source_index_, previous.timestamp = last_timestamp_, previous.grey = &last_image_;
  previous.rgb = last_colour_.empty() ? nullptr : &last_colour_;
  current.index = source_index, current.timestamp = timestamp, current.grey = &image, current.rgb = colour;
  const auto pose_start = std::chrono::steady_clock::now();
  std::optional<PairPrediction> pair = predictor_->PredictPair(previous, current);
  stats->ms_pose = Milliseconds(pose_start, std::chrono::steady_clock::now());
  *calibrate = pair && (options_.calibrate_pose_information == PoseCalibration::kOn ||
                        (options_.calibrate_pose_information == PoseCalibration::kAuto && pair->nominal_information));
  if (*calibrate && pose_calibration_.ready()) {
    pair->information = pose_calibration_.Information(pair->information);
    stats->pose_calibrated = true;
    stats->calibrated_translation_sigma = pose_calibration_.sigma().head<3>().norm() / std::sqrt(3.0);
  }
  return pair;
}

AffineBrightness Frontend::StartBrightness(const std::optional<PairPrediction>& pair, const Motion& m) const {
  // The keyframe itself: no change; then the predicted a, b on top (I_cur ~ a I_last + b).
  AffineBrightness start = last_affine_reference_ == reference_id_ ? last_affine_ : AffineBrightness();
  if (pair && m.last_on_reference && pair->a > 0) {
    const AffineBrightness last = last_was_keyframe_ ? AffineBrightness() : last_affine_;
    start.a = last.a + std::log(pair->a);
    start.b = pair->a * last.b + pair->b;
  }
  return start;
}

std::string Frontend::DegenerateReason(const TrackResult& r, const SE3& tracked_motion,
                                       const std::optional<PairPrediction>& pair, const Motion& m,
                                       FrameStats* stats) const {
  const auto displacement = [&](const SE3& motion) { return tracker_.Displacement(motion); };
  std::ostringstream why;
  // Implausible only when the tracked motion disagrees with every motion prior there is: a
  // network's pose may be poor where tracking is fine, and constant velocity fails on sharp
  // turns, but a track that slides away disagrees with both.
  bool implausible = true;  // By every prior consulted (constant velocity always among them).
  std::ostringstream against;
  if (pair && options_.max_prediction_sigmas > 0) {
    const SE3 off = tracked_motion * pair->second_from_first.inverse();
    const Vec6 e = off.Log();
    stats->prediction_sigmas = std::sqrt(std::max(0.0, e.dot(pair->information * e)));
    stats->motion_jump = displacement(off);
    implausible = implausible && stats->prediction_sigmas > options_.max_prediction_sigmas;
    against << stats->motion_jump << " m (" << stats->prediction_sigmas
            << " standard deviations) from the predicted pose (limit " << options_.max_prediction_sigmas << ")";
  }
  if (m.have_velocity && options_.max_motion_jump > 0) {
    const double jump = displacement(tracked_motion * m.velocity.inverse());
    const double limit = options_.max_motion_jump * displacement(m.velocity) + options_.min_motion_jump;
    if (!pair) stats->motion_jump = jump;
    implausible = implausible && jump > limit;
    against << (against.tellp() > 0 ? " and " : "") << jump << " m from constant velocity (limit " << limit << " m)";
  }
  // Constant velocity must be among them (from the third frame on): a poor pose network alone
  // never marks a frame.
  if (implausible && m.have_velocity && options_.max_motion_jump > 0) why << "tracked motion " << against.str();
  if (options_.degenerate_sigma > 0 && r.weakest_sigma > options_.degenerate_sigma) {
    why << (why.tellp() > 0 ? "; " : "") << "the image constrains the pose to " << r.weakest_sigma
        << " m along its weakest direction (limit " << options_.degenerate_sigma << " m)";
  }
  return why.str();
}

std::optional<PoseFactor> Frontend::ChainFactor(bool pending, int id) const {
  if (!chain_valid_ || !(options_.window.pose_factor_weight > 0)) return std::nullopt;
  PoseFactor f;
  // The chain starts at the latest keyframe decided (not yet the reference while pending).
  f.first_id = pending ? pending_keyframe_ : reference_id_, f.second_id = id;
  f.second_from_first = chain_, f.information = chain_information_;
  return f;
}

void Frontend::TrackFrame(const std::shared_ptr<Frame>& frame, const GreyImage& image, const RgbImage* colour,
                          size_t source_index, std::chrono::steady_clock::time_point start, FrameStats* stats) {
  Motion m;
  m.ref_cw = KeyframeCamFromWorld(reference_id_);
  const FrameRecord& last = records_.back();
  m.last_cw = RecordCamFromWorld(last);
  m.last_from_ref = m.last_cw * m.ref_cw.inverse();
  m.have_velocity = records_.size() >= 2;
  if (m.have_velocity) m.velocity = m.last_cw * RecordCamFromWorld(records_[records_.size() - 2]).inverse();
  m.last_on_reference =
      last_was_keyframe_ ? last.reference_id == reference_id_ : last_affine_reference_ == reference_id_;
  const auto from_reference = [&](const SE3& motion) { return motion * m.last_cw * m.ref_cw.inverse(); };
  std::vector<SE3> hypotheses = {from_reference(m.velocity), m.last_from_ref};
  bool calibrate = false;  // The prediction's information is learned online (calibrate_pose_information).
  std::optional<PairPrediction> pair = PredictPair(image, colour, stats->timestamp, source_index, stats, &calibrate);
  ExtendChain(pair);
  // The drift check's steps: with the predictor's own information only (a calibrated one measures
  // the size of the error, not that it is independent from frame to frame).
  if (pair && !calibrate && options_.max_drift_sigmas > 0) {
    predicted_steps_.push_back({pair->second_from_first, pair->information.inverse()});
    while (predicted_steps_.size() > static_cast<size_t>(options_.drift_check_frames)) predicted_steps_.pop_front();
  } else {
    predicted_steps_.clear();
  }
  if (pair && options_.pose_hypothesis) {
    hypotheses.insert(hypotheses.begin(), from_reference(pair->second_from_first));
    stats->pose_predicted = true;
  }
  // Good enough: within the ratio of the previous frame's RMSE and of the latest first RMSE on a
  // keyframe (frames far from their keyframe track with larger residuals, and a wrong motion
  // hypothesis must not pass against those).
  const double rmse_bound = first_rmse_ > 0 && last_rmse_ > 0 ? std::min(last_rmse_, first_rmse_) : last_rmse_;
  const double good_enough = rmse_bound > 0 ? options_.hypothesis_rmse_ratio * rmse_bound : 0.0;
  // The deep-pose prior: the previous frame's estimate (exact when it is the reference keyframe)
  // composed with the predicted motion; none when the previous frame's pose is not known against
  // this keyframe.
  std::optional<TrackPrior> prior;
  if (pair && m.last_on_reference && options_.tracker.pose_prior_weight > 0) {
    prior = ComposePosePrior(m.last_from_ref, last_was_keyframe_ ? Mat6::Zero() : last_information_,
                             pair->second_from_first, pair->information);
    stats->pose_prior = true;
  }
  // Without it, the constant-velocity motion as the prior (vo.motion_prior).
  const MotionPriorOptions& mp = options_.motion_prior;
  const double dt = stats->timestamp - last.timestamp;
  if (!prior && !calibrate && mp.enabled && mp.weight > 0 && m.have_velocity && m.last_on_reference &&
      dt > 0 && std::isfinite(dt) && since_flagged_ >= mp.history) {
    const double t = mp.translation_floor + mp.acceleration * dt * dt;
    const double w = mp.rotation_floor + mp.angular_acceleration * dt * dt;
    Mat6 information = Mat6::Zero();
    information.diagonal() << Vec3::Constant(1 / (t * t)), Vec3::Constant(1 / (w * w));
    const SE3 motion = MedoidMotion(mp.history);  // history 1: m.velocity.
    prior = ComposePosePrior(m.last_from_ref, last_was_keyframe_ ? Mat6::Zero() : last_information_, motion,
                             information);
    prior->weight = mp.weight;
    stats->motion_prior = true;
  }
  const double max_jump = m.have_velocity && options_.hypothesis_max_jump > 0
                              ? options_.hypothesis_max_jump * m.velocity.translation().norm() + options_.min_motion_jump
                              : 0.0;
  const NearPolicy near = options_.prefer_near_hypothesis           ? NearPolicy::kPrefer
                           : options_.near_hypothesis_on_long_step ? NearPolicy::kReport
                                                                     : NearPolicy::kIgnore;
  TrackResult r = tracker_.Track(*frame, hypotheses, StartBrightness(pair, m), good_enough, prior ? &*prior : nullptr,
                                 max_jump, near);
  if (r.near_alternative && r.status == TrackResult::Status::kOk &&
      step_check_.LongStep((r.cur_from_ref * m.last_from_ref.inverse()).translation().norm(),
                           options_.near_hypothesis_step_ratio)) {
    // Far from every start, and a step much longer than the last ones: the best result near a
    // start instead (whatever the RMSE: a turn onto a plain wall matches it at a low one).
    std::vector<HypothesisTrial> trials = std::move(r.trials);
    const TrackResult alternative = *r.near_alternative;
    r = alternative;
    r.trials = std::move(trials);
    r.hypotheses_tried = static_cast<int>(r.trials.size());
    stats->far_result_rejected = true;
  }
  usage_.pose_prior_frames += stats->pose_prior;
  usage_.pose_hypothesis_frames += stats->pose_predicted;
  usage_.uncertainty_tracked_frames += options_.tracker.uncertainty_alpha > 0 && reference_has_sigma_;
  stats->ms_tracking = Milliseconds(start, std::chrono::steady_clock::now()) - stats->ms_pose;
  stats->status = StatusOf(r.status);
  stats->rmse = r.rmse, stats->reason = r.reason, stats->weakest_sigma = r.weakest_sigma;
  stats->residuals = r.residuals, stats->inlier_ratio = r.inlier_ratio, stats->tracker_iterations = r.iterations;
  stats->hypotheses_tried = r.hypotheses_tried, stats->hypothesis = r.hypothesis, stats->trials = r.trials;
  stats->affine_a = r.affine.a, stats->affine_b = r.affine.b;
  bool ok = r.status == TrackResult::Status::kOk;
  if (ok) {
    const SE3 tracked_motion = r.cur_from_ref * m.last_from_ref.inverse();
    const std::string why = DegenerateReason(r, tracked_motion, pair, m, stats);
    if (!why.empty()) {
      ok = false;
      stats->status = FrameStatus::kDegenerate;
      stats->reason = why;
    } else {
      stats->reason = step_check_.Add(tracked_motion.translation().norm(), r.rmse);
      if (stats->reason.empty() && !r.near_start) {
        std::ostringstream why;
        why << "tracking ended far from every motion hypothesis (" << r.start_distance << " m from the nearest, limit "
            << max_jump << " m)";
        stats->reason = why.str();
      }
      if (stats->motion_prior) {
        const Vec6 e = (r.cur_from_ref * prior->cur_from_ref.inverse()).Log();
        stats->motion_prior_sigmas = std::sqrt(std::max(0.0, e.dot(prior->information * e)));
        if (stats->reason.empty() && mp.max_sigmas > 0 && stats->motion_prior_sigmas > mp.max_sigmas) {
          std::ostringstream why;
          why << "tracking ended " << stats->motion_prior_sigmas << " standard deviations from the motion prior (limit "
              << mp.max_sigmas << ")";
          stats->reason = why.str();
        }
      }
      stats->drift_sigmas = DriftSigmas(r.cur_from_ref * m.ref_cw);  // -1 when off: no steps kept.
      if (stats->reason.empty() && stats->drift_sigmas > options_.max_drift_sigmas) {
        std::ostringstream why;
        why << "the tracked motion over the last " << options_.drift_check_frames << " frames is "
            << stats->drift_sigmas << " standard deviations from the predicted motions composed (limit "
            << options_.max_drift_sigmas << ")";
        stats->reason = why.str();
      }
      stats->trusted = stats->reason.empty();
    }
  }
  // The prediction's error as this frame's image alone sees it, for the calibration.
  if (ok && calibrate && m.last_on_reference) {
    // (Without a prior, r.information is the photometric one and this is the plain offset.)
    const SE3 mean = prior ? prior->cur_from_ref : from_reference(pair->second_from_first);
    pose_calibration_.Add(
        PoseErrorCalibration::ImageOnlyError(r.cur_from_ref, mean, r.information, r.photometric_information));
  }
  // A frame that did not track takes the motion prior's pose: the predicted relative pose, else
  // constant velocity (from the third frame on).
  if (!ok && pair) hypotheses[0] = from_reference(pair->second_from_first);
  if (!ok && !pair && m.have_velocity) hypotheses[0] = from_reference(m.velocity);
  since_flagged_ = ok && stats->trusted ? std::min(since_flagged_ + 1, 1 << 30) : 0;
  last_rmse_ = ok ? r.rmse : -1;
  last_affine_ = r.affine;
  last_affine_reference_ = ok ? reference_id_ : -1;
  last_information_ = r.information;
  const SE3 cur_from_ref = ok ? r.cur_from_ref : hypotheses[0];
  records_.push_back({stats->timestamp, reference_id_, cur_from_ref});
  ++frames_since_keyframe_;
  stats->keyframe_score = KeyframeScore(cameras_[0], reference_points_, cur_from_ref, r.affine, options_.keyframes);
  if (ok && reference_rmse_ < 0) reference_rmse_ = first_rmse_ = r.rmse;
  SubmitTracked(frame, source_index, ok, cur_from_ref, ok ? r.affine : AffineBrightness(), m.ref_cw, stats);
}

void Frontend::SubmitTracked(const std::shared_ptr<Frame>& frame, size_t source_index, bool ok,
                             const SE3& cur_from_ref, const AffineBrightness& affine, const SE3& ref_cw,
                             FrameStats* stats) {
  const int id = static_cast<int>(stats->index);
  KeyframeCandidate candidate;
  candidate.tracked = ok;
  candidate.pending = pending_keyframe_ >= 0;
  candidate.score = stats->keyframe_score;
  candidate.frames_since_keyframe = frames_since_keyframe_;
  candidate.rmse = stats->rmse;
  candidate.reference_rmse = reference_rmse_;
  MappingJob job;
  job.frame = frame;
  job.index = stats->index;
  job.source_index = source_index;
  job.tracked = ok;
  job.reference_id = reference_id_;
  job.cur_from_ref = cur_from_ref;
  job.affine = affine;
  job.keyframe = NeedKeyframe(candidate, options_.keyframes);
  last_was_keyframe_ = job.keyframe;
  if (job.keyframe) {
    job.pose_factor = ChainFactor(candidate.pending, id);
    stats->pose_factor = job.pose_factor.has_value();
    ResetChain();
    stats->keyframe = true;
    frames_since_keyframe_ = 0;
    reference_rmse_ = -1;
    records_.back() = {stats->timestamp, id, SE3()};
    keyframe_poses_[id] = cur_from_ref * ref_cw;  // Until the mapper's estimate.
  }
  const bool keyframe = job.keyframe;
  mapper_->Submit(std::move(job));
  // The next frame is tracked against this keyframe: wait until the mapper has published it (its
  // depth and points; the optimization runs on in the background). Threaded without waiting: the
  // next frames track against the previous reference until then (not after a failed frame: that
  // reference did not hold).
  int reference = -1;
  if (keyframe && (!mapper_->threaded() || options_.wait_for_keyframe || !ok)) {
    reference = id;
  } else if (keyframe) {
    pending_keyframe_ = id;
  }
  AfterSubmit(reference);
}

void Frontend::AfterSubmit(int reference) {
  if (reference >= 0 && reference_id_ != reference) mapper_->WaitForReference(reference);
  mapper_->RethrowError();
  AdoptPublication();
}

void Frontend::FillMappingStats(FrameStats* stats) {
  const MappingStats mapping = mapper_->TakeStats();
  stats->ms_trace = mapping.ms_trace;
  stats->ms_predict = mapping.ms_predict;
  stats->ms_backend = mapping.ms_backend;
  stats->active_points = mapping.active_points;
  stats->immature_points = mapping.immature_points;
  stats->traced_good = mapping.traced_good;
  stats->traced_outliers = mapping.traced_outliers;
  stats->activated_points = mapping.activated_points;
}

FrameStats Frontend::AddFrame(const GreyImage& image, double timestamp, size_t source_index, const RgbImage* colour) {
  const auto start = std::chrono::steady_clock::now();
  mapper_->RethrowError();
  AdoptPublication();
  FrameStats stats;
  stats.index = records_.size();
  stats.source_index = source_index;
  stats.timestamp = timestamp;
  CheckImageSize(image, cameras_[0].width(), cameras_[0].height(), "VO frame " + std::to_string(stats.index));
  auto frame = std::make_shared<Frame>(static_cast<int>(stats.index), timestamp, image, cameras_, 1.0, colour);
  if (stats.index == 0) {
    records_.push_back({timestamp, 0, SE3()});
    keyframe_poses_[0] = SE3();
    last_was_keyframe_ = true;
    ResetChain();
    MappingJob job;
    job.frame = frame;
    job.index = 0;
    job.source_index = source_index;
    job.keyframe = true;
    stats.keyframe = true;
    stats.status = FrameStatus::kFirst;
    mapper_->Submit(std::move(job));
    AfterSubmit(0);  // The first keyframe is the reference of the second frame.
  } else {
    TrackFrame(frame, image, colour, source_index, start, &stats);
  }
  FillMappingStats(&stats);
  if (UsesPredictedPoses()) {
    last_image_ = image;
    last_colour_ = colour != nullptr ? *colour : RgbImage();
    last_source_index_ = source_index;
    last_timestamp_ = timestamp;
  }
  ++usage_.frames;
  usage_.keyframes += stats.keyframe;
  stats.ms_total = Milliseconds(start, std::chrono::steady_clock::now());
  return stats;
}

}  // namespace d3vo
