// Front-end tracking: direct image alignment of a frame against the newest keyframe, over the
// image pyramid from coarse to fine, estimating cur_from_ref (SE(3)) and the relative affine
// brightness (a, b) by Levenberg-Marquardt on Huber-weighted photometric residuals (DSO's
// 8-pixel pattern around each reference point, all with the point's inverse depth; above the
// finest level each pixel the patterns cover once), evaluated in single precision.
#pragma once

#include <map>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "common/lie.h"
#include "vo/frame.h"
#include "vo/photometric.h"

namespace d3vo {

struct TrackerOptions {
  int levels = 0;                                          // Pyramid levels used (0: all the frames have).
  std::vector<int> max_iterations = {10, 20, 50, 50, 50};  // Per level, finest first (as DSO).
  double min_relative_decrease = 1e-3;                     // Stop a level when an accepted step lowers the cost less.
  // ... or when a step, accepted or not, moves the pose less than this (metres / radians; x 2^level
  // at coarser levels, x 10 for a, x 1000 for b).
  double min_step = 5e-4;
  // huber, gradient_weight, uncertainty_alpha, residual_sigma: vo.photometric's (PhotometricOptions).
  double huber = 9.0;
  double outlier_threshold = 60.0;  // Residuals above this are outliers (no weight, capped cost).
  double gradient_weight = 50.0;
  double uncertainty_alpha = 0.0;
  // With uncertainty_alpha > 0: true weights those points by the product of the uncertainty weight
  // and the gradient weight; false replaces the gradient weight (as the paper's Eq. 11 does).
  // Measured with the default model on 12 tuning roads (docs/trained_model_terms.md): in place of
  // the gradient weight the uncertainty lets tracking collapse on a low-texture stretch (a road
  // where the motion shrank to a fifth for seven frames); the product keeps it and lowers dd+du's
  // mean t_rel from 1.13% to 0.93% on ten of them. The window keeps the paper's replacement (the
  // product was not measured there).
  bool uncertainty_with_gradient_weight = true;
  // Whether tracking uses the uncertainty weights when vo.photometric.uncertainty_alpha > 0 (off:
  // the window's only; measured in docs/trained_model_terms.md).
  bool uncertainty_weights = true;
  double lambda = 0.01;  // Initial Levenberg-Marquardt damping.
  // At the levels above the finest, the points' patterns overlap (at the coarsest several times
  // over each pixel): sample each pixel they cover once, with the mean inverse depth of the points
  // covering it (DSO's coarse depth maps). false: every point keeps its 8 pattern pixels there.
  bool merge_coarse_pixels = true;
  // How many pixels of each point's pattern the levels above the finest use, level 1 first (the
  // last repeats): 8 (the whole pattern), 5 (the centre and the four at distance 2) or 1 (the
  // centre: DSO's coarse tracking). The finest level always uses the whole pattern, as the window
  // does. Measured: 5 keeps 8's convergence basin from rest (road 2.7 m, room 13 cm) and its
  // accuracy on the six VO speed sequences (exact depth: ATE equal or lower on each) at 2-5% less
  // CPU; the centre alone at level 2 and above (0.6-0.7x the tracking time) loses the basin's outer
  // part (road 2.7 m, room 11-13 cm no longer found), and with it a test's wrong motion hypothesis
  // once won the first frame.
  std::vector<int> coarse_pattern_pixels = {5};
  // D3VO's deep-pose prior factor (the predictor's pose composed with the previous frame's
  // estimate, TrackPrior): weight of its normalized cost 1/2 e^T Lambda e against the photometric
  // cost normalized by residual_sigma^2 (0: no prior).
  double pose_prior_weight = 0.0;
  double residual_sigma = 8.0;
  // Weight pulling (a, b) to the initial guess, in the cost's units (grey levels^2: the tracker's
  // cost is the window's normalized energy times residual_sigma^2); 0: free.
  double affine_prior = 0.0;
  bool estimate_affine = true;    // Estimate (a, b); false keeps the initial values.
  double max_rmse = 25.0;         // Final RMSE above this (grey levels): lost.
  double min_inlier_ratio = 0.3;  // Share of usable residuals that must be inliers.
  int min_residuals = 200;        // Fewer usable residuals at the finest level: lost.
  // When no motion hypothesis tracked well enough (Track's good_enough_rmse; on the second frame,
  // with no bound, always), two more kinds of start, in this order until one does:
  // - each hypothesis again over only the `fallback_levels` finest levels (0: off): the coarse
  //   levels' minimum can be a wrong one where a large mirror or moving object dominates the
  //   blurred image while the start was right;
  // - a search over rotations about the camera's x and y axes (pitch, yaw) within
  //   +-`rotation_search_degrees` (0: off) in steps of `rotation_search_step_degrees` around each
  //   hypothesis, scored by the coarsest level's cost; the `rotation_search_candidates` best that
  //   are local minima of that grid and score below their hypothesis are aligned over all levels.
  //   Without it a fast turn on the second frame, when no velocity is known yet, can align a
  //   repeating texture (a brick wall) onto its next period.
  // A fallback result far from every given start (Track's max_jump) is recorded, never kept.
  int fallback_levels = 2;
  double rotation_search_degrees = 6.0;
  double rotation_search_step_degrees = 1.0;
  int rotation_search_candidates = 2;

