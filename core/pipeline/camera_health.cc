#include "core/pipeline/camera_health.h"

#include <opencv2/imgproc.hpp>

namespace avm {

std::array<CameraHealth, 4> CameraMonitor::Check(const std::array<cv::Mat, 4>& images, bool moving) {
  std::array<CameraHealth, 4> out;
  for (CameraId id : kAllCameras) {
    const cv::Mat& image = images[Index(id)];
    CameraHealth& h = out[Index(id)];
    if (image.empty()) {
      h.reason = "missing";
      last_[Index(id)].release();
      continue;
    }
    // A thumbnail (every pixel averaged into it) shows a dead sensor; every
    // 8th row kept exactly shows a bit-identical repeat.
    cv::Mat small;
    cv::resize(image, small, {80, 50}, 0, 0, cv::INTER_AREA);
    cv::Scalar mean, sd;
    cv::meanStdDev(small, mean, sd);
    const double spread = std::max({sd[0], sd[1], sd[2]});
    cv::Mat rows(image.rows / 8, image.cols, image.type());
    for (int r = 0; r < rows.rows; ++r) image.row(8 * r).copyTo(rows.row(r));
    const cv::Mat& last = last_[Index(id)];
    if (spread < 1.5) {
      h.reason = "shows no image";
    } else if (moving && last.size() == rows.size() && last.type() == rows.type() && cv::norm(rows, last, cv::NORM_INF) == 0) {
      h.reason = "frozen";
    } else {
      h.usable = true;
    }
    last_[Index(id)] = rows;
  }
  return out;
}

}  // namespace avm
