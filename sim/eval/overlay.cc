#include "sim/eval/overlay.h"

#include <cmath>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "sim/scene/assets.h"

namespace avm::sim {

void DrawObstacles(cv::Mat& image, const BevGeometry& bev, const NearObstacleDetector& detector,
                   const NearObstacleResult& result, const BevRig& body) {
  for (Corner c : kAllCorners) {
    if (detector.region(c).empty()) continue;
    // The detector's grid may be coarser than the BEV: scale its masks up.
    const BevGeometry& grid = detector.geometry();
    auto on_bev = [&](const cv::Rect& r) {
      const Eigen::Vector2d a = bev.PixelFromVehicle(grid.VehicleFromPixel(Eigen::Vector2d(r.x - 0.5, r.y - 0.5)));
      return cv::Rect(cvRound(a.x() + 0.5), cvRound(a.y() + 0.5), cvRound(r.width * grid.m_per_px / bev.m_per_px),
                      cvRound(r.height * grid.m_per_px / bev.m_per_px)) & cv::Rect(0, 0, image.cols, image.rows);
    };
    auto scaled = [](const cv::Mat& mask, const cv::Size& size) {
      cv::Mat out;
      cv::resize(mask, out, size, 0, 0, cv::INTER_NEAREST);
      return out;
    };
    const cv::Rect region = on_bev(detector.region(c)), search = on_bev(detector.search_region(c));
    cv::Mat edge;
    cv::morphologyEx(scaled(detector.region_mask(c), region.size()), edge, cv::MORPH_GRADIENT, cv::Mat());
    image(region).setTo(cv::Scalar(255, 200, 0), edge);
    // Blobs whose foot is in the region red, the others (smears from outside) orange.
    const cv::Mat off = scaled(detector.off_ground(c), search.size());
    image(search).setTo(cv::Scalar(0, 140, 255), off == 128);
    image(search).setTo(cv::Scalar(0, 0, 255), off == 255);
    // Where the height layers find the ground hidden from both cameras (dark
    // yellow), and something with structure standing there (yellow).
    image(search).setTo(cv::Scalar(0, 128, 160), scaled(detector.occluding(c), search.size()));
    image(search).setTo(cv::Scalar(0, 255, 255), scaled(detector.standing(c), search.size()));
    auto mark = [&](const Eigen::Vector2d& g, int radius, const cv::Scalar& colour) {
      const Eigen::Vector2d p = bev.PixelFromVehicle(g);
      cv::circle(image, cv::Point(cvRound(p.x()), cvRound(p.y())), radius, colour, 2);
    };
    const CornerResult& cr = result.corners[static_cast<int>(c)];
    if (cr.present) mark(cr.closest_m, 5, cv::Scalar(0, 255, 0));
    // A long object's near edge (green line across the region).
    if (cr.present && (std::isfinite(cr.lateral_m) || std::isfinite(cr.longitudinal_m))) {
      const cv::Rect& box = detector.region(c);
      const Eigen::Vector2d a = detector.geometry().VehicleFromPixel(Eigen::Vector2d(box.x, box.y));
      const Eigen::Vector2d b = detector.geometry().VehicleFromPixel(Eigen::Vector2d(box.br().x, box.br().y));
      const bool left = IsLeft(c), front = IsFront(c);
      auto line = [&](const Eigen::Vector2d& p, const Eigen::Vector2d& q) {
        const Eigen::Vector2d u = bev.PixelFromVehicle(p), v = bev.PixelFromVehicle(q);
        cv::line(image, cv::Point(cvRound(u.x()), cvRound(u.y())), cv::Point(cvRound(v.x()), cvRound(v.y())),
                 cv::Scalar(0, 255, 0), 2);
      };
      if (std::isfinite(cr.lateral_m)) {
        const double y = left ? body.body_y_max_m + cr.lateral_m : body.body_y_min_m - cr.lateral_m;
        line({a.x(), y}, {b.x(), y});
      }
      if (std::isfinite(cr.longitudinal_m)) {
        const double x = front ? body.body_x_max_m + cr.longitudinal_m : body.body_x_min_m - cr.longitudinal_m;
        line({x, a.y()}, {x, b.y()});
      }
    }
  }
}

void DrawPadOutline(cv::Mat& image, const BevGeometry& bev, const Eigen::Vector2d& c, double yaw,
                    const cv::Scalar& colour) {
  const Eigen::Vector2d ax(std::cos(yaw), std::sin(yaw)), ay(-std::sin(yaw), std::cos(yaw));
  auto px = [&](double x, double y) {
    const Eigen::Vector2d p = bev.PixelFromVehicle(c + x * ax + y * ay);
    return cv::Point(cvRound(p.x() * 4), cvRound(p.y() * 4));
  };
  const double hx = kPadLengthM / 2, hy = kPadWidthM / 2;
  const std::vector<cv::Point> box = {px(-hx, -hy), px(hx, -hy), px(hx, hy), px(-hx, hy)};
  cv::polylines(image, box, true, colour, 1, cv::LINE_AA, 2);
  cv::line(image, px(0, 0), px(hx + 0.1, 0), colour, 1, cv::LINE_AA, 2);
}

}  // namespace avm::sim
