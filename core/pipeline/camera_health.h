#pragma once
// Per-camera health from the images alone: a camera that shows nothing (black
// or flat) or repeats its last image while the car moves is not used; the stages
// see it as missing and say so.

#include <array>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/camera/rig.h"
#include "core/io/image_input.h"
#include "core/obstacles/near_obstacles.h"

namespace avm {

struct CameraHealth {
  bool usable = false;
  std::string reason;  // why not: "missing", "shows no image", "frozen"
  // A usable camera can still be partly blind: the fraction of its ground view
  // (the image cells the BEV takes from it) that looks obstructed, and why.
  double obstructed_fraction = 0;
  std::string warning;
};

// Dirt on a lens: a patch of the camera's ground view that stops changing, and
// loses its texture, while the car moves and the rest of the view changes as it
// usually does. Each cell of a grid over the image (only cells the BEV uses)
// learns how much its view usually changes from frame to frame and how much
// texture it shows, while the car moves; a cell whose change and texture both
// fall far below its own usual (each relative to the camera's median cell, so a
// slower car, an exposure change or a new ground texture move all cells
// together and say nothing) is still; a connected patch of `min_cells` or more
// such cells that stayed in place (its centroid within `max_drift_cells`) while
// the car travelled `still_distance_m` is reported. Distance and place are what
// tell dirt from the flat side of a parked car or a large painted area: those
// also change little and show no texture, but they slide through the view as
// the car drives by; dirt stays where it is.
// It needs `learn_frames` moving frames first: dirt already there at start is
// learnt as the cell's usual and not seen, and a patch of the view that truly
// moves with the car (a car driving alongside at the same speed) looks the same.
class LensMonitor {
 public:
  struct Options {
    cv::Size grid{40, 25};             // cells over the image
    double min_usual_change = 1.0;     // grey levels: cells changing less take no part (featureless, far, blurred)
    double change_ratio = 0.3;         // still: change below this times the camera's median ratio ...
    double texture_ratio = 0.5;        // ... and texture below this times the camera's median ratio
    double min_median_ratio = 0.5;     // the view as a whole must change at least this much of its usual
    int learn_frames = 5;              // moving frames before any verdict
    double learn_rate = 0.1;           // of the usual per moving frame
    double still_distance_m = 6.0;     // travel [m] (plus 2 m per radian turned) a patch must stay still
    double max_drift_cells = 1.5;      // ... without its centroid leaving where it started by more than this
    int min_cells = 8;                 // connected still cells that make a report
    void Check() const;  // throws std::invalid_argument naming the bad option
  };
  // The reduced image the monitor works on at the default grid (8 x 8 samples
  // a cell); images of this size are used as they are.
  static inline const cv::Size kReduced = kReducedImage;
  LensMonitor() = default;
  // `used`: per CameraId, the cells the BEV takes from the camera (CV_8U at
  // options.grid; empty: that camera is not checked).
  LensMonitor(const std::array<cv::Mat, 4>& used, const Options& options);
  // Per CameraId, the fraction of its used cells found obstructed (0 when
  // nothing is found or nothing can be said). Images may be empty (skipped).
  // `sweep_m`: how far the car moved since the last frame (ego-motion; turning
  // counts 2 m per radian); 0 while it stands.
  std::array<double, 4> Update(const std::array<cv::Mat, 4>& images, double sweep_m);

 private:
  struct Patch {
    cv::Mat cells;        // CV_8U, 255 on the patch
    int area = 0;
    cv::Point2d anchor;   // centroid [cells] where it was first seen
    double still_m = 0;   // travel [m] over which it stayed
  };
  struct State {
    cv::Mat used;                  // CV_8U cells
    int used_cells = 0;            // its non-zero count
    cv::Mat sampled;               // CV_8UC3 reduced image (kept from frame to frame)
    cv::Mat last;                  // CV_8U reduced grey image of the last frame
    cv::Mat usual_change, usual_texture;  // CV_32F per cell
    std::vector<Patch> patches;  // of still cells, this frame
    int learnt = 0;
  };
  Options options_;
  std::array<State, 4> states_;
};

class CameraMonitor {
 public:
  CameraMonitor() = default;
  // With the cells of each image the BEV uses (BevStitcher::ImageCellsUsed at
  // LensMonitor's grid), dirty lenses are reported too.
  explicit CameraMonitor(const std::array<cv::Mat, 4>& used_cells, const LensMonitor::Options& lens = {})
      : lens_(used_cells, lens) {}
  // `moving`: the car moved over the last frame (ego-motion), so a camera's
  // view must change; a bit-identical image then means a frozen camera. A
  // standing car with a noise-free camera and a still scene would also repeat
  // itself, harmlessly, so nothing is said then.
  // `sweep_m`: as LensMonitor::Update.
  std::array<CameraHealth, 4> Check(const std::array<cv::Mat, 4>& images, bool moving, double sweep_m = 0);

 private:
  std::array<cv::Mat, 4> last_;   // every 8th row of the last image per camera
  std::array<cv::Mat, 4> spare_;  // the buffer the next frame's rows go into
  std::array<cv::Mat, 4> sampled_;  // every 4th pixel of every 4th row (LensMonitor::kReduced; kept: no page faults)
  LensMonitor lens_;  // without used cells: checks nothing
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
