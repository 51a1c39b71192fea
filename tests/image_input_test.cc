// Camera image files: the formats a recording holds decode, everything else is a
// clear refusal before a decoder sees it.
#include <filesystem>
#include <fstream>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "core/io/image_input.h"

namespace avm {
namespace {

namespace fs = std::filesystem;

std::vector<uint8_t> Encoded(const std::string& ext) {
  cv::Mat image(20, 30, CV_8UC3, cv::Scalar(10, 120, 240));
  std::vector<uint8_t> bytes;
  EXPECT_TRUE(cv::imencode(ext, image, bytes)) << ext;
  return bytes;
}

TEST(ImageInput, CameraFormatsDecode) {
  for (const char* ext : {".png", ".jpg", ".bmp", ".tiff", ".ppm"}) {
    std::string why;
    const cv::Mat image = DecodeCameraImage(Encoded(ext), &why);
    ASSERT_FALSE(image.empty()) << ext << ": " << why;
    EXPECT_EQ(image.size(), cv::Size(30, 20)) << ext;
    EXPECT_EQ(image.type(), CV_8UC3) << ext;
  }
}

TEST(ImageInput, OtherBytesAreRefusedWithAReason) {
  std::string why;
  EXPECT_TRUE(DecodeCameraImage({}, &why).empty());
  EXPECT_EQ(why, "not a PNG, JPEG, BMP, TIFF or PNM file");
  std::vector<uint8_t> truncated = Encoded(".png");
  truncated.resize(40);
  EXPECT_TRUE(DecodeCameraImage(truncated, &why).empty());
  EXPECT_EQ(why, "a PNG the decoder could not read");
}

// Fuzz regression (scripts/fuzz.sh): these bytes made Debian's DICOM decoder,
// reached through cv::imdecode, abort the process.
TEST(ImageInput, FuzzRegressionDicomAbortIsARefusal) {
  const std::string path = std::string(AVM_SOURCE_DIR) + "/tests/fuzz_regressions/dicom_assert.bin";
  try {
    ReadCameraImageFile(path);
    FAIL() << "accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), ::testing::HasSubstr("dicom_assert.bin: not a readable image (not a PNG, JPEG"));
  }
}

TEST(ImageInput, MissingFileNamesThePath) {
  EXPECT_THROW(
      {
        try {
          ReadCameraImageFile("/nonexistent/front.png");
        } catch (const std::runtime_error& e) {
          EXPECT_THAT(e.what(), ::testing::HasSubstr("/nonexistent/front.png: cannot open"));
          throw;
        }
      },
      std::runtime_error);
}

}  // namespace
}  // namespace avm