  template <class V>
  void VisitFields(V& v) {
    v("levels", levels);
    v("max_iterations", max_iterations);
    v("min_relative_decrease", min_relative_decrease);
    v("min_step", min_step);
    v("outlier_threshold", outlier_threshold);
    v("uncertainty_with_gradient_weight", uncertainty_with_gradient_weight);
    v("uncertainty_weights", uncertainty_weights);
    v("lambda", lambda);
    v("merge_coarse_pixels", merge_coarse_pixels);
    v("coarse_pattern_pixels", coarse_pattern_pixels);
    v("pose_prior_weight", pose_prior_weight);
    v("affine_prior", affine_prior);
    v("estimate_affine", estimate_affine);
    v("max_rmse", max_rmse);
    v("min_inlier_ratio", min_inlier_ratio);
    v("min_residuals", min_residuals);
    v("fallback_levels", fallback_levels);
    v("rotation_search_degrees", rotation_search_degrees);
    v("rotation_search_step_degrees", rotation_search_step_degrees);
    v("rotation_search_candidates", rotation_search_candidates);
  }
  void Check(const std::string& prefix) const;
};

// A reference point: level-0 pixel of the keyframe and its inverse depth (1 / z, metres^-1).
struct TrackPoint {
  Vec2 uv = Vec2::Zero();
  double idepth = 0.0;
  float uncertainty = -1.0f;  // The predictor's Sigma at the pixel (< 0: none).
};

// A Gaussian prior on cur_from_ref: e = Log(cur_from_ref * mean^-1), information in SE3's
// tangent ([v; w]; 1/m^2, 1/rad^2).
struct TrackPrior {
  SE3 cur_from_ref;
  Mat6 information = Mat6::Zero();
  double weight = -1.0;  // Its weight in the tracker's cost; < 0: options().pose_prior_weight.
};

// The prior on the current frame's pose from the previous frame's (last_from_ref with its
// information, zero where it is exact, e.g. the keyframe itself) and a predicted cur_from_last with
// its information: Sigma = Sigma_pred + Ad(cur_from_last) Sigma_last Ad(cur_from_last)^T.
TrackPrior ComposePosePrior(const SE3& last_from_ref, const Mat6& last_information, const SE3& cur_from_last,
                            const Mat6& predicted_information);

// Online calibration of a predictor's relative-pose information. A network's stated information
// can be far from its real error (a model trained on one drive, run on another); this keeps an
// exponentially weighted per-axis second moment of the prediction's error as the images alone see
// it (ImageOnlyError), over frames that tracked well, and gives the information to use instead.
class PoseErrorCalibration {
 public:
  // `window`: the weight of each new sample is 1 / min(samples, window); `min_samples` before the
  // calibration replaces the stated information; once calibrated, a sample component beyond
  // `max_sigmas` of its standard deviation counts as that many (outliers do not blow it up).
  explicit PoseErrorCalibration(int window = 100, int min_samples = 20, double max_sigmas = 5.0);
  void Add(const Vec6& error);
  int samples() const { return samples_; }
  bool ready() const { return samples_ >= min_samples_; }
  Vec6 sigma() const { return variance_.cwiseSqrt(); }
  // `stated` until ready(); then diag(1 / variance) (each variance at least 1e-12).
  Mat6 Information(const Mat6& stated) const;
  // The prediction's error as the image alone sees it, in the left tangent (SE3::Log order): the
  // tracked pose x was found with a prior at mean mu (residual Log(x mu^-1)), `total` its
  // information (photometric + prior), `photometric` the image's alone; to first order the
  // image-only estimate lies at H_photometric^-1 H_total Log(x mu^-1) from mu. Without a prior
  // (total == photometric) that is Log(x mu^-1) itself.
  static Vec6 ImageOnlyError(const SE3& x, const SE3& mu, const Mat6& total, const Mat6& photometric);

