#pragma once
// The body's attitude against the ground, from the four overlap corners.
//
// A loaded car sits off the attitude it was calibrated at: a full boot puts
// the nose up a little and the rear down a few centimetres. Every camera moves
// with the body, the ground then lies off the plane z = 0 of the calibration's
// vehicle frame, and each camera's ground projection slides along its rays:
// the BEV shifts, the ego-motion's scale is off (a 3 cm sink under a 1 m high
// camera: 3 %), and in the corners the two views of the ground no longer meet,
// so that the ground stands as an obstacle (session 41: a 0.6 degree, 3 cm
// load made 46 % of a negative clip's corner-frames false positives).
//
// Each corner's two cameras see the ground at its true height h where their
// views of the plane z = h agree. So the estimator samples both views of a
// small square of each corner on planes from -sweep_m to +sweep_m (lookups made
// once, from the calibration) and takes the plane where they correlate best
// (zero-mean normalised cross-correlation, blind to the cameras' gains),
// refined between planes by a parabola. Four corners' heights give the
// ground's plane in the vehicle frame, z = pitch x - roll y - height
// (BodyAttitude), by least squares, with one degree of freedom left to check
// it. Unlike phase correlation of the ground views, whose peak fades at the
// 15-20 cm shifts such a load gives in the rear corners, the sweep has no
// range to outgrow but its own.
//
// Measured every `every` frames; once the last `window` answers agree (a body
// rocking on its springs does not) and say the body is off by more than the
// gates, Update returns the attitude and the pipeline carries the cameras
// with it (GroundProjector::BodyCorrected) from the next frame on.

#include <array>
#include <optional>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "core/birdseye/ground_projector.h"

namespace avm {

struct AttitudeEstimatorOptions {
  // Measure every this many frames (the first included; 0: never), and every
  // frame while the last measurement found an attitude past the gates below
  // and every corner within twice max_spread_m of the whole measurement
  // before it (something to correct that holds about still).
  int every = 5;
  double box_m = 0.6;             // per corner, a square this wide around its measuring point ...
  double step_m = 0.02;           // ... sampled this finely [m]
  double sweep_m = 0.15;          // the planes tried: -sweep_m .. +sweep_m ...
  double sweep_step_m = 0.01;     // ... this far apart [m]
  double blur_px = 1.0;           // the images' Gaussian blur before sampling (sigma, px of the image)
  double min_texture = 3.0;       // both views' grey sd over the square at least this
  // The views' texture high-passed over this many samples each way (the
  // square's grid less its local mean) and clipped at `clip` times its mean
  // absolute value, so that one bright marking does not decide.
  int highpass_cells = 9;
  double clip = 2.5;
  double min_correlation = 0.3;   // the best plane's correlation at least this ...
  // ... and this much over both planes peak_steps to either side.
  double min_contrast = 0.1;
  int peak_steps = 3;
  // The four corners' heights fit by one plane to this RMS (the loaded car:
  // 0-1.2 mm; a charging pad in one square, 35 mm up there: 8.6 mm).
  double max_residual_m = 0.005;
  // An answer counts towards a correction only once the car has moved this
  // far (turning: 2 m per radian) since the last that counted: a standing
  // car's answers repeat whatever stands in a square (that pad, five times
  // alike, made 0.26 degrees of roll) [m].
  double min_travel_m = 0.15;
  // Corners whose heights hold still before a correction: four, so that the
  // plane is checked (three fit any plane; an obstacle pulling one corner
  // would tilt it) [3 or 4; 3 lets a rig with a camera out be corrected].
  int min_corners = 4;
  // Each corner's last this many heights, all but one within max_spread_m of
  // their median, give its height (the median). The sweep's answers scatter by
  // about a centimetre in the rear corners (at CI size), where the ground is
  // seen coarsest; a body rocking on its springs moves them farther.
  int window = 5;
  double max_spread_m = 0.01;
  // The attitude must stand this many standard errors out of the corners'
  // scatter (each corner's median absolute deviation over its window, at
  // least min_sigma_m) ...
  double min_significance = 5.0;
  double min_sigma_m = 0.003;
  // ... and smaller attitudes are left alone (the sweep's noise on exact
  // rigs is a few millimetres at a corner) ...
  double min_tilt_rad = 0.15 * 3.14159265358979 / 180;
  double min_height_m = 0.01;
  // ... and larger ones are not a load to correct (the sweep's own range).
  double max_tilt_rad = 3.0 * 3.14159265358979 / 180;
  double max_height_m = 0.12;
  // A corner whose ground the last two measurements one plane explains put
  // this far off the tables' plane (ground_off_m) is unavailable until the
  // tables are corrected:
  // its views are compared on planes that miss the ground, and the layers'
  // answers there are not to be trusted (the loaded car: 26 % of its
  // corner-frames false while the rear corners' ground lay 5-8 cm off).
  double max_ground_off_m = 0.03;
  void Check() const;
};

// One measurement.
struct AttitudeMeasurement {
  bool measured = false;                           // due this frame and tried
  std::array<std::optional<double>, 4> height_m;   // per Corner, the ground's height found there
  std::array<double, 4> correlation = {0, 0, 0, 0};  // per Corner, the best plane's correlation
  std::optional<BodyAttitude> attitude;            // the plane through them (three corners or more)
  double residual_m = 0;                           // its RMS residual over the corners (four)
};

class AttitudeEstimator {
 public:
  using Options = AttitudeEstimatorOptions;

