#pragma once
// Kannala-Brandt fisheye lens with OpenCV-fisheye parameters (fx, fy, cx, cy, k1..k4).

#include <optional>

#include <Eigen/Core>

namespace avm {

// Intrinsics of one fisheye camera. Pixel coordinates follow OpenCV: the centre
// of the top-left pixel is (0, 0). Rays are in the OpenCV camera frame
// (x right, y down, z along the optical axis).
struct KannalaBrandtCamera {
  int width = 0;             // image width [px]
  int height = 0;            // image height [px]
  double fx = 0, fy = 0;     // focal lengths [px/rad]
  double cx = 0, cy = 0;     // principal point [px]
  double k1 = 0, k2 = 0, k3 = 0, k4 = 0;  // theta_d = theta (1 + k1 t^2 + k2 t^4 + k3 t^6 + k4 t^8)
  double max_theta_rad = 0;  // half field of view [rad]; rays beyond it miss the lens

  // Throws std::invalid_argument naming the field when a value is nonsense
  // (non-positive size or focal length, non-finite value, non-monotonic lens
  // inside max_theta_rad).
  void Check() const;

  // Distorted angle theta_d for an incidence angle theta [rad].
  double DistortTheta(double theta) const;
  // d theta_d / d theta.
  double DistortThetaDerivative(double theta) const;
  // Inverse of DistortTheta by Newton iteration; nullopt past max_theta_rad.
  std::optional<double> UndistortTheta(double theta_d) const;

  // Pixel of a ray (any length > 0) in the camera frame; nullopt when the ray is
  // beyond max_theta_rad. The pixel may lie outside the image: see InImage.
  std::optional<Eigen::Vector2d> Project(const Eigen::Vector3d& ray_in_camera) const;
  // Unit ray of a pixel; nullopt when the pixel lies outside the lens circle.
  std::optional<Eigen::Vector3d> Unproject(const Eigen::Vector2d& pixel) const;
  // True when the pixel lies inside the image rectangle (pixel centres 0..w-1).
  bool InImage(const Eigen::Vector2d& pixel) const;

  // The same lens at another resolution: focal lengths and principal point scaled
  // so that pixel areas map to the same rays (pixel-centre convention kept).
  KannalaBrandtCamera Scaled(double scale) const;

  // The largest theta in (0, pi] up to which DistortTheta is increasing.
  double MonotonicLimit() const;
};

}  // namespace avm