 private:
  int window_, min_samples_;
  double max_sigmas_;
  int samples_ = 0;
  Vec6 variance_ = Vec6::Zero();
};

// Where a start of Track() came from: a hypothesis given to it, a given one aligned over the
// finest levels only, or the rotation search (TrackerOptions::fallback_levels, rotation_search_*).
enum class StartKind { kGiven, kFineLevels, kRotationSearch };
const char* StartKindName(StartKind kind);  // "given", "fine levels", "rotation search".

// One start's outcome in Track(), in the order tried (frames.jsonl "tried").
struct HypothesisTrial {
  StartKind kind = StartKind::kGiven;
  bool ok = false;
  double rmse = 0.0;
  int residuals = 0;
  double start_distance = 0.0;  // As TrackResult::start_distance.
};

struct TrackResult {
  enum class Status { kOk, kLost, kDiverged };
  Status status = Status::kLost;
  SE3 cur_from_ref;
  AffineBrightness affine;
  double rmse = 0.0;               // Finest level, over the inliers (grey levels).
  std::vector<double> level_rmse;  // Finest first.
  int residuals = 0;               // Usable residuals at the finest level.
  double inlier_ratio = 0.0;
  int iterations = 0;   // Over all levels.
  int hypothesis = -1;  // Which start won (its index in trials).
  int hypotheses_tried = 0;
  std::vector<HypothesisTrial> trials;  // Every hypothesis tried, in order (set by Track()).
  // How far the result put the camera from where the nearest hypothesis put it (metres, camera
  // centres), and whether that was within Track's max_jump (always, without one).
  double start_distance = 0.0;
  bool near_start = true;
  // Information of cur_from_ref at the estimate (finest level, affine marginalized, residuals
  // divided by residual_sigma; with the prior when one was given): the next frame's prior starts here.
  Mat6 information = Mat6::Zero();
  // The same without the prior: what the image alone constrains (its smallest eigenvalue tells a
  // degenerate view).
  Mat6 photometric_information = Mat6::Zero();
  // The image's weakest constraint: the standard deviation (metres) along the least constrained
  // direction of photometric_information, rotations counted as the displacement they cause at the
  // reference points' median depth. Large on a degenerate view (few or one-sided points).
  double weakest_sigma = 0.0;
  std::string reason;  // Why it is not kOk.
  // With NearPolicy::kReport, when this result is far from every start: the best-ranked result that
  // tracked near one (null when none did, or when this one is near).
  std::shared_ptr<const TrackResult> near_alternative;
};

// What Track does with a result far from every start (TrackResult::near_start false):
// kIgnore: nothing (the first good-enough result ends the search, near or far);
// kReport: it does not end the search, the lowest RMSE still wins, and the best result near a
//   start comes with it (TrackResult::near_alternative) for the caller to weigh;
// kPrefer: it ranks below every result near a start, whatever their RMSE.
enum class NearPolicy { kIgnore, kReport, kPrefer };

// The standard deviation along the least constrained direction of a pose information matrix
// ([v; w]), rotations scaled by `depth` (metres) so that both count as displacements.
double WeakestDirectionSigma(const Mat6& information, double depth);

// The order in which Track keeps its results: tracked before not tracked; then, with
// `prefer_near`, one near a start before one far from every start (TrackResult::near_start);
// then the lower RMSE.
bool TrackResultRanksAbove(const TrackResult& a, const TrackResult& b, bool prefer_near = false);

class CoarseTracker {
 public:
  explicit CoarseTracker(const TrackerOptions& options);

  // The keyframe and its points. Points outside the image or with idepth <= 0 are ignored.
  void SetReference(std::shared_ptr<const Frame> reference, const std::vector<TrackPoint>& points);
  const Frame* reference() const { return reference_.get(); }
  double reference_median_depth() const { return median_depth_; }