  // `points`: per Corner, the vehicle-frame point to measure around
  // (NearObstacleDetector::agreement_point; a corner whose two cameras do not
  // both see the square on every plane is never measured). Disabled (enabled()
  // false) where a camera cannot be corrected (BodyCorrected) or cannot
  // project points off the ground.
  AttitudeEstimator(const BevRig& rig, const std::array<Eigen::Vector2d, 4>& points, const Options& options = {});
  bool enabled() const { return enabled_; }

  // One frame's images (BGR 8 bit, per CameraId; `available` false where a
  // camera is out). Returns the attitude to correct by once it is clear, and
  // then forgets its answers (they were of the tables being corrected).
  // `travelled_m`: how far the car moved since the last frame (the pipeline's
  // sweep: the motion's step, 2 m per radian turned). `flat`: footprints of
  // known flat objects (vehicle frame [m], convex; the charging pads the pad
  // finder found): a corner whose square reaches one has no answer, since a
  // pad's top 4.5 cm up under both rear squares is a pitch to the plane fit
  // (`pad_reverse` at full size: 41 and 49 mm there, the rear corners made
  // unavailable for 11 frames).
  using Footprint = std::vector<Eigen::Vector2d>;
  std::optional<BodyAttitude> Update(const std::array<cv::Mat, 4>& images, const std::array<bool, 4>& available,
                                     double travelled_m, const std::vector<Footprint>& flat = {},
                                     AttitudeMeasurement* measurement = nullptr);

  // Per Corner, the ground's height against the tables' plane by the last two
  // measurements one plane explained (four corners within max_residual_m; the
  // nearer of the two, zero where they disagree in sign); nullopt before two
  // and once 2 `every` frames old.
  const std::optional<std::array<double, 4>>& ground_off_m() const { return ground_off_m_; }

  // While the body rocks on its springs (the ego-motion finds it so,
  // EgoMotionResult::rocking), every frame is measured, a corner's ground
  // (ground_off_m) is this frame's answer alone, where one plane through
  // three corners or more explains the answers (a corner without an answer of
  // its own: the plane's height there), and no answer counts towards a
  // correction (a rocking body's answers hold no still attitude, and whatever
  // phase they were taken at would bias one).
  void SetRocking(bool rocking) { rocking_ = rocking; }
  bool rocking() const { return rocking_; }

  // The measurement alone, on these images.
  AttitudeMeasurement Measure(const std::array<cv::Mat, 4>& images, const std::array<bool, 4>& available,
                              const std::vector<Footprint>& flat = {}) const;

  // The least-squares plane through per-corner heights at `points`: nullopt
  // with fewer than three.
  static std::optional<BodyAttitude> FitPlane(const std::array<Eigen::Vector2d, 4>& points,
                                              const std::array<std::optional<double>, 4>& height_m, double* residual_m);

 private:
  struct CornerTable {
    int cam_a = -1, cam_b = -1;  // CameraId indices
    int side = 0;                // the square's samples each way ...
    int points = 0;              // ... and in all, per plane
    // Per camera, the image pixel of sample i on plane k at [k * points + i]
    // (CV_32FC2, one row, for cv::remap).
    cv::Mat map_a, map_b;
    std::vector<cv::Point2f> keep_clear;  // vehicle frame [m]: the square grown by 5 cm, which no flat object may reach
  };

  Options options_;
  std::array<Eigen::Vector2d, 4> points_;
  std::vector<double> planes_m_;
  std::array<CornerTable, 4> tables_;
  std::array<cv::Rect, 4> rois_;       // per CameraId, the image box the tables sample
  std::array<cv::Size, 4> rig_sizes_;  // per CameraId, the calibration's image size
  bool enabled_ = false;
  int frame_ = 0;
  std::array<std::vector<double>, 4> history_;  // per Corner, its heights of whole answers, oldest first
  bool burst_ = false;                          // measure the next frame too
  bool rocking_ = false;                        // SetRocking
  double travelled_m_ = 0;                      // since the last answer that counted
  bool counted_ = false;                        // some answer has counted
  std::optional<std::array<double, 4>> ground_off_m_;
  std::optional<std::array<double, 4>> last_whole_;  // the last measurement one plane explained, per Corner
  int ground_off_age_ = 0;                           // frames since ground_off_m_ was measured
};

}  // namespace avm
