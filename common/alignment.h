// Least-squares alignment of two corresponding 3D point sets (Umeyama, PAMI 1991).
#pragma once

#include <Eigen/Core>

#include "common/lie.h"

namespace d3vo {

// Finds dst_from_src minimizing sum_i |dst_i - T * src_i|^2 over SE(3) (with_scale = false, scale
// fixed at 1) or Sim(3) (with_scale = true). Points are the columns of `src` and `dst`.
// Throws DataError when the sets differ in size, hold fewer than 3 points, or are degenerate
// (all points coincide, or they are collinear so that the rotation about their line is undetermined).
// With allow_collinear, collinear points give one of the equally good minimizers instead (what
// trajectory evaluation wants for a straight drive).
Sim3 AlignUmeyama(const Eigen::Matrix3Xd& src, const Eigen::Matrix3Xd& dst, bool with_scale,
                  bool allow_collinear = false);

}  // namespace d3vo