  // Aligns `frame` from each hypothesis (cur_from_ref) in turn and keeps the best (lowest RMSE);
  // stops at the first that tracks with an RMSE below `good_enough_rmse` (0: tries them all, and
  // the fallback starts of TrackerOptions::fallback_levels and rotation_search_* after them).
  // With `max_jump` > 0 a result whose camera ended more than `max_jump` metres from where every
  // hypothesis put it is marked far (near_start false: a minimum far from every start may be a
  // wrong one, a zero-motion start sliding metres along a plain wall to a slightly lower RMSE than
  // the constant-velocity start's); `near` says what follows from that (NearPolicy). `prior` (may
  // be null) enters with its weight, else options().pose_prior_weight.
  TrackResult Track(const Frame& frame, const std::vector<SE3>& hypotheses,
                    const AffineBrightness& affine = AffineBrightness(), double good_enough_rmse = 0.0,
                    const TrackPrior* prior = nullptr, double max_jump = 0.0,
                    NearPolicy near = NearPolicy::kIgnore) const;
  // |t| + median depth x rotation angle of `motion`: how far it moves the reference's points.
  double Displacement(const SE3& motion) const;
  const TrackerOptions& options() const { return options_; }

  // Energy and (when given) the 8x8 normal equations at a state, level `level` (tests, benchmarks).
  struct LevelSystem {
    Eigen::Matrix<double, 8, 8> h = Eigen::Matrix<double, 8, 8>::Zero();
    Eigen::Matrix<double, 8, 1> g = Eigen::Matrix<double, 8, 1>::Zero();
    double cost = 0.0;
    double squared_sum = 0.0;  // Sum of the inliers' r^2, for the RMSE.
    int residuals = 0, inliers = 0;
  };
  LevelSystem Linearize(const Frame& frame, int level, const SE3& cur_from_ref, const AffineBrightness& affine,
                        bool with_system) const;

 private:
  // A level's reference cell: the points that fall into one pixel of it (at coarse levels several
  // do: merged, so that no area is counted many times), summed.
  struct ReferenceCell {
    Vec2 uv = Vec2::Zero();
    double idepth = 0.0, sigma = 0.0;
    int count = 0, with_sigma = 0;
  };
  // The points with depth merged per pixel of the level at `scale` (1 / 2^level), keyed (x, y).
  static std::map<std::pair<int, int>, ReferenceCell> MergeIntoCells(const std::vector<TrackPoint>& points,
                                                                     double scale);
  // The pattern pixels level l samples (vo/photometric.h's order; 4 is the centre).
  std::vector<int> LevelPattern(int l) const;
  // The pose's information with the affine parameters marginalized, in normalized units.
  Mat6 PoseInformation(const Eigen::Matrix<double, 8, 8>& h) const;
  // The finest level's counts and information (without the prior: the image's own) into `result`.
  void FinestLevel(const Frame& frame, const LevelSystem& current, const SE3& cur_from_ref,
                   const AffineBrightness& affine, bool with_pose_prior, TrackResult* result) const;
  // The status of a finished alignment (its pose, brightness, RMSE and counts set) and why.
  void Classify(TrackResult* result) const;
  // Coarse to fine from level `coarsest` (levels above it are skipped: level_rmse 0 there).
  TrackResult Align(const Frame& frame, SE3 cur_from_ref, AffineBrightness affine, int levels, int coarsest,
                    const TrackPrior* prior) const;
  // The rotation search's starts around `hypotheses` (TrackerOptions::rotation_search_*), best
  // first, scored at level `level`.
  std::vector<SE3> RotationSearch(const Frame& frame, const std::vector<SE3>& hypotheses,
                                  const AffineBrightness& affine, int level) const;

  // The pattern pixels of a level: ray K_l^-1 [u + delta; 1] scaled to z = 1 with the inverse depth
  // scaled alike, host intensity, weight (float: the hot loop of Linearize).
  struct LevelArrays {
    std::vector<float> ray_x, ray_y, idepth, host_intensity, weight;
  };

  TrackerOptions options_;
  std::shared_ptr<const Frame> reference_;
  std::vector<LevelArrays> arrays_;  // Per level: the pattern pixels of the points.
  double median_depth_ = 1.0;        // Of the reference points (metres).
};

}  // namespace d3vo
