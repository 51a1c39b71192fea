// Lens model: round trips, agreement with OpenCV's fisheye model, bad values.
#include <cmath>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>

#include "core/camera/kannala_brandt.h"
#include "core/camera/rig.h"

namespace avm {
namespace {

constexpr double kDeg = M_PI / 180.0;

KannalaBrandtCamera TestLens() { return DefaultRig().camera(CameraId::kFront).lens; }

Eigen::Vector3d RayAt(double theta, double phi) {
  return {std::sin(theta) * std::cos(phi), std::sin(theta) * std::sin(phi), std::cos(theta)};
}

TEST(KannalaBrandt, UnprojectInvertsProjectUpTo100Degrees) {
  KannalaBrandtCamera lens = TestLens();
  lens.max_theta_rad = 100 * kDeg;
  double worst = 0;
  for (double theta_deg = 0; theta_deg <= 100.0; theta_deg += 0.5) {
    for (double phi_deg = -180; phi_deg < 180; phi_deg += 7.5) {
      const Eigen::Vector3d ray = RayAt(theta_deg * kDeg, phi_deg * kDeg);
      const auto px = lens.Project(ray * 3.7);
      ASSERT_TRUE(px) << theta_deg;
      const auto back = lens.Unproject(*px);
      ASSERT_TRUE(back) << theta_deg;
      const double angle = std::atan2(ray.cross(*back).norm(), ray.dot(*back));
      worst = std::max(worst, angle);
    }
  }
  EXPECT_LT(worst, 1e-9);
}

TEST(KannalaBrandt, ProjectsRaysBehindTheCameraPlane) {
  KannalaBrandtCamera lens = TestLens();  // 190 degrees
  const auto px = lens.Project(RayAt(94 * kDeg, 0.0));
  ASSERT_TRUE(px);
  EXPECT_GT(px->x(), lens.cx + lens.fx * lens.DistortTheta(90 * kDeg));
  EXPECT_FALSE(lens.Project(RayAt(96 * kDeg, 0.0)));
  EXPECT_FALSE(lens.Unproject(Eigen::Vector2d(lens.cx + 5 * lens.fx, lens.cy)));
}

TEST(KannalaBrandt, AgreesWithOpenCvFisheyeBelow85Degrees) {
  const KannalaBrandtCamera lens = TestLens();
  const cv::Matx33d k(lens.fx, 0, lens.cx, 0, lens.fy, lens.cy, 0, 0, 1);
  const cv::Vec4d d(lens.k1, lens.k2, lens.k3, lens.k4);
  std::vector<cv::Point3d> points;
  std::vector<Eigen::Vector2d> ours;
  for (double theta_deg = 0; theta_deg < 85.0; theta_deg += 0.7) {
    for (double phi_deg = -180; phi_deg < 180; phi_deg += 11) {
      const Eigen::Vector3d p = RayAt(theta_deg * kDeg, phi_deg * kDeg) * 2.5;
      points.emplace_back(p.x(), p.y(), p.z());
      ours.push_back(*lens.Project(p));
    }
  }
  std::vector<cv::Point2d> theirs;
  cv::fisheye::projectPoints(points, theirs, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), k, d);
  double worst = 0;
  for (size_t i = 0; i < points.size(); ++i) {
    worst = std::max(worst, std::hypot(ours[i].x() - theirs[i].x, ours[i].y() - theirs[i].y));
  }
  EXPECT_LT(worst, 1e-6);
}

TEST(KannalaBrandt, ScaledLensKeepsRaysOnPixelAreas) {
  const KannalaBrandtCamera lens = TestLens();
  const KannalaBrandtCamera half = lens.Scaled(0.5);
  EXPECT_EQ(half.width, 640);
  EXPECT_EQ(half.height, 400);
  // The corner of pixel (0, 0) at full size is the corner of pixel (0, 0) at half size.
  const auto a = lens.Unproject({-0.5 + 600, -0.5 + 380});
  const auto b = half.Unproject({-0.5 + 300, -0.5 + 190});
  ASSERT_TRUE(a && b);
  EXPECT_LT((*a - *b).norm(), 1e-12);
}

TEST(KannalaBrandt, CheckNamesTheBadField) {
  KannalaBrandtCamera lens = TestLens();
  lens.fx = -1;
  EXPECT_THAT([&] { lens.Check(); }, testing::ThrowsMessage<std::invalid_argument>(testing::HasSubstr("fx")));
  lens = TestLens();
  lens.k2 = -1.0;  // turns over well inside 95 degrees
  EXPECT_THAT([&] { lens.Check(); }, testing::ThrowsMessage<std::invalid_argument>(testing::HasSubstr("monotonic")));
  lens = TestLens();
  lens.width = 0;
  EXPECT_THAT([&] { lens.Check(); }, testing::ThrowsMessage<std::invalid_argument>(testing::HasSubstr("width")));
}

}  // namespace
}  // namespace avm
