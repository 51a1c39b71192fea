#include "core/io/image_input.h"

#include <algorithm>
#include <cstring>
#include <fstream>
#include <iterator>
#include <stdexcept>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace avm {
namespace {

const char* Format(const std::vector<uint8_t>& b) {
  auto starts = [&](std::initializer_list<uint8_t> magic) {
    return b.size() >= magic.size() && std::equal(magic.begin(), magic.end(), b.begin());
  };
  if (starts({0x89, 'P', 'N', 'G', 0x0D, 0x0A, 0x1A, 0x0A})) return "PNG";
  if (starts({0xFF, 0xD8, 0xFF})) return "JPEG";
  if (starts({'B', 'M'})) return "BMP";
  if (starts({'I', 'I', 0x2A, 0x00}) || starts({'M', 'M', 0x00, 0x2A})) return "TIFF";
  if (b.size() >= 2 && b[0] == 'P' && b[1] >= '1' && b[1] <= '6') return "PNM";
  return nullptr;
}

}  // namespace

cv::Mat DecodeCameraImage(const std::vector<uint8_t>& bytes, std::string* why) {
  const char* format = Format(bytes);
  if (!format) {
    *why = "not a PNG, JPEG, BMP, TIFF or PNM file";
    return {};
  }
  cv::Mat image;
  try {
    image = cv::imdecode(cv::Mat(1, static_cast<int>(bytes.size()), CV_8U, const_cast<uint8_t*>(bytes.data())),
                         cv::IMREAD_COLOR);
  } catch (const cv::Exception&) {
    image.release();
  }
  if (image.empty()) *why = std::string("a ") + format + " the decoder could not read";
  return image;
}

cv::Mat ReadCameraImageFile(const std::string& path) {
  std::ifstream file(path, std::ios::binary);
  if (!file) throw std::runtime_error(path + ": cannot open");
  const std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(file)), std::istreambuf_iterator<char>());
  std::string why;
  cv::Mat image = DecodeCameraImage(bytes, &why);
  if (image.empty()) throw std::runtime_error(path + ": not a readable image (" + why + ")");
  return image;
}

double ImageSpread(const cv::Mat& image, cv::Mat* reduced) {
  cv::Mat own;
  cv::Mat& sampled = reduced ? *reduced : own;
  cv::resize(image, sampled, kReducedImage, 0, 0, cv::INTER_NEAREST);
  cv::Mat small;
  cv::resize(sampled, small, {80, 50}, 0, 0, cv::INTER_AREA);
  cv::Scalar mean, sd;
  cv::meanStdDev(small, mean, sd);
  return std::max({sd[0], sd[1], sd[2]});
}

}  // namespace avm
