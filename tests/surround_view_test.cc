// The real four-camera sample (surround-view project's calibration format).
#include <filesystem>
#include <fstream>
#include <regex>
#include <tuple>
#include <cstdlib>
#include <unistd.h>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/birdseye/stitcher.h"
#include "core/obstacles/near_obstacles.h"

namespace avm {
namespace {

namespace fs = std::filesystem;

const fs::path kSample = fs::path(AVM_SHARED_DIR) / "real" / "surround-view-sample";

std::array<cv::Mat, 4> SampleImages() {
  std::array<cv::Mat, 4> images;
  const char* names[4] = {"front.png", "back.png", "left.png", "right.png"};
  for (int c = 0; c < 4; ++c) images[c] = cv::imread((kSample / names[c]).string(), cv::IMREAD_COLOR);
  return images;
}

// Fuzz regressions (scripts/fuzz.sh found them): garbled matrix headers must be
// clear errors, not a 48 GB allocation inside OpenCV's reader.
TEST(SurroundView, GarbledMatrixHeaderIsAClearError) {
  if (!fs::exists(kSample / "front.yaml")) GTEST_SKIP() << "real sample not found at " << kSample;
  const fs::path dir = fs::temp_directory_path() / "avm_garbled_rig";
  fs::create_directories(dir);
  for (const char* name : {"back.yaml", "left.yaml", "right.yaml"}) {
    fs::copy_file(kSample / name, dir / name, fs::copy_options::overwrite_existing);
  }
  const fs::path crash = fs::path(AVM_SOURCE_DIR) / "tests/fuzz_regressions/surround_front_garbled_cols.yaml";
  fs::copy_file(crash, dir / "front.yaml", fs::copy_options::overwrite_existing);
  try {
    LoadSurroundViewRig(dir.string());
    FAIL() << "accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), ::testing::HasSubstr("front.yaml: project_matrix: rows and cols must be"));
  }
  // The same header in our rig format.
  std::ofstream(dir / "rig.yaml") << "%YAML:1.0\n---\nfront:\n  camera_matrix: !!opencv-matrix\n    rows: 3\n"
                                     "    cols: 4000000000\n    dt: d\n    data: [ 1., 0., 0. ]\n";
  try {
    LoadRig((dir / "rig.yaml").string());
    FAIL() << "accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), ::testing::HasSubstr("front.camera_matrix"));
  }
}

TEST(SurroundView, StitchesTheRealSampleOnItsCanvas) {
  if (!fs::exists(kSample / "front.yaml")) GTEST_SKIP() << "real sample not found at " << kSample;
  const BevRig rig = LoadSurroundViewRig(kSample.string());
  const BevStitcher stitcher(rig, rig.default_bev);
  const BevFrame frame = stitcher.Stitch(SampleImages());
  EXPECT_EQ(frame.bgr.cols, 1200);
  EXPECT_EQ(frame.bgr.rows, 1600);
  // The car rectangle is unknown; nearly everything else is seen.
  EXPECT_EQ(cv::countNonZero(frame.unknown(cv::Rect(500, 550, 200, 500))), 200 * 500);
  EXPECT_GT(cv::countNonZero(frame.unknown == 0), 1200 * 1600 - 200 * 500 - 60000);
  // Every camera contributes, and the cloth (white) is where the canvas puts it:
  // the band 1 m in front of the car is mostly cloth.
  for (const cv::Mat& c : stitcher.coverage()) EXPECT_GT(cv::countNonZero(c), 100000);
  cv::Mat grey;
  cv::cvtColor(frame.bgr, grey, cv::COLOR_BGR2GRAY);
  EXPECT_GT(cv::mean(grey(cv::Rect(350, 400, 500, 100)))[0], 90.0);
}

// The intrinsics say where each lens's axis is: a pixel's off-axis angle is
// its distance from camera_matrix's principal point in focal lengths (the
// vignetting model's variable), also seen through the ground-only wrapper.
TEST(SurroundView, OffAxisFromTheCameraMatrix) {
  if (!fs::exists(kSample / "front.yaml")) GTEST_SKIP() << "real sample not found at " << kSample;
  cv::FileStorage fs((kSample / "front.yaml").string(), cv::FileStorage::READ);
  cv::Mat k;
  fs["camera_matrix"] >> k;
  const BevRig rig = LoadSurroundViewRig(kSample.string());
  const auto& front = *rig.cameras[Index(CameraId::kFront)];
  const double fx = k.at<double>(0, 0), fy = k.at<double>(1, 1), cx = k.at<double>(0, 2), cy = k.at<double>(1, 2);
  EXPECT_NEAR(front.OffAxis(Eigen::Vector2d(cx, cy)).value(), 0.0, 1e-12);
  EXPECT_NEAR(front.OffAxis(Eigen::Vector2d(cx + 0.3 * fx, cy - 0.4 * fy)).value(), 0.5, 1e-12);
  EXPECT_NEAR(GroundOnly(rig).cameras[Index(CameraId::kFront)]->OffAxis(Eigen::Vector2d(cx, cy + fy)).value(), 1.0, 1e-12);
}

// The sample's lenses darken their rims, and the detector's estimate from the
// corners' ground views says by how much; the stitch takes it on this rig's
// intrinsics (camera_matrix), keeps its canvas, and brightens each pixel one
// camera alone gives by the factor at its angle (and the change of gain).
// What that does to each corner's two views on the cloth's white squares is
// printed (the views through the same factors, as the stitch applies them to
// the samples it blends), not held to a bar: there the views differ by 18-30
// grey levels with the gains alone, and undoing the falloff moves that by -2
// to +4 (misregistration at the squares' edges, a cloth that is not equally
// bright from every direction and views near saturation outweigh the lens).
TEST(SurroundView, VignettingEstimateIsTakenByTheStitch) {
  if (!fs::exists(kSample / "front.yaml")) GTEST_SKIP() << "real sample not found at " << kSample;
  const BevRig rig = LoadSurroundViewRig(kSample.string());
  const auto images = SampleImages();
  NearObstacleDetector detector(rig, rig.default_bev);
  std::array<cv::Vec3d, 4> unit;
  unit.fill(cv::Vec3d(1, 1, 1));
  ASSERT_TRUE(detector.EstimateVignetting(images, unit));
  EXPECT_FALSE(detector.EstimateVignetting(images, unit)) << "once a frame";
  const Vignetting v = detector.vignetting();
  std::printf("brightness left at 90 degrees: %.3f (widest angle seen %.2f rad)\n", v.At90(),
              detector.vignetting_widest_rad());
  EXPECT_LT(v.At90(), 0.95);
  EXPECT_GT(v.At90(), 0.6);
  const BevStitcher plain(rig, rig.default_bev);
  BevStitcher undone(rig, rig.default_bev);
  ASSERT_TRUE(undone.SetVignetting(v, detector.vignetting_widest_rad()));
  const BevFrame plain_frame = plain.Stitch(images), undone_frame = undone.Stitch(images);
  EXPECT_EQ(cv::countNonZero(plain_frame.unknown != undone_frame.unknown), 0);
  // Each camera's view on the BEV, and where in its image each BEV pixel lies
  // (its coordinates projected as an image), for the factor there.
  std::array<cv::Mat, 4> view, factor;
  for (int c = 0; c < 4; ++c) {
    const cv::Size size = rig.cameras[c]->image_size();
    cv::Mat xy(size, CV_32FC2);
    for (int y = 0; y < size.height; ++y) {
      for (int x = 0; x < size.width; ++x) xy.at<cv::Vec2f>(y, x) = cv::Vec2f(static_cast<float>(x), static_cast<float>(y));
    }
    const cv::Mat at = plain.ProjectCamera(static_cast<CameraId>(c), xy);
    factor[c] = cv::Mat(at.size(), CV_32F, cv::Scalar(1));
    for (int y = 0; y < at.rows; ++y) {
      for (int x = 0; x < at.cols; ++x) {
        const cv::Vec2f p = at.at<cv::Vec2f>(y, x);
        const double angle = std::min(rig.cameras[c]->OffAxis(Eigen::Vector2d(p[0], p[1])).value(),
                                      detector.vignetting_widest_rad());
        factor[c].at<float>(y, x) = static_cast<float>(std::exp(-v.LogFalloff(angle)));
      }
    }
    cv::cvtColor(plain.ProjectCamera(static_cast<CameraId>(c), images[c]), view[c], cv::COLOR_BGR2GRAY);
    view[c].convertTo(view[c], CV_32F);
  }
  auto grey_gain = [](const BevFrame& f, int c) { return (f.gains[c][0] + f.gains[c][1] + f.gains[c][2]) / 3; };
  // Where one camera alone gives the pixel (its sector, away from the
  // corners), the undone BEV over the plain one is that camera's factor there
  // times the change of its gain: the stitch applies the factors it says.
  {
    cv::Mat plain_grey, undone_grey;
    cv::cvtColor(plain_frame.bgr, plain_grey, cv::COLOR_BGR2GRAY);
    cv::cvtColor(undone_frame.bgr, undone_grey, cv::COLOR_BGR2GRAY);
    plain_grey.convertTo(plain_grey, CV_32F);
    undone_grey.convertTo(undone_grey, CV_32F);
    for (int c = 0; c < 4; ++c) {
      cv::Mat alone = plain.coverage()[c].clone();
      for (int o = 0; o < 4; ++o) {
        if (o != c) alone &= ~plain.coverage()[o];
      }
      std::vector<float> error;
      const double gain_change = grey_gain(undone_frame, c) / grey_gain(plain_frame, c);
      for (int y = 0; y < alone.rows; y += 3) {
        for (int x = 0; x < alone.cols; x += 3) {
          const float p = plain_grey.at<float>(y, x), u = undone_grey.at<float>(y, x);
          if (!alone.at<uint8_t>(y, x) || p < 40 || u > 240) continue;
          error.push_back(static_cast<float>(u / p / (factor[c].at<float>(y, x) * gain_change) - 1));
        }
      }
      ASSERT_GT(error.size(), 1000u) << CameraName(static_cast<CameraId>(c));
      std::nth_element(error.begin(), error.begin() + error.size() / 2, error.end());
      EXPECT_NEAR(error[error.size() / 2], 0.0, 0.01) << CameraName(static_cast<CameraId>(c)) << ": median ratio error";
    }
  }
  const std::array<std::pair<CameraId, CameraId>, 4> corners = {
      std::pair{CameraId::kFront, CameraId::kLeft}, {CameraId::kFront, CameraId::kRight},
      {CameraId::kRear, CameraId::kLeft}, {CameraId::kRear, CameraId::kRight}};
  for (const auto& [ca, cb] : corners) {
    const int a = Index(ca), b = Index(cb);
    const cv::Mat cloth = plain.coverage()[a] & plain.coverage()[b] & (view[a] > 150) & (view[b] > 150);
    ASSERT_GT(cv::countNonZero(cloth), 2000) << CameraName(ca) << "-" << CameraName(cb);
    cv::Mat before, after;
    cv::absdiff(view[a] * grey_gain(plain_frame, a), view[b] * grey_gain(plain_frame, b), before);
    cv::absdiff(view[a].mul(factor[a]) * grey_gain(undone_frame, a), view[b].mul(factor[b]) * grey_gain(undone_frame, b),
                after);
    std::printf("%s-%s corner, cloth's white: the two views %.1f grey levels apart with the gains alone, %.1f with "
                "the vignetting undone\n", CameraName(ca), CameraName(cb), cv::mean(before, cloth)[0],
                cv::mean(after, cloth)[0]);
  }
}

// The cloth's 40 cm checker corners in the stitched view must lie on a regular
// 40 px grid (1 cm/px): detect corners on the cloth, fit the grid's rotation and
// offset robustly, report the RMS distance of the inliers to their grid nodes.
TEST(SurroundView, ClothCornersFitARegular40cmGrid) {
  if (!fs::exists(kSample / "front.yaml")) GTEST_SKIP() << "real sample not found at " << kSample;
  const BevRig rig = LoadSurroundViewRig(kSample.string());
  const BevStitcher stitcher(rig, rig.default_bev);
  const BevFrame frame = stitcher.Stitch(SampleImages());
  cv::Mat grey;
  cv::cvtColor(frame.bgr, grey, cv::COLOR_BGR2GRAY);
  // The cloth spans 6 m x 10 m centred on the canvas; keep clear of the car.
  cv::Mat mask(grey.size(), CV_8U, cv::Scalar(0));
  mask(cv::Rect(300, 300, 600, 1000)).setTo(255);
  mask(cv::Rect(480, 530, 240, 540)).setTo(0);
  mask.setTo(0, frame.unknown);
  std::vector<cv::Point2f> corners;
  cv::goodFeaturesToTrack(grey, corners, 3000, 0.02, 15, mask, 7);
  ASSERT_GT(corners.size(), 150u);
  cv::cornerSubPix(grey, corners, cv::Size(6, 6), cv::Size(-1, -1),
                   cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 50, 1e-3));
  // Keep checker X-junctions only: on a circle around one, brightness changes
  // sides of its mean exactly four times (circle edges and blobs give two).
  std::vector<cv::Point2f> x_corners;
  for (const cv::Point2f& p : corners) {
    constexpr int kSamples = 32;
    constexpr double kRadius = 7.0;
    std::vector<double> ring;
    for (int k = 0; k < kSamples; ++k) {
      const double a = 2 * M_PI * k / kSamples;
      const int x = cvRound(p.x + kRadius * std::cos(a)), y = cvRound(p.y + kRadius * std::sin(a));
      if (x < 0 || y < 0 || x >= grey.cols || y >= grey.rows) break;
      ring.push_back(grey.at<uint8_t>(y, x));
    }
    if (ring.size() != kSamples) continue;
    double mean = 0;
    for (double v : ring) mean += v / kSamples;
    int changes = 0;
    for (int k = 0; k < kSamples; ++k) changes += (ring[k] > mean) != (ring[(k + 1) % kSamples] > mean);
    if (changes == 4) x_corners.push_back(p);
  }
  std::printf("cloth grid: %zu X-junctions among %zu corners\n", x_corners.size(), corners.size());
  corners = x_corners;
  ASSERT_GT(corners.size(), 100u);
  constexpr double kPitch = 40.0;  // 40 cm at 1 cm/px
  auto wrap = [&](double v) { return v - kPitch * std::round(v / kPitch); };
  // Rotation and offset: the angle whose rotated coordinates cluster best modulo the pitch.
  double best_score = -1, best_theta = 0, best_ox = 0, best_oy = 0;
  for (double theta = -0.06; theta <= 0.06; theta += 0.0005) {
    double cx = 0, sx = 0, cy = 0, sy = 0;
    for (const cv::Point2f& p : corners) {
      const double x = std::cos(theta) * p.x + std::sin(theta) * p.y, y = -std::sin(theta) * p.x + std::cos(theta) * p.y;
      cx += std::cos(2 * M_PI * x / kPitch);
      sx += std::sin(2 * M_PI * x / kPitch);
      cy += std::cos(2 * M_PI * y / kPitch);
      sy += std::sin(2 * M_PI * y / kPitch);
    }
    const double score = std::hypot(cx, sx) + std::hypot(cy, sy);
    if (score > best_score) {
      best_score = score;
      best_theta = theta;
      best_ox = kPitch * std::atan2(sx, cx) / (2 * M_PI);
      best_oy = kPitch * std::atan2(sy, cy) / (2 * M_PI);
    }
  }
  // Give every corner near a node its grid indices, then fit the grid (similarity:
  // rotation, offset, pitch) with OpenCV's RANSAC and a 3 px inlier threshold;
  // detections on the paving around the cloth are the outliers.
  std::vector<cv::Point2f> nodes, detected;
  for (const cv::Point2f& p : corners) {
    const double x = std::cos(best_theta) * p.x + std::sin(best_theta) * p.y - best_ox;
    const double y = -std::sin(best_theta) * p.x + std::cos(best_theta) * p.y - best_oy;
    if (std::hypot(wrap(x), wrap(y)) > 10.0) continue;
    nodes.emplace_back(static_cast<float>(kPitch * std::round(x / kPitch)), static_cast<float>(kPitch * std::round(y / kPitch)));
    detected.push_back(p);
  }
  ASSERT_GT(nodes.size(), 150u);
  std::vector<uint8_t> inlier;
  const cv::Mat model = cv::estimateAffinePartial2D(nodes, detected, inlier, cv::RANSAC, 3.0, 5000, 0.999);
  ASSERT_FALSE(model.empty());
  const double pitch_scale = std::hypot(model.at<double>(0, 0), model.at<double>(1, 0));
  double sum_sq = 0, sum_sq_all = 0;
  int inliers = 0;
  for (size_t i = 0; i < nodes.size(); ++i) {
    const double px = model.at<double>(0, 0) * nodes[i].x + model.at<double>(0, 1) * nodes[i].y + model.at<double>(0, 2);
    const double py = model.at<double>(1, 0) * nodes[i].x + model.at<double>(1, 1) * nodes[i].y + model.at<double>(1, 2);
    const double r2 = (px - detected[i].x) * (px - detected[i].x) + (py - detected[i].y) * (py - detected[i].y);
    sum_sq_all += r2;
    if (inlier[i]) {
      sum_sq += r2;
      ++inliers;
    }
  }
  const double rms = std::sqrt(sum_sq / std::max(inliers, 1));
  if (const char* dump = std::getenv("AVM_DUMP")) {
    cv::Mat vis = frame.bgr.clone();
    for (size_t i = 0; i < nodes.size(); ++i) cv::circle(vis, detected[i], 4, inlier[i] ? cv::Scalar(0, 255, 0) : cv::Scalar(0, 0, 255), 2);
    cv::imwrite(dump, vis);
  }
  std::printf("cloth grid: %zu corners, %zu near a node, %d RANSAC inliers; fitted pitch %.2f px (40 px expected), "
              "RMS %.2f px over inliers, %.2f px over all near a node\n",
              corners.size(), nodes.size(), inliers, kPitch * pitch_scale, rms, std::sqrt(sum_sq_all / nodes.size()));
  EXPECT_GE(inliers, 0.5 * static_cast<double>(nodes.size()));  // most X-junctions sit on the grid
  EXPECT_NEAR(kPitch * pitch_scale, 40.0, 0.4);  // 1 % scale
  EXPECT_LE(rms, 2.0);
}

struct BadYamlCase {
  std::string name, file, from, to, message;
  friend void PrintTo(const BadYamlCase& c, std::ostream* os) { *os << c.name; }
};

class BadSurroundView : public testing::TestWithParam<BadYamlCase> {};

TEST_P(BadSurroundView, IsAClearError) {
  if (!fs::exists(kSample / "front.yaml")) GTEST_SKIP() << "real sample not found at " << kSample;
  const BadYamlCase& c = GetParam();
  const fs::path dir = fs::temp_directory_path() / ("avm_sv_" + c.name);
  fs::remove_all(dir);
  fs::create_directories(dir);
  for (const char* f : {"front.yaml", "back.yaml", "left.yaml", "right.yaml"}) fs::copy_file(kSample / f, dir / f);
  if (c.to == "<delete>") {
    fs::remove(dir / c.file);
  } else {
    std::ifstream in(dir / c.file);
    const std::string text((std::istreambuf_iterator<char>(in)), {});
    const std::string bad = std::regex_replace(text, std::regex(c.from), c.to, std::regex_constants::format_first_only);
    ASSERT_NE(bad, text) << c.from;
    std::ofstream(dir / c.file) << bad;
  }
  EXPECT_THAT([&] { LoadSurroundViewRig(dir.string()); },
              testing::ThrowsMessage<std::runtime_error>(testing::HasSubstr(c.message)));
}

INSTANTIATE_TEST_SUITE_P(
    Cases, BadSurroundView,
    testing::Values(
        BadYamlCase{"missing_camera", "back.yaml", "", "<delete>", "back.yaml: (file): missing"},
        BadYamlCase{"singular_homography", "left.yaml", "(project_matrix: !!opencv-matrix\\n   rows: 3\\n   cols: 3\\n   dt: d\\n   data: \\[)[^\\]]*\\]",
                    "$01 1., 2., 3., 2., 4., 6., 1., 1., 1. ]", "left.yaml: project_matrix: not invertible"},
        BadYamlCase{"nan", "right.yaml", "(camera_matrix: !!opencv-matrix\\n   rows: 3\\n   cols: 3\\n   dt: d\\n   data: \\[ )[0-9.e+-]+", "$01.nan", "right.yaml: camera_matrix: element 0 is not finite"},
        BadYamlCase{"wrong_size", "front.yaml", "(dist_coeffs: !!opencv-matrix\\n   rows: )4", "$012", "front.yaml: dist_coeffs: 4 data elements for a 2x1 matrix"}),
    [](const testing::TestParamInfo<BadYamlCase>& param_info) { return param_info.param.name; });

// A homography rig's cameras in 3-D: the centre from each ground homography's
// decomposition. On our rig, calibrated as a homography rig is (lens and a
// homography fitted to the ground points each camera sees), the centres come
// back within a millimetre and points above the ground land on the rig's own
// pixels.
TEST(GroundHomography, DecompositionFindsTheRigsCameras) {
  const Rig rig = DefaultRig();
  const BevRig exact = MakeBevRig(rig);
  const BevRig fitted = FromGroundHomographies(rig);
  cv::RNG rng(7);
  for (CameraId id : kAllCameras) {
    SCOPED_TRACE(CameraName(id));
    const auto centre = fitted.cameras[Index(id)]->Centre();
    ASSERT_TRUE(centre.has_value());
    EXPECT_LT((*centre - rig.camera(id).vehicle_from_camera.translation()).norm(), 1e-4);  // measured: 2e-8 m
    int compared = 0;
    double worst = 0;
    for (int i = 0; i < 4000; ++i) {
      const Eigen::Vector3d p(rng.uniform(-4.0, 7.0), rng.uniform(-4.0, 4.0), rng.uniform(0.0, 0.5));
      const auto want = exact.cameras[Index(id)]->PixelOfPoint(p);
      const auto got = fitted.cameras[Index(id)]->PixelOfPoint(p);
      if (!want || !got) continue;
      // (Within 80 degrees of the axis, where the homography was fitted.)
      const auto ray = rig.camera(id).lens.Unproject(*want);
      if (!ray || ray->z() < std::cos(80.0 * M_PI / 180.0)) continue;
      worst = std::max(worst, (*want - *got).norm());
      ++compared;
    }
    EXPECT_GT(compared, 500);
    EXPECT_LT(worst, 0.01) << "px";  // measured: about 1e-5
    // The decomposition alone, of the camera's exact homography [r1 r2 t] at
    // a negative scale: the rotation, the centre and which side is in front.
    const Eigen::Isometry3d cam_from_vehicle = rig.camera(id).vehicle_from_camera.inverse();
    Eigen::Matrix3d h;
    h << cam_from_vehicle.linear().col(0), cam_from_vehicle.linear().col(1), cam_from_vehicle.translation();
    const GroundHomographyPose pose = PoseFromGroundHomography(-2.7 * h);
    ASSERT_TRUE(pose.centre.has_value()) << pose.problem;
    EXPECT_LT((*pose.centre - rig.camera(id).vehicle_from_camera.translation()).norm(), 1e-9);
    EXPECT_LT((pose.camera_from_vehicle - cam_from_vehicle.linear()).norm(), 1e-9);
    EXPECT_EQ(pose.front, -1);
  }
}

// The real sample's cameras sit where a car carries them: the front one at the
// front, the mirrors' beside the car rectangle, all 0.5 to 1.5 m up.
TEST(GroundHomography, RealSampleCamerasSitWhereACarCarriesThem) {
  if (!fs::exists(kSample / "front.yaml")) GTEST_SKIP() << "real sample not found at " << kSample;
  std::vector<std::string> notes;
  const BevRig rig = LoadSurroundViewRig(kSample.string(), &notes);
  EXPECT_TRUE(notes.empty()) << notes.front();
  std::array<Eigen::Vector3d, 4> c;
  for (CameraId id : kAllCameras) {
    const auto centre = rig.cameras[Index(id)]->Centre();
    ASSERT_TRUE(centre.has_value()) << CameraName(id);
    c[Index(id)] = *centre;
    EXPECT_GT(centre->z(), 0.5) << CameraName(id);
    EXPECT_LT(centre->z(), 1.5) << CameraName(id);
  }
  EXPECT_GT(c[Index(CameraId::kFront)].x(), 1.5);
  EXPECT_LT(c[Index(CameraId::kRear)].x(), -1.5);
  EXPECT_GT(c[Index(CameraId::kLeft)].y(), 0.7);
  EXPECT_LT(c[Index(CameraId::kRight)].y(), -0.7);
  // Each camera sees the ground 1.5 m out from it on its own side, inside its image.
  const std::pair<CameraId, Eigen::Vector2d> out[] = {{CameraId::kFront, {1.5, 0}},
                                                      {CameraId::kRear, {-1.5, 0}},
                                                      {CameraId::kLeft, {0, 1.5}},
                                                      {CameraId::kRight, {0, -1.5}}};
  for (const auto& [id, step] : out) {
    const auto p = rig.cameras[Index(id)]->PixelOfGround(c[Index(id)].head<2>() + step);
    ASSERT_TRUE(p.has_value()) << CameraName(id);
    const cv::Size size = rig.cameras[Index(id)]->image_size();
    EXPECT_TRUE(p->x() >= 0 && p->y() >= 0 && p->x() < size.width && p->y() < size.height) << CameraName(id) << " " << p->transpose();
  }
  // Ground beside the front camera but behind its image plane (it looks
  // forward and down) is not seen: the homography would show it mirrored.
  EXPECT_FALSE(rig.cameras[Index(CameraId::kFront)]->PixelOfGround({2.6, -5.0}).has_value());
}

// Turned for a yaw error, a camera of the sample sees no less of the ground:
// the turn is in its homography, and its tile of the canvas stays where it was.
TEST(GroundHomography, YawCorrectionKeepsTheSamplesTiles) {
  if (!fs::exists(kSample / "front.yaml")) GTEST_SKIP() << "real sample not found at " << kSample;
  const BevRig rig = LoadSurroundViewRig(kSample.string());
  BevRig turned = rig;
  for (CameraId id : kAllCameras) {
    turned.cameras[Index(id)] = rig.cameras[Index(id)]->YawCorrected((Index(id) % 2 ? -1.0 : 1.0) * M_PI / 180);
    ASSERT_TRUE(turned.cameras[Index(id)]);
  }
  const BevFrame before = BevStitcher(rig, rig.default_bev).Stitch(SampleImages());
  const BevFrame after = BevStitcher(turned, rig.default_bev).Stitch(SampleImages());
  const int unknown_before = cv::countNonZero(before.unknown), unknown_after = cv::countNonZero(after.unknown);
  EXPECT_LE(unknown_after, unknown_before + 200) << unknown_before << " -> " << unknown_after;
  // And it does turn the view: the front camera sees 3 m ahead elsewhere.
  const auto a = rig.cameras[Index(CameraId::kFront)]->PixelOfGround({5.5, 0.5});
  const auto b = turned.cameras[Index(CameraId::kFront)]->PixelOfGround({5.5, 0.5});
  ASSERT_TRUE(a && b);
  EXPECT_GT((*a - *b).norm(), 2.0);
}

// A homography no camera over a plane gives (its ground axes stretched
// differently) has no centre, and says why; a rig folder holding one loads
// with that camera on the ground only and a note naming the file.
TEST(GroundHomography, AHomographyNoCameraGivesHasNoCentre) {
  Eigen::Matrix3d h;
  h << 1, 0, 0, 0, 1.3, 0, 0, 0, 1;
  const GroundHomographyPose pose = PoseFromGroundHomography(h);
  EXPECT_FALSE(pose.centre.has_value());
  EXPECT_THAT(pose.problem, testing::HasSubstr("not a camera's over a plane"));
  h(0, 0) = std::nan("");
  EXPECT_THAT(PoseFromGroundHomography(h).problem, testing::HasSubstr("degenerate"));
  // A camera 20 m up: a homography whose third column is nearly in the span
  // of the first two, which noise makes.
  h << 1, 0, 0, 0, 0, -0.05, 0, 1, 0.05 * 20;
  EXPECT_THAT(PoseFromGroundHomography(h).problem, testing::HasSubstr("m above the ground"));
  EXPECT_THAT([] { CentredGroundProjector(GroundOnly(MakeBevRig(DefaultRig())).cameras[0], Eigen::Vector3d(0, 0, -1)); },
              testing::ThrowsMessage<std::invalid_argument>(testing::HasSubstr("above the ground")));

  if (!fs::exists(kSample / "front.yaml")) GTEST_SKIP() << "real sample not found at " << kSample;
  const fs::path dir = fs::temp_directory_path() / ("avm_sv_skewed_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  for (const char* f : {"front.yaml", "back.yaml", "left.yaml", "right.yaml"}) fs::copy_file(kSample / f, dir / f);
  // The left and front cameras' scale_xy made unequal: each undistorted image
  // is stretched along one axis, and the homography, unchanged, no longer
  // fits a camera.
  for (const auto& [file, from, to] : {std::tuple{"left.yaml", "4.00000006e-01, 8.00000012e-01", "4.00000006e-01, 1.2"},
                                       std::tuple{"front.yaml", "6.99999988e-01, 8.00000012e-01", "1.2, 8.00000012e-01"}}) {
    std::ifstream in(dir / file);
    const std::string text((std::istreambuf_iterator<char>(in)), {});
    const std::string bad = std::regex_replace(text, std::regex(from), to);
    ASSERT_NE(bad, text) << file;
    in.close();
    std::ofstream(dir / file) << bad;
  }
  std::vector<std::string> notes;
  const BevRig rig = LoadSurroundViewRig(dir.string(), &notes);
  EXPECT_FALSE(rig.cameras[Index(CameraId::kLeft)]->Centre().has_value());
  EXPECT_FALSE(rig.cameras[Index(CameraId::kFront)]->Centre().has_value());
  EXPECT_TRUE(rig.cameras[Index(CameraId::kRight)]->Centre().has_value());
  ASSERT_EQ(notes.size(), 2u);
  EXPECT_THAT(notes[0], testing::HasSubstr("front.yaml: camera_matrix, scale_xy, shift_xy and project_matrix together"));
  EXPECT_THAT(notes[1], testing::HasSubstr("left.yaml: camera_matrix, scale_xy, shift_xy and project_matrix together"));
  EXPECT_THAT(notes[1], testing::HasSubstr("not a camera's over a plane"));
  // Ground-only, the front camera still tells front from back: the ground
  // beside it, behind its image plane, is not taken mirrored.
  EXPECT_TRUE(rig.cameras[Index(CameraId::kFront)]->PixelOfGround({3.5, 0.0}).has_value());
  EXPECT_FALSE(rig.cameras[Index(CameraId::kFront)]->PixelOfGround({2.6, -5.0}).has_value());
}

// Corrected for a yaw error, the centred ground calibration sees what the
// rig's camera corrected the same way sees.
TEST(GroundHomography, YawCorrectedAsTheRigsCamera) {
  const Rig rig = DefaultRig();
  const BevRig exact = MakeBevRig(rig);
  const BevRig fitted = FromGroundHomographies(rig);
  const double error = 1.5 * M_PI / 180;
  for (CameraId id : kAllCameras) {
    SCOPED_TRACE(CameraName(id));
    const auto want = exact.cameras[Index(id)]->YawCorrected(error);
    const auto got = fitted.cameras[Index(id)]->YawCorrected(error);
    ASSERT_TRUE(got);
    int compared = 0, seen_by_one = 0;
    for (double x = -3; x <= 6; x += 0.25) {
      for (double y = -3; y <= 3; y += 0.25) {
        const auto a = want->PixelOfGround({x, y});
        const auto b = got->PixelOfGround({x, y});
        if (a.has_value() != b.has_value()) ++seen_by_one;
        if (!a || !b) continue;
        const auto ray = rig.camera(id).lens.Unproject(*a);
        if (!ray || ray->z() < std::cos(75.0 * M_PI / 180.0)) continue;
        EXPECT_LT((*a - *b).norm(), 0.01) << x << ", " << y;
        ++compared;
      }
    }
    EXPECT_GT(compared, 100);
    // Where each sees the ground at all: the body, tested on the real rays by both.
    EXPECT_EQ(seen_by_one, 0);
  }
}

}  // namespace
}  // namespace avm
