// The under-vehicle view on synthetic BEV frames with exact motion: fill,
// fidelity (no rot over a long drive), unknown stays unknown, status.
#include <cmath>
#include <filesystem>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "core/birdseye/bilinear_taps.h"
#include "core/underbody/underbody.h"
#include "sim/eval/bev_metrics.h"

namespace avm {
namespace {

// A ground texture in "world" pixels and BEV frames cut from it as the car drives.
struct SyntheticDrive {
  BevGeometry bev = BevGeometry::Centred(0.0, 0.0, 10.0, 0.02);  // 500 x 500
  cv::Mat world;        // CV_8UC3, 2 cm per px
  cv::Mat body;         // CV_8U footprint in the BEV
  cv::Point2d origin;   // world px of the BEV centre at the start

  SyntheticDrive() {
    cv::RNG rng(5);
    cv::Mat noise(3000, 1200, CV_8UC3);
    rng.fill(noise, cv::RNG::UNIFORM, 0, 255);
    cv::GaussianBlur(noise, world, cv::Size(0, 0), 1.5);
    cv::normalize(world, world, 0, 255, cv::NORM_MINMAX);
    body = cv::Mat(bev.size(), CV_8U, cv::Scalar(0));
    body(cv::Rect(204, 135, 93, 230)).setTo(255);  // 1.86 m x 4.6 m
    origin = cv::Point2d(600, 2700);
  }
  // The BEV at a car pose (forward travel in BEV px, heading change), with the
  // body unknown; `warp` maps BEV px -> world px.
  BevFrame Frame(double travelled_px, double yaw_rad, cv::Matx23d* warp) const {
    const double c = std::cos(yaw_rad), s = std::sin(yaw_rad);
    // BEV centre moves "up" (towards smaller world rows) along the heading.
    const cv::Point2d centre = origin + cv::Point2d(-s * travelled_px, -c * travelled_px);
    const cv::Matx23d m(c, s, centre.x - (c * 250 + s * 250), -s, c, centre.y - (-s * 250 + c * 250));
    *warp = m;
    BevFrame f;
    cv::warpAffine(world, f.bgr, cv::Mat(m), bev.size(), cv::WARP_INVERSE_MAP | cv::INTER_LINEAR);
    f.unknown = body.clone();
    f.bgr.setTo(cv::Scalar::all(0), body);
    return f;
  }
};

EgoMotionResult MotionBetween(const cv::Matx23d& previous_world_from_bev, const cv::Matx23d& current_world_from_bev) {
  cv::Mat inv;
  cv::invertAffineTransform(cv::Mat(previous_world_from_bev), inv);
  const cv::Matx23d p(inv);
  const cv::Matx33d a(p(0, 0), p(0, 1), p(0, 2), p(1, 0), p(1, 1), p(1, 2), 0, 0, 1);
  const cv::Matx33d b(current_world_from_bev(0, 0), current_world_from_bev(0, 1), current_world_from_bev(0, 2),
                      current_world_from_bev(1, 0), current_world_from_bev(1, 1), current_world_from_bev(1, 2), 0, 0, 1);
  const cv::Matx33d r = a * b;
  EgoMotionResult m;
  m.status = StageStatus::kOk;
  m.previous_from_current = cv::Matx23d(r(0, 0), r(0, 1), r(0, 2), r(1, 0), r(1, 1), r(1, 2));
  return m;
}

// A view fed the first frame and then `frames` frames at 7.3 px a frame
// straight ahead; `pose` ends as the last frame's BEV -> world px map.
UnderbodyResult DriveStraight(const SyntheticDrive& drive, UnderbodyView& view, int frames, cv::Matx23d* pose,
                              BevFrame* last = nullptr) {
  cv::Matx23d previous, current;
  BevFrame f = drive.Frame(0, 0, &previous);
  UnderbodyResult r = view.Update(0.0, f, EgoMotionResult{});
  for (int k = 1; k <= frames; ++k) {
    f = drive.Frame(7.3 * k, 0, &current);
    r = view.Update(0.1 * k, f, MotionBetween(previous, current));
    previous = current;
  }
  *pose = previous;
  if (last) *last = f;
  return r;
}

struct DriveOutcome {
  double psnr_after_car = -1, psnr_end = -1, fill_after_car = -1, fill_end = -1;
  StageStatus status_after_car = StageStatus::kUnavailable;
  int sources = 0;
};

// 300 frames: a slow start (under a pixel a frame), then 7.3 px a frame, turning
// at `yaw_per_frame` from frame 100 on.
DriveOutcome Drive(double yaw_per_frame) {
  const SyntheticDrive drive;
  UnderbodyView view(drive.bev, drive.body);
  cv::Matx23d previous, current;
  BevFrame f = drive.Frame(0, 0, &previous);
  UnderbodyResult r = view.Update(0.0, f, EgoMotionResult{});
  EXPECT_EQ(r.status, StageStatus::kUnavailable);
  EXPECT_EQ(r.reason, "first frame: no history yet");
  double travelled = 0;
  DriveOutcome out;
  for (int k = 1; k <= 300; ++k) {
    travelled += k < 20 ? 0.3 : 7.3;
    f = drive.Frame(travelled, yaw_per_frame * std::max(0, k - 100), &current);
    r = view.Update(0.1 * k, f, MotionBetween(previous, current));
    previous = current;
    cv::Mat truth;
    cv::warpAffine(drive.world, truth, cv::Mat(current), drive.bev.size(), cv::WARP_INVERSE_MAP | cv::INTER_LINEAR);
    const double psnr = cv::PSNR(r.composite(r.region), truth(r.region));
    if (k == 60) {  // 298 px driven: one car length (230 px) and a little
      out.psnr_after_car = psnr;
      out.fill_after_car = r.filled_fraction;
      out.status_after_car = r.status;
    }
    if (k == 300) {
      out.psnr_end = psnr;
      out.fill_end = r.filled_fraction;
      out.sources = r.sources;
    }
  }
  return out;
}

TEST(Underbody, FillsFromHistoryAndDoesNotRot) {
  const DriveOutcome d = Drive(0.0);
  EXPECT_GE(d.fill_after_car, 0.99);
  EXPECT_EQ(d.status_after_car, StageStatus::kOk);
  EXPECT_GT(d.psnr_after_car, 40.0);  // measured 43.2 dB
  // 240 frames (35 m) later as sharp: each pixel is sampled once from the
  // frame that saw it (measured 43.3 dB).
  EXPECT_GT(d.psnr_end, d.psnr_after_car - 0.5) << d.psnr_after_car << " -> " << d.psnr_end;
  EXPECT_GE(d.fill_end, 0.99);
  EXPECT_LE(d.sources, 64);
}

// More frames in play than max_sources: the composite is baked into the
// newest frame (whose record of what it saw changes; the frames' records are
// shared while equal). With a cap of 8 that happens every frame once the car
// drives, so each pixel is resampled every frame: 36.4 and 36.9 dB measured,
// against 43.2 dB unbaked (FillsFromHistoryAndDoesNotRot), and nothing lost.
TEST(Underbody, LongCreepBakesWithoutCorruptingOtherFrames) {
  const SyntheticDrive drive;
  UnderbodyOptions options;
  options.max_sources = 8;
  UnderbodyView view(drive.bev, drive.body, options);
  cv::Matx23d previous, current;
  BevFrame f = drive.Frame(0, 0, &previous);
  view.Update(0.0, f, EgoMotionResult{});
  double travelled = 0;
  int most_sources = 0;
  for (int k = 1; k <= 160; ++k) {
    travelled += k <= 60 ? 0.2 : (k <= 100 ? 7.3 : 0.2);
    f = drive.Frame(travelled, 0, &current);
    const UnderbodyResult r = view.Update(0.1 * k, f, MotionBetween(previous, current));
    previous = current;
    most_sources = std::max(most_sources, r.sources);
    if (k == 100 || k == 160) {
      cv::Mat truth;
      cv::warpAffine(drive.world, truth, cv::Mat(current), drive.bev.size(), cv::WARP_INVERSE_MAP | cv::INTER_LINEAR);
      EXPECT_GE(r.filled_fraction, 0.99) << "frame " << k;
      EXPECT_GT(cv::PSNR(r.composite(r.region), truth(r.region)), 35.0) << "frame " << k;
    }
  }
  EXPECT_LE(most_sources, options.max_sources + 1);
}

// The per-frame loops' vector paths (taps along a run, nearest sources along a
// row, the sampler) against their scalar paths: a creep start, then driving
// while turning, every frame bit for bit.
TEST(Underbody, ScalarPathsGiveTheSameView) {
  const SyntheticDrive drive;
  auto run = [&](bool scalar) {
    BilinearTaps::ForceScalar(scalar);
    UnderbodyView view(drive.bev, drive.body);
    cv::Matx23d previous, current;
    BevFrame f = drive.Frame(0, 0, &previous);
    view.Update(0.0, f, EgoMotionResult{});
    std::vector<UnderbodyResult> out;
    double travelled = 0;
    for (int k = 1; k <= 70; ++k) {
      travelled += k < 20 ? 0.3 : 7.3;
      f = drive.Frame(travelled, 0.004 * std::max(0, k - 30), &current);
      out.push_back(view.Update(0.1 * k, f, MotionBetween(previous, current)));
      out.back().composite = out.back().composite.clone();
      previous = current;
    }
    BilinearTaps::ForceScalar(false);
    return out;
  };
  const std::vector<UnderbodyResult> vec = run(false), scalar = run(true);
  ASSERT_EQ(vec.size(), scalar.size());
  for (size_t k = 0; k < vec.size(); ++k) {
    EXPECT_EQ(cv::norm(vec[k].composite, scalar[k].composite, cv::NORM_INF), 0) << "frame " << k + 1;
    EXPECT_EQ(cv::norm(vec[k].observed, scalar[k].observed, cv::NORM_INF), 0) << "frame " << k + 1;
    EXPECT_EQ(cv::norm(vec[k].age_s, scalar[k].age_s, cv::NORM_INF), 0) << "frame " << k + 1;
  }
  EXPECT_GE(vec.back().filled_fraction, 0.99);
}

TEST(Underbody, KeepsUpWhileTurning) {
  const DriveOutcome d = Drive(0.0015);  // 0.086 deg a frame, 0.86 deg/s at 10 Hz
  EXPECT_GE(d.fill_end, 0.99);
  EXPECT_GT(d.psnr_end, 30.0);
}

// Which frame saw a hidden pixel, and where: driving forward, the ground under
// the car was last seen just ahead of the front edge of the footprint.
TEST(Underbody, SaysWhereAHiddenPixelWasSeen) {
  const SyntheticDrive drive;
  UnderbodyView view(drive.bev, drive.body);
  const cv::Point hidden(250, 250), beside(100, 250);
  cv::Matx23d pose;
  DriveStraight(drive, view, 0, &pose);
  EXPECT_FALSE(view.CurrentFromObservation(hidden));  // never seen yet
  UnderbodyView driven(drive.bev, drive.body);
  DriveStraight(drive, driven, 40, &pose);
  const auto off = driven.CurrentFromObservation(beside);
  ASSERT_TRUE(off);
  EXPECT_LT(cv::norm(*off - cv::Matx33d::eye()), 1e-12);
  const auto seen = driven.CurrentFromObservation(hidden);
  ASSERT_TRUE(seen);
  const cv::Vec3d q = seen->inv() * cv::Vec3d(hidden.x, hidden.y, 1);
  EXPECT_NEAR(q[0], hidden.x, 1e-6);
  EXPECT_GE(q[1], 135 - 2 * 7.3);  // the footprint starts at row 135; a frame moves 7.3 px (measured 125.9)
  EXPECT_LT(q[1], 135);
  EXPECT_FALSE(driven.CurrentFromObservation(cv::Point(-1, 0)));
}

// Across an ignition cycle: saved on stop, reused at the next start when the car
// has not moved, refused when it has.
TEST(Underbody, SavedStateReusedOnlyWhereTheCarStood) {
  const SyntheticDrive drive;
  const std::string path = (std::filesystem::temp_directory_path() / "avm_underbody_state.yaml").string();
  cv::Matx23d previous, current;
  const double travelled = 7.3 * 40;
  {
    UnderbodyView view(drive.bev, drive.body);
    BevFrame f;
    const UnderbodyResult r = DriveStraight(drive, view, 40, &previous, &f);
    ASSERT_EQ(r.status, StageStatus::kOk);
    view.Save(path, r, f);
  }
  auto truth_psnr = [&](const UnderbodyResult& r, const cv::Matx23d& pose) {
    cv::Mat truth;
    cv::warpAffine(drive.world, truth, cv::Mat(pose), drive.bev.size(), cv::WARP_INVERSE_MAP | cv::INTER_LINEAR);
    return cv::PSNR(r.composite(r.region), truth(r.region));
  };
  {  // the next start, where the car stood
    UnderbodyView view(drive.bev, drive.body);
    view.Restore(path);
    BevFrame f = drive.Frame(travelled, 0, &previous);
    UnderbodyResult r = view.Update(0.0, f, EgoMotionResult{});
    EXPECT_EQ(r.status, StageStatus::kOk) << r.reason;
    EXPECT_EQ(r.reason, "history restored from the last drive");
    EXPECT_GE(r.filled_fraction, 0.99);
    EXPECT_GT(truth_psnr(r, previous), 40.0);
    EXPECT_THROW(view.Restore(path), std::logic_error);
    for (int k = 1; k <= 10; ++k) {  // and it drives on from there
      f = drive.Frame(travelled + 7.3 * k, 0, &current);
      r = view.Update(0.1 * k, f, MotionBetween(previous, current));
      previous = current;
    }
    EXPECT_EQ(r.status, StageStatus::kOk) << r.reason;
    EXPECT_GT(truth_psnr(r, current), 40.0);
  }
  {  // moved 5 cm in between: not reused
    UnderbodyView view(drive.bev, drive.body);
    view.Restore(path);
    BevFrame f = drive.Frame(travelled + 2.5, 0, &previous);
    const UnderbodyResult r = view.Update(0.0, f, EgoMotionResult{});
    EXPECT_EQ(r.status, StageStatus::kUnavailable);
    EXPECT_NE(r.reason.find("the car moved since it was saved"), std::string::npos) << r.reason;
    EXPECT_EQ(cv::countNonZero(r.observed), 0);
  }
  // A missing file, or a state of another BEV, is an error naming the file.
  cv::Mat other_body(400, 400, CV_8U, cv::Scalar(0));
  other_body(cv::Rect(160, 110, 80, 180)).setTo(255);
  UnderbodyView other(BevGeometry::Centred(0.0, 0.0, 10.0, 0.025), other_body);
  try {
    other.Restore(path);
    ADD_FAILURE() << "a state of another BEV was accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(path + ": key m_per_px"), std::string::npos) << e.what();
  }
  UnderbodyView view(drive.bev, drive.body);
  EXPECT_THROW(view.Restore(path + ".missing"), std::runtime_error);
}

TEST(Underbody, LostMotionDropsHistoryAndSaysSo) {
  const SyntheticDrive drive;
  UnderbodyView view(drive.bev, drive.body);
  cv::Matx23d current;
  UnderbodyResult r = DriveStraight(drive, view, 40, &current);
  ASSERT_EQ(r.status, StageStatus::kOk);
  BevFrame lost = drive.Frame(7.3 * 41, 0, &current);
  r = view.Update(4.1, lost, EgoMotionResult{});  // unavailable
  EXPECT_EQ(r.status, StageStatus::kUnavailable);
  EXPECT_EQ(r.reason, "ego-motion unavailable: history dropped");
  EXPECT_EQ(cv::countNonZero(r.observed), 0);
  // Unknown is black, never stale colour.
  EXPECT_EQ(cv::norm(r.composite(r.region), cv::NORM_INF), 0);
}

// The bench's position check of the under-car view: a composite whose ground
// sits (2.3, -1.6) px off truth, with a pad-like object on it that the
// ground-only truth does not show, reads that shift.
TEST(UnderbodyEvaluation, ReadsTheShiftOfTheGroundNotOfObjects) {
  const SyntheticDrive drive;
  sim::TopView ground, objects;
  drive.world(cv::Rect(300, 1000, 500, 500)).copyTo(ground.bgr);
  ground.instance_id = cv::Mat(ground.bgr.size(), CV_16U, cv::Scalar(sim::kGroundId));
  objects.instance_id = ground.instance_id.clone();
  const cv::Rect region(204, 135, 93, 230), pad(220, 200, 30, 25);
  objects.instance_id(pad).setTo(7);
  cv::Mat composite;
  const cv::Matx23d shift(1, 0, 2.3, 0, 1, -1.6);
  cv::warpAffine(ground.bgr, composite, cv::Mat(shift), ground.bgr.size(), cv::INTER_LINEAR, cv::BORDER_REFLECT);
  composite(pad).setTo(cv::Scalar(230, 230, 230));
  const cv::Mat observed(region.size(), CV_8U, cv::Scalar(255));
  const sim::UnderbodyFrameMetrics m = sim::EvaluateUnderbody(composite, region, observed, ground, objects, 10);
  EXPECT_NEAR(m.shift.x, 2.3, 0.1) << m.shift;  // measured within 0.01 px
  EXPECT_NEAR(m.shift.y, -1.6, 0.1) << m.shift;
  EXPECT_GT(m.psnr_db, 10);
  // Unfilled: no position.
  EXPECT_LT(sim::EvaluateUnderbody(composite, region, cv::Mat(region.size(), CV_8U, cv::Scalar(0)), ground, objects, 10).shift_px, 0);
}

// The most the view can show: driving straight, the ground a car's footprint
// covers was seen where the car has since moved off it; turning on the spot,
// none of it was.
TEST(UnderbodyEvaluation, SeenGroundIsWhatTheCarHasUncovered) {
  const BevGeometry bev = BevGeometry::Centred(0.0, 0.0, 10.0, 0.02);
  const cv::Rect region(204, 135, 93, 230);  // 1.86 m x 4.6 m
  cv::Mat unknown(bev.size(), CV_8U, cv::Scalar(0));
  unknown(region).setTo(255);
  auto at = [](double x_m, double yaw_rad) {
    Eigen::Isometry3d p = Eigen::Isometry3d::Identity();
    p.translation().x() = x_m;
    p.linear() = Eigen::AngleAxisd(yaw_rad, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    return p;
  };
  std::vector<Eigen::Isometry3d> straight;
  for (int k = 0; k < 4; ++k) straight.push_back(at(0.5 * k, 0));
  sim::SeenGround seen(bev, region, 0.6, straight);
  EXPECT_EQ(seen.SeenFraction(straight[0]), 0);
  for (int k = 0; k < 3; ++k) seen.Add(straight[k], unknown);
  EXPECT_NEAR(seen.SeenFraction(straight[3]), 1.5 / 4.6, 1.0 / 230) << "1.5 m of 4.6 m uncovered";
  std::vector<Eigen::Isometry3d> spin;
  for (int k = 0; k < 4; ++k) spin.push_back(at(0, 0.02 * k));
  sim::SeenGround turning(bev, region, 0.6, spin);
  for (int k = 0; k < 3; ++k) turning.Add(spin[k], unknown);
  const double f = turning.SeenFraction(spin[3]);
  EXPECT_GT(f, 0.0);   // the ends swing out over seen ground
  EXPECT_LT(f, 0.15);  // the middle stays covered
}

// Ground the view saw in the ego car's shadow is compared with truth darkened
// as it was then: the car moved 0.5 m forward since a frame whose shadow
// halved the ground's brightness.
TEST(UnderbodyEvaluation, TruthLitAsTheGroundWasWhenSeen) {
  const BevGeometry bev = BevGeometry::Centred(0.0, 0.0, 10.0, 0.02);
  const cv::Rect region(204, 135, 93, 230);
  sim::ObservedLighting lighting(bev, region, 0.7);
  const cv::Mat unshadowed(bev.size(), CV_8UC3, cv::Scalar(200, 100, 50));
  cv::Mat shadowed = unshadowed.clone();
  shadowed(cv::Rect(0, 0, bev.width_px(), 150)).setTo(cv::Scalar(100, 50, 25));  // ahead of row 150, in shadow
  Eigen::Isometry3d first = Eigen::Isometry3d::Identity(), now = Eigen::Isometry3d::Identity();
  now.translation().x() = 0.5;  // 25 px forward
  lighting.Add(0.0, first, shadowed, unshadowed);
  lighting.Add(0.5, now, unshadowed, unshadowed);
  const cv::Mat observed(region.size(), CV_8U, cv::Scalar(255));
  cv::Mat age(region.size(), CV_32F, cv::Scalar(0.5f));  // all seen by the first frame
  age.rowRange(200, 230).setTo(-1.0f);                  // never seen: unshadowed
  const cv::Mat lit = lighting.LitTruth(0.5, now, unshadowed, observed, age);
  // Now-row r was row r - 25 then: in shadow where r - 25 < 150.
  EXPECT_EQ(lit.at<cv::Vec3b>(region.y + 10, 250), cv::Vec3b(100, 50, 25));
  EXPECT_EQ(lit.at<cv::Vec3b>(region.y + 100, 250), cv::Vec3b(200, 100, 50));
  EXPECT_EQ(lit.at<cv::Vec3b>(region.y + 210, 250), cv::Vec3b(200, 100, 50));
  EXPECT_EQ(lit.at<cv::Vec3b>(10, 10), cv::Vec3b(200, 100, 50));  // outside the region: untouched
}

}  // namespace
}  // namespace avm
