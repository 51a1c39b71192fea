#pragma once
// Ego-motion from the bird's-eye view (downward-view paper, sections IV-VI):
// Shi-Tomasi corners in side ROIs (and, past the paper, two more ahead of and
// behind the car), pyramidal KLT, a forward-backward check over
// k frames, obstacle filtering, and a RANSAC similarity from current to previous.

#include <array>
#include <deque>
#include <limits>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "core/birdseye/bev_geometry.h"
#include "core/geometry/pose.h"
#include "core/pipeline/stage_status.h"

namespace avm {

enum class ObstacleFilter {
  kHistogram,    // the paper: keep features within 1 px of the tracking-distance mode
  kMotionField,  // past the paper: keep features that agree with one rigid planar motion
};

// The prior on a frame's change of roll and pitch
// (EgoMotionOptions::attitude_sigma_rad): 0.5 degrees, what a car rocking 0.8
// degrees with a period of 1 s moves in a tenth of a second [rad].
inline constexpr double kAttitudeSigmaRad = 0.0087;

// When the motion solves for the body's change of attitude
// (EgoMotionOptions::attitude_terms).
enum class AttitudeTerms {
  kOff,          // never: the planar motion (the paper's)
  kOn,           // in every frame (`avmbench run --motion-attitude`)
  kWhenRocking,  // while the body rocks on its springs (the default)
};

struct EgoMotionOptions {
  // Regions of interest in the vehicle frame [m]: beside the car, away from the
  // seams (the paper uses only the side boxes: features there live longest).
  double roi_x_min_m = -0.6, roi_x_max_m = 3.3;
  double roi_y_inner_m = 1.05, roi_y_outer_m = 2.8;  // |y| range of the left and right boxes
  // Past the paper, off by default: two more boxes, ahead of and behind the car
  // (|y| up to roi_end_half_width_m), filled with up to end_max_corners each
  // only while a side box is covered (the last answer had fewer than
  // end_rois_below inliers from it, or there was no answer). Where parked cars
  // or passing traffic cover a side the ground in the driving path is usually
  // clear and the longer baseline pins the yaw (the tight turn past parked
  // cars: 3.7 -> 2.0 mm RMS at CI size); but a charging pad in the path moves
  // with parallax and the ground ahead is seen obliquely, which cost the pad
  // scenes their alignment (pad_reverse 1.1 -> 11.6 mm) at full size. 50: on.
  double roi_ahead_x_min_m = 4.0, roi_ahead_x_max_m = 5.5;
  double roi_behind_x_min_m = -2.8, roi_behind_x_max_m = -1.3;
  double roi_end_half_width_m = 0.8;
  int end_max_corners = 0;
  int end_rois_below = 30;
  int max_corners = 100;          // per ROI (paper: 100)
  double corner_quality = 0.01;   // Shi-Tomasi quality level
  double corner_min_distance_px = 8;
  // Top a ROI up when it holds this many tracks or fewer. The paper waits until 10,
  // but features detected together leave the ROI together: at 3 m/s both ROIs
  // emptied in one frame, so we top up at half of max_corners.
  int redetect_at = 50;
  // Pyramidal KLT (OpenCV's algorithm; windows up to 15 px run TrackKlt's AVX2
  // kernel, core/motion/klt.h: the library's tracks at a third of its cost,
  // bit for bit on the benchmark's drive; elsewhere its float sums may round
  // the last bits differently). A 15 px window, not OpenCV's default 21: tracking costs the
  // window's area, and at 1 cm/px the ground's texture fills it (full suite:
  // the same motion errors, docs/motion.md).
  int klt_window_px = 15;
  int klt_levels = 3;            // pyramid levels above the image, without a prediction
  // With the last motion's prediction, which leaves a few px to find. Not 1:
  // where a turn begins the prediction is off by the step in yaw rate (CI-size
  // turn_past_cars, frame 18: 0.033 rad, 2-5 px at the boxes), and one level
  // above the image converged short (0.21 degrees off, reported ok); two:
  // 0.07 degrees, at the same cost (bench_motion 1.17-1.20 ms against 1.20-1.24).
  int klt_levels_predicted = 2;
  // The forward-backward check starts where the track was k frames ago, so a
  // right track converges at once: the image level alone does.
  int fb_levels = 0;
  int klt_iterations = 30;       // per level, at most
  double klt_epsilon_px = 0.01;  // stop when a step moves less
  // The tracker works on the ROIs' bounding box grown by this: room for the
  // window at the predicted levels and for a track to leave its ROI for a frame
  // or two before it is dropped.
  int work_margin_px = 42;
  int fb_frames = 3;              // forward-backward check over k frames (paper: 3)
  double fb_max_error_px = 2.0;   // drop at this error or more (paper: 2)
  ObstacleFilter filter = ObstacleFilter::kMotionField;
  double histogram_band_px = 1.0; // kHistogram: keep within this of the mode (paper: 1)
  // kMotionField: a track whose residual under the accepted motion stays above
  // this (running mean over its frames, from its second frame) is left out of
  // RANSAC: a point a few cm above the ground disagrees with the ground motion by
  // a fraction of a pixel every frame, systematically, which one frame's 1 px
  // gate lets through; ground tracks scatter around zero. 0: off.
  double track_residual_px = 0.5;
  // Past the paper: a car's rear axle does not slide sideways. Its centre (the
  // vehicle origin) moves along an arc tangent to the heading, so between two
  // frames dy = dx tan(dyaw / 2). The motion is refitted on the RANSAC
  // inliers (rigid, by least squares) with that as a prior of this standard
  // deviation [mm]: where the inliers pin the motion it changes nothing; where
  // they bunch on one side (parked cars cover the other) the yaw and the
  // translation at the car trade against each other, and the prior holds the
  // pair. The scripted drives and a car at parking speed keep it to well under
  // a millimetre a frame, except where the curvature changes within the
  // frame. 0: off (the similarity's rotation and translation, as the paper).
  // The prior holds at the rear-axle centre, slip_axle_x_m along the vehicle x
  // axis (0: the origin, as in our rigs); the pipeline turns the prior off for
  // a rig that does not say where its rear axle is.
  double slip_sigma_mm = 1.0;
  double slip_axle_x_m = 0.0;
  // Past the paper: the body pitches, rolls and rides up and down on its
  // springs, and between two frames that change moves each camera's ground
  // projection, which the planar motion alone reads as travel. With the
  // centres of the cameras that see the left, right, ahead and behind boxes
  // (vehicle frame [m], set by the pipeline from a calibration that knows
  // them in 3-D), the refit after RANSAC also solves for the change of roll,
  // pitch and height, with these priors (per frame): a rotation about a
  // horizontal axis through the origin by (roll, pitch) and a rise dz lift
  // the ground point g by roll g.y - pitch g.x + dz, so the ray of the camera
  // at C that saw it lands that much over C.z further along (g - C),
  // horizontally. Flat ground pays for that freedom (session 40, CI size:
  // turn_past_cars 0.93 -> 1.74 mm RMS, where parked cars cover one box and
  // the attitude trades against the yaw), so by default the refit with the
  // terms runs beside the planar one in every frame and its motion is the
  // answer only while the body rocks: while, over the last rocking_window
  // frames with an answer, the (lower) median of the change's chi-square
  // against what the inliers alone know of it (EgoMotionResult::
  // attitude_chi2) stays above rocking_chi2 (with n < rocking_window answers
  // so far, from two, above rocking_chi2 * rocking_window / n), and the
  // median of the change of roll and pitch, |(roll, pitch)|, above
  // rocking_min_change_rad. Significance alone grows with the inliers: at
  // full size a level body's systematic residue (the shadows of nod_shadows)
  // reached it with changes of 0.02-0.03 degrees a frame; a rocking body
  // changes by 0.06-0.5. Seed 2026's generated scenes (CI size, 20 frames),
  // the suite and scenes/nod/ (CI and full size), the nearer of the two
  // medians to its threshold (session 42; over 1: rocking): the 80 with a
  // bounce over it in 1427 of their 1439 frames with two answers or more,
  // the 120 without at most 0.75, the suite 0.53 and 0.35, scenes/nod/ 0.61
  // and 0.41. Without camera centres: the planar motion.
  std::vector<Eigen::Vector3d> roi_camera_centres;
  AttitudeTerms attitude_terms = AttitudeTerms::kWhenRocking;
  double attitude_sigma_rad = kAttitudeSigmaRad;  // prior on a frame's change of roll and pitch [rad]
  double attitude_height_sigma_m = 0.01;          // and of height [m]
  int rocking_window = 5;
  double rocking_chi2 = 60;
  double rocking_min_change_rad = 0.05 * 3.14159265358979 / 180;  // a frame (0.5 degrees a second at 10 Hz)
  int ransac_iterations = 10;     // paper: 10
  double ransac_threshold_px = 1.0;
  double max_scale_error = 0.02;  // |s - 1| above this: no answer
  int min_inliers = 12;           // fewer: unavailable
  // Above: degraded ("motion poorly constrained"): a per-axis standard error
  // over half the 3 mm per-frame bar puts the 2-D error likely past it. 0: no check.
  double max_predicted_error_mm = 1.5;
  void Check() const;
};

// The two ROI boxes (left, right) of the options in BEV pixels, clipped to the
// BEV; throws std::invalid_argument when one lies outside it.
std::array<cv::Rect, 2> MotionRois(const BevGeometry& bev, const EgoMotionOptions& options);

// One tracked feature of the current frame, for evaluation and reports.
struct TrackedFeature {
  cv::Point2f current_px, previous_px;  // BEV pixels
  bool removed_by_filter = false;       // dropped as off-ground by the obstacle filter
  bool inlier = false;                  // RANSAC inlier
};

struct EgoMotionResult {
  StageStatus status = StageStatus::kUnavailable;
  std::string reason;
  cv::Matx23d previous_from_current = cv::Matx23d(1, 0, 0, 0, 1, 0);  // BEV px, the paper's [sR | t]
  Motion2 motion;   // pose of the current vehicle in the previous vehicle frame
  int tracked = 0, after_fb = 0, after_filter = 0, inliers = 0;
  // Standard error of the translation (per axis, at the vehicle origin) that
  // the inliers' residuals, layout and windows imply [mm]: a few inliers
  // bunched in one place far from the car constrain the rotation, and so the
  // translation at the car, poorly; inliers on edges that all run one way
  // constrain nothing along them. 0 without an answer; infinity where some
  // direction is not constrained at all (results.jsonl: null).
  double predicted_error_mm = 0;
  // The refit with the attitude terms (EgoMotionOptions::attitude_terms): the
  // body's change of roll and pitch [rad] and height [m] since the last frame
  // that it found, whether or not its motion is the answer, and that change's
  // chi-square against what the inliers alone know of it (3 degrees of
  // freedom; the suite's level body reads a median of 6.5 at CI size, 5.2 at
  // full size, a rocking one hundreds); zeros where the refit does not run
  // (terms off, no camera centres, no answer).
  Eigen::Vector3d attitude_change = Eigen::Vector3d::Zero();
  double attitude_chi2 = 0;
  // The body rocks (kWhenRocking: the chi-squares' median over the window),
  // and whether this frame's motion is the refit's with the terms.
  bool rocking = false;
  bool attitude_terms = false;
  std::vector<TrackedFeature> features;
  double ms = 0;
};

class EgoMotionEstimator {
 public:
  EgoMotionEstimator(const BevGeometry& bev, const EgoMotionOptions& options);
  // Feeds one BEV frame (CV_8UC3) with its unknown mask; the first frame has no
  // motion. With the frame's time `t_s`, each track starts where the last
  // motion carries it over the time since the last frame (constant velocity in
  // time: dropped frames, jittered timestamps); without, over one frame.
  EgoMotionResult Process(const cv::Mat& bev_bgr, const cv::Mat& unknown,
                          double t_s = std::numeric_limits<double>::quiet_NaN());

