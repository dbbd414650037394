#include "vo/schur_system.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>

#include "common/error.h"

namespace d3vo {

SchurSystem::SchurSystem(int num_frames, int num_points)
    : num_frames_(num_frames),
      hff_(MatX::Zero(kFrameParams * num_frames, kFrameParams * num_frames)),
      gf_(VecX::Zero(kFrameParams * num_frames)),
      hdd_(num_points, 0.0),
      gd_(num_points, 0.0),
      hfd_(static_cast<size_t>(num_points) * num_frames),
      count_(num_points, 0) {
  D3VO_CHECK(num_frames < 256, "too many frames: " << num_frames);
}

void SchurSystem::AddResidual(int host, const RowVec8& j_host, int target, const RowVec8& j_target, int point,
                              double j_point, double r, double w) {
  D3VO_CHECK(target >= 0 && target < num_frames_ && host < num_frames_, "frame index out of range");
  D3VO_CHECK(point >= 0 && point < num_points(), "point index " << point << " out of range");
  const int t = kFrameParams * target;
  hff_.block<8, 8>(t, t).noalias() += w * j_target.transpose() * j_target;
  gf_.segment<8>(t) += w * r * j_target.transpose();
  Coupling(point, target) += w * j_point * j_target.transpose();
  if (host >= 0) {
    const int h = kFrameParams * host;
    hff_.block<8, 8>(h, h).noalias() += w * j_host.transpose() * j_host;
    hff_.block<8, 8>(h, t).noalias() += w * j_host.transpose() * j_target;
    hff_.block<8, 8>(t, h).noalias() += w * j_target.transpose() * j_host;
    gf_.segment<8>(h) += w * r * j_host.transpose();
    Coupling(point, host) += w * j_point * j_host.transpose();
  }
  hdd_[point] += w * j_point * j_point;
  gd_[point] += w * j_point * r;
}

void SchurSystem::AddRelativePairBlock(int host, int target, const Mat8& m_host, const Mat8& m_target,
                                       const Mat8& h_rel, const Vec8& g_rel) {
  const int h = kFrameParams * host, t = kFrameParams * target;
  const Mat8 hm_h = h_rel * m_host, hm_t = h_rel * m_target;
  hff_.block<8, 8>(h, h).noalias() += m_host.transpose() * hm_h;
  hff_.block<8, 8>(t, t).noalias() += m_target.transpose() * hm_t;
  const Mat8 ht = m_host.transpose() * hm_t;
  hff_.block<8, 8>(h, t) += ht;
  hff_.block<8, 8>(t, h) += ht.transpose();
  gf_.segment<8>(h).noalias() += m_host.transpose() * g_rel;
  gf_.segment<8>(t).noalias() += m_target.transpose() * g_rel;
}

void SchurSystem::AddPointTerms(int point, int host, int target, const Mat8& m_host, const Mat8& m_target,
                                const Vec8& c_rel, double h_point, double g_point) {
  Coupling(point, host).noalias() += m_host.transpose() * c_rel;
  Coupling(point, target).noalias() += m_target.transpose() * c_rel;
  hdd_[point] += h_point;
  gd_[point] += g_point;
}

Vec8& SchurSystem::Coupling(int point, int frame) {
  Coupled* first = hfd_.data() + static_cast<size_t>(point) * num_frames_;
  for (Coupled* c = first; c != first + count_[point]; ++c) {
    if (c->frame == frame) return c->column;
  }
  Coupled& added = first[count_[point]++];
  added.frame = frame;
  added.column.setZero();
  return added.column;
}

void SchurSystem::AddPointPrior(int point, double residual, double w) {
  hdd_[point] += w;
  gd_[point] += w * residual;
}

void SchurSystem::AddPointOnly(int point, double h, double g) {
  hdd_[point] += h;
  gd_[point] += g;
}

void SchurSystem::AddFramePrior(const MatX& h, const VecX& g) {
  D3VO_CHECK(h.rows() == hff_.rows() && h.cols() == hff_.cols() && g.size() == gf_.size(),
             "frame prior of size " << h.rows() << " for " << hff_.rows() << " frame parameters");
  hff_ += h;
  gf_ += g;
}

void SchurSystem::AddFrameDiagonalPrior(int frame, const Vec8& weights, const Vec8& residual) {
  const int f = kFrameParams * frame;
  hff_.block<8, 8>(f, f).diagonal() += weights;
  gf_.segment<8>(f) += weights.cwiseProduct(residual);
}

void SchurSystem::Reduced(double lambda, MatX* h, VecX* g) const {
  *h = hff_;
  *g = gf_;
  h->diagonal() *= 1.0 + lambda;
  for (int p = 0; p < num_points(); ++p) {
    const double hdd = hdd_[p] * (1.0 + lambda);
    if (!(hdd > 0)) continue;
    const double inv = 1.0 / hdd;
    for (const Coupled* a = begin(p); a != end(p); ++a) {
      const int fa = a->frame;
      const Vec8& ca = a->column;
      g->segment<8>(kFrameParams * fa) -= inv * gd_[p] * ca;
      // Upper blocks only (the lower ones are mirrored below): half the work.
      for (const Coupled* b = a; b != end(p); ++b) {
        const int fb = b->frame;
        const Vec8& cb = b->column;
        if (fa <= fb) {
          h->block<8, 8>(kFrameParams * fa, kFrameParams * fb).noalias() -= (inv * ca) * cb.transpose();
        } else {
          h->block<8, 8>(kFrameParams * fb, kFrameParams * fa).noalias() -= (inv * cb) * ca.transpose();
        }
      }
    }
  }
  *h = h->selfadjointView<Eigen::Upper>();
}

bool SchurSystem::Solve(double lambda, VecX* frame_step, VecX* point_step) const {
  MatX h;
  VecX g;
  Reduced(lambda, &h, &g);
  const Eigen::LDLT<MatX> ldlt(h);
  if (ldlt.info() != Eigen::Success || !ldlt.isPositive()) return false;
  *frame_step = -ldlt.solve(g);
  if (!frame_step->allFinite()) return false;
  point_step->setZero(num_points());
  for (int p = 0; p < num_points(); ++p) {
    const double hdd = hdd_[p] * (1.0 + lambda);
    if (!(hdd > 0)) continue;
    double rhs = gd_[p];
    for (const Coupled* c = begin(p); c != end(p); ++c) {
      rhs += c->column.dot(frame_step->segment<8>(kFrameParams * c->frame));
    }
    (*point_step)(p) = -rhs / hdd;
  }
  return true;
}

void SchurSystem::MarginalizeFrame(int frame, MatX* h_prior, VecX* g_prior) const {
  MatX h;
  VecX g;
  Reduced(0.0, &h, &g);
  const int n = kFrameParams * num_frames_, f = kFrameParams * frame;
  // Reorder to [keep; frame].
  std::vector<int> keep;
  for (int i = 0; i < n; ++i) {
    if (i < f || i >= f + kFrameParams) keep.push_back(i);
  }
  const int k = static_cast<int>(keep.size());
  MatX hkk(k, k), hkm(k, kFrameParams);
  VecX gk(k);
  for (int a = 0; a < k; ++a) {
    gk(a) = g(keep[a]);
    for (int b = 0; b < k; ++b) hkk(a, b) = h(keep[a], keep[b]);
    for (int b = 0; b < kFrameParams; ++b) hkm(a, b) = h(keep[a], f + b);
  }
  Mat8 hmm = h.block<8, 8>(f, f);
  const Vec8 gm = g.segment<8>(f);
  // Pseudo-inverse through eigen-decomposition: directions without information (gauge) carry none.
  const Eigen::SelfAdjointEigenSolver<Mat8> eig(0.5 * (hmm + hmm.transpose()));
  Vec8 inv_values = Vec8::Zero();
  const double cutoff = 1e-10 * std::max(1.0, eig.eigenvalues().cwiseAbs().maxCoeff());
  for (int i = 0; i < 8; ++i) inv_values(i) = eig.eigenvalues()(i) > cutoff ? 1.0 / eig.eigenvalues()(i) : 0.0;
  const Mat8 hmm_inv = eig.eigenvectors() * inv_values.asDiagonal() * eig.eigenvectors().transpose();
  *h_prior = hkk - hkm * hmm_inv * hkm.transpose();
  *h_prior = 0.5 * (*h_prior + h_prior->transpose());
  *g_prior = gk - hkm * hmm_inv * gm;
}

void SchurSystem::Dense(MatX* h, VecX* g) const {
  const int nf = kFrameParams * num_frames_, np = num_points();
  *h = MatX::Zero(nf + np, nf + np);
  *g = VecX::Zero(nf + np);
  h->topLeftCorner(nf, nf) = hff_;
  g->head(nf) = gf_;
  for (int p = 0; p < np; ++p) {
    (*h)(nf + p, nf + p) = hdd_[p];
    (*g)(nf + p) = gd_[p];
    for (const Coupled* c = begin(p); c != end(p); ++c) {
      h->block(kFrameParams * c->frame, nf + p, 8, 1) = c->column;
      h->block(nf + p, kFrameParams * c->frame, 1, 8) = c->column.transpose();
    }
  }
}

}  // namespace d3vo
