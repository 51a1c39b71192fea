#include "core/camera/kannala_brandt.h"

#include <cmath>
#include <stdexcept>
#include <string>

namespace avm {
namespace {

void RequireFinite(const char* name, double value) {
  if (!std::isfinite(value)) {
    throw std::invalid_argument(std::string("camera ") + name + " is not finite: " +
                                std::to_string(value));
  }
}

}  // namespace

void KannalaBrandtCamera::Check() const {
  if (width <= 0) throw std::invalid_argument("camera width must be > 0, got " + std::to_string(width));
  if (height <= 0) throw std::invalid_argument("camera height must be > 0, got " + std::to_string(height));
  RequireFinite("fx", fx);
  RequireFinite("fy", fy);
  RequireFinite("cx", cx);
  RequireFinite("cy", cy);
  RequireFinite("k1", k1);
  RequireFinite("k2", k2);
  RequireFinite("k3", k3);
  RequireFinite("k4", k4);
  RequireFinite("max_theta_rad", max_theta_rad);
  if (fx <= 0) throw std::invalid_argument("camera fx must be > 0, got " + std::to_string(fx));
  if (fy <= 0) throw std::invalid_argument("camera fy must be > 0, got " + std::to_string(fy));
  if (max_theta_rad <= 0 || max_theta_rad > M_PI) {
    throw std::invalid_argument("camera max_theta_rad must be in (0, pi], got " +
                                std::to_string(max_theta_rad));
  }
  if (MonotonicLimit() < max_theta_rad) {
    throw std::invalid_argument("camera distortion k1..k4 is not monotonic up to max_theta_rad " +
                                std::to_string(max_theta_rad) + " (turns at " +
                                std::to_string(MonotonicLimit()) + ")");
  }
}

double KannalaBrandtCamera::DistortTheta(double theta) const {
  const double t2 = theta * theta;
  return theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))));
}

double KannalaBrandtCamera::DistortThetaDerivative(double theta) const {
  const double t2 = theta * theta;
  return 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)));
}

double KannalaBrandtCamera::MonotonicLimit() const {
  // Scan for the first non-positive derivative; the polynomial is smooth, so a
  // 0.1 mrad step finds the turning point to well under the tolerance we need.
  constexpr double kStep = 1e-4;
  for (double theta = 0.0; theta <= M_PI; theta += kStep) {
    if (DistortThetaDerivative(theta) <= 0.0) return theta;
  }
  return M_PI;
}

std::optional<double> KannalaBrandtCamera::UndistortTheta(double theta_d) const {
  if (theta_d < 0.0 || !std::isfinite(theta_d)) return std::nullopt;
  if (theta_d > DistortTheta(max_theta_rad) * (1.0 + 1e-12)) return std::nullopt;
  double theta = theta_d;  // good start: the distortion is a small correction
  for (int i = 0; i < 50; ++i) {
    const double step = (DistortTheta(theta) - theta_d) / DistortThetaDerivative(theta);
    theta -= step;
    if (std::abs(step) < 1e-15) break;
  }
  if (!std::isfinite(theta) || theta < 0.0 || theta > max_theta_rad + 1e-12) return std::nullopt;
  return theta;
}

std::optional<Eigen::Vector2d> KannalaBrandtCamera::Project(const Eigen::Vector3d& ray) const {
  const double r_xy = std::hypot(ray.x(), ray.y());
  // atan2 keeps rays past 90 degrees (z < 0) valid, unlike atan(r_xy / z).
  const double theta = std::atan2(r_xy, ray.z());
  if (!(theta <= max_theta_rad) || ray.squaredNorm() == 0.0) return std::nullopt;
  const double theta_d = DistortTheta(theta);
  // Near the axis theta_d / r_xy -> 1 / z; use the limit to avoid 0/0.
  const double scale = r_xy > 1e-12 * std::abs(ray.z()) ? theta_d / r_xy : 1.0 / ray.z();
  return Eigen::Vector2d(fx * ray.x() * scale + cx, fy * ray.y() * scale + cy);
}

std::optional<Eigen::Vector3d> KannalaBrandtCamera::Unproject(const Eigen::Vector2d& pixel) const {
  const double mx = (pixel.x() - cx) / fx;
  const double my = (pixel.y() - cy) / fy;
  const double theta_d = std::hypot(mx, my);
  const std::optional<double> theta = UndistortTheta(theta_d);
  if (!theta) return std::nullopt;
  if (theta_d < 1e-15) return Eigen::Vector3d(0.0, 0.0, 1.0);
  const double s = std::sin(*theta) / theta_d;
  return Eigen::Vector3d(mx * s, my * s, std::cos(*theta));
}

bool KannalaBrandtCamera::InImage(const Eigen::Vector2d& pixel) const {
  return pixel.x() >= -0.5 && pixel.y() >= -0.5 && pixel.x() < width - 0.5 &&
         pixel.y() < height - 0.5;
}

KannalaBrandtCamera KannalaBrandtCamera::Scaled(double scale) const {
  KannalaBrandtCamera out = *this;
  out.width = static_cast<int>(std::lround(width * scale));
  out.height = static_cast<int>(std::lround(height * scale));
  const double sx = static_cast<double>(out.width) / width;
  const double sy = static_cast<double>(out.height) / height;
  out.fx = fx * sx;
  out.fy = fy * sy;
  out.cx = (cx + 0.5) * sx - 0.5;
  out.cy = (cy + 0.5) * sy - 0.5;
  return out;
}

}  // namespace avm
