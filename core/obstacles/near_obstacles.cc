#include "core/obstacles/near_obstacles.h"

#include <chrono>
#include <cmath>
#include <stdexcept>

#include <opencv2/imgproc.hpp>

namespace avm {
namespace {

constexpr double kCornerReachM = 0.3;  // the corner box starts this far inside the body's front/rear and sides

// Otsu's threshold of the masked 8-bit values.
int OtsuThreshold(const cv::Mat& values, const cv::Mat& mask) {
  int hist[256] = {0};
  long n = 0;
  double sum = 0;
  for (int r = 0; r < values.rows; ++r) {
    const uint8_t* v = values.ptr<uint8_t>(r);
    const uint8_t* m = mask.ptr<uint8_t>(r);
    for (int c = 0; c < values.cols; ++c) {
      if (!m[c]) continue;
      ++hist[v[c]];
      ++n;
      sum += v[c];
    }
  }
  if (n == 0) return 255;
  double sum_b = 0, best = -1;
  long w_b = 0;
  int threshold = 0;
  for (int t = 0; t < 256; ++t) {
    w_b += hist[t];
    if (w_b == 0) continue;
    const long w_f = n - w_b;
    if (w_f == 0) break;
    sum_b += static_cast<double>(t) * hist[t];
    const double m_b = sum_b / w_b, m_f = (sum - sum_b) / w_f;
    const double between = static_cast<double>(w_b) * w_f * (m_b - m_f) * (m_b - m_f);
    if (between > best) best = between, threshold = t;
  }
  return threshold;
}

}  // namespace

const char* CornerName(Corner c) {
  switch (c) {
    case Corner::kFrontLeft: return "front_left";
    case Corner::kFrontRight: return "front_right";
    case Corner::kRearLeft: return "rear_left";
    case Corner::kRearRight: return "rear_right";
  }
  return "?";
}

std::array<CameraId, 2> CornerCameras(Corner c) {
  switch (c) {
    case Corner::kFrontLeft: return {CameraId::kFront, CameraId::kLeft};
    case Corner::kFrontRight: return {CameraId::kFront, CameraId::kRight};
    case Corner::kRearLeft: return {CameraId::kRear, CameraId::kLeft};
    case Corner::kRearRight: return {CameraId::kRear, CameraId::kRight};
  }
  return {CameraId::kFront, CameraId::kLeft};
}

void NearObstacleOptions::Check() const {
  if (!(max_distance_m > min_distance_m && min_distance_m >= 0)) {
    throw std::invalid_argument("obstacles: need 0 <= min_distance_m < max_distance_m");
  }
  if (threshold_floor < 1 || threshold_floor > 254) throw std::invalid_argument("obstacles.threshold_floor must be in [1, 254]");
  if (off_pixels < 1 || off_pixels > on_pixels) {
    throw std::invalid_argument("obstacles: need 1 <= off_pixels <= on_pixels");
  }
}

NearObstacleDetector::NearObstacleDetector(const BevRig& rig, const BevGeometry& bev, const NearObstacleOptions& options)
    : rig_(rig), bev_(bev), options_(options) {
  options_.Check();
  bev_.Check();
  for (Corner corner : kAllCorners) {
    CornerTable& t = corners_[static_cast<int>(corner)];
    const bool front = corner == Corner::kFrontLeft || corner == Corner::kFrontRight;
    const bool left = corner == Corner::kFrontLeft || corner == Corner::kRearLeft;
    const auto cams = CornerCameras(corner);
    cv::Mat full(bev_.size(), CV_8U, cv::Scalar(0));
    std::array<cv::Mat, 2> mx, my;
    for (int k = 0; k < 2; ++k) {
      mx[k] = cv::Mat(bev_.size(), CV_32F, cv::Scalar(-1));
      my[k] = cv::Mat(bev_.size(), CV_32F, cv::Scalar(-1));
    }
    cv::Mat dist(bev_.size(), CV_32F, cv::Scalar(0));
    for (int v = 0; v < bev_.height_px(); ++v) {
      for (int u = 0; u < bev_.width_px(); ++u) {
        const Eigen::Vector2d g = bev_.VehicleFromPixel(Eigen::Vector2d(u, v));
        if (rig_.InBody(g)) continue;
        const bool in_x = front ? g.x() >= rig_.body_x_max_m - kCornerReachM : g.x() <= rig_.body_x_min_m + kCornerReachM;
        const bool in_y = left ? g.y() >= rig_.body_y_max_m - kCornerReachM : g.y() <= rig_.body_y_min_m + kCornerReachM;
        if (!in_x || !in_y) continue;
        const double d = rig_.DistanceToBody(g);
        if (d < options_.min_distance_m || d > options_.max_distance_m) continue;
        bool both = true;
        for (int k = 0; k < 2 && both; ++k) {
          const auto& proj = rig_.cameras[Index(cams[k])];
          const auto p = proj ? proj->PixelOfGround(g) : std::nullopt;
          const cv::Size size = proj ? proj->image_size() : cv::Size();
          if (!p || p->x() < 0 || p->y() < 0 || p->x() > size.width - 1 || p->y() > size.height - 1) {
            both = false;
            break;
          }
          mx[k].at<float>(v, u) = static_cast<float>(p->x());
          my[k].at<float>(v, u) = static_cast<float>(p->y());
        }
        if (!both) continue;
        full.at<uint8_t>(v, u) = 255;
        dist.at<float>(v, u) = static_cast<float>(d);
      }
    }
    t.rect = cv::boundingRect(full);
    if (t.rect.empty()) continue;  // no overlap there: the corner stays unavailable
    t.mask = full(t.rect).clone();
    for (int k = 0; k < 2; ++k) {
      t.map_x[k] = mx[k](t.rect).clone();
      t.map_y[k] = my[k](t.rect).clone();
    }
    t.distance = dist(t.rect).clone();
    t.off = cv::Mat(t.rect.size(), CV_8U, cv::Scalar(0));
  }
}

NearObstacleResult NearObstacleDetector::Process(const std::array<cv::Mat, 4>& images,
                                                 const std::array<cv::Vec3d, 4>& gains) {
  const auto start = std::chrono::steady_clock::now();
  NearObstacleResult out;
  const cv::Mat kernel = cv::getStructuringElement(cv::MORPH_RECT, {3, 3});
  for (Corner corner : kAllCorners) {
    CornerTable& t = corners_[static_cast<int>(corner)];
    CornerResult& r = out.corners[static_cast<int>(corner)];
    if (t.rect.empty()) {
      r.reason = "the two cameras do not overlap here";
      continue;
    }
    const auto cams = CornerCameras(corner);
    std::array<cv::Mat, 2> z;  // gain-corrected grey views
    bool usable = true;
    for (int k = 0; k < 2 && usable; ++k) {
      const cv::Mat& image = images[Index(cams[k])];
      if (image.empty()) {
        r.reason = std::string(CameraName(cams[k])) + " camera missing";
        usable = false;
        break;
      }
      const auto& proj = rig_.cameras[Index(cams[k])];
      if (image.type() != CV_8UC3 || image.size() != proj->image_size()) {
        throw std::invalid_argument(std::string("NearObstacleDetector: ") + CameraName(cams[k]) +
                                    " image of the wrong size or type");
      }
      cv::Mat colour, grey;
      cv::remap(image, colour, t.map_x[k], t.map_y[k], cv::INTER_LINEAR, cv::BORDER_CONSTANT);
      const cv::Vec3d& g = gains[Index(cams[k])];
      cv::multiply(colour, cv::Scalar(g[0], g[1], g[2]), colour);
      cv::cvtColor(colour, grey, cv::COLOR_BGR2GRAY);
      cv::Scalar mean, sd;
      cv::meanStdDev(grey, mean, sd, t.mask);
      if (sd[0] < 1.5) {
        // A dead (black, flat) camera: nothing to compare; not "absent".
        r.reason = std::string(CameraName(cams[k])) + " camera shows no image";
        usable = false;
        break;
      }
      z[k] = grey;
    }
    if (!usable) {
      t.present = false;
      t.off.setTo(0);
      continue;
    }
    cv::Mat diff8;
    cv::absdiff(z[0], z[1], diff8);
    diff8.setTo(0, ~t.mask);
    r.threshold = std::max(OtsuThreshold(diff8, t.mask), options_.threshold_floor);
    cv::threshold(diff8, t.off, r.threshold, 255, cv::THRESH_BINARY);
    cv::morphologyEx(t.off, t.off, cv::MORPH_OPEN, kernel);
    r.pixels = cv::countNonZero(t.off);
    t.present = t.present ? r.pixels >= options_.off_pixels : r.pixels >= options_.on_pixels;
    r.present = t.present;
    r.status = StageStatus::kOk;
    if (r.present) {
      double best = 1e9;
      cv::Point at;
      for (int y = 0; y < t.off.rows; ++y) {
        const uint8_t* o = t.off.ptr<uint8_t>(y);
        const float* d = t.distance.ptr<float>(y);
        for (int x = 0; x < t.off.cols; ++x) {
          if (o[x] && d[x] < best) best = d[x], at = {x, y};
        }
      }
      r.distance_m = best;
      r.closest_m = bev_.VehicleFromPixel(Eigen::Vector2d(at.x + t.rect.x, at.y + t.rect.y));
    }
  }
  out.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  return out;
}

}  // namespace avm
