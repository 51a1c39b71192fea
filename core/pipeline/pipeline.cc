#include "core/pipeline/pipeline.h"

#include <chrono>

namespace avm {

const char* StatusName(StageStatus status) {
  switch (status) {
    case StageStatus::kOk: return "ok";
    case StageStatus::kDegraded: return "degraded";
    case StageStatus::kUnavailable: return "unavailable";
  }
  return "?";
}

Pipeline::Pipeline(const BevRig& rig, const BevGeometry& bev, const PipelineOptions& options)
    : options_(options), stitcher_(rig, bev, options.stitch) {
  options_.Check();
  for (int c = 0; c < 4; ++c) sizes_[c] = rig.cameras[c]->image_size();
}

FrameResult Pipeline::Process(const FrameInput& input) {
  const auto start = std::chrono::steady_clock::now();
  FrameResult result;
  result.t_s = input.t_s;
  std::array<bool, 4> available{};
  int missing = 0;
  for (CameraId id : kAllCameras) {
    available[Index(id)] = !input.images[Index(id)].empty();
    if (!available[Index(id)]) {
      result.bev.reason += std::string(result.bev.reason.empty() ? "" : ", ") + CameraName(id) + " missing";
      ++missing;
    }
  }
  stitcher_.StitchInto(input.images, &result.bev.frame, available);
  result.bev.status = missing == 0 ? StageStatus::kOk : missing == 4 ? StageStatus::kUnavailable : StageStatus::kDegraded;
  result.bev.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  return result;
}

}  // namespace avm
