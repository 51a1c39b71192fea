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
    : options_(options),
      stitcher_(rig, bev, options.stitch),
      motion_(bev, options.motion),
      underbody_(bev, stitcher_.body_mask(), options.underbody),
      obstacles_(rig, bev, options.obstacles) {
  options_.Check();
  if (rig.receiver_coil_m) {
    const Eigen::Vector2d centre(0.5 * (rig.body_x_min_m + rig.body_x_max_m), 0.5 * (rig.body_y_min_m + rig.body_y_max_m));
    pad_.emplace(bev, *rig.receiver_coil_m, centre, options.pad);
  }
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
  stitcher_.StitchInto(input.images, &result.bev.frame, available, have_gains_ ? &last_gains_ : nullptr);
  last_gains_ = result.bev.frame.gains;
  have_gains_ = true;
  result.bev.status = missing == 0 ? StageStatus::kOk : missing == 4 ? StageStatus::kUnavailable : StageStatus::kDegraded;
  result.bev.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  result.obstacles = obstacles_.Process(input.images, result.bev.frame.gains);
  result.motion = motion_.Process(result.bev.frame.bgr, result.bev.frame.unknown);
  result.underbody = underbody_.Update(input.t_s, result.bev.frame, result.motion);
  if (pad_) {
    cv::Mat unknown = result.bev.frame.unknown.clone();
    unknown(result.underbody.region).setTo(0, result.underbody.observed);
    result.pad = pad_->Find(result.underbody.composite, unknown);
  } else {
    result.pad.reason = "the rig names no receiver coil";
  }
  // Integrate; where the stage has no answer, carry the last motion on (constant
  // velocity) so the pose does not stop dead; the status still says unavailable.
  if (result.motion.status != StageStatus::kUnavailable) last_step_ = result.motion.motion;
  Pose6 step;
  step.x_m = last_step_.dx_m;
  step.y_m = last_step_.dy_m;
  step.yaw_rad = last_step_.dyaw_rad;
  odometry_from_vehicle_ = odometry_from_vehicle_ * ToIsometry(step);
  result.odometry_from_vehicle = odometry_from_vehicle_;
  return result;
}

}  // namespace avm
