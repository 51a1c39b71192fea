// Online yaw refinement: the corrected projector against the real camera, and
// the refiner's solve and its gates on synthetic corner measurements (the
// closed loop on rendered frames is in faults_test).
#include <cmath>

#include <gtest/gtest.h>

#include "core/birdseye/ground_projector.h"
#include "core/pipeline/extrinsic_refiner.h"
#include "core/pipeline/pipeline.h"

namespace avm {
namespace {

constexpr double kDeg = M_PI / 180;

// The default rig with one camera's calibration turned by `deg` about the
// vertical through its centre, as a knocked mirror turns it.
Rig Yawed(CameraId id, double deg) {
  Rig rig = DefaultRig();
  RigCamera& cam = rig.camera(id);
  cam.vehicle_from_camera.linear() =
      Eigen::AngleAxisd(deg * kDeg, Eigen::Vector3d::UnitZ()).toRotationMatrix() * cam.vehicle_from_camera.linear();
  return rig;
}

TEST(YawCorrected, GivesTheRealCameraBack) {
  const Rig real = DefaultRig();
  for (CameraId id : kAllCameras) {
    const RigGroundProjector truth(real.camera(id), real.vehicle);
    const RigGroundProjector wrong(Yawed(id, 1.5).camera(id), real.vehicle);
    const auto corrected = wrong.YawCorrected(1.5 * kDeg);
    ASSERT_TRUE(corrected);
    int compared = 0, hidden = 0;
    for (double x = -4; x <= 6; x += 0.25) {
      for (double y = -4; y <= 4; y += 0.25) {
        const Eigen::Vector2d g(x, y);
        const auto want = truth.PixelOfGround(g), got = corrected->PixelOfGround(g);
        // Seen or not (the body hides the same ground from the real camera) alike.
        ASSERT_EQ(want.has_value(), got.has_value()) << CameraName(id) << " at " << g.transpose();
        if (!want) {
          ++hidden;
          continue;
        }
        EXPECT_NEAR((*got - *want).norm(), 0.0, 1e-6) << CameraName(id) << " at " << g.transpose();
        const Eigen::Vector3d p(x, y, 0.4);
        const auto want_p = truth.PixelOfPoint(p), got_p = corrected->PixelOfPoint(p);
        ASSERT_EQ(want_p.has_value(), got_p.has_value()) << CameraName(id) << " at " << p.transpose();
        if (want_p) {
          EXPECT_NEAR((*got_p - *want_p).norm(), 0.0, 1e-6) << CameraName(id);
        }
        ++compared;
      }
    }
    EXPECT_GT(compared, 200) << CameraName(id);
    EXPECT_GT(hidden, 200) << CameraName(id);
    EXPECT_EQ(*corrected->Centre(), *truth.Centre());
  }
  // The uncorrected calibration is really off: several pixels at 3 m.
  const RigGroundProjector truth(real.camera(CameraId::kFront), real.vehicle);
  const RigGroundProjector wrong(Yawed(CameraId::kFront, 1.5).camera(CameraId::kFront), real.vehicle);
  EXPECT_GT((*wrong.PixelOfGround({6.5, 0.5}) - *truth.PixelOfGround({6.5, 0.5})).norm(), 2.0);
}

TEST(YawCorrected, OnlyWhereTheCalibrationKnowsItsCamera) {
  const BevRig rig = MakeBevRig(DefaultRig());
  EXPECT_EQ(GroundOnly(rig).cameras[0]->YawCorrected(0.01), nullptr);
  EXPECT_THROW(rig.cameras[0]->YawCorrected(std::nan("")), std::invalid_argument);
}

// Corners' measuring points and the cameras' nadirs like the default rig's.
const std::array<Eigen::Vector2d, 4> kPoints = {Eigen::Vector2d(4.6, 1.8), Eigen::Vector2d(4.6, -1.8),
                                                Eigen::Vector2d(-1.7, 1.8), Eigen::Vector2d(-1.7, -1.8)};
const std::array<Eigen::Vector2d, 4> kNadirs = {Eigen::Vector2d(3.67, 0), Eigen::Vector2d(-0.97, 0),
                                                Eigen::Vector2d(2.05, 1.045), Eigen::Vector2d(2.05, -1.045)};

// What each corner's check measures for the errors `e` (per CameraId [rad]).
std::array<Eigen::Vector2d, 4> Shifts(const std::array<double, 4>& e) {
  auto perp = [](const Eigen::Vector2d& v) { return Eigen::Vector2d(-v.y(), v.x()); };
  std::array<Eigen::Vector2d, 4> s;
  for (Corner c : kAllCorners) {
    const auto cams = CornerCameras(c);
    const int k = static_cast<int>(c), a = Index(cams[0]), b = Index(cams[1]);
    s[k] = e[b] * perp(kPoints[k] - kNadirs[b]) - e[a] * perp(kPoints[k] - kNadirs[a]);
  }
  return s;
}

NearObstacleResult Measured(const std::array<Eigen::Vector2d, 4>& shifts) {
  NearObstacleResult r;
  for (int k = 0; k < 4; ++k) {
    CornerResult& c = r.corners[k];
    c.status = StageStatus::kOk;
    c.agreement_measured = true;
    c.agreement_shift_m = shifts[k];
    c.agreement_peak = 0.9;
    c.agreement_texture = 25;
    c.off_fraction = 0.03;
  }
  return r;
}

std::array<std::optional<Eigen::Vector2d>, 4> Nadirs() {
  std::array<std::optional<Eigen::Vector2d>, 4> n;
  for (int c = 0; c < 4; ++c) n[c] = kNadirs[c];
  return n;
}

TEST(ExtrinsicRefiner, SolvesTheFourYawErrors) {
  const std::array<double, 4> e = {1.0 * kDeg, 0.2 * kDeg, -1.0 * kDeg, -0.4 * kDeg};
  const auto s = Shifts(e);
  double residual = 1;
  const auto got = ExtrinsicRefiner::Solve(kPoints, kNadirs, {s[0], s[1], s[2], s[3]}, &residual);
  for (int c = 0; c < 4; ++c) EXPECT_NEAR(got[c], e[c], 1e-4 * kDeg) << c;
  EXPECT_LT(residual, 1e-6);
  // Three corners answer for the cameras both of whose corners they hold;
  // a camera measured in one corner alone keeps its calibration.
  const std::array<double, 4> fl = {1.0 * kDeg, 0, -1.0 * kDeg, 0};  // front and left off
  const auto s3 = Shifts(fl);
  const auto three = ExtrinsicRefiner::Solve(kPoints, kNadirs, {s3[0], s3[1], s3[2], std::nullopt}, &residual);
  for (int c = 0; c < 4; ++c) EXPECT_NEAR(three[c], fl[c], 1e-3 * kDeg) << c;
  // One corner's shift alone (what a pad's raised top gives) is no camera's error.
  const auto one = ExtrinsicRefiner::Solve(kPoints, kNadirs, {s[0], std::nullopt, std::nullopt, std::nullopt}, &residual);
  for (double v : one) EXPECT_NEAR(v, 0.0, 1e-6);
  const auto none = ExtrinsicRefiner::Solve(kPoints, kNadirs, {std::nullopt, std::nullopt, std::nullopt, std::nullopt}, &residual);
  for (double v : none) EXPECT_EQ(v, 0.0);
}

TEST(ExtrinsicRefiner, AnswersOnceTheMeasurementsAreClear) {
  const std::array<double, 4> e = {1.0 * kDeg, 0, -1.0 * kDeg, 0};
  ExtrinsicRefiner refiner(kPoints, Nadirs());
  ASSERT_TRUE(refiner.enabled());
  NearObstacleResult r = Measured(Shifts(e));
  // A bad measurement: that corner does not hold still while it is in the
  // window, and without it the front and left cameras are each measured in
  // one corner only, so nothing is said until it has left.
  NearObstacleResult bad = r;
  bad.corners[0].agreement_shift_m += Eigen::Vector2d(0.3, -0.2);
  EXPECT_FALSE(refiner.Update(r));
  EXPECT_FALSE(refiner.Update(bad));
  EXPECT_FALSE(refiner.Update(r));
  EXPECT_FALSE(refiner.Update(r));
  const auto got = refiner.Update(r);
  ASSERT_TRUE(got);
  for (int c = 0; c < 4; ++c) EXPECT_NEAR((*got)[c], e[c], 0.01 * kDeg) << c;
  // It starts again: the next measurements come from the new calibration.
  for (int i = 0; i < 3; ++i) EXPECT_FALSE(refiner.Update(Measured(Shifts({0, 0, 0, 0}))));
  // What the correction left on a corrected camera is taken down to 0.15
  // degree; the same on a camera never corrected is not.
  const NearObstacleResult left_over = Measured(Shifts({0, 0, -0.2 * kDeg, 0}));
  std::optional<std::array<double, 4>> again;
  for (int i = 0; i < 3 && !again; ++i) again = refiner.Update(left_over);
  ASSERT_TRUE(again);
  EXPECT_NEAR((*again)[2], -0.2 * kDeg, 0.01 * kDeg);
  EXPECT_NEAR(refiner.total_rad()[2], -1.2 * kDeg, 0.02 * kDeg);
  ExtrinsicRefiner fresh(kPoints, Nadirs());
  for (int i = 0; i < 5; ++i) EXPECT_FALSE(fresh.Update(left_over));
}

TEST(ExtrinsicRefiner, LeavesSmallErrorsAndWhatItCannotExplain) {
  {  // A tenth of a degree: within what the detector tolerates.
    ExtrinsicRefiner refiner(kPoints, Nadirs());
    const auto r = Measured(Shifts({0.1 * kDeg, 0, -0.1 * kDeg, 0}));
    for (int i = 0; i < 5; ++i) EXPECT_FALSE(refiner.Update(r));
    EXPECT_EQ(refiner.last_corners(), 4);
  }
  {  // Shifts no set of yaw errors gives (every corner 5 cm along x).
    ExtrinsicRefiner refiner(kPoints, Nadirs());
    const auto r = Measured({Eigen::Vector2d(0.05, 0), Eigen::Vector2d(0.05, 0), Eigen::Vector2d(-0.05, 0), Eigen::Vector2d(-0.05, 0)});
    for (int i = 0; i < 5; ++i) EXPECT_FALSE(refiner.Update(r));
    EXPECT_GT(refiner.last_residual_m(), ExtrinsicRefiner::Options{}.max_residual_m);
  }
  {  // Measurements on flat ground, at low peaks, over obstacles, or not made.
    ExtrinsicRefiner refiner(kPoints, Nadirs());
    NearObstacleResult r = Measured(Shifts({1.0 * kDeg, 0, -1.0 * kDeg, 0}));
    r.corners[0].agreement_texture = 2;
    r.corners[1].agreement_peak = 0.1;
    r.corners[2].off_fraction = 0.3;
    r.corners[3].agreement_measured = false;
    for (int i = 0; i < 5; ++i) EXPECT_FALSE(refiner.Update(r));
    EXPECT_EQ(refiner.last_corners(), 0);
  }
}

TEST(ExtrinsicRefiner, CorrectsOnlyTheCamerasThatAreOff) {
  ExtrinsicRefiner refiner(kPoints, Nadirs());
  const auto r = Measured(Shifts({1.0 * kDeg, 0.1 * kDeg, -1.0 * kDeg, -0.1 * kDeg}));
  std::optional<std::array<double, 4>> got;
  for (int i = 0; i < 3 && !got; ++i) got = refiner.Update(r);
  ASSERT_TRUE(got);
  EXPECT_NEAR((*got)[0], 1.0 * kDeg, 0.01 * kDeg);
  EXPECT_NEAR((*got)[2], -1.0 * kDeg, 0.01 * kDeg);
  EXPECT_EQ((*got)[1], 0.0);  // a tenth of a degree: left as it is
  EXPECT_EQ((*got)[3], 0.0);
  EXPECT_EQ(refiner.total_rad()[0], (*got)[0]);
}

TEST(ExtrinsicRefiner, NeverTurnsACameraFarOff) {
  ExtrinsicRefiner::Options o;
  o.max_total_rad = 4.0 * kDeg;
  ExtrinsicRefiner refiner(kPoints, Nadirs(), o);
  const auto r = Measured(Shifts({2.5 * kDeg, 0, 0, 0}));  // the same error seen again and again
  int answers = 0;
  for (int i = 0; i < 12; ++i) answers += refiner.Update(r).has_value();
  EXPECT_EQ(answers, 1);
  EXPECT_NEAR(refiner.total_rad()[0], 2.5 * kDeg, 0.01 * kDeg);
  // The capped camera does not hold the others back.
  const auto both = Measured(Shifts({2.5 * kDeg, 0, -0.5 * kDeg, 0}));
  std::optional<std::array<double, 4>> got;
  for (int i = 0; i < 3 && !got; ++i) got = refiner.Update(both);
  ASSERT_TRUE(got);
  EXPECT_EQ((*got)[0], 0.0);
  EXPECT_NEAR((*got)[2], -0.5 * kDeg, 0.01 * kDeg);
}

TEST(ExtrinsicRefiner, TakesAFarErrorInSteps) {
  ExtrinsicRefiner refiner(kPoints, Nadirs());
  const auto r = Measured(Shifts({6.0 * kDeg, 0, 0, 0}));
  std::optional<std::array<double, 4>> got;
  for (int i = 0; i < 3 && !got; ++i) got = refiner.Update(r);
  ASSERT_TRUE(got);
  EXPECT_NEAR((*got)[0], ExtrinsicRefiner::Options{}.max_step_rad, 1e-9);
}

TEST(ExtrinsicRefiner, NeedsEveryCamerasNadirAndSaneOptions) {
  auto nadirs = Nadirs();
  nadirs[2].reset();
  const ExtrinsicRefiner refiner(kPoints, nadirs);
  EXPECT_FALSE(refiner.enabled());
  ExtrinsicRefiner::Options o;
  o.window = 0;
  EXPECT_THROW(ExtrinsicRefiner(kPoints, Nadirs(), o), std::invalid_argument);
  o = {};
  o.min_corners = 5;
  EXPECT_THROW(ExtrinsicRefiner(kPoints, Nadirs(), o), std::invalid_argument);
}

TEST(Pipeline, RefinesOnlyCalibrationsThatCanBeCorrected) {
  const Rig rig = DefaultRig();
  BevGeometry bev = DefaultBev(rig);
  bev.m_per_px = 0.02;
  FrameInput input;
  cv::RNG rng(5);
  for (CameraId id : kAllCameras) {
    cv::Mat& image = input.images[Index(id)];
    image.create(rig.camera(id).lens.height, rig.camera(id).lens.width, CV_8UC3);
    rng.fill(image, cv::RNG::UNIFORM, 0, 255);
  }
  PipelineOptions options;
  EXPECT_TRUE(Pipeline(MakeBevRig(rig), bev, options).Process(input).calibration_refinement);
  // A ground-only calibration does not know where its cameras are.
  EXPECT_FALSE(Pipeline(GroundOnly(MakeBevRig(rig)), bev, options).Process(input).calibration_refinement);
  options.refine_calibration = false;
  const FrameResult off = Pipeline(MakeBevRig(rig), bev, options).Process(input);
  EXPECT_FALSE(off.calibration_refinement);
  for (double e : off.yaw_correction_rad) EXPECT_EQ(e, 0.0);
}

}  // namespace
}  // namespace avm
