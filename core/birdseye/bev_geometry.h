#pragma once
// The one place that maps bird's-eye-view pixels to vehicle-frame metres and back.

#include <Eigen/Core>
#include <opencv2/core/types.hpp>

namespace avm {

// A metric rectangle on the ground (z = 0) of the vehicle frame, sampled at
// m_per_px. Forward (+x) is up in the image, left (+y) is left. Pixel centres
// are at integer coordinates: pixel (0, 0) is centred at (x_max - m/2, y_max - m/2).
struct BevGeometry {
  double x_min_m = -5.0, x_max_m = 5.0;  // longitudinal extent [m]
  double y_min_m = -5.0, y_max_m = 5.0;  // lateral extent [m]
  double m_per_px = 0.01;                // [m/px]

  // Throws std::invalid_argument when the extent is empty or not a whole number of pixels.
  void Check() const;
  int width_px() const;
  int height_px() const;
  cv::Size size() const { return {width_px(), height_px()}; }

  // Pixel (column u, row v) -> ground point (x, y) in the vehicle frame [m].
  Eigen::Vector2d VehicleFromPixel(const Eigen::Vector2d& pixel) const;
  // Ground point (x, y) [m] -> pixel (u, v).
  Eigen::Vector2d PixelFromVehicle(const Eigen::Vector2d& point_in_vehicle) const;
  // VehicleFromPixel as a 3 x 3 homogeneous matrix (the map is affine).
  Eigen::Matrix3d VehicleFromPixelMatrix() const;

  // A square of `extent_m` centred on (centre_x_m, centre_y_m).
  static BevGeometry Centred(double centre_x_m, double centre_y_m, double extent_m, double m_per_px);
};

}  // namespace avm
