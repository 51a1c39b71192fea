// The real four-camera sample (surround-view project's calibration format).
#include <filesystem>
#include <fstream>
#include <regex>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/birdseye/stitcher.h"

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

struct BadYamlCase {
  std::string name, file, from, to, message;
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
        BadYamlCase{"wrong_size", "front.yaml", "(dist_coeffs: !!opencv-matrix\\n   rows: )4", "$012", "front.yaml: dist_coeffs: not a matrix"}),
    [](const testing::TestParamInfo<BadYamlCase>& info) { return info.param.name; });

}  // namespace
}  // namespace avm
