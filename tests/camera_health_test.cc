// Camera health on synthetic image streams: dead and frozen cameras, and the
// lens-dirt monitor (a still, textureless patch that stays put while the car
// drives) against a flat object sliding through the view.
#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "core/pipeline/camera_health.h"

namespace avm {
namespace {

constexpr int kW = 640, kH = 400;

// A textured "ground" that scrolls `shift` px a frame (the car driving).
cv::Mat Ground(int frame, int shift) {
  static const cv::Mat texture = [] {
    cv::Mat t(kH, 4 * kW, CV_8UC3);
    cv::RNG rng(7);
    rng.fill(t, cv::RNG::UNIFORM, cv::Scalar::all(40), cv::Scalar::all(220));
    cv::GaussianBlur(t, t, {0, 0}, 1.5);
    return t;
  }();
  const int x = (frame * shift) % (3 * kW);
  return texture(cv::Rect(x, 0, kW, kH)).clone();
}

std::array<cv::Mat, 4> AllCells() {
  std::array<cv::Mat, 4> used;
  for (auto& u : used) u = cv::Mat(LensMonitor::Options{}.grid, CV_8U, cv::Scalar(255));
  return used;
}

std::array<cv::Mat, 4> Four(const cv::Mat& right, int frame) {
  return {Ground(frame + 11, 9), Ground(frame + 23, 9), Ground(frame + 37, 9), right};
}

TEST(CameraHealth, DeadAndFrozenCamerasAreNotUsable) {
  CameraMonitor monitor;
  std::array<cv::Mat, 4> images = Four(Ground(0, 9), 0);
  images[0] = cv::Mat(kH, kW, CV_8UC3, cv::Scalar::all(0));
  auto h = monitor.Check(images, true);
  EXPECT_FALSE(h[0].usable);
  EXPECT_EQ(h[0].reason, "shows no image");
  EXPECT_TRUE(h[3].usable);
  // The right camera repeats its image while the car moves.
  images = Four(Ground(1, 9), 1);
  monitor.Check(images, true);
  images[0] = Ground(2, 9);
  h = monitor.Check(images, true);
  EXPECT_FALSE(h[3].usable);
  EXPECT_EQ(h[3].reason, "frozen");
  // Standing still, a repeat is harmless.
  EXPECT_TRUE(monitor.Check(images, false)[3].usable);
  images[1].release();
  EXPECT_EQ(monitor.Check(images, true)[1].reason, "missing");
}

TEST(CameraHealth, DirtThatStaysIsReportedAfterSixMetres) {
  CameraMonitor monitor(AllCells());
  const double step_m = 0.15;
  int first_report = -1;
  for (int f = 0; f < 80; ++f) {
    cv::Mat right = Ground(f, 9);
    if (f >= 10) cv::circle(right, {320, 250}, 90, cv::Scalar(40, 42, 44), -1, cv::LINE_AA);  // dirt from frame 10
    const auto h = monitor.Check(Four(right, f), true, step_m);
    for (int c = 0; c < 3; ++c) EXPECT_EQ(h[c].obstructed_fraction, 0.0) << "camera " << c << " frame " << f;
    if (h[3].obstructed_fraction > 0 && first_report < 0) {
      first_report = f;
      EXPECT_NE(h[3].warning.find("view obstructed"), std::string::npos) << h[3].warning;
      EXPECT_TRUE(h[3].usable);
    }
  }
  // 6 m at 0.15 m a frame is 40 frames after the dirt appeared.
  EXPECT_GE(first_report, 10 + 39);
  EXPECT_LE(first_report, 10 + 45);
  // Cleaned: silent at once.
  EXPECT_EQ(monitor.Check(Four(Ground(80, 9), 80), true, step_m)[3].obstructed_fraction, 0.0);
}

TEST(CameraHealth, AFlatPanelSlidingPastIsNotDirt) {
  CameraMonitor monitor(AllCells());
  for (int f = 0; f < 120; ++f) {
    cv::Mat right = Ground(f, 9);
    // A flat, dark, textureless panel (a parked car's side) 500 px long,
    // entering at the right and sliding left 9 px a frame: its middle covers
    // some cells for 55 frames (8 m of driving), so only its moving place
    // tells it from dirt.
    const int x = kW - (f * 9) % (kW + 500);
    const cv::Rect panel = cv::Rect(x, 150, 500, 200) & cv::Rect(0, 0, kW, kH);
    if (panel.area() > 0) right(panel).setTo(cv::Scalar(50, 30, 30));
    const auto h = monitor.Check(Four(right, f), true, 0.15);
    EXPECT_EQ(h[3].obstructed_fraction, 0.0) << "frame " << f;
  }
}

TEST(CameraHealth, StandingStillSaysNothing) {
  CameraMonitor monitor(AllCells());
  for (int f = 0; f < 100; ++f) {
    cv::Mat right = Ground(f < 10 ? f : 10, 9);
    if (f >= 10) cv::circle(right, {320, 250}, 90, cv::Scalar(40, 42, 44), -1, cv::LINE_AA);
    EXPECT_EQ(monitor.Check(Four(right, f), f < 10, f < 10 ? 0.15 : 0.0)[3].obstructed_fraction, 0.0);
  }
}

TEST(CameraHealth, BadLensOptionsAreRefused) {
  LensMonitor::Options o;
  o.still_distance_m = 0;
  EXPECT_THROW(CameraMonitor(AllCells(), o), std::invalid_argument);
  o = {};
  o.learn_rate = 2;
  EXPECT_THROW(CameraMonitor(AllCells(), o), std::invalid_argument);
  EXPECT_THROW(LensMonitor({cv::Mat(3, 3, CV_8U)}, LensMonitor::Options{}), std::invalid_argument);
}

}  // namespace
}  // namespace avm
