#include "core/pipeline/pipeline.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>

namespace avm {

const char* StatusName(StageStatus status) {
  switch (status) {
    case StageStatus::kOk: return "ok";
    case StageStatus::kDegraded: return "degraded";
    case StageStatus::kUnavailable: return "unavailable";
  }
  return "?";
}

namespace {

std::array<cv::Mat, 4> ImageCellsUsed(const BevStitcher& stitcher, cv::Size grid) {
  std::array<cv::Mat, 4> out;
  for (CameraId id : kAllCameras) out[Index(id)] = stitcher.ImageCellsUsed(id, grid);
  return out;
}

// A flat object's footprint is grown by this much: what the parallax
// correction and the fit leave, and the layers' own few centimetres [m].
constexpr double kFlatMarginM = 0.06;

// A pad the finder saw lately but misses in this frame is still there: seen
// obliquely, ghosted where the two views of a corner blend its raised top, or
// blurred, its fit scores under the finder's bar for a frame or more. It is
// carried on by the ego-motion for this long after it was last found (10
// frames at 10 Hz; full size: frame 42 of nod_charging_pad, where the
// rear-left pad's fit scored 0.56 against the finder's 0.6 and its top's
// edges were taken for an obstacle; session 32, 0.35 -> 1 s: a pad yawed 37
// degrees, crossing a front corner's blend on a turn, was not found again
// for the rest of its crossing, and its last three frames were false
// positives, generated scenario 35 of seed 2026). A pad does not move, and a
// second of the motion the suite measures errs by millimetres; without a
// motion (unavailable) it is forgotten, and a wrong one reported as degraded
// or ok carries it wrongly (its footprint then hides what stands there) [s].
constexpr double kFlatKeepS = 1.0;

// Why the BEV and the near-obstacle corners are degraded while the
// ego-motion finds the body rocking: both assume the calibrated attitude.
constexpr const char* kRockingNotCompensated = "the body rocks on its springs (not compensated)";

// The footprints of the pads `finder` sees in `windows` of a BEV, their
// parallax undone (a pad reaching into two windows comes twice; FlatMemory
// keeps it once).
std::vector<std::vector<Eigen::Vector2d>> PadFootprints(const PadAligner& finder, const std::vector<cv::Rect>& windows,
                                                        const cv::Mat& bev_bgr, const cv::Mat& unknown,
                                                        const ObserverLookup& observer, const PadDesign& d) {
  std::vector<std::vector<Eigen::Vector2d>> out;
  const double hx = d.light_length_m / 2 + d.border_m + kFlatMarginM, hy = d.light_width_m / 2 + d.border_m + kFlatMarginM;
  for (const cv::Rect& window : windows) {
    for (PadResult& p : finder.FindAll(bev_bgr, unknown, window)) {
      finder.UndoParallax(p, observer);  // seen from the side a pad's top lies up to 15 cm out
      const Eigen::Rotation2Dd rot(p.yaw_rad);
      out.push_back({p.centre_m + rot * Eigen::Vector2d(-hx, -hy), p.centre_m + rot * Eigen::Vector2d(hx, -hy),
                     p.centre_m + rot * Eigen::Vector2d(hx, hy), p.centre_m + rot * Eigen::Vector2d(-hx, hy)});
    }
  }
  return out;
}

Eigen::Vector2d BodyCentre(const BevRig& rig) {
  return {0.5 * (rig.body_x_min_m + rig.body_x_max_m), 0.5 * (rig.body_y_min_m + rig.body_y_max_m)};
}

// The motion's no-slip prior holds at the rig's rear axle; a rig that does not
// say where that is (the surround-view project's files) goes without it.
EgoMotionOptions MotionOptionsFor(const BevRig& rig, EgoMotionOptions options) {
  if (rig.rear_axle_x_m) {
    options.slip_axle_x_m = *rig.rear_axle_x_m;
  } else {
    options.slip_sigma_mm = 0;
  }
  options.roi_camera_centres = MotionRoiCameraCentres(rig);  // for its attitude terms
  return options;
}

// Where each corner's calibration check measures, for the refiner.
std::array<Eigen::Vector2d, 4> AgreementPoints(const NearObstacleDetector& detector) {
  std::array<Eigen::Vector2d, 4> points;
  for (Corner c : kAllCorners) points[static_cast<int>(c)] = detector.agreement_point(c);
  return points;
}

}  // namespace

std::vector<Eigen::Vector3d> MotionRoiCameraCentres(const BevRig& rig) {
  std::vector<Eigen::Vector3d> centres;
  for (CameraId id : {CameraId::kLeft, CameraId::kRight, CameraId::kFront, CameraId::kRear}) {
    const auto c = rig.cameras[Index(id)] ? rig.cameras[Index(id)]->Centre() : std::nullopt;
    if (!c) return {};
    centres.push_back(*c);
  }
  return centres;
}

Pipeline::Pipeline(const BevRig& rig, const BevGeometry& bev, const PipelineOptions& options)
    : options_(options),
      rig_(rig),
      bev_(bev),
      stitcher_(rig, bev, options.stitch),
      motion_(bev, MotionOptionsFor(rig, options.motion)),
      underbody_(bev, stitcher_.body_mask(), options.underbody),
      flat_finder_(bev, Eigen::Vector2d::Zero(), BodyCentre(rig), options.pad),
      flat_memory_(kFlatKeepS),
      obstacles_(rig, bev, options.obstacles),
      monitor_(ImageCellsUsed(stitcher_, options.lens.grid), options.lens) {
  options_.Check();
  for (CameraId id : kAllCameras) {
    if (rig.cameras[Index(id)]) camera_centres_[Index(id)] = rig.cameras[Index(id)]->Centre();
  }
  if (rig.receiver_coil_m) pad_.emplace(bev, *rig.receiver_coil_m, BodyCentre(rig), options.pad);
  if (options.refine_calibration) {
    std::array<std::optional<Eigen::Vector2d>, 4> nadirs;
    for (CameraId id : kAllCameras) {
      if (camera_centres_[Index(id)]) nadirs[Index(id)] = camera_centres_[Index(id)]->head<2>();
    }
    refiner_.emplace(AgreementPoints(obstacles_), nadirs, options.refine);
    // (Only a calibration that can undo a yaw error on every camera.)
    const bool correctable = std::all_of(rig.cameras.begin(), rig.cameras.end(),
                                         [](const auto& c) { return c && c->YawCorrected(0.0) != nullptr; });
    if (!refiner_->enabled() || !correctable) refiner_.reset();
    if (options.refine_attitude) {
      attitude_.emplace(rig_, AgreementPoints(obstacles_), options.attitude);
      if (!attitude_->enabled()) attitude_.reset();
    }
  }
  flat_windows_ = FlatWindows();
}

// Pads as flat objects for the near-obstacle detector (flat_finder_):
// searched in each corner's search box (the detector's grid) grown so that a
// pad reaching into it is found whole.
std::vector<cv::Rect> Pipeline::FlatWindows() const {
  std::vector<cv::Rect> windows;
  const BevGeometry& grid = obstacles_.geometry();
  const double grow = std::max(options_.pad.design.light_length_m, options_.pad.design.light_width_m) / 2 + options_.pad.design.border_m;
  for (Corner c : kAllCorners) {
    const cv::Rect r = obstacles_.search_region(c);
    if (r.empty()) continue;
    const Eigen::Vector2d a = bev_.PixelFromVehicle(grid.VehicleFromPixel(Eigen::Vector2d(r.x, r.y)));
    const Eigen::Vector2d b = bev_.PixelFromVehicle(grid.VehicleFromPixel(Eigen::Vector2d(r.br().x, r.br().y)));
    const int g = static_cast<int>(std::ceil(grow / bev_.m_per_px));
    const cv::Point lo(static_cast<int>(std::floor(std::min(a.x(), b.x()))) - g, static_cast<int>(std::floor(std::min(a.y(), b.y()))) - g);
    const cv::Point hi(static_cast<int>(std::ceil(std::max(a.x(), b.x()))) + g, static_cast<int>(std::ceil(std::max(a.y(), b.y()))) + g);
    windows.push_back(cv::Rect(lo, hi) & cv::Rect(cv::Point(0, 0), bev_.size()));
  }
  return windows;
}

void Pipeline::Recalibrate(const std::array<double, 4>& yaw_error_rad, const BodyAttitude& attitude) {
  BevRig rig = rig_;
  for (int c = 0; c < 4; ++c) {
    if (!attitude.Zero()) rig.cameras[c] = rig.cameras[c]->BodyCorrected(attitude);
    if (yaw_error_rad[c] != 0) rig.cameras[c] = rig.cameras[c]->YawCorrected(yaw_error_rad[c]);
    if (!rig.cameras[c]) throw std::logic_error("Pipeline: a camera's calibration cannot be corrected");
  }
  // Both built before either is replaced: a throw leaves the old pair.
  BevStitcher stitcher(rig, bev_, options_.stitch);
  NearObstacleDetector obstacles(rig, bev_, options_.obstacles);
  obstacles.TakeStateFrom(obstacles_);
  stitcher.SetVignetting(obstacles.vignetting(), obstacles.vignetting_widest_rad());  // (none: it stays off)
  // (Built before anything is replaced, from the corrected calibration.)
  std::optional<AttitudeEstimator> attitude_estimator;
  if (attitude_) attitude_estimator.emplace(rig, AgreementPoints(obstacles), options_.attitude);
  stitcher_ = std::move(stitcher);
  obstacles_ = std::move(obstacles);
  attitude_ = std::move(attitude_estimator);
  yaw_correction_ = yaw_error_rad;
  attitude_correction_ = attitude;
  for (CameraId id : kAllCameras) {
    if (rig.cameras[Index(id)]) camera_centres_[Index(id)] = rig.cameras[Index(id)]->Centre();
  }
  offered_vignetting_ = obstacles_.vignetting();
  flat_windows_ = FlatWindows();
  if (refiner_) {  // its measurements were of the old tables
    refiner_->SetPoints(AgreementPoints(obstacles_));
    refiner_->Forget();
  }
  // The calibration check starts afresh: its measurements were of the old tables.
  calibration_ = CalibrationMonitor();
}

std::optional<Eigen::Vector3d> Pipeline::ObserverOf(const Eigen::Vector2d& ground_m) const {
  const BevGeometry& bev = stitcher_.geometry();
  const Eigen::Vector2d px = bev.PixelFromVehicle(ground_m);
  const auto current_from_seen = underbody_.CurrentFromObservation(cv::Point(cvRound(px.x()), cvRound(px.y())));
  if (!current_from_seen) return std::nullopt;
  const cv::Vec3d q = current_from_seen->inv() * cv::Vec3d(px.x(), px.y(), 1);
  const cv::Point qi(cvRound(q[0]), cvRound(q[1]));
  const cv::Mat& dominant = stitcher_.dominant_camera();
  if (!cv::Rect(cv::Point(0, 0), dominant.size()).contains(qi) || dominant.at<uint8_t>(qi) >= 4) return std::nullopt;
  const std::optional<Eigen::Vector3d>& centre = camera_centres_[dominant.at<uint8_t>(qi)];
  if (!centre) return std::nullopt;
  const Eigen::Vector2d c_px = bev.PixelFromVehicle(centre->head<2>());
  const cv::Vec3d c_now = *current_from_seen * cv::Vec3d(c_px.x(), c_px.y(), 1);
  const Eigen::Vector2d c_m = bev.VehicleFromPixel(Eigen::Vector2d(c_now[0], c_now[1]));
  return Eigen::Vector3d(c_m.x(), c_m.y(), centre->z());
}

FrameResult Pipeline::Process(const FrameInput& input) {
  const auto start = std::chrono::steady_clock::now();
  FrameResult result;
  result.t_s = input.t_s;
  if (last_t_s_ && !(input.t_s > *last_t_s_)) {
    throw std::invalid_argument("Pipeline: timestamp " + std::to_string(input.t_s) + " s does not follow " +
                                std::to_string(*last_t_s_) + " s");
  }
  const double dt = last_t_s_ ? input.t_s - *last_t_s_ : 0.0;
  if (pending_recalibration_) {  // the last frame's correction
    const auto recalibrate_start = std::chrono::steady_clock::now();
    pending_recalibration_ = false;
    try {
      Recalibrate(refiner_ ? refiner_->total_rad() : yaw_correction_, attitude_wanted_);
    } catch (...) {  // the tables stay as they were, and the refiners know it
      if (refiner_) refiner_->SetTotal(yaw_correction_);
      attitude_wanted_ = attitude_correction_;
      throw;
    }
    result.calibration_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - recalibrate_start).count();
  }
  last_t_s_ = input.t_s;
  result.cameras = monitor_.Check(input.images, moving_, sweep_m_);
  std::array<cv::Mat, 4> images;
  std::array<bool, 4> available{};
  int missing = 0;
  for (CameraId id : kAllCameras) {
    const CameraHealth& h = result.cameras[Index(id)];
    available[Index(id)] = h.usable;
    if (h.usable) {
      images[Index(id)] = input.images[Index(id)];
      if (!h.warning.empty()) result.bev.reason += std::string(result.bev.reason.empty() ? "" : ", ") + CameraName(id) + " " + h.warning;
    } else {
      result.bev.reason += std::string(result.bev.reason.empty() ? "" : ", ") + CameraName(id) + " " + h.reason;
      ++missing;
    }
  }
  // The lenses' vignetting, estimated on the detector's schedule before the
  // stitch, so that the BEV undoes it in this very frame (the first one too),
  // with the gains known now: the previous frame's, or none. The fit takes
  // each overlap's constant ratio out, which is most of what the gains
  // change; they still move the grey window its pairs must lie in, so the
  // estimate differs in its last digits from one made with this frame's
  // gains. Its time is the detector's; handing it to the stitcher is the
  // BEV's. With the BEV keeping the vignetting the detector makes its
  // estimate itself, after the stitch, as it did before the BEV took it.
  double vignetting_ms = 0;
  if (options_.stitch.undo_vignetting) {
    const auto vignetting_start = std::chrono::steady_clock::now();
    std::array<cv::Vec3d, 4> unit_gains;
    unit_gains.fill(cv::Vec3d(1, 1, 1));
    obstacles_.EstimateVignetting(images, have_gains_ ? last_gains_ : unit_gains);
    vignetting_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - vignetting_start).count();
    const Vignetting& v = obstacles_.vignetting();
    if (v.a2 != offered_vignetting_.a2 || v.a4 != offered_vignetting_.a4) {
      stitcher_.SetVignetting(v, obstacles_.vignetting_widest_rad());
      offered_vignetting_ = v;
    }
  }
  stitcher_.StitchInto(images, &result.bev.frame, available, have_gains_ ? &last_gains_ : nullptr);
  last_gains_ = result.bev.frame.gains;
  have_gains_ = true;
  result.bev.status = missing == 0 ? StageStatus::kOk : missing == 4 ? StageStatus::kUnavailable : StageStatus::kDegraded;
  if (result.bev.status == StageStatus::kOk && !result.bev.reason.empty()) result.bev.status = StageStatus::kDegraded;
  result.bev.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count() -
                  vignetting_ms - result.calibration_ms;
  result.motion = motion_.Process(result.bev.frame.bgr, result.bev.frame.unknown, input.t_s);
  if (attitude_) attitude_->SetRocking(result.motion.rocking);
  if (result.motion.rocking && result.bev.status != StageStatus::kUnavailable) {
    // The stitch assumes the calibrated attitude: a rocking body's ground
    // lies off its plane, and the view shifts by centimetres far out.
    result.bev.reason += std::string(result.bev.reason.empty() ? "" : ", ") + kRockingNotCompensated;
    result.bev.status = StageStatus::kDegraded;
  }
  result.underbody = underbody_.Update(input.t_s, result.bev.frame, result.motion);
  auto observer = [this](const Eigen::Vector2d& ground_m) { return ObserverOf(ground_m); };
  if (pad_) {
    cv::Mat unknown = result.bev.frame.unknown.clone();
    unknown(result.underbody.region).setTo(0, result.underbody.observed);
    result.pad = pad_->Find(result.underbody.composite, unknown, observer);
  } else {
    result.pad.reason = "the rig names no receiver coil";
  }
  // Near obstacles, told where pads lie flat on the ground (found in the
  // corners' search boxes of this frame's BEV or, missed now, carried on by
  // the motion from the last few frames; their top's edges would stand on the
  // lowest layers), and the motion, which carries the last frame's standing
  // cells.
  const auto obstacles_start = std::chrono::steady_clock::now();
  std::optional<Motion2> moved;
  if (result.motion.status != StageStatus::kUnavailable) moved = result.motion.motion;
  const auto flat = flat_memory_.Update(input.t_s,
                                        PadFootprints(flat_finder_, flat_windows_, result.underbody.composite,
                                                      result.bev.frame.unknown, observer, options_.pad.design),
                                        moved);
  const double flat_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - obstacles_start).count();
  result.obstacles = obstacles_.Process(images, result.bev.frame.gains, flat, moved);
  result.obstacles.ms += flat_ms + vignetting_ms;
  result.calibration = calibration_.Update(result.obstacles);
  if (refiner_) {
    const auto refine_start = std::chrono::steady_clock::now();
    // A correction found now takes effect with the next frame, so that this
    // frame's results and the stitcher and detector that made them agree.
    if (refiner_->Update(result.obstacles)) {
      pending_recalibration_ = true;
      result.calibration_refined = true;
    }
    result.calibration_ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - refine_start).count();
  }
  if (attitude_) {
    const auto attitude_start = std::chrono::steady_clock::now();
    // How far the car moved since the last frame (this frame's motion, or the last one carried on).
    const Motion2& step = result.motion.status != StageStatus::kUnavailable ? result.motion.motion : last_step_;
    const double travelled = std::hypot(step.dx_m, step.dy_m) + 2.0 * std::abs(step.dyaw_rad);
    if (const std::optional<BodyAttitude> off = attitude_->Update(images, available, travelled, flat, &result.attitude)) {
      // Measured against these tables, which carry the cameras by the last
      // correction: the new one adds to it (to first order in the angles).
      attitude_wanted_.roll_rad = attitude_correction_.roll_rad + off->roll_rad;
      attitude_wanted_.pitch_rad = attitude_correction_.pitch_rad + off->pitch_rad;
      attitude_wanted_.height_m = attitude_correction_.height_m + off->height_m;
      pending_recalibration_ = true;
      result.calibration_refined = true;
    }
    result.calibration_ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - attitude_start).count();
  }
  const std::optional<std::array<double, 4>> no_ground_off;
  const auto& ground_off = attitude_ ? attitude_->ground_off_m() : no_ground_off;
  for (Corner c : kAllCorners) {
    CornerResult& r = result.obstacles.corners[static_cast<int>(c)];
    if (r.status == StageStatus::kUnavailable) continue;
    const double off = ground_off ? (*ground_off)[static_cast<int>(c)] : 0.0;
    if (std::abs(off) > options_.attitude.max_ground_off_m) {
      // Where the ground lies far off the tables' plane the layers miss it.
      r.status = StageStatus::kUnavailable;
      r.present = false;
      char reason[160];
      std::snprintf(reason, sizeof(reason),
                    "the ground lies %.1f cm %s the calibration's plane here (%s)", std::abs(100 * off),
                    off > 0 ? "above" : "below",
                    attitude_->rocking() ? "the body rocks on its springs" : "the body's attitude: being refined");
      r.reason = reason;
    } else if (result.motion.rocking && r.status == StageStatus::kOk) {
      // Within the ground's reach the layers still answer, but the ground
      // moves under them frame to frame: the answers are not to be trusted
      // as on a level body (seed 2026's 80 bounce scenes, session 42: false
      // positives in 2.6 % of the negatives whose ground lay within 5 mm of
      // the plane, 11.7 % at 25-30 mm).
      r.status = StageStatus::kDegraded;
      r.reason = kRockingNotCompensated;
    }
  }
  result.calibration_refinement = refiner_.has_value();
  result.attitude_refinement = attitude_.has_value();
  result.attitude_correction = attitude_correction_;
  result.yaw_correction_rad = yaw_correction_;
  for (CameraId id : kAllCameras) {
    if (result.calibration[Index(id)].empty()) continue;
    result.bev.reason += std::string(result.bev.reason.empty() ? "" : ", ") + CameraName(id) + " " + result.calibration[Index(id)];
    if (result.bev.status == StageStatus::kOk) result.bev.status = StageStatus::kDegraded;
  }
  for (Corner c : kAllCorners) {  // say why a camera is out, not just that it is
    CornerResult& r = result.obstacles.corners[static_cast<int>(c)];
    for (CameraId id : CornerCameras(c)) {
      const CameraHealth& h = result.cameras[Index(id)];
      if (r.status == StageStatus::kUnavailable && !h.usable) {
        r.reason = std::string(CameraName(id)) + " camera " + h.reason;
        break;
      }
    }
  }

  // Integrate; where the stage has no answer, carry the last motion on at the
  // same velocity (scaled to this frame's time step) so the pose does not stop
  // dead; the status still says unavailable.
  Motion2 step_motion;
  if (result.motion.status != StageStatus::kUnavailable) {
    step_motion = last_step_ = result.motion.motion;
    last_step_dt_s_ = dt;
  } else if (last_step_dt_s_ > 0) {
    const double k = std::min(dt / last_step_dt_s_, 5.0);
    step_motion.dx_m = k * last_step_.dx_m;
    step_motion.dy_m = k * last_step_.dy_m;
    step_motion.dyaw_rad = k * last_step_.dyaw_rad;
  }
  moving_ = std::abs(step_motion.dx_m) + std::abs(step_motion.dy_m) > 0.005 || std::abs(step_motion.dyaw_rad) > 0.002;
  sweep_m_ = std::hypot(step_motion.dx_m, step_motion.dy_m) + 2.0 * std::abs(step_motion.dyaw_rad);
  Pose6 step;
  step.x_m = step_motion.dx_m;
  step.y_m = step_motion.dy_m;
  step.yaw_rad = step_motion.dyaw_rad;
  odometry_from_vehicle_ = odometry_from_vehicle_ * ToIsometry(step);
  result.odometry_from_vehicle = odometry_from_vehicle_;
  return result;
}

}  // namespace avm