 private:
  struct Track {
    std::deque<cv::Point2f> history;  // newest last, at most fb_frames + 1
    int roi = 0;
    double residual_px = 0;  // running mean residual under the accepted motions
    int residual_frames = 0;
  };
  void Detect(const cv::Mat& grey, const cv::Mat& unknown);
  Motion2 MotionFromPixels(const cv::Matx23d& previous_from_current) const;
  cv::Matx23d PixelsFromMotion(const Motion2& motion) const;  // the inverse
  // The rigid motion of the inlier pairs (BEV px) by weighted least squares
  // with the no-slip prior, starting from `start`; `with_attitude` (and
  // camera centres) also the change of (roll, pitch, height) that `attitude`
  // receives, with its chi-square against the data's information on it
  // (zeros without); rois: each pair's box.
  Motion2 RefineWithoutSlip(const std::vector<cv::Point2f>& cur, const std::vector<cv::Point2f>& prev,
                            const std::vector<uint8_t>& inlier, const std::vector<int>& rois, const Motion2& start,
                            double sigma_px, bool with_attitude, Eigen::Vector3d* attitude,
                            double* attitude_chi2) const;

  BevGeometry bev_;
  EgoMotionOptions options_;
  cv::Rect work_;                      // the part of the BEV the tracker looks at
  // Left, right, then (when on) ahead and behind.
  std::vector<cv::Mat> roi_masks_;   // in work_ coordinates
  std::vector<cv::Rect> roi_rects_;  // the same boxes, in work_ coordinates
  std::vector<cv::Rect> areas_;        // per ROI, where its tracks live: the ROI and the margin, in work_ coordinates
  using Pyramids = std::vector<std::vector<cv::Mat>>;  // a KLT pyramid per area
  std::deque<Pyramids> pyramids_;      // newest last, at most fb_frames + 1
  std::vector<Track> tracks_;
  cv::Matx23d last_current_from_previous_ = cv::Matx23d(1, 0, 0, 0, 1, 0);  // prediction for the next frame
  bool have_prediction_ = false;
  double last_t_s_ = std::numeric_limits<double>::quiet_NaN();  // time of the last frame
  double last_dt_s_ = std::numeric_limits<double>::quiet_NaN();  // the interval the last motion spans
  bool want_end_rois_ = false;  // a side box was covered in the last frame
  // The last rocking_window answers' EgoMotionResult::attitude_chi2 and |(roll, pitch)| of attitude_change.
  std::deque<double> attitude_chi2_, attitude_tilt_;
};

}  // namespace avm
