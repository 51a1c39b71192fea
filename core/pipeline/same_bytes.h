#pragma once
// Whether two images hold the same bytes (size and type included), row by
// row, stopping at the first difference. cv::norm(a, b, NORM_INF) == 0 says the
// same but always scans both whole: 0.22 ms for a 590 x 310 mask here against
// 0.008 ms (the under-vehicle view's unknown masks), and a live camera's rows
// differ in their first bytes.

#include <cstring>

#include <opencv2/core.hpp>

namespace avm {

inline bool SameBytes(const cv::Mat& a, const cv::Mat& b) {
  if (a.size() != b.size() || a.type() != b.type() || a.dims > 2 || b.dims > 2) return false;
  const size_t row_bytes = static_cast<size_t>(a.cols) * a.elemSize();
  for (int y = 0; y < a.rows; ++y) {
    if (std::memcmp(a.ptr(y), b.ptr(y), row_bytes) != 0) return false;
  }
  return true;
}

}  // namespace avm
