// BEV geometry, poses and glTF assets.
#include <filesystem>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "core/birdseye/bev_geometry.h"
#include "core/geometry/pose.h"
#include "sim/scene/gltf_io.h"
#include "sim/scene/assets.h"
#include "sim/scene/primitives.h"

namespace avm {
namespace {

TEST(BevGeometry, PixelsAndMetresRoundTrip) {
  const BevGeometry g = BevGeometry::Centred(1.375, 0.0, 10.0, 0.01);
  EXPECT_EQ(g.width_px(), 1000);
  EXPECT_EQ(g.height_px(), 1000);
  // Forward is up, left is left: the front-left corner is pixel (0, 0).
  const Eigen::Vector2d corner = g.VehicleFromPixel({-0.5, -0.5});
  EXPECT_NEAR(corner.x(), g.x_max_m, 1e-12);
  EXPECT_NEAR(corner.y(), g.y_max_m, 1e-12);
  for (const Eigen::Vector2d& p : {Eigen::Vector2d(3.3, -1.2), Eigen::Vector2d(-2.0, 4.9)}) {
    EXPECT_LT((g.VehicleFromPixel(g.PixelFromVehicle(p)) - p).norm(), 1e-12);
  }
}

TEST(BevGeometry, CheckRejectsNonsense) {
  BevGeometry g;
  g.m_per_px = 0;
  EXPECT_THAT([&] { g.Check(); }, testing::ThrowsMessage<std::invalid_argument>(testing::HasSubstr("m_per_px")));
  g = BevGeometry{};
  g.x_max_m = g.x_min_m;
  EXPECT_THAT([&] { g.Check(); }, testing::ThrowsMessage<std::invalid_argument>(testing::HasSubstr("empty")));
  g = BevGeometry{};
  g.m_per_px = 0.03;  // 10 m is not a whole number of 3 cm pixels
  EXPECT_THAT([&] { g.Check(); }, testing::ThrowsMessage<std::invalid_argument>(testing::HasSubstr("whole number")));
}

TEST(Pose, EulerRoundTrip) {
  Pose6 p;
  p.x_m = 1;
  p.y_m = -2;
  p.z_m = 0.3;
  p.roll_rad = 0.1;
  p.pitch_rad = -0.2;
  p.yaw_rad = 2.9;
  const Pose6 q = ToPose6(ToIsometry(p));
  EXPECT_NEAR(q.roll_rad, p.roll_rad, 1e-12);
  EXPECT_NEAR(q.pitch_rad, p.pitch_rad, 1e-12);
  EXPECT_NEAR(q.yaw_rad, p.yaw_rad, 1e-12);
  EXPECT_NEAR(WrapAngle(3 * M_PI), M_PI, 1e-12);
}

// A point of the last vehicle frame in the current one: the car moved 1 m
// ahead and turned 90 degrees left, so a point 2 m ahead of it before lies 1 m
// to its right now; reversing 0.5 m puts what was 1 m ahead 1.5 m ahead.
TEST(Pose, PointIntoTheCurrentFrame) {
  const Eigen::Vector2d turned = IntoCurrentFrame(Motion2{1.0, 0.0, M_PI / 2}, Eigen::Vector2d(2.0, 0.0));
  EXPECT_NEAR(turned.x(), 0.0, 1e-12);
  EXPECT_NEAR(turned.y(), -1.0, 1e-12);
  const Eigen::Vector2d reversed = IntoCurrentFrame(Motion2{-0.5, 0.0, 0.0}, Eigen::Vector2d(1.0, 0.0));
  EXPECT_NEAR(reversed.x(), 1.5, 1e-12);
  EXPECT_NEAR(reversed.y(), 0.0, 1e-12);
  // The last frame's origin is where the motion started: -R(-dyaw) t.
  const Motion2 m{0.3, 0.1, 0.2};
  const Eigen::Vector2d origin = IntoCurrentFrame(m, Eigen::Vector2d::Zero());
  EXPECT_NEAR((Eigen::Rotation2Dd(m.dyaw_rad) * origin + Eigen::Vector2d(m.dx_m, m.dy_m)).norm(), 0.0, 1e-12);
}

TEST(Gltf, GeneratedConeRoundTripsThroughTheFile) {
  const sim::Model cone = sim::MakeConeModel();
  const std::string path = (std::filesystem::temp_directory_path() / "avm_cone.gltf").string();
  sim::SaveGltfModel(cone, path);
  const sim::Model back = sim::LoadGltfModel(path);
  EXPECT_EQ(back.primitives.size(), cone.primitives.size());
  const Eigen::AlignedBox3d a = cone.Bounds(), b = back.Bounds();
  EXPECT_LT((a.min() - b.min()).norm(), 1e-6);
  EXPECT_LT((a.max() - b.max()).norm(), 1e-6);
  EXPECT_NEAR(b.max().z(), 0.75, 1e-6);  // z up survives glTF's y-up convention
}

TEST(Gltf, ShippedAssetLoads) {
  const sim::Model cone = sim::LoadGltfModel(std::string(AVM_SOURCE_DIR) + "/scenes/assets/cone.gltf");
  EXPECT_NEAR(cone.Bounds().max().z(), 0.75, 1e-6);
  EXPECT_THAT([] { sim::LoadGltfModel("/nonexistent.gltf"); },
              testing::ThrowsMessage<std::runtime_error>(testing::HasSubstr("/nonexistent.gltf: glTF")));
}

}  // namespace
}  // namespace avm
