// The body's attitude against the ground: the corrected projector against the
// real camera, the plane fit, and the estimator on images of a textured ground
// seen through a rig carried by a known attitude (the closed loop on rendered
// frames is CTest's closedloop_nod_loaded).
#include <cmath>
#include <random>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "core/birdseye/ground_projector.h"
#include "core/pipeline/attitude_estimator.h"
#include "core/pipeline/pipeline.h"

namespace avm {
namespace {

constexpr double kDeg = M_PI / 180;

// The rig as it really sits: every camera carried by the body's attitude.
Rig Carried(const Rig& rig, const BodyAttitude& a) {
  Rig out = rig;
  for (CameraId id : kAllCameras) {
    out.camera(id).vehicle_from_camera = a.GroundFromBody() * rig.camera(id).vehicle_from_camera;
  }
  return out;
}

// Each camera's image of a flat textured ground (z = 0 of the ground frame):
// blurred noise on a 1 cm grid over 12 m x 12 m (grain of a few cm), grey elsewhere.
std::array<cv::Mat, 4> GroundImages(const Rig& rig) {
  static const cv::Mat texture = [] {
    cv::Mat t(1200, 1200, CV_32F);
    cv::randn(t, 0, 1);
    cv::GaussianBlur(t, t, cv::Size(0, 0), 2.0);
    cv::Scalar mean, sd;
    cv::meanStdDev(t, mean, sd);
    t = (t - mean[0]) * (35 / sd[0]) + 128;  // grain of a few centimetres, grey sd 35
    return t;
  }();
  std::array<cv::Mat, 4> images;
  for (CameraId id : kAllCameras) {
    const RigCamera& cam = rig.camera(id);
    cv::Mat map(cam.lens.height, cam.lens.width, CV_32FC2, cv::Scalar(-1, -1));
    for (int v = 0; v < map.rows; ++v) {
      for (int u = 0; u < map.cols; ++u) {
        const auto ray = cam.lens.Unproject(Eigen::Vector2d(u, v));
        if (!ray) continue;
        const Eigen::Vector3d d = cam.vehicle_from_camera.linear() * *ray;
        const Eigen::Vector3d c = cam.vehicle_from_camera.translation();
        if (!(d.z() < -1e-6)) continue;
        const Eigen::Vector3d g = c - d * (c.z() / d.z());
        map.at<cv::Vec2f>(v, u) = cv::Vec2f(static_cast<float>(g.x() * 100 + 400), static_cast<float>(g.y() * 100 + 600));
      }
    }
    cv::Mat grey;
    cv::remap(texture, grey, map, cv::noArray(), cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(128));
    grey.convertTo(grey, CV_8U);
    cv::cvtColor(grey, images[Index(id)], cv::COLOR_GRAY2BGR);
  }
  return images;
}

std::array<Eigen::Vector2d, 4> Points(const BevRig& rig) {
  const NearObstacleDetector detector(rig, DefaultBev(DefaultRig()));
  std::array<Eigen::Vector2d, 4> points;
  for (Corner c : kAllCorners) points[static_cast<int>(c)] = detector.agreement_point(c);
  return points;
}

TEST(BodyCorrected, GivesTheRealCameraBack) {
  const Rig calibrated = DefaultRig();
  const BodyAttitude load{0.3 * kDeg, -0.6 * kDeg, -0.04};
  const Rig real = Carried(calibrated, load);
  for (CameraId id : kAllCameras) {
    const RigGroundProjector truth(real.camera(id));
    const RigGroundProjector wrong(calibrated.camera(id));
    const auto corrected = wrong.BodyCorrected(load);
    ASSERT_TRUE(corrected);
    int compared = 0;
    double off = 0;
    for (double x = -4; x <= 6; x += 0.5) {
      for (double y = -4; y <= 4; y += 0.5) {
        const auto want = truth.PixelOfGround({x, y}), got = corrected->PixelOfGround({x, y});
        ASSERT_EQ(want.has_value(), got.has_value()) << CameraName(id) << " at " << x << ", " << y;
        if (!want) continue;
        EXPECT_NEAR((*got - *want).norm(), 0.0, 1e-6) << CameraName(id);
        off = std::max(off, (*wrong.PixelOfGround({x, y}) - *want).norm());
        ++compared;
      }
    }
    EXPECT_GT(compared, 50) << CameraName(id);
    EXPECT_GT(off, 3.0) << CameraName(id) << ": the uncorrected calibration is really off";
  }
  EXPECT_THROW(RigGroundProjector(calibrated.camera(CameraId::kFront)).BodyCorrected({NAN, 0, 0}), std::invalid_argument);
}

// With the car's own body in the views: the corrected calibration sees a
// ground point as the calibration sees that point in the body's frame, hidden
// by the body where it is (the box turns with the body).
TEST(BodyCorrected, CarriesTheBodyThatHidesTheGround) {
  const Rig calibrated = DefaultRig();
  const BodyAttitude load{0.3 * kDeg, -0.6 * kDeg, -0.04};
  const Eigen::Isometry3d body_from_ground = load.GroundFromBody().inverse();
  for (CameraId id : kAllCameras) {
    const RigGroundProjector body_frame(calibrated.camera(id), calibrated.vehicle);
    const auto corrected = body_frame.BodyCorrected(load);
    int seen = 0, hidden = 0;
    for (double x = -4; x <= 6; x += 0.05) {
      for (double y = -3; y <= 3; y += 0.05) {
        const auto want = body_frame.PixelOfPoint(body_from_ground * Eigen::Vector3d(x, y, 0));
        const auto got = corrected->PixelOfGround({x, y});
        ASSERT_EQ(want.has_value(), got.has_value()) << CameraName(id) << " at " << x << ", " << y;
        if (!want) {
          ++hidden;
          continue;
        }
        EXPECT_NEAR((*got - *want).norm(), 0.0, 1e-6) << CameraName(id);
        ++seen;
      }
    }
    EXPECT_GT(seen, 1000) << CameraName(id);
    EXPECT_GT(hidden, 1000) << CameraName(id);
  }
}

TEST(AttitudeEstimator, FitsThePlaneThroughTheCorners) {
  const std::array<Eigen::Vector2d, 4> points = {Eigen::Vector2d(4.2, 1.5), Eigen::Vector2d(4.2, -1.5),
                                                 Eigen::Vector2d(-2.6, 1.5), Eigen::Vector2d(-2.6, -1.5)};
  const BodyAttitude a{0.2 * kDeg, -0.5 * kDeg, 0.02};
  std::array<std::optional<double>, 4> h;
  for (int c = 0; c < 4; ++c) h[c] = a.pitch_rad * points[c].x() - a.roll_rad * points[c].y() - a.height_m;
  double residual = 1;
  const auto fit = AttitudeEstimator::FitPlane(points, h, &residual);
  ASSERT_TRUE(fit);
  EXPECT_NEAR(fit->pitch_rad, a.pitch_rad, 1e-12);
  EXPECT_NEAR(fit->roll_rad, a.roll_rad, 1e-12);
  EXPECT_NEAR(fit->height_m, a.height_m, 1e-12);
  EXPECT_NEAR(residual, 0.0, 1e-12);
  h[0] = *h[0] + 0.02;  // one corner off: the fit says so
  AttitudeEstimator::FitPlane(points, h, &residual);
  EXPECT_GT(residual, 0.004);
  h[1].reset();
  h[2].reset();
  EXPECT_FALSE(AttitudeEstimator::FitPlane(points, h, &residual));  // two corners fit no plane
}

TEST(AttitudeEstimator, FindsTheLoadOnTheGroundItsCornersSee) {
  const Rig calibrated = DefaultRig().Scaled(0.5);
  const BevRig rig = MakeBevRig(calibrated);
  AttitudeEstimator::Options options;
  options.every = 1;
  AttitudeEstimator estimator(rig, Points(rig), options);
  ASSERT_TRUE(estimator.enabled());
  const std::array<bool, 4> all = {true, true, true, true};

  // Unloaded: every corner at the ground, nothing to correct.
  const AttitudeMeasurement level = estimator.Measure(GroundImages(calibrated), all);
  for (int c = 0; c < 4; ++c) {
    ASSERT_TRUE(level.height_m[c]) << c;
    EXPECT_NEAR(*level.height_m[c], 0.0, 0.003) << c;
  }

  // Loaded: the corners' heights give the attitude.
  const BodyAttitude load{0.3 * kDeg, -0.6 * kDeg, -0.044};
  const std::array<cv::Mat, 4> loaded = GroundImages(Carried(calibrated, load));
  const AttitudeMeasurement m = estimator.Measure(loaded, all);
  ASSERT_TRUE(m.attitude);
  EXPECT_NEAR(m.attitude->pitch_rad, load.pitch_rad, 0.05 * kDeg);
  EXPECT_NEAR(m.attitude->roll_rad, load.roll_rad, 0.05 * kDeg);
  EXPECT_NEAR(m.attitude->height_m, load.height_m, 0.003);
  EXPECT_LT(m.residual_m, 0.003);

  // A standing car's answers repeat themselves: they count once.
  {
    AttitudeEstimator standing(rig, Points(rig), options);
    for (int k = 0; k < 2 * options.window; ++k) EXPECT_FALSE(standing.Update(loaded, all, 0.0)) << k;
  }

  // Update answers once `window` measurements agree, then starts again.
  std::optional<BodyAttitude> found;
  int frames = 0;
  while (!found && frames < 10) {
    found = estimator.Update(loaded, all, 0.2);
    ++frames;
  }
  ASSERT_TRUE(found);
  EXPECT_EQ(frames, options.window);
  EXPECT_NEAR(found->pitch_rad, load.pitch_rad, 0.05 * kDeg);
  EXPECT_FALSE(estimator.Update(loaded, all, 0.2));

  // Until a correction, two whole measurements in a row say where the ground
  // lies off the tables' plane (the pipeline makes such corners unavailable),
  // for at most 2 `every` frames after the last.
  {
    AttitudeEstimator::Options o;
    o.every = 3;
    AttitudeEstimator fresh(rig, Points(rig), o);
    EXPECT_FALSE(fresh.ground_off_m());
    fresh.Update(loaded, all, 0.2);
    EXPECT_FALSE(fresh.ground_off_m());  // one measurement is not enough
    fresh.Update(loaded, all, 0.2);      // the next frame is measured too: something to correct
    ASSERT_TRUE(fresh.ground_off_m());
    const auto& off = *fresh.ground_off_m();
    EXPECT_LT(std::abs(off[static_cast<int>(Corner::kFrontLeft)]), 0.03);
    EXPECT_LT(std::abs(off[static_cast<int>(Corner::kFrontRight)]), 0.03);
    EXPECT_GT(off[static_cast<int>(Corner::kRearLeft)], 0.04);
    EXPECT_GT(off[static_cast<int>(Corner::kRearRight)], 0.05);
    const std::array<bool, 4> none = {false, false, false, false};
    for (int k = 0; k < 2 * o.every; ++k) fresh.Update(loaded, none, 0.2);
    EXPECT_TRUE(fresh.ground_off_m());
    fresh.Update(loaded, none, 0.2);
    EXPECT_FALSE(fresh.ground_off_m());
  }

  // While the body rocks (the ego-motion says so), every frame is measured,
  // one measurement says where the ground lies, and nothing is corrected.
  {
    AttitudeEstimator::Options o;
    o.every = 3;
    AttitudeEstimator rocking(rig, Points(rig), o);
    rocking.SetRocking(true);
    AttitudeMeasurement seen;
    for (int k = 0; k < 2 * o.window; ++k) {
      EXPECT_FALSE(rocking.Update(loaded, all, 0.2, {}, &seen)) << k;
      EXPECT_TRUE(seen.measured) << k;
      ASSERT_TRUE(rocking.ground_off_m()) << k;
      EXPECT_GT((*rocking.ground_off_m())[static_cast<int>(Corner::kRearRight)], 0.05) << k;
    }
    // The next frame's ground alone, not the last one's.
    const std::array<cv::Mat, 4> level_images = GroundImages(calibrated);
    rocking.Update(level_images, all, 0.2);
    EXPECT_LT(std::abs((*rocking.ground_off_m())[static_cast<int>(Corner::kRearRight)]), 0.005);
    rocking.SetRocking(false);
    rocking.Update(loaded, all, 0.2, {}, &seen);  // (not due on the schedule)
    EXPECT_FALSE(seen.measured);
  }

  // A known pad reaching a corner's square: no answer there.
  {
    const Eigen::Vector2d p = Points(rig)[static_cast<int>(Corner::kRearLeft)];
    const AttitudeEstimator::Footprint pad = {p + Eigen::Vector2d(0.2, 0.2), p + Eigen::Vector2d(0.8, 0.2),
                                              p + Eigen::Vector2d(0.8, 0.7), p + Eigen::Vector2d(0.2, 0.7)};
    const AttitudeMeasurement with_pad = estimator.Measure(loaded, all, {pad});
    EXPECT_FALSE(with_pad.height_m[static_cast<int>(Corner::kRearLeft)]);
    EXPECT_TRUE(with_pad.height_m[static_cast<int>(Corner::kRearRight)]);
    const AttitudeEstimator::Footprint far = {p + Eigen::Vector2d(2.0, 2.0), p + Eigen::Vector2d(2.5, 2.0),
                                              p + Eigen::Vector2d(2.5, 2.5)};
    EXPECT_TRUE(estimator.Measure(loaded, all, {far}).height_m[static_cast<int>(Corner::kRearLeft)]);
  }

  // A camera out: its two corners have no answer, the other two no plane.
  std::array<bool, 4> no_rear = all;
  no_rear[Index(CameraId::kRear)] = false;
  const AttitudeMeasurement two = estimator.Measure(loaded, no_rear);
  EXPECT_FALSE(two.height_m[static_cast<int>(Corner::kRearLeft)]);
  EXPECT_FALSE(two.height_m[static_cast<int>(Corner::kRearRight)]);
  EXPECT_FALSE(two.attitude);
}

TEST(AttitudeEstimator, SaysNothingOnAPlainGround) {
  const Rig calibrated = DefaultRig().Scaled(0.5);
  const BevRig rig = MakeBevRig(calibrated);
  const AttitudeEstimator estimator(rig, Points(rig));
  std::array<cv::Mat, 4> plain;
  for (CameraId id : kAllCameras) {
    plain[Index(id)] = cv::Mat(calibrated.camera(id).lens.height, calibrated.camera(id).lens.width, CV_8UC3, cv::Scalar(90, 90, 90));
  }
  const AttitudeMeasurement m = estimator.Measure(plain, {true, true, true, true});
  for (int c = 0; c < 4; ++c) EXPECT_FALSE(m.height_m[c]) << c;
  EXPECT_FALSE(m.attitude);
}

TEST(AttitudeEstimator, RejectsBadOptions) {
  AttitudeEstimator::Options o;
  o.sweep_step_m = 0;
  EXPECT_THROW(o.Check(), std::invalid_argument);
  o = {};
  o.highpass_cells = 4;
  EXPECT_THROW(o.Check(), std::invalid_argument);
  o = {};
  o.min_corners = 2;
  EXPECT_THROW(o.Check(), std::invalid_argument);
  o = {};
  o.max_tilt_rad = o.min_tilt_rad;
  EXPECT_THROW(o.Check(), std::invalid_argument);
}

}  // namespace
}  // namespace avm
