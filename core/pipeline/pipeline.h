#pragma once
// The on-car pipeline: one frame in (four images and a timestamp), one result out.
// It sees only images, timestamps and the calibration; never the truth.

#include <array>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/birdseye/stitcher.h"
#include "core/motion/ego_motion.h"
#include "core/pipeline/attitude_estimator.h"
#include "core/pipeline/camera_health.h"
#include "core/pipeline/extrinsic_refiner.h"
#include "core/pipeline/flat_memory.h"
#include "core/pipeline/stage_status.h"
#include "core/obstacles/near_obstacles.h"
#include "core/pad/pad_aligner.h"
#include "core/underbody/underbody.h"

namespace avm {


struct PipelineOptions {
  StitchOptions stitch;
  EgoMotionOptions motion;
  UnderbodyOptions underbody;
  PadOptions pad;
  NearObstacleOptions obstacles;
  LensMonitor::Options lens;
  // Online refinement of the cameras' yaw from the overlaps (ExtrinsicRefiner;
  // calibrations that know their cameras in 3-D only).
  bool refine_calibration = true;
  ExtrinsicRefiner::Options refine;
  // And of the body's attitude against the ground (AttitudeEstimator: a
  // loaded car), with refine_calibration; calibrations whose cameras can be
  // carried with the body only (ours; not a ground homography's).
  bool refine_attitude = true;
  AttitudeEstimator::Options attitude;
  void Check() const {
    stitch.Check();
    motion.Check();
    underbody.Check();
    pad.Check();
    obstacles.Check();
    lens.Check();
    refine.Check();
    attitude.Check();
  }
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
  std::array<CameraHealth, 4> cameras;  // per CameraId: an unusable camera is treated as missing by every stage
  std::array<std::string, 4> calibration;  // per CameraId: empty, or why its calibration is suspect (BEV degraded)
  BevStageResult bev;  // its image has the region under the car filled by the under-vehicle view (black where never seen)
  EgoMotionResult motion;
  UnderbodyResult underbody;
  PadResult pad;  // unavailable with a reason when the rig names no receiver coil
  NearObstacleResult obstacles;
  Eigen::Isometry3d odometry_from_vehicle = Eigen::Isometry3d::Identity();  // integrated motion, start = identity
  // The online yaw refinement (PipelineOptions::refine_calibration): whether
  // it runs (not for calibrations that cannot be corrected so), the cameras'
  // yaw errors undone in this frame's tables, per CameraId [rad], and whether
  // this frame found new ones (the next frame is the first with the new
  // tables; yaw_correction_rad changes there).
  bool calibration_refinement = false;
  std::array<double, 4> yaw_correction_rad = {0, 0, 0, 0};
  bool calibration_refined = false;
  double calibration_ms = 0;  // wall time of the refinement, a rebuild of the tables included [ms]
  // The attitude refinement (PipelineOptions::refine_attitude): whether it
  // runs, this frame's measurement (against this frame's tables; measured
  // false between measurements) and the attitude the tables carry the cameras
  // by (attitude_correction; a new one found in this frame takes effect in the
  // next, and calibration_refined says so).
  bool attitude_refinement = false;
  AttitudeMeasurement attitude;
  BodyAttitude attitude_correction;
};

// The centres of the cameras that see the ego-motion's boxes (left, right,
// ahead, behind: EgoMotionOptions::roi_camera_centres), vehicle frame [m];
// empty where the calibration does not know some camera in 3-D.
std::vector<Eigen::Vector3d> MotionRoiCameraCentres(const BevRig& rig);

class Pipeline {
 public:
  Pipeline(const BevRig& rig, const BevGeometry& bev, const PipelineOptions& options);
  // Processes one frame; a missing, dead or frozen camera degrades the BEV (its
  // region is unknown) and makes its corners unavailable; a wrong image size
  // throws std::invalid_argument naming the camera. Timestamps may jump (dropped
  // frames); they must not go backwards.
  FrameResult Process(const FrameInput& input);
  const BevStitcher& stitcher() const { return stitcher_; }
  // The under-vehicle view across an ignition cycle (UnderbodyView::Save,
  // Restore): save after the last frame, restore before the first.
  void SaveUnderbody(const std::string& path, const FrameResult& last) const { underbody_.Save(path, last.underbody, last.bev.frame); }
  void RestoreUnderbody(const std::string& path) { underbody_.Restore(path); }
  const NearObstacleDetector& obstacle_detector() const { return obstacles_; }

 private:
  // Where the camera that saw a ground point (vehicle frame) was, in the
  // current vehicle frame: the current frame's dominant camera there beside
  // the car, under it the camera of the frame the under-vehicle view shows it
  // from; nullopt where not known.
  std::optional<Eigen::Vector3d> ObserverOf(const Eigen::Vector2d& ground_m) const;
  // The stitcher and the near-obstacle detector from the calibration with
  // these yaw errors undone (the detector's state carried over), and what
  // follows from their tables (the pad windows, the refiner's measuring
  // points). The lens monitor keeps the image cells the old tables used
  // (they move by a pixel's worth), the other stages need no camera.
  // And with the cameras carried by the body's attitude (when not zero).
  void Recalibrate(const std::array<double, 4>& yaw_error_rad, const BodyAttitude& attitude);
  // Where the pad finder looks for pads as flat objects: the detector's
  // corner search boxes grown by half a pad (BEV px).
  std::vector<cv::Rect> FlatWindows() const;

  PipelineOptions options_;
  BevRig rig_;    // the calibration as given
  BevGeometry bev_;
  BevStitcher stitcher_;
  EgoMotionEstimator motion_;
  UnderbodyView underbody_;
  std::optional<PadAligner> pad_;
  PadAligner flat_finder_;                  // pads anywhere, for the near-obstacle detector
  std::vector<cv::Rect> flat_windows_;      // where it looks: the corners' search boxes grown, BEV px
  FlatMemory flat_memory_;                  // the pads it found lately, for a frame it misses one
  std::array<std::optional<Eigen::Vector3d>, 4> camera_centres_;  // vehicle frame [m], where the rig knows them
  NearObstacleDetector obstacles_;
  Eigen::Isometry3d odometry_from_vehicle_ = Eigen::Isometry3d::Identity();
  CameraMonitor monitor_;
  CalibrationMonitor calibration_;
  std::optional<ExtrinsicRefiner> refiner_;
  std::array<double, 4> yaw_correction_ = {0, 0, 0, 0};  // undone in the current tables [rad]
  std::optional<AttitudeEstimator> attitude_;
  BodyAttitude attitude_correction_;   // the current tables' ...
  BodyAttitude attitude_wanted_;       // ... and the next frame's
  bool pending_recalibration_ = false;  // the refiners' last answers, for the next frame
  bool moving_ = false;       // the car moved over the last frame
  double sweep_m_ = 0;        // how far (turning: 2 m per radian) it moved
  Motion2 last_step_;         // the last motion the stage answered ...
  double last_step_dt_s_ = 0; // ... and the time it spanned
  std::optional<double> last_t_s_;
  std::array<cv::Vec3d, 4> last_gains_;  // seeds the next frame's gain solve
  bool have_gains_ = false;
  Vignetting offered_vignetting_;  // the detector's estimate the stitcher was last given
};

}  // namespace avm
