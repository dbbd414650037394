#include "common/alignment.h"

#include <Eigen/Geometry>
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

  // Rank < 2 (collinear points) leaves the rotation about the line undetermined.
  const Vec3 sv = Eigen::JacobiSVD<Mat3>(dst_c * src_c.transpose() / n).singularValues();
  D3VO_CHECK_AS(DataError, allow_collinear || sv(1) > 1e-12 * sv(0),
                "alignment is degenerate: the " << n << " points are collinear, the rotation is undetermined");
  const Eigen::Matrix4d T = Eigen::umeyama(src, dst, with_scale);  // Umeyama's solution, reflection excluded.
  const double scale = with_scale ? T.block<3, 1>(0, 0).norm() : 1.0;  // T's block is c R.
  D3VO_CHECK_AS(DataError, scale > 0, "alignment produced a non-positive scale " << scale);
  return Sim3(scale, SO3::FromMatrix(T.block<3, 3>(0, 0) / scale), T.block<3, 1>(0, 3));
}

}  // namespace d3vo
