#pragma once
// Per-camera health from the images alone: a camera that shows nothing (black
// or flat) or repeats its last image while the car moves is not used; the stages
// see it as missing and say so.

#include <array>
#include <string>

#include <opencv2/core.hpp>

#include "core/camera/rig.h"

namespace avm {

struct CameraHealth {
  bool usable = false;
  std::string reason;  // why not: "missing", "shows no image", "frozen"
};

class CameraMonitor {
 public:
  // `moving`: the car moved over the last frame (ego-motion), so a camera's
  // view must change; a bit-identical image then means a frozen camera. A
  // standing car with a noise-free camera and a still scene would also repeat
  // itself, harmlessly, so nothing is said then.
  std::array<CameraHealth, 4> Check(const std::array<cv::Mat, 4>& images, bool moving);

 private:
  std::array<cv::Mat, 4> last_;  // every 8th row of the last image per camera
};

}  // namespace avm
