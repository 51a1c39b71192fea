// An independent check of the whole lens path: OpenCV's own fisheye calibration
// on the rendered chessboard views must recover the rig's intrinsics.
#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "sim/render/renderer.h"
#include "sim/scenario/scenario.h"
#include "sim/scene/world.h"

namespace avm::sim {
namespace {

TEST(Calibration, OpenCvFisheyeCalibrateRecoversTheRig) {
  const Scenario scenario = LoadScenario(std::string(AVM_SOURCE_DIR) + "/scenes/calibration_checkerboard.json");
  ASSERT_EQ(scenario.objects.size(), 1u);
  const ObjectSpec& board = scenario.objects[0];
  const int per_camera = scenario.expect.at("poses_per_camera").get<int>();
  ASSERT_GE(per_camera, 12);
  ASSERT_EQ(scenario.FrameCount(), 4 * per_camera);
  const cv::Size pattern(board.cols - 1, board.rows - 1);
  // Inner corners in the board frame, in the order findChessboardCorners reports
  // them is not known in advance; the fit is invariant to the board's own frame,
  // so a planar grid with the right spacing is all it needs.
  std::vector<cv::Point3f> grid;
  for (int j = 0; j < pattern.height; ++j)
    for (int i = 0; i < pattern.width; ++i)
      grid.emplace_back(static_cast<float>(i * board.square_m), static_cast<float>(j * board.square_m), 0.f);

  const World world = BuildWorld(scenario);
  auto context = CreateOsMesaContext();
  Renderer renderer(*context, world, scenario.rig, scenario.lighting, RendererOptions::From(scenario.render));
  for (CameraId id : kAllCameras) {
    const KannalaBrandtCamera& lens = scenario.rig.camera(id).lens;
    std::vector<std::vector<cv::Point3f>> object_points;
    std::vector<std::vector<cv::Point2f>> image_points;
    for (int k = 0; k < per_camera; ++k) {
      const int frame = Index(id) * per_camera + k;
      const double t = scenario.FrameTime(frame);
      const CameraImages img = renderer.RenderCamera(id, scenario.WorldFromVehicleAt(t), t);
      cv::Mat grey;
      cv::cvtColor(img.bgr, grey, cv::COLOR_BGR2GRAY);
      std::vector<cv::Point2f> corners;
      if (!cv::findChessboardCorners(grey, pattern, corners, cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE)) {
        ADD_FAILURE() << CameraName(id) << " frame " << frame << ": chessboard not found";
        continue;
      }
      cv::cornerSubPix(grey, corners, cv::Size(5, 5), cv::Size(-1, -1),
                       cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 100, 1e-4));
      object_points.push_back(grid);
      image_points.push_back(corners);
    }
    ASSERT_GE(image_points.size(), 12u) << CameraName(id);
    cv::Matx33d k = cv::Matx33d::eye();
    cv::Vec4d d;
    std::vector<cv::Vec3d> rvecs, tvecs;
    const double rms = cv::fisheye::calibrate(
        object_points, image_points, cv::Size(lens.width, lens.height), k, d, rvecs, tvecs,
        cv::fisheye::CALIB_RECOMPUTE_EXTRINSIC | cv::fisheye::CALIB_FIX_SKEW,
        cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 200, 1e-10));
    RecordProperty(std::string(CameraName(id)) + "_rms_px", std::to_string(rms));
    std::printf("%s: rms %.3f px, fx %.3f (%.3f) fy %.3f (%.3f) cx %.3f (%.3f) cy %.3f (%.3f)\n", CameraName(id), rms,
                k(0, 0), lens.fx, k(1, 1), lens.fy, k(0, 2), lens.cx, k(1, 2), lens.cy);
    EXPECT_LT(rms, 0.3) << CameraName(id);
    EXPECT_NEAR(k(0, 0), lens.fx, 1.0) << CameraName(id);
    EXPECT_NEAR(k(1, 1), lens.fy, 1.0) << CameraName(id);
    EXPECT_NEAR(k(0, 2), lens.cx, 1.0) << CameraName(id);
    EXPECT_NEAR(k(1, 2), lens.cy, 1.0) << CameraName(id);
  }
}

}  // namespace
}  // namespace avm::sim
