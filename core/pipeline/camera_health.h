#pragma once
// Per-camera health from the images alone: a camera that shows nothing (black
// or flat) or repeats its last image while the car moves is not used; the stages
// see it as missing and say so.

#include <array>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/camera/rig.h"
#include "core/obstacles/near_obstacles.h"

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

// Calibration check from the overlaps: where two cameras see the same textured
// ground their projections must line up (NearObstacleDetector measures it per
// corner). A camera both of whose corners disagree with its neighbours in most
// of the recent measurements, while the others agree, is "calibration suspect".
// Only corners of textured ground without obstacles take part: an obstacle also
// breaks the views' agreement (it is what NOD-AVM detects), a miscalibration
// breaks it without standing out.
class CalibrationMonitor {
 public:
  struct Options {
    double min_texture = 4.0;   // grey sd below which a corner says nothing (featureless ground)
    double min_peak = 0.3;      // phase-correlation peak below which the views do not line up
    double max_shift_m = 0.04;  // a clear peak farther than this is a misalignment
    double max_off_fraction = 0.02;  // a corner with more off-ground pixels holds obstacles: it says nothing
    int window = 4;             // measurements remembered per corner
    int needed = 3;             // of which this many must disagree
  };
  CalibrationMonitor() = default;
  explicit CalibrationMonitor(const Options& options) : options_(options) {}
  // One frame's corners (measurements only where agreement_measured); returns,
  // per CameraId, an empty string or why the camera's calibration is suspect.
  std::array<std::string, 4> Update(const NearObstacleResult& corners);

 private:
  Options options_;
  std::array<std::vector<int>, 4> history_;  // per Corner: 1 disagree, 0 agree (textured measurements only)
  std::array<std::string, 4> verdict_;
};

}  // namespace avm
