#pragma once
// Camera image files as the core accepts them from recordings: PNG, JPEG, BMP,
// TIFF or PNM by their leading bytes, decoded to 8-bit BGR. Anything else is
// refused before a decoder sees it: OpenCV's build also carries decoders for
// formats no camera writes (DICOM, HDR, ...), and Debian's DICOM reader aborts
// the process on a malformed header (found by scripts/fuzz.sh).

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

}  // namespace avm
