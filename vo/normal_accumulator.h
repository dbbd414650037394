// The 8x8 Gauss-Newton matrix sum of w j j^T over many residuals (j: 8 parameters, pose and
// affine brightness): the hot loop of tracking (CoarseTracker::Linearize). Residuals are
// gathered four at a time and accumulated in single precision, one SIMD lane each (Eigen's packet
// types), and the lanes are flushed into double every few hundred residuals so that long sums keep
// their precision. The gradient, which cancels near the optimum, is left to the caller in double.
#pragma once

#include <Eigen/Core>

namespace d3vo {

class NormalAccumulator8 {
 public:
  NormalAccumulator8() {
    for (Eigen::Array4f& v : h_) v.setZero();  // Eigen leaves them uninitialized.
  }

  void Add(float w, const float* j) {
    const int lane = count_ & 3;
    w_[lane] = w;
    for (int c = 0; c < 8; ++c) j_[c][lane] = j[c];
    if ((++count_ & 3) == 0) Block();
  }

  // Adds the upper triangle of the sum so far to `h` (column-major: h[c * 8 + r], r <= c) and
  // starts over.
  void AddUpperTo(double* h) {
    if ((count_ & 3) != 0) {
      for (int lane = count_ & 3; lane < 4; ++lane) w_[lane] = 0.0f;  // Unused lanes weigh nothing.
      Block();
    }
    Flush();
    for (int c = 0; c < 8; ++c) {
      for (int r = 0; r <= c; ++r) h[c * 8 + r] += sum_[c * 8 + r], sum_[c * 8 + r] = 0.0;
    }
    count_ = 0;
  }

 private:
  static constexpr int kFlushEvery = 128;  // Blocks of four.
  void Block() {
    Eigen::Array4f jv[8];
    for (int c = 0; c < 8; ++c) jv[c] = Eigen::Array4f(j_[c][0], j_[c][1], j_[c][2], j_[c][3]);
    const Eigen::Array4f w(w_[0], w_[1], w_[2], w_[3]);
    for (int c = 0; c < 8; ++c) {
      const Eigen::Array4f wc = w * jv[c];
      for (int r = 0; r <= c; ++r) h_[c * 8 + r] += wc * jv[r];
    }
    if (++blocks_ == kFlushEvery) Flush();
  }
  void Flush() {
    for (int c = 0; c < 8; ++c) {
      for (int r = 0; r <= c; ++r) {
        sum_[c * 8 + r] += static_cast<double>(h_[c * 8 + r].sum());
        h_[c * 8 + r].setZero();
      }
    }
    blocks_ = 0;
  }

  int count_ = 0, blocks_ = 0;
  float w_[4] = {}, j_[8][4] = {};
  Eigen::Array4f h_[64];
  double sum_[64] = {};
};

}  // namespace d3vo
