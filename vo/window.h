// The backend: windowed photometric bundle adjustment over up to N keyframes (poses, absolute
// affine brightness a, b, and the inverse depths of the points they host), Levenberg-Marquardt
// on the block normal equations with the points eliminated through the Schur complement
// (SchurSystem), and marginalization of old keyframes (and their points) into a prior.
//
// Keyframe parameters: cam_from_world T_k (left increments), a_k, b_k with DSO's model
// (I_t - b_t) = e^(a_t - a_h) (I_h - b_h). The energy is a list of factors (vo/factors/):
// photometric blocks (every active point against every other keyframe, 8-pixel pattern, Huber and
// gradient weights, vo/photometric.h), virtual stereo, pose factors, depth priors, frame priors
// and the marginalization prior; optimization and marginalization linearize the same list.
// The prior from marginalization is a fixed quadratic in the tangent coordinates at its
// linearization point (first estimates), re-centred exactly when the window changes.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "common/lie.h"
#include "vo/frame.h"
#include "vo/photometric.h"
#include "vo/schur_system.h"
#include "vo/virtual_stereo.h"

namespace d3vo {

struct WindowOptions {
  int max_keyframes = 7;                // Window size; older keyframes are marginalized.
  int iterations = 6;                   // Levenberg-Marquardt iterations per optimization.
  double lambda = 1e-3;                 // Initial damping.
  double min_relative_decrease = 1e-3;  // Stop when an accepted step lowers the energy less.
  // huber, gradient_weight, uncertainty_alpha, residual_sigma: vo.photometric's (PhotometricOptions).
  double huber = 9.0;
  double outlier_threshold = 40.0;      // A point-frame block with RMS above this is always dropped.
  // Blocks are also dropped above outlier_factor x the median block RMS of the window (adapts to
  // noise and appearance change, like DSO's per-frame energy thresholds), never below outlier_min.
  double outlier_factor = 1.5;
  double outlier_min = 5.0;
  double gradient_weight = 50.0;
  double uncertainty_alpha = 0.0;
  // lambda of D3VO's virtual stereo term (paper Eq. 9): each point's pattern compared with the
  // keyframe's virtual right image (vo/virtual_stereo.h), weighted and Huber-robust like the
  // photometric residuals; 0: off. Applies to keyframes given a virtual image (SetVirtualStereo).
  double virtual_stereo_weight = 0.0;
  // Whether the window uses the uncertainty weights when vo.photometric.uncertainty_alpha > 0.
  bool uncertainty_weights = true;
  // The energy is normalized: residuals in grey levels are divided by residual_sigma (the image
  // noise), and each prior below weighs its residual by its true standard deviation.
  double residual_sigma = 8.0;
  double depth_prior_weight = 1.0;  // Weight of the predictor's inverse depth per point (0: none).
  // Relative standard deviation of the predicted depth. The default is looser than a network's
  // error (10-20%) because the photometric residuals, correlated, overstate their information:
  // measured best with a trained model and with a network-like oracle (docs/results/2026-12-20-vo.md,
  // "The depth prior's sigma").
  double depth_prior_sigma = 0.8;
  double gauge_weight = 1e8;  // Prior fixing the first keyframe (pose and affine), per squared unit.
  // D3VO's deep-pose term E_pose: weight w of the factors between consecutive keyframes
  // (AddPoseFactor), cost w/2 e^T Lambda e with Lambda the measurement's information; 0: off.
  double pose_factor_weight = 0.0;
  double affine_prior_weight = 0.0;  // Prior pulling each keyframe's a (and b / 100) towards 0; 0: free.
  int min_good_residuals = 1;        // A point needs this many good frame blocks to stay active.
  // First-estimate Jacobians: the maps from pair-relative to absolute parameters of a keyframe the
  // prior involves are evaluated at the prior's linearization point (DSO's FEJ), so directions the
  // images cannot see (global pose, a common a offset) stay unobservable after marginalization.
  bool first_estimate_jacobians = true;

