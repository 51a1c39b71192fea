#pragma once
// Camera image files as the core accepts them from recordings: PNG, JPEG, BMP,
// TIFF or PNM by their leading bytes, decoded to 8-bit BGR. Anything else is
// refused before a decoder sees it: OpenCV's build also carries decoders for
// formats no camera writes (DICOM, HDR, ...), and Debian's DICOM reader aborts
// the process on a malformed header (found by scripts/fuzz.sh).
// And whether a decoded image shows anything at all (a dead sensor's does not).

#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace avm {

// The decoded image, or an empty Mat with *why set ("not a PNG, JPEG, BMP, TIFF
// or PNM file", "a PNG the decoder could not read").
cv::Mat DecodeCameraImage(const std::vector<uint8_t>& bytes, std::string* why);
// The same for a file; throws std::runtime_error "PATH: why".
cv::Mat ReadCameraImageFile(const std::string& path);

// The reduced image a camera's checks look at: every 4th pixel of every 4th
// row of a 1280 x 800 image.
inline const cv::Size kReducedImage{320, 200};
// How much a camera image varies at a glance: the largest channel standard
// deviation of an 80 x 50 thumbnail averaged from the image resized (nearest)
// to kReducedImage, which is left in `*reduced` when given (averaging every
// pixel would cost 1 ms a camera at 1280 x 800). A black or flat image, a dead
// sensor, spreads less than kNoImageSpread; a plain floor seen by a working
// camera does not, as the car's body, walls or the horizon are in the image too.
double ImageSpread(const cv::Mat& image, cv::Mat* reduced = nullptr);
constexpr double kNoImageSpread = 1.5;  // grey levels

}  // namespace avm
