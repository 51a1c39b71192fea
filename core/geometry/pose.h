#pragma once
// Rigid poses as (x, y, z, roll, pitch, yaw) and their Eigen form.

#include <Eigen/Geometry>

namespace avm {

// A rigid transform written as translation [m] and intrinsic Z-Y-X Euler angles
// [rad]: R = Rz(yaw) * Ry(pitch) * Rx(roll), the ISO 8855 / aerospace convention.
struct Pose6 {
  double x_m = 0, y_m = 0, z_m = 0;
  double roll_rad = 0, pitch_rad = 0, yaw_rad = 0;
};

Eigen::Isometry3d ToIsometry(const Pose6& pose);
Pose6 ToPose6(const Eigen::Isometry3d& transform);

// A planar rigid motion in the vehicle frame (used for relative motion).
struct Motion2 {
  double dx_m = 0, dy_m = 0, dyaw_rad = 0;
};

// A point p [m] of the last vehicle frame in the current one, given the
// motion between them as the current pose in the last frame's: R(-dyaw) (p - t).
Eigen::Vector2d IntoCurrentFrame(const Motion2& motion, const Eigen::Vector2d& p);

// The planar part (x, y, yaw) of a pose, on z = 0: a car's ground frame when
// its body pitches and rolls.
Eigen::Isometry3d PlanarPart(const Eigen::Isometry3d& transform);

// Wraps an angle to (-pi, pi].
double WrapAngle(double angle_rad);

}  // namespace avm
