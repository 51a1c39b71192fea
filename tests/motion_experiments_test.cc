// The paper's design experiments (Table I, Fig. 10, Fig. 11) on synthetic BEV
// clips of known motion: the measuring code itself against truth.
#include <cmath>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "sim/experiments/motion_experiments.h"
#include "sim/scene/textures.h"

namespace avm::sim {
namespace {

// Textured ground under a car moving (dx, 0, dyaw) per frame; optionally a
// textured box that moves with the car (a car alongside at the same speed),
// over part of the left ROI: its features are wrong for the ground motion.
BevClip Clip(double dx, double dyaw, int frames, bool alongside) {
  BevClip clip;
  clip.name = "synthetic";
  clip.bev = BevGeometry::Centred(1.375, 0.0, 8.0, 0.02);
  static const cv::Mat grey_texture = [] {
    cv::Mat grey;
    cv::cvtColor(MakeAsphaltTexture(5, 2048, 0.005), grey, cv::COLOR_RGBA2GRAY);
    return grey;
  }();
  cv::Mat patch;
  cv::resize(grey_texture(cv::Rect(0, 0, 400, 400)), patch, {40, 40}, 0, 0, cv::INTER_AREA);
  const std::array<cv::Rect, 2> rois = MotionRois(clip.bev, EgoMotionOptions{});
  double x = 0, y = 0, yaw = 0;
  for (int k = 0; k < frames; ++k) {
    cv::Mat map_x(clip.bev.size(), CV_32F), map_y(clip.bev.size(), CV_32F);
    for (int v = 0; v < clip.bev.height_px(); ++v) {
      for (int u = 0; u < clip.bev.width_px(); ++u) {
        const Eigen::Vector2d p = clip.bev.VehicleFromPixel(Eigen::Vector2d(u, v));
        map_x.at<float>(v, u) = static_cast<float>(1024 + (x + std::cos(yaw) * p.x() - std::sin(yaw) * p.y()) / 0.005);
        map_y.at<float>(v, u) = static_cast<float>(1024 + (y + std::sin(yaw) * p.x() + std::cos(yaw) * p.y()) / 0.005);
      }
    }
    cv::Mat frame;
    cv::remap(grey_texture, frame, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_WRAP);
    if (alongside) patch.copyTo(frame(cv::Rect(rois[0].x + 10, rois[0].y + 20, 40, 40)));
    clip.grey.push_back(frame);
    clip.unknown.push_back(cv::Mat(clip.bev.size(), CV_8U, cv::Scalar(0)));
    clip.truth_step.push_back(k == 0 ? Motion2{} : Motion2{dx, 0, dyaw});
    x += std::cos(yaw) * dx;
    y += std::sin(yaw) * dx;
    yaw += dyaw;
  }
  return clip;
}

TEST(MotionExperiments, TruthPreviousInvertsTheStep) {
  const BevClip clip = Clip(0.1, 0.02, 2, false);
  // A point 1 m ahead of the car: the car moved 10 cm forward and turned, so a
  // frame ago the same ground lay at the step applied to it.
  const Eigen::Vector2d ahead = clip.bev.PixelFromVehicle({1.0, 0.0});
  const cv::Point2f p(static_cast<float>(ahead.x()), static_cast<float>(ahead.y()));
  const cv::Point2f q = clip.TruthPrevious(1, p);
  const Eigen::Vector2d g = clip.bev.VehicleFromPixel(Eigen::Vector2d(q.x, q.y));
  EXPECT_NEAR(g.x(), 0.1 + std::cos(0.02) * 1.0, 1e-4);
  EXPECT_NEAR(g.y(), std::sin(0.02) * 1.0, 1e-4);
}

TEST(MotionExperiments, Table1TracksGroundCorrectly) {
  const BevClip clip = Clip(0.06, 0.0, 12, false);
  const std::vector<DetectorRow> rows = RunTable1(clip, EgoMotionOptions{});
  ASSERT_EQ(rows.size(), 4u);
  for (const DetectorRow& r : rows) {
    SCOPED_TRACE(r.detector);
    EXPECT_GT(r.detections, 0);
    EXPECT_LE(r.detected_per_detection, 100.0);
    EXPECT_LE(r.frames_tracked_correctly, r.frames_tracked + 1e-9);
  }
  const DetectorRow& shi = rows.back();
  EXPECT_EQ(shi.detector, "Shi-Tomasi");
  EXPECT_GT(shi.detected_per_detection, 50);
  EXPECT_GT(shi.frames_tracked, 3);
  // On pure ground of exact motion nearly every step is within 1 px of truth.
  EXPECT_GT(shi.frames_tracked_correctly, 0.9 * shi.frames_tracked);
}

TEST(MotionExperiments, Fig10FindsNoWrongTracksOnCleanGround) {
  const BevClip clip = Clip(0.06, 0.0, 14, false);
  const FbExperiment e = RunFig10(clip, EgoMotionOptions{}, 10);
  ASSERT_EQ(e.rows.size(), 10u);
  EXPECT_GT(e.tracks, 100);
  EXPECT_LE(e.wrong, e.tracks / 100);
  EXPECT_LE(e.rows.back().right_dropped, e.tracks / 50);
  for (const FbRow& r : e.rows) EXPECT_EQ(r.flagged, r.wrong_caught + r.right_dropped);
}

TEST(MotionExperiments, Fig11ReachesTheTruthInliersWithOutliersPresent) {
  const BevClip clip = Clip(0.06, 0.01, 8, true);
  const std::vector<RansacRow> rows = RunFig11(clip, EgoMotionOptions{}, {1, 2, 5, 10, 50}, 20);
  ASSERT_EQ(rows.size(), 5u);
  for (size_t i = 1; i < rows.size(); ++i) EXPECT_GE(rows[i].share_of_max + 1e-12, rows[i - 1].share_of_max);
  EXPECT_NEAR(rows.back().share_of_max, 1.0, 1e-12);
  // The features on the box alongside are outliers; 50 samples find the ground.
  EXPECT_NEAR(rows.back().share_of_truth, 1.0, 0.05);
  EXPECT_LT(rows.back().trans_rms_mm, 2.0);
  EXPECT_LT(rows.front().share_of_truth, rows.back().share_of_truth);
}

TEST(MotionExperiments, ClipsTooShortAreRefused) {
  BevClip clip = Clip(0.06, 0.0, 1, false);
  EXPECT_THROW(RunTable1(clip, EgoMotionOptions{}), std::invalid_argument);
  EXPECT_THROW(RunFig10(clip, EgoMotionOptions{}), std::invalid_argument);
  EXPECT_THROW(RunFig11(clip, EgoMotionOptions{}, {10}), std::invalid_argument);
}

}  // namespace
}  // namespace avm::sim
