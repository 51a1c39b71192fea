#pragma once
// The on-car pipeline: one frame in (four images and a timestamp), one result out.
// It sees only images, timestamps and the calibration; never the truth.

#include <array>
#include <string>

#include <opencv2/core.hpp>

#include "core/birdseye/stitcher.h"

namespace avm {

enum class StageStatus { kOk, kDegraded, kUnavailable };
const char* StatusName(StageStatus status);  // "ok", "degraded", "unavailable"

struct PipelineOptions {
  StitchOptions stitch;
  void Check() const { stitch.Check(); }
};

struct FrameInput {
  double t_s = 0;                     // capture time [s]
  std::array<cv::Mat, 4> images;      // CV_8UC3 per CameraId; empty = camera missing this frame
};

struct BevStageResult {
  StageStatus status = StageStatus::kUnavailable;
  std::string reason;  // why the status is not ok
  BevFrame frame;
  double ms = 0;       // wall time of the stage [ms]
};

struct FrameResult {
  double t_s = 0;
  BevStageResult bev;
};

class Pipeline {
 public:
  Pipeline(const BevRig& rig, const BevGeometry& bev, const PipelineOptions& options);
  // Processes one frame; a missing camera degrades the BEV (its region is
  // unknown), a wrong image size throws std::invalid_argument naming the camera.
  FrameResult Process(const FrameInput& input);
  const BevStitcher& stitcher() const { return stitcher_; }

 private:
  PipelineOptions options_;
  BevStitcher stitcher_;
  std::array<cv::Size, 4> sizes_;
};

}  // namespace avm