  template <class V>
  void VisitFields(V& v) {
    v("max_keyframes", max_keyframes);
    v("iterations", iterations);
    v("lambda", lambda);
    v("min_relative_decrease", min_relative_decrease);
    v("outlier_threshold", outlier_threshold);
    v("outlier_factor", outlier_factor);
    v("outlier_min", outlier_min);
    v("virtual_stereo_weight", virtual_stereo_weight);
    v("uncertainty_weights", uncertainty_weights);
    v("depth_prior_weight", depth_prior_weight);
    v("depth_prior_sigma", depth_prior_sigma);
    v("gauge_weight", gauge_weight);
    v("pose_factor_weight", pose_factor_weight);
    v("affine_prior_weight", affine_prior_weight);
    v("min_good_residuals", min_good_residuals);
    v("first_estimate_jacobians", first_estimate_jacobians);
  }
  void Check(const std::string& prefix) const;
};

struct WindowKeyframe {
  int id = -1;  // Caller's frame id.
  std::shared_ptr<const Frame> frame;
  SE3 cam_from_world;
  double a = 0.0, b = 0.0;                                   // Absolute affine brightness.
  std::shared_ptr<const VirtualStereoImage> virtual_stereo;  // The predicted virtual right image, if any.
  // A keyframe whose image did not constrain its pose (HoldKeyframe): its pose is held at
  // hold_pose by a prior of this weight (per squared tangent unit), so that the photometric terms
  // cannot slide it along the directions its image leaves free. 0: not held.
  double hold_weight = 0.0;
  SE3 hold_pose;
};

enum class PointState { kActive, kOutlier, kMarginalized };

struct WindowPoint {
  int host_id = -1;        // Keyframe id of the host.
  Vec2 uv = Vec2::Zero();  // Level-0 pixel in the host.
  double idepth = 0.0;
  double idepth_prior = 0.0;  // From the predictor (0: none).
  PointState state = PointState::kActive;
  std::array<Vec3, kPatternSize> rays;
  std::array<float, kPatternSize> host_intensity;
  std::array<float, kPatternSize> weight;
  // Inverse depth of pattern pixel j = idepth * idepth_ratio[j]: 1 (DSO: one depth per point) or
  // the shape of the predicted depth map around the point, so that slanted surfaces warp right.
  std::array<float, kPatternSize> idepth_ratio;
  int valid_pixels = 0;  // Pattern pixels inside the host image.
};

// A measurement of the relative pose of two keyframes (e.g. the predictor's frame-to-frame poses
// composed between them): e = Log(T_second T_first^-1 second_from_first^-1), T = cam_from_world,
// information in SE3's tangent ([v; w]).
struct PoseFactor {
  int first_id = -1, second_id = -1;
  SE3 second_from_first;
  Mat6 information = Mat6::Zero();
};

struct WindowSummary {
  double initial_cost = 0.0, final_cost = 0.0;
  int iterations = 0, accepted = 0;
  int residual_blocks = 0, dropped_blocks = 0;  // Point-frame blocks used / dropped as outliers.
  int active_points = 0, new_outliers = 0;
};

class WindowFactor;
struct WindowFactorContext;
struct PhotometricPass;
class PoseFactors;
class FramePriors;
class MarginalizationPrior;

class WindowedBundleAdjustment {
 public:
  explicit WindowedBundleAdjustment(const WindowOptions& options);
  ~WindowedBundleAdjustment();
  WindowedBundleAdjustment(const WindowedBundleAdjustment&) = delete;
  WindowedBundleAdjustment& operator=(const WindowedBundleAdjustment&) = delete;

  // Adds a keyframe at the newest end of the window with its initial estimate.
  void AddKeyframe(std::shared_ptr<const Frame> frame, int id, const SE3& cam_from_world, double a, double b);
  // Holds keyframe `id`'s pose where it is now (WindowKeyframe::hold_weight): for a keyframe made
  // from a frame that did not track (its pose came from the motion prior). The prior leaves with
  // the keyframe into the marginalization prior.
  void HoldKeyframe(int id, double weight);
  // Adds a point hosted in keyframe `host_id` (level-0 pixel, inverse depth, predictor prior).
  // Returns false when the pattern leaves the host image.
  // `predicted_depth` (optional): the predictor's depth map of the host, for the pattern's shape;
  // `uncertainty` (optional): its uncertainty map, for the weights when uncertainty_alpha > 0.
  bool AddPoint(int host_id, const Vec2& uv, double idepth, double idepth_prior,
                const GreyImage* predicted_depth = nullptr, const GreyImage* uncertainty = nullptr);

  // Adds a relative-pose factor between two keyframes of the window (used when pose_factor_weight
  // > 0); it leaves with the first of them to be marginalized, into the prior.
  void AddPoseFactor(const PoseFactor& factor);
  const std::vector<PoseFactor>& pose_factors() const;
  // The pose-factor part of Energy() (tests, diagnostics).
  double PoseFactorEnergy() const;

  // Gives keyframe `id` its virtual right image (used when virtual_stereo_weight > 0).
  void SetVirtualStereo(int id, std::shared_ptr<const VirtualStereoImage> image);

  WindowSummary Optimize();
  // Marginalizes the oldest keyframe and the points it hosts into the prior; residuals of other
  // points in it are dropped. Returns the removed keyframe.
  WindowKeyframe MarginalizeOldest(std::vector<WindowPoint>* marginalized_points = nullptr);
  // The same for the keyframe at `index` (0 = oldest).
  WindowKeyframe MarginalizeKeyframe(int index, std::vector<WindowPoint>* marginalized_points = nullptr);

