#include "core/geometry/pose.h"

#include <cmath>

namespace avm {

Eigen::Isometry3d ToIsometry(const Pose6& p) {
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  t.linear() = (Eigen::AngleAxisd(p.yaw_rad, Eigen::Vector3d::UnitZ()) *
                Eigen::AngleAxisd(p.pitch_rad, Eigen::Vector3d::UnitY()) *
                Eigen::AngleAxisd(p.roll_rad, Eigen::Vector3d::UnitX()))
                   .toRotationMatrix();
  t.translation() = Eigen::Vector3d(p.x_m, p.y_m, p.z_m);
  return t;
}

Pose6 ToPose6(const Eigen::Isometry3d& t) {
  const Eigen::Matrix3d r = t.linear();
  Pose6 p;
  p.x_m = t.translation().x();
  p.y_m = t.translation().y();
  p.z_m = t.translation().z();
  // Z-Y-X decomposition; pitch in [-pi/2, pi/2].
  p.pitch_rad = std::asin(std::clamp(-r(2, 0), -1.0, 1.0));
  p.roll_rad = std::atan2(r(2, 1), r(2, 2));
  p.yaw_rad = std::atan2(r(1, 0), r(0, 0));
  return p;
}

Eigen::Vector2d IntoCurrentFrame(const Motion2& motion, const Eigen::Vector2d& p) {
  return Eigen::Rotation2Dd(-motion.dyaw_rad) * (p - Eigen::Vector2d(motion.dx_m, motion.dy_m));
}

double WrapAngle(double a) {
  a = std::remainder(a, 2.0 * M_PI);
  return a <= -M_PI ? a + 2.0 * M_PI : a;
}

Eigen::Isometry3d PlanarPart(const Eigen::Isometry3d& transform) {
  const Pose6 p = ToPose6(transform);
  Pose6 planar;
  planar.x_m = p.x_m;
  planar.y_m = p.y_m;
  planar.yaw_rad = p.yaw_rad;
  return ToIsometry(planar);
}

}  // namespace avm
