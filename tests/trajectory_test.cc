// Trajectories: closed-form poses against hand-computed geometry.
#include <cmath>

#include <gtest/gtest.h>

#include "sim/scenario/trajectory.h"

namespace avm::sim {
namespace {

TrajectorySegment Straight(double length, double speed, bool reverse = false) {
  TrajectorySegment s;
  s.kind = TrajectorySegment::Kind::kStraight;
  s.length_m = length;
  s.speed_mps = speed;
  s.reverse = reverse;
  return s;
}

TrajectorySegment Arc(double radius, double turn_deg, double speed, bool reverse = false) {
  TrajectorySegment s;
  s.kind = TrajectorySegment::Kind::kArc;
  s.radius_m = radius;
  s.turn_rad = turn_deg * M_PI / 180;
  s.speed_mps = speed;
  s.reverse = reverse;
  return s;
}

TrajectorySegment Stop(double duration) {
  TrajectorySegment s;
  s.kind = TrajectorySegment::Kind::kStop;
  s.duration_s = duration;
  return s;
}

TEST(Trajectory, StraightWithTrapezoidalSpeed) {
  TrajectoryOptions o;
  o.accel_mps2 = 1.0;
  const Trajectory t(o, {Straight(10.0, 2.0)});
  // 2 s accelerating (2 m), 6 m cruising (3 s), 2 s braking (2 m).
  EXPECT_NEAR(t.duration_s(), 7.0, 1e-12);
  EXPECT_NEAR(t.PoseAt(2.0).x_m, 2.0, 1e-12);
  EXPECT_NEAR(t.PoseAt(5.0).x_m, 8.0, 1e-12);
  EXPECT_NEAR(t.PoseAt(7.0).x_m, 10.0, 1e-12);
  EXPECT_NEAR(t.VelocityAt(3.0), 2.0, 1e-12);
  EXPECT_NEAR(t.PoseAt(7.0).y_m, 0.0, 1e-12);
}

TEST(Trajectory, ArcEndsOnTheCircle) {
  TrajectoryOptions o;
  o.start = {1.0, 2.0, 0.0};
  const Trajectory t(o, {Arc(5.0, 90.0, 1.5)});
  const PlanarPose end = t.PoseAt(t.duration_s());
  // Left turn of radius 5 from heading +x: the centre is at (1, 7); the end at (6, 7) heading +y.
  EXPECT_NEAR(end.x_m, 6.0, 1e-9);
  EXPECT_NEAR(end.y_m, 7.0, 1e-9);
  EXPECT_NEAR(end.yaw_rad, M_PI / 2, 1e-12);
  for (double time = 0; time < t.duration_s(); time += 0.37) {
    const PlanarPose p = t.PoseAt(time);
    EXPECT_NEAR(std::hypot(p.x_m - 1.0, p.y_m - 7.0), 5.0, 1e-9);
  }
}

TEST(Trajectory, ReverseArcTurnsTheGivenWay) {
  const Trajectory t(TrajectoryOptions{}, {Arc(4.0, 30.0, 1.0, /*reverse=*/true)});
  const PlanarPose end = t.PoseAt(t.duration_s());
  EXPECT_NEAR(end.yaw_rad, M_PI / 6, 1e-12);
  EXPECT_LT(end.x_m, 0.0);  // moved backwards
  EXPECT_LT(t.VelocityAt(0.5 * t.duration_s()), 0.0);
}

TEST(Trajectory, StopHoldsThePoseAndSegmentsChain) {
  const Trajectory t(TrajectoryOptions{}, {Straight(3.0, 1.0), Stop(2.0), Straight(3.0, 1.0, true)});
  // Find the stop: velocity zero for 2 s in the middle, pose at x = 3.
  double zero_time = 0;
  for (double time = 0; time < t.duration_s(); time += 0.01) {
    if (std::abs(t.VelocityAt(time)) < 1e-12 && t.PoseAt(time).x_m > 2.99) zero_time += 0.01;
  }
  EXPECT_NEAR(zero_time, 2.0, 0.03);
  EXPECT_NEAR(t.PoseAt(t.duration_s()).x_m, 0.0, 1e-9);
}

TEST(Trajectory, RejectsNonsense) {
  EXPECT_THROW(Trajectory(TrajectoryOptions{}, {Straight(3.0, 0.0)}), std::invalid_argument);
  EXPECT_THROW(Trajectory(TrajectoryOptions{}, {Arc(-1.0, 10.0, 1.0)}), std::invalid_argument);
  TrajectoryOptions o;
  o.accel_mps2 = 0;
  EXPECT_THROW(Trajectory(o, {}), std::invalid_argument);
}

}  // namespace
}  // namespace avm::sim