  const std::vector<WindowKeyframe>& keyframes() const { return keyframes_; }
  const std::vector<WindowPoint>& points() const { return points_; }
  // Takes active point `index` out of the optimization, as an outlier.
  void MarkOutlier(size_t index) {
    if (points_[index].state == PointState::kActive) points_[index].state = PointState::kOutlier;
  }
  int KeyframeIndex(int id) const;
  int num_active_points() const;
  // Total energy at the current state (photometric + priors).
  double Energy() const;
  // The energy of each factor at the current state, by name (vo/factors/), in list order.
  std::vector<std::pair<std::string, double>> EnergyTerms() const;
  // The gradient of Energy() over [keyframe params (8 each); active point inverse depths] from the
  // analytic Jacobians, with the residual blocks chosen at the current state (tests).
  VecX Gradient() const;
  // Energy after moving keyframe k by `delta` (left increment; a, b added) with the residual
  // blocks of the current state (tests).
  double EnergyAfter(int k, const Vec8& delta) const;
  // Energy after adding `delta` to the inverse depth of the active point `point` (its index among
  // the active points; tests).
  double EnergyAfterPoint(int point, double delta) const;
  // The virtual stereo part of Energy() (tests, diagnostics).
  double VirtualStereoEnergy() const;
  // The normal equations over [keyframe params (8 each); active point inverse depths] at the
  // current state, as the optimizer builds them (first-estimate Jacobians included).
  void NormalEquations(MatX* h, VecX* g) const;
  // Moves keyframe k by `delta` (left increment of cam_from_world; a, b added), e.g. after a
  // correction from outside the window.
  void MoveKeyframe(int k, const Vec8& delta);
  // Whether the marginalization prior involves keyframe k (its linearization point is then fixed).
  bool InPrior(int k) const;
  // Where the Jacobians of keyframe k are evaluated: the prior's linearization point for keyframes
  // in the prior (with first_estimate_jacobians), the current estimate otherwise.
  const WindowKeyframe& LinearizationPoint(int k) const;

 private:
  // The factors' view of a state: `points` (default: the active points, in order) with
  // `idepths`, frame factors restricted to `only_frame` when >= 0.
  WindowFactorContext Context(const std::vector<WindowKeyframe>& keyframes, const std::vector<double>& idepths,
                              PhotometricPass* pass, const std::vector<const WindowPoint*>* points = nullptr,
                              int only_frame = -1) const;
  // The energy of every factor at the context's state (with the normal equations when `system`):
  // photometric + the others; `priors` (optional) receives the others' part.
  double EvaluateFactors(const WindowFactorContext& c, SchurSystem* system, double* priors = nullptr,
                         std::vector<double>* per_factor = nullptr) const;
  // Energy at (keyframes, idepths) over the residual blocks chosen at the current state (tests).
  double EnergyWithCurrentBlocks(const std::vector<WindowKeyframe>& keyframes,
                                 const std::vector<double>& idepths) const;
  // The energy of the factor named `name` at the current state.
  double FactorEnergy(const std::string& name) const;
  // A photometric pass over `masks` (empty: chosen at the state evaluated) with this
  // optimization's block threshold.
  PhotometricPass Pass(std::vector<uint8_t>* masks) const;
  // The adaptive block threshold of this optimization, from the blocks at the state (keyframes_,
  // idepths): outlier_factor x their median RMS, within [outlier_min, outlier_threshold].
  void SetBlockThreshold(const std::vector<double>& idepths);
  // Moves a state by a solved step (left increments, a and b added; inverse depths kept positive).
  static void Step(const VecX& frame_step, const VecX& point_step, std::vector<WindowKeyframe>* keyframes,
                   std::vector<double>* idepths);
  // Writes the optimized inverse depths back; points seen nowhere any more (`blocks` chosen at the
  // final state) become outliers. Returns how many.
  int WriteBack(const std::vector<double>& idepths, const std::vector<uint8_t>& blocks);
  // Inverse depths of the active points, in order (the optimizer's point parameters).
  std::vector<double> ActiveIdepths() const;

  WindowOptions options_;
  std::vector<WindowKeyframe> keyframes_;
  std::vector<WindowPoint> points_;
  // The energy's terms, the photometric factor first; the typed pointers point into the list.
  std::vector<std::unique_ptr<WindowFactor>> factors_;
  PoseFactors* pose_factors_ = nullptr;
  FramePriors* frame_priors_ = nullptr;
  MarginalizationPrior* prior_ = nullptr;
  double block_threshold_ = 0.0;  // Block RMS threshold of the current optimization (0: the cap).
};

}  // namespace d3vo
