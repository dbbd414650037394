#include "common/alignment.h"

#include <Eigen/SVD>

#include "common/error.h"

namespace d3vo {

Sim3 AlignUmeyama(const Eigen::Matrix3Xd& src, const Eigen::Matrix3Xd& dst, bool with_scale, bool allow_collinear) {
  const Eigen::Index n = src.cols();
  D3VO_CHECK_AS(DataError, n == dst.cols(),
                "alignment needs corresponding point sets, got " << n << " and " << dst.cols() << " points");
  D3VO_CHECK_AS(DataError, n >= 3, "alignment needs at least 3 corresponding points, got " << n);
  D3VO_CHECK_AS(DataError, src.allFinite() && dst.allFinite(), "alignment input contains NaN or infinity");

  const Vec3 src_mean = src.rowwise().mean();
  const Vec3 dst_mean = dst.rowwise().mean();
  const Eigen::Matrix3Xd src_c = src.colwise() - src_mean;
  const Eigen::Matrix3Xd dst_c = dst.colwise() - dst_mean;
  const double src_var = src_c.squaredNorm() / n;
  const double dst_var = dst_c.squaredNorm() / n;
  const double spread = std::max(src_mean.norm(), 1.0);
  D3VO_CHECK_AS(DataError, src_var > 1e-24 * spread * spread && dst_var > 1e-24 * spread * spread,
                "alignment is degenerate: all " << n << " points coincide");

  const Mat3 covariance = dst_c * src_c.transpose() / n;
  Eigen::JacobiSVD<Mat3> svd(covariance, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Vec3 sv = svd.singularValues();
  // Rank < 2 (collinear points) leaves the rotation about the line undetermined.
  D3VO_CHECK_AS(DataError, allow_collinear || sv(1) > 1e-12 * sv(0),
                "alignment is degenerate: the " << n << " points are collinear, the rotation is undetermined");
  Vec3 signs = Vec3::Ones();
  if (svd.matrixU().determinant() * svd.matrixV().determinant() < 0) signs(2) = -1;
  const Mat3 R = svd.matrixU() * signs.asDiagonal() * svd.matrixV().transpose();
  const double scale = with_scale ? sv.dot(signs) / src_var : 1.0;
  D3VO_CHECK_AS(DataError, scale > 0, "alignment produced a non-positive scale " << scale);
  const Vec3 t = dst_mean - scale * R * src_mean;
  return Sim3(scale, SO3::FromMatrix(R), t);
}

}  // namespace d3vo
