// Ego-motion on synthetic BEV sequences with known planar motion.
#include <cmath>
#include <cstdio>
#include <functional>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "core/motion/ego_motion.h"
#include "sim/scene/textures.h"

namespace avm {
namespace {

// A textured ground seen by a car moving (dx, dy, dyaw) per frame (in the last
// frame's vehicle frame): frame k is the ground warped into the vehicle frame
// at pose k.
// The change of the body's attitude that frame k shows: roll and pitch [rad]
// and height [m] against the calibrated pose (zero: a rigid rig on flat
// ground), with the centres of the cameras that see the left and right of the
// BEV [m, vehicle frame].
struct Rocking {
  std::function<Eigen::Vector3d(int)> attitude;
  Eigen::Vector3d left_camera, right_camera;
};

// The body pitches (0.6 degrees), rolls (0.25) and bobs (8 mm) with a period
// of 9 frames, seen by side cameras 1 m up.
Rocking BodyRocking() {
  Rocking rocking;
  rocking.left_camera = {2.0, 1.0, 1.0};
  rocking.right_camera = {2.0, -1.0, 1.0};
  rocking.attitude = [](int k) {
    const double phase = 2 * M_PI * k / 9.0;
    return Eigen::Vector3d(0.0044 * std::sin(phase + 1.9), 0.0105 * std::sin(phase), 0.008 * std::sin(phase + 0.7));
  };
  return rocking;
}

// The centres the pipeline would give the motion for `rocking`'s cameras (left, right, ahead, behind).
std::vector<Eigen::Vector3d> Centres(const Rocking& rocking) {
  return {rocking.left_camera, rocking.right_camera, {3.9, 0, 0.65}, {-1.0, 0, 0.95}};
}

std::vector<cv::Mat> Sequence(const BevGeometry& bev, double dx, double dyaw, int frames, double dy = 0,
                              const Rocking* rocking = nullptr) {
  const cv::Mat texture = sim::MakeAsphaltTexture(5, 2048, 0.005);  // 10 m tile at 5 mm
  cv::Mat bgr;
  cv::cvtColor(texture, bgr, cv::COLOR_RGBA2BGR);
  std::vector<cv::Mat> out;
  double x = 0, y = 0, yaw = 0;
  for (int k = 0; k < frames; ++k) {
    // BEV pixel -> vehicle -> world -> texture pixel (texture centred on the world origin).
    cv::Mat map_x(bev.size(), CV_32F), map_y(bev.size(), CV_32F);
    for (int v = 0; v < bev.height_px(); ++v) {
      for (int u = 0; u < bev.width_px(); ++u) {
        Eigen::Vector2d p = bev.VehicleFromPixel(Eigen::Vector2d(u, v));
        if (rocking) {
          // The ray of the camera that sees p meets the ground lifted by the
          // body's turn and rise that much over its height further out.
          const Eigen::Vector3d a = rocking->attitude(k);
          const Eigen::Vector3d& c = p.y() > 0 ? rocking->left_camera : rocking->right_camera;
          p += (a[0] * p.y() - a[1] * p.x() + a[2]) / c.z() * (p - c.head<2>());
        }
        const double wx = x + std::cos(yaw) * p.x() - std::sin(yaw) * p.y();
        const double wy = y + std::sin(yaw) * p.x() + std::cos(yaw) * p.y();
        map_x.at<float>(v, u) = static_cast<float>(1024 + wx / 0.005);
        map_y.at<float>(v, u) = static_cast<float>(1024 + wy / 0.005);
      }
    }
    cv::Mat frame;
    cv::remap(bgr, frame, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_WRAP);
    out.push_back(frame);
    x += std::cos(yaw) * dx - std::sin(yaw) * dy;
    y += std::sin(yaw) * dx + std::cos(yaw) * dy;
    yaw += dyaw;
  }
  return out;
}

struct MotionCase {
  const char* name;
  double dx_m, dyaw_rad;
  friend void PrintTo(const MotionCase& c, std::ostream* os) { *os << c.name; }
};

class EgoMotionKnown : public testing::TestWithParam<MotionCase> {};

TEST_P(EgoMotionKnown, RecoversThePlanarMotion) {
  const MotionCase& c = GetParam();
  const BevGeometry bev = BevGeometry::Centred(1.375, 0.0, 8.0, 0.01);
  const auto frames = Sequence(bev, c.dx_m, c.dyaw_rad, 8);
  const cv::Mat unknown(bev.size(), CV_8U, cv::Scalar(0));
  for (ObstacleFilter filter : {ObstacleFilter::kMotionField, ObstacleFilter::kHistogram}) {
    EgoMotionOptions options;
    options.filter = filter;
    EgoMotionEstimator estimator(bev, options);
    EXPECT_EQ(estimator.Process(frames[0], unknown).status, StageStatus::kUnavailable);  // no history yet
    for (size_t k = 1; k < frames.size(); ++k) {
      const EgoMotionResult r = estimator.Process(frames[k], unknown);
      ASSERT_EQ(r.status, StageStatus::kOk) << c.name << " frame " << k << ": " << r.reason;
      // The truth step in the previous vehicle frame is (dx, 0, dyaw).
      EXPECT_NEAR(r.motion.dx_m, c.dx_m, 0.002) << c.name << " frame " << k;
      EXPECT_NEAR(r.motion.dy_m, 0.0, 0.002) << c.name << " frame " << k;
      EXPECT_NEAR(r.motion.dyaw_rad, c.dyaw_rad, 0.0005) << c.name << " frame " << k;
      EXPECT_GE(r.inliers, 20);
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Cases, EgoMotionKnown,
                         testing::Values(MotionCase{"standing", 0.0, 0.0}, MotionCase{"forward_10cm", 0.10, 0.0},
                                         MotionCase{"reverse_5cm", -0.05, 0.0},
                                         MotionCase{"turning", 0.08, 1.5 * M_PI / 180}),
                         [](const testing::TestParamInfo<MotionCase>& param_info) { return std::string(param_info.param.name); });

// Two frames dropped (10 Hz, then a 0.3 s gap): with the frames' times every
// track starts where the motion carries it over the gap, 30 px here.
// (Bars as RecoversThePlanarMotion's, 1.5x for the turn's three steps.)
TEST(EgoMotion, DroppedFramesAreSpannedWithTheirTimes) {
  const BevGeometry bev = BevGeometry::Centred(1.375, 0.0, 8.0, 0.01);
  const auto frames = Sequence(bev, 0.10, 0.0, 7);
  const cv::Mat unknown(bev.size(), CV_8U, cv::Scalar(0));
  EgoMotionEstimator estimator(bev, EgoMotionOptions{});
  for (int k : {0, 1, 2, 3}) estimator.Process(frames[static_cast<size_t>(k)], unknown, 0.1 * k);
  const EgoMotionResult r = estimator.Process(frames[6], unknown, 0.6);
  ASSERT_EQ(r.status, StageStatus::kOk) << r.reason;
  EXPECT_NEAR(r.motion.dx_m, 0.30, 0.002);
  EXPECT_NEAR(r.motion.dy_m, 0.0, 0.002);
  EXPECT_NEAR(r.motion.dyaw_rad, 0.0, 0.0005);
  EXPECT_GE(r.inliers, 20);
  // Turning (8 cm and 1.5 degrees a frame, then the same gap): the prediction
  // turns about the same centre. Truth: three steps composed in frame 3's
  // vehicle frame (each step moves along the heading, then turns).
  const double dx = 0.08, dyaw = 1.5 * M_PI / 180;
  const auto turning = Sequence(bev, dx, dyaw, 7);
  EgoMotionEstimator turner(bev, EgoMotionOptions{});
  for (int k : {0, 1, 2, 3}) turner.Process(turning[static_cast<size_t>(k)], unknown, 0.1 * k);
  const EgoMotionResult t = turner.Process(turning[6], unknown, 0.6);
  ASSERT_EQ(t.status, StageStatus::kOk) << t.reason;
  const double want_x = dx * (1 + std::cos(dyaw) + std::cos(2 * dyaw)), want_y = dx * (std::sin(dyaw) + std::sin(2 * dyaw));
  EXPECT_NEAR(t.motion.dx_m, want_x, 0.003);
  EXPECT_NEAR(t.motion.dy_m, want_y, 0.003);
  EXPECT_NEAR(t.motion.dyaw_rad, 3 * dyaw, 0.0008);
}

// A car's rear axle moves along an arc tangent to its heading: 10 cm a frame on
// a 5 m radius, dy = dx tan(dyaw / 2). With one side of the car unseen, the
// no-slip prior keeps the translation at the car within 1 mm; the similarity
// alone (the paper's model) is up to 1.9 mm off here.
TEST(EgoMotion, AnArcKeepsToTheRearAxle) {
  const BevGeometry bev = BevGeometry::Centred(1.375, 0.0, 8.0, 0.01);
  const double radius = 5.0, dyaw = 0.1 / radius;
  const double dx = radius * std::sin(dyaw), dy = radius * (1 - std::cos(dyaw));
  const auto frames = Sequence(bev, dx, dyaw, 7, dy);
  cv::Mat unknown(bev.size(), CV_8U, cv::Scalar(0));
  unknown(cv::Rect(0, 0, bev.width_px() / 2 - 60, bev.height_px())).setTo(255);  // left of the body
  double worst[2] = {0, 0};  // translation error [m] with the prior, without
  for (int with_prior = 1; with_prior >= 0; --with_prior) {
    EgoMotionOptions options;
    options.slip_sigma_mm = with_prior ? 1.0 : 0.0;
    EgoMotionEstimator estimator(bev, options);
    estimator.Process(frames[0], unknown);
    for (size_t k = 1; k < frames.size(); ++k) {
      const EgoMotionResult r = estimator.Process(frames[k], unknown);
      SCOPED_TRACE(testing::Message() << (with_prior ? "with" : "without") << " the prior, frame " << k);
      ASSERT_NE(r.status, StageStatus::kUnavailable) << r.reason;
      worst[1 - with_prior] = std::max(worst[1 - with_prior], std::hypot(r.motion.dx_m - dx, r.motion.dy_m - dy));
      EXPECT_NEAR(r.motion.dyaw_rad, dyaw, 0.0003);
      // The transform the under-vehicle view uses is the motion's, rigid.
      const cv::Matx23d& a = r.previous_from_current;
      EXPECT_NEAR(std::hypot(a(0, 0), a(1, 0)), 1.0, 1e-9);
      EXPECT_NEAR(a(0, 0) * a(1, 1) - a(0, 1) * a(1, 0), 1.0, 1e-9);
    }
  }
  std::printf("worst translation error on the arc: %.2f mm with the no-slip prior, %.2f mm without\n", 1000 * worst[0],
              1000 * worst[1]);
  EXPECT_LT(worst[0], 0.001);
  EXPECT_LT(worst[1], 0.003);
}

// A rig whose origin is not on the rear axle (here 1.3 m ahead of it): the
// prior is put where the axle is, and the same arc is tracked as well. At the
// origin the car slides sideways by 26 mm a frame; the prior at the origin
// would pull against that.
TEST(EgoMotion, ThePriorHoldsAtTheRearAxle) {
  const BevGeometry bev = BevGeometry::Centred(1.375, 0.0, 8.0, 0.01);
  const double radius = 5.0, dyaw = 0.1 / radius, axle = -1.3;
  // The axle moves along the arc; the origin's motion follows from it.
  const double ax = radius * std::sin(dyaw), ay = radius * (1 - std::cos(dyaw));
  const double dx = ax + axle - axle * std::cos(dyaw), dy = ay - axle * std::sin(dyaw);
  const auto frames = Sequence(bev, dx, dyaw, 6, dy);
  cv::Mat unknown(bev.size(), CV_8U, cv::Scalar(0));
  unknown(cv::Rect(0, 0, bev.width_px() / 2 - 60, bev.height_px())).setTo(255);  // left of the body
  EgoMotionOptions options;
  options.slip_axle_x_m = axle;
  EgoMotionEstimator estimator(bev, options);
  estimator.Process(frames[0], unknown);
  for (size_t k = 1; k < frames.size(); ++k) {
    const EgoMotionResult r = estimator.Process(frames[k], unknown);
    ASSERT_NE(r.status, StageStatus::kUnavailable) << r.reason;
    EXPECT_LT(std::hypot(r.motion.dx_m - dx, r.motion.dy_m - dy), 0.001) << "frame " << k;
    EXPECT_NEAR(r.motion.dyaw_rad, dyaw, 0.0003) << "frame " << k;
  }
}

TEST(EgoMotion, FeaturelessGroundHasNoAnswer) {
  const BevGeometry bev = BevGeometry::Centred(1.375, 0.0, 8.0, 0.01);
  const cv::Mat flat(bev.size(), CV_8UC3, cv::Scalar(120, 120, 118));
  const cv::Mat unknown(bev.size(), CV_8U, cv::Scalar(0));
  EgoMotionEstimator estimator(bev, EgoMotionOptions{});
  for (int k = 0; k < 4; ++k) {
    const EgoMotionResult r = estimator.Process(flat, unknown);
    EXPECT_EQ(r.status, StageStatus::kUnavailable) << r.reason;
  }
}

TEST(EgoMotion, OneSideUnseenIsDegradedButRight) {
  // The left camera is out: its half of the BEV is unknown. The right ROI
  // still gives the motion, and the status says it rests on one side.
  const BevGeometry bev = BevGeometry::Centred(1.375, 0.0, 8.0, 0.01);
  const auto frames = Sequence(bev, 0.08, 0.0, 6);
  cv::Mat unknown(bev.size(), CV_8U, cv::Scalar(0));
  unknown(cv::Rect(0, 0, bev.width_px() / 2 - 60, bev.height_px())).setTo(255);  // left of the body
  EgoMotionEstimator estimator(bev, EgoMotionOptions{});
  estimator.Process(frames[0], unknown);
  for (size_t k = 1; k < frames.size(); ++k) {
    const EgoMotionResult r = estimator.Process(frames[k], unknown);
    ASSERT_EQ(r.status, StageStatus::kDegraded) << r.reason;
    EXPECT_NE(r.reason.find("left ROI not seen"), std::string::npos) << r.reason;
    EXPECT_NEAR(r.motion.dx_m, 0.08, 0.002);
  }
}

TEST(EgoMotion, CoveredSidesFallBackToTheGroundAheadAndBehind) {
  // Both side boxes show featureless flanks (vans alongside, close); the
  // ground ahead of and behind the car is visible. The side boxes alone (the
  // default) give no answer; with the boxes ahead and behind switched on
  // (filled once a side is covered) the motion comes back, right, two frames
  // later.
  const BevGeometry bev = BevGeometry::Centred(1.375, 0.0, 8.0, 0.01);
  const auto frames = Sequence(bev, 0.08, 0.01, 8);
  const cv::Mat unknown(bev.size(), CV_8U, cv::Scalar(0));
  const Eigen::Vector2d a = bev.PixelFromVehicle({3.5, 3.0}), b = bev.PixelFromVehicle({-0.8, -3.0});
  const cv::Rect flanks(cv::Point(cvRound(a.x()), cvRound(a.y())), cv::Point(cvRound(b.x()), cvRound(b.y())));
  for (const bool end_rois : {false, true}) {
    EgoMotionOptions options;
    options.end_max_corners = end_rois ? 50 : 0;
    EgoMotionEstimator estimator(bev, options);
    int answered = 0;
    for (size_t k = 0; k < frames.size(); ++k) {
      cv::Mat frame = frames[k].clone();
      frame(flanks).setTo(cv::Scalar(90, 92, 95));
      const EgoMotionResult r = estimator.Process(frame, unknown);
      if (!end_rois) {
        EXPECT_EQ(r.status, StageStatus::kUnavailable) << "frame " << k;
        continue;
      }
      if (k < 2) continue;  // the first frame, then the one that finds the sides covered
      ASSERT_NE(r.status, StageStatus::kUnavailable) << "frame " << k << ": " << r.reason;
      EXPECT_NEAR(r.motion.dx_m, 0.08, 0.002) << "frame " << k;
      EXPECT_NEAR(r.motion.dy_m, 0.0, 0.002) << "frame " << k;
      EXPECT_NEAR(r.motion.dyaw_rad, 0.01, 0.0005) << "frame " << k;
      ++answered;
    }
    if (end_rois) {
      EXPECT_EQ(answered, static_cast<int>(frames.size()) - 2);
    }
  }
}

TEST(EgoMotion, InliersBunchedFarFromTheCarArePoorlyConstrained) {
  // Ground texture only in a 40 cm patch at the outer edge of the left ROI,
  // the rest of the view featureless: the translation at the car rests on a
  // short lever, and the status says so.
  const BevGeometry bev = BevGeometry::Centred(1.375, 0.0, 8.0, 0.02);
  const auto frames = Sequence(bev, 0.06, 0.02, 6);
  const Eigen::Vector2d a = bev.PixelFromVehicle({1.6, 2.75}), b = bev.PixelFromVehicle({1.2, 2.35});
  const cv::Rect patch(cv::Point(cvRound(a.x()), cvRound(a.y())), cv::Point(cvRound(b.x()), cvRound(b.y())));
  cv::Mat unknown(bev.size(), CV_8U, cv::Scalar(0));
  EgoMotionOptions options;
  options.min_inliers = 6;
  EgoMotionEstimator estimator(bev, options);
  bool said = false;
  for (size_t k = 0; k < frames.size(); ++k) {
    cv::Mat frame(bev.size(), CV_8UC3, cv::Scalar(120, 120, 118));
    frames[k](patch).copyTo(frame(patch));
    const EgoMotionResult r = estimator.Process(frame, unknown);
    if (r.status == StageStatus::kUnavailable) continue;
    EXPECT_GT(r.predicted_error_mm, 0.0);
    EXPECT_NE(r.status, StageStatus::kOk) << "frame " << k << ": predicted " << r.predicted_error_mm << " mm";
    said = said || r.reason.find("poorly constrained") != std::string::npos;
  }
  EXPECT_TRUE(said);
}

TEST(EgoMotion, EdgesAllAlongTheDrivingDirectionAreNotAnOkMotion) {
  // A floor of stripes that run along the car (a garage's straight joints,
  // a parked car's flank on a plain floor): plain along them, sharp across
  // them, with fresh sensor noise every frame. The corners found are noise
  // on the stripes' edges; they pin the sideways motion and the yaw, but
  // along the stripes a track only finds where it started. The car drives
  // 8 cm a frame: no frame may report an ok motion that is wrong.
  const BevGeometry bev = BevGeometry::Centred(1.375, 0.0, 8.0, 0.01);
  const double dx = 0.08;
  cv::RNG rng(7);
  EgoMotionEstimator estimator(bev, EgoMotionOptions{});
  // Across the stripes (vehicle y, which the car does not move along): a
  // smooth square wave of 24 cm period; along them every frame looks the same.
  cv::Mat grey(bev.size(), CV_32F);
  for (int v = 0; v < bev.height_px(); ++v) {
    for (int u = 0; u < bev.width_px(); ++u) {
      const double y = bev.VehicleFromPixel(Eigen::Vector2d(u, v)).y();
      grey.at<float>(v, u) = static_cast<float>(120 + 40 * std::tanh(4 * std::sin(2 * M_PI * y / 0.24)));
    }
  }
  int ok = 0, answered = 0;
  for (int k = 0; k < 8; ++k) {
    cv::Mat noise(bev.size(), CV_32F);
    rng.fill(noise, cv::RNG::NORMAL, 0, 1.5);
    cv::Mat frame8, frame;
    cv::Mat(grey + noise).convertTo(frame8, CV_8U);
    cv::cvtColor(frame8, frame, cv::COLOR_GRAY2BGR);
    const EgoMotionResult r = estimator.Process(frame, cv::Mat(bev.size(), CV_8U, cv::Scalar(0)));
    if (r.status == StageStatus::kUnavailable) continue;
    ++answered;
    if (r.status != StageStatus::kOk) continue;
    ++ok;
    EXPECT_NEAR(r.motion.dx_m, dx, 0.01) << "frame " << k << ": reported ok, predicted " << r.predicted_error_mm << " mm";
  }
  std::printf("edges one way: %d answers, %d ok\n", answered, ok);
}

TEST(EgoMotion, AttitudeTermsTakeOutTheBodyRocking) {
  // The body pitches (0.6 degrees), rolls (0.25) and bobs (8 mm) with a
  // period of 9 frames while the car drives 10 cm a frame: the planar motion
  // reads the rocking as travel, the attitude terms take it out.
  const BevGeometry bev = BevGeometry::Centred(1.375, 0.0, 8.0, 0.01);
  const Rocking rocking = BodyRocking();
  const auto frames = Sequence(bev, 0.10, 0.0, 12, 0.0, &rocking);
  const cv::Mat unknown(bev.size(), CV_8U, cv::Scalar(0));
  double worst[2] = {0, 0};
  for (const bool attitude : {false, true}) {
    EgoMotionOptions options;
    options.attitude_terms = attitude ? AttitudeTerms::kOn : AttitudeTerms::kOff;
    options.roi_camera_centres = Centres(rocking);
    EgoMotionEstimator estimator(bev, options);
    for (size_t k = 0; k < frames.size(); ++k) {
      const EgoMotionResult r = estimator.Process(frames[k], unknown);
      if (k == 0) continue;
      ASSERT_NE(r.status, StageStatus::kUnavailable) << "frame " << k << ": " << r.reason;
      const double error = std::hypot(r.motion.dx_m - 0.10, r.motion.dy_m);
      worst[attitude] = std::max(worst[attitude], error);
      if (attitude) {
        // The change it found: this frame's attitude less the last's.
        const Eigen::Vector3d change = rocking.attitude(static_cast<int>(k)) - rocking.attitude(static_cast<int>(k) - 1);
        // (Found in part: pitch and height trade against the travel, and the
        // priors hold them back. The roll and the pitch go the right way.)
        for (int axis = 0; axis < 2; ++axis) {
          if (std::abs(change[axis]) > 0.002) {
            EXPECT_GT(r.attitude_change[axis] * change[axis], 0) << "frame " << k << ", axis " << axis;
          }
        }
      }
    }
  }
  std::printf("rocking: worst translation error %.2f mm planar, %.2f mm with the attitude terms\n", 1000 * worst[0],
              1000 * worst[1]);
  EXPECT_GT(worst[0], 0.003);  // the rocking is there to be found: past the 3 mm bar
  EXPECT_LT(worst[1], 0.0015);  // half of it, as the predicted-error gate
}

TEST(EgoMotion, RockingIsFoundAndOnlyThenSolvedFor) {
  // The default (AttitudeTerms::kWhenRocking): the refit with the attitude
  // terms runs beside the planar one, and its motion is the answer only while
  // the chi-squares of the changes it finds say the body rocks. A level drive
  // (and a turn) keeps the planar motion bit for bit; the rocking drive of the
  // test above is found and solved for.
  const BevGeometry bev = BevGeometry::Centred(1.375, 0.0, 8.0, 0.01);
  const Rocking rocking = BodyRocking();
  const std::vector<Eigen::Vector3d> centres = Centres(rocking);
  const cv::Mat unknown(bev.size(), CV_8U, cv::Scalar(0));
  for (const double dyaw : {0.0, 0.02}) {
    const auto level = Sequence(bev, 0.10, dyaw, 10);
    EgoMotionOptions options;
    options.roi_camera_centres = centres;
    EgoMotionEstimator by_default(bev, options);
    options.attitude_terms = AttitudeTerms::kOff;
    EgoMotionEstimator planar(bev, options);
    for (size_t k = 0; k < level.size(); ++k) {
      const EgoMotionResult a = by_default.Process(level[k], unknown), b = planar.Process(level[k], unknown);
      EXPECT_FALSE(a.rocking) << "level, dyaw " << dyaw << ", frame " << k << ": chi-square " << a.attitude_chi2;
      EXPECT_EQ(a.motion.dx_m, b.motion.dx_m) << "frame " << k;
      EXPECT_EQ(a.motion.dy_m, b.motion.dy_m) << "frame " << k;
      EXPECT_EQ(a.motion.dyaw_rad, b.motion.dyaw_rad) << "frame " << k;
      EXPECT_FALSE(b.rocking);
      EXPECT_EQ(b.attitude_chi2, 0.0);  // (no refit with the terms)
    }
  }
  const auto frames = Sequence(bev, 0.10, 0.0, 12, 0.0, &rocking);
  EgoMotionOptions options;
  options.roi_camera_centres = centres;
  EgoMotionEstimator estimator(bev, options);
  int rocking_frames = 0;
  double worst = 0;
  for (size_t k = 0; k < frames.size(); ++k) {
    const EgoMotionResult r = estimator.Process(frames[k], unknown);
    if (k == 0) continue;
    ASSERT_NE(r.status, StageStatus::kUnavailable) << "frame " << k << ": " << r.reason;
    rocking_frames += r.rocking;
    EXPECT_EQ(r.attitude_terms, r.rocking);
    if (k >= 2) {  // (two answers: EgoMotionOptions::rocking_window)
      EXPECT_TRUE(r.rocking) << "frame " << k << ": chi-square " << r.attitude_chi2;
      worst = std::max(worst, std::hypot(r.motion.dx_m - 0.10, r.motion.dy_m));
    }
  }
  std::printf("rocking found in %d of %zu frames; from frame 2 the worst translation error %.2f mm\n", rocking_frames,
              frames.size() - 1, 1000 * worst);
  EXPECT_LT(worst, 0.0015);
  options.rocking_window = 1;
  EXPECT_THROW(options.Check(), std::invalid_argument);
}

}  // namespace
}  // namespace avm
