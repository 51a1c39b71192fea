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

std::array<std::string, 4> CalibrationMonitor::Update(const NearObstacleResult& result) {
  bool measured = false;
  for (Corner c : kAllCorners) {
    const CornerResult& r = result.corners[static_cast<int>(c)];
    if (!r.agreement_measured || r.status == StageStatus::kUnavailable || r.agreement_texture < options_.min_texture ||
        r.off_fraction > options_.max_off_fraction) {
      continue;
    }
    measured = true;
    const bool disagree = r.agreement_peak < options_.min_peak || r.agreement_shift_m.norm() > options_.max_shift_m;
    std::vector<int>& h = history_[static_cast<int>(c)];
    h.push_back(disagree ? 1 : 0);
    if (static_cast<int>(h.size()) > options_.window) h.erase(h.begin());
  }
  if (!measured) return verdict_;
  auto bad = [&](Corner c) {
    const std::vector<int>& h = history_[static_cast<int>(c)];
    int n = 0;
    for (int v : h) n += v;
    return static_cast<int>(h.size()) >= options_.needed && n >= options_.needed;
  };
  for (CameraId id : kAllCameras) {
    std::vector<Corner> mine, others;
    for (Corner c : kAllCorners) {
      const auto cams = CornerCameras(c);
      (cams[0] == id || cams[1] == id ? mine : others).push_back(c);
    }
    const bool all_mine = bad(mine[0]) && bad(mine[1]);
    const bool others_fine = !bad(others[0]) || !bad(others[1]);
    verdict_[Index(id)] = all_mine && others_fine ? "calibration suspect: its ground does not line up with its neighbours'" : "";
  }
  return verdict_;
}

}  // namespace avm
