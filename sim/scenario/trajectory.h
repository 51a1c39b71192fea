#pragma once
// Scripted ego trajectories: straight, arc, stop and reverse segments with a
// trapezoidal speed profile, evaluated in closed form (exact poses at any time).

#include <string>
#include <vector>

#include "core/geometry/pose.h"

namespace avm::sim {

struct TrajectorySegment {
  enum class Kind { kStraight, kArc, kStop };
  Kind kind = Kind::kStraight;
  double length_m = 0;    // straight: path length [m]
  double radius_m = 0;    // arc: turning radius of the rear-axle centre [m]
  double turn_rad = 0;    // arc: signed heading change over the segment [rad] (+ = yaw grows)
  double duration_s = 0;  // stop: time standing still [s]
  double speed_mps = 0;   // cruise speed along the path [m/s], > 0
  bool reverse = false;   // drive backwards
};

// A planar ego pose in the world: rear-axle centre on the ground and heading.
struct PlanarPose {
  double x_m = 0, y_m = 0, yaw_rad = 0;
};

struct TrajectoryOptions {
  PlanarPose start;
  double accel_mps2 = 1.5;  // acceleration and braking used between speeds [m/s^2]
  void Check() const;
};

class Trajectory {
 public:
  // Throws std::invalid_argument naming the segment index for nonsense segments
  // (zero speed, a segment too short to brake in).
  Trajectory(TrajectoryOptions options, std::vector<TrajectorySegment> segments);

  double duration_s() const { return duration_s_; }
  // Exact planar pose at time t (clamped to [0, duration]).
  PlanarPose PoseAt(double t_s) const;
  // Signed speed along the heading [m/s] (negative when reversing).
  double VelocityAt(double t_s) const;
  // Signed yaw rate [rad/s].
  double YawRateAt(double t_s) const;

 private:
  struct Piece {
    TrajectorySegment segment;
    PlanarPose start;
    double t0 = 0, t1 = 0;                 // time span [s]
    double v_in = 0, v_peak = 0, v_out = 0;  // speeds [m/s]
    double t_acc = 0, t_cruise = 0, t_dec = 0;
    double curvature = 0;  // signed, per metre of signed travel
    double length = 0;
  };
  // Distance travelled (unsigned) and speed (unsigned) within a piece at local time tau.
  static void Travel(const Piece& p, double tau, double* distance, double* speed);
  const Piece& PieceAt(double t_s) const;
  static PlanarPose Advance(const PlanarPose& start, double signed_distance, double curvature);

  TrajectoryOptions options_;
  std::vector<Piece> pieces_;
  double duration_s_ = 0;
};

}  // namespace avm::sim
