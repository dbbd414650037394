// The normal equations of the windowed photometric bundle adjustment, kept in the block structure
// that makes them cheap: frame blocks of 8 parameters (pose tangent [v; w], affine a, b) are dense,
// each point's inverse depth couples only with the frames it is seen in, so the point part is
// diagonal and is eliminated through the Schur complement. Also marginalization: eliminating a
// frame and its points leaves a dense prior on the remaining frames.
//
// Conventions: the energy is E(x + dx) ~ E + g^T dx + 1/2 dx^T H dx; a step solves H dx = -g.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <utility>
#include <vector>

namespace d3vo {

constexpr int kFrameParams = 8;
using Vec8 = Eigen::Matrix<double, 8, 1>;
using Mat8 = Eigen::Matrix<double, 8, 8>;
using RowVec8 = Eigen::Matrix<double, 1, 8>;
using MatX = Eigen::MatrixXd;
using VecX = Eigen::VectorXd;

class SchurSystem {
 public:
  SchurSystem(int num_frames, int num_points);

  int num_frames() const { return num_frames_; }
  int num_points() const { return static_cast<int>(hdd_.size()); }

  // One weighted residual r (weight w) of `point` between frames `host` and `target` (host may be
  // -1 for residuals that involve one frame only), with its Jacobian blocks.
  void AddResidual(int host, const RowVec8& j_host, int target, const RowVec8& j_target, int point, double j_point,
                   double r, double w);
  // Normal equations accumulated in the relative parameters of a host-target pair (pose of
  // target_from_host and relative a, b): with d(relative) = M_host d(host) + M_target d(target),
  // adds the blocks M^T h_rel M and M^T g_rel of both frames (no point part).
  void AddRelativePairBlock(int host, int target, const Mat8& m_host, const Mat8& m_target, const Mat8& h_rel,
                            const Vec8& g_rel);
  // A point's coupling with the frames, given in the same relative parameters (c_rel = sum of
  // w J_rel^T j_point), plus its own terms (sum of w j_point^2, sum of w j_point r).
  void AddPointTerms(int point, int host, int target, const Mat8& m_host, const Mat8& m_target, const Vec8& c_rel,
                     double h_point, double g_point);
  // A prior on one point's inverse depth: w (d - d0)^2 / 2 with residual (d - d0).
  void AddPointPrior(int point, double residual, double w);
  // Terms of one point alone (no frame): adds h to its H_dd and g to its gradient (e.g. the
  // virtual stereo term: sum of w j^2 and of w j r).
  void AddPointOnly(int point, double h, double g);
  // A dense prior 1/2 dx^T H dx + g^T dx on all frame parameters (8 * num_frames).
  void AddFramePrior(const MatX& h, const VecX& g);
  // A prior on one frame's parameters (diagonal weights), e.g. the gauge of the first keyframe.
  void AddFrameDiagonalPrior(int frame, const Vec8& weights, const Vec8& residual);

  // Solves (H + lambda diag(H)) dx = -g with the points eliminated. Returns false when the reduced
  // system is not positive definite.
  bool Solve(double lambda, VecX* frame_step, VecX* point_step) const;
  // Eliminates all points and then frame `frame`: the information the system holds on the other
  // frames (8 * (num_frames - 1) parameters, frames in order without `frame`).
  void MarginalizeFrame(int frame, MatX* h_prior, VecX* g_prior) const;

  // The full dense system over [frames; points] (tests).
  void Dense(MatX* h, VecX* g) const;
  // The reduced (Schur complement) system over the frames, with damping lambda.
  void Reduced(double lambda, MatX* h, VecX* g) const;

 private:
  int num_frames_;
  MatX hff_;                      // 8F x 8F.
  VecX gf_;                       // 8F.
  std::vector<double> hdd_, gd_;  // Per point.
  // Per point: (frame, coupling column) for the few frames it is seen in, in one flat array of
  // num_frames slots per point (no allocation per point), the first count_[point] in use.
  struct Coupled {
    int frame;
    Vec8 column;
  };
  std::vector<Coupled> hfd_;
  std::vector<uint8_t> count_;
  Vec8& Coupling(int point, int frame);
  const Coupled* begin(int point) const { return hfd_.data() + static_cast<size_t>(point) * num_frames_; }
  const Coupled* end(int point) const { return begin(point) + count_[point]; }
};

}  // namespace d3vo
