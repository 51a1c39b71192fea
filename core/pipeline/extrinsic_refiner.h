#pragma once
// Online refinement of the cameras' yaw from the four overlap corners.
//
// A knocked mirror or a refitted bumper turns a camera about the vertical, and
// its ground view then turns about the camera's nadir: in the two corners it
// shares, its view of the ground no longer lines up with the neighbour's.
// The near-obstacle detector measures that misregistration (its calibration
// check: phase correlation of each corner's two ground views, a shift in
// metres), and on flat ground every misregistered edge is an off-ground
// difference to it. One degree on two cameras made 31 % of a negative clip's
// corner-frames false positives (nod_stress/nod_calibration_1deg).
//
// For small errors the shift a corner measures at its point g is linear in
// the four cameras' yaw errors: with a and b the corner's two cameras (b's
// view against a's) and n their nadirs,
//   s = e_b perp(g - n_b) - e_a perp(g - n_a),  perp(x, y) = (-y, x),
// eight equations (four corners) for four unknowns. The refiner solves them
// by least squares from each corner's recent measurements (their median) once
// they are clear: textured ground, a clear correlation peak, and an error the
// model explains. The pipeline then recalibrates (GroundProjector::
// YawCorrected, from the next frame on) and the refiner starts again from the
// new calibration's measurements.

#include <array>
#include <optional>
#include <vector>

#include <Eigen/Core>

#include "core/obstacles/near_obstacles.h"

namespace avm {

struct ExtrinsicRefinerOptions {
  double min_texture = 4.0;        // a measurement on ground this flat says nothing (grey sd)
  // Nor one whose correlation peak is lower. (The calibration check's 0.3
  // lets through corners where a moving car or a cone pulls the peak: 0.3-0.6
  // on exact rigs, 0.8-1.1 where only a calibration error moves the views.)
  double min_peak = 0.7;
  // Nor one over a corner this much off the ground: an obstacle, not a
  // calibration. (Higher than the calibration check's 0.02: a misregistered
  // corner's own edges are off the ground to the detector, 5 % at 1 degree.)
  double max_off_fraction = 0.1;
  int window = 3;                  // the last this many measurements of a corner, their median ...
  double max_spread_m = 0.03;      // ... all within this of it (per axis): a calibration error holds still
  int min_corners = 3;             // corners with a full window before solving
  double min_error_rad = 0.25 * 3.14159265358979 / 180;  // smaller errors are left alone ...
  // ... except on a camera corrected before, down to this: what a first
  // correction left (CI size, nod_calibration_1deg: the left camera's first
  // step took 0.76 of its degree, 0.23 degrees left). Above the solve's
  // noise (up to about 0.12 degrees on exact cameras), so that a corrected
  // camera is not corrected again by noise; a camera never corrected keeps
  // the coarser gate.
  double min_follow_up_rad = 0.15 * 3.14159265358979 / 180;
  // The model must explain the shifts: to this RMS, and to this share of
  // the shifts' own RMS (a raised pad's parallax in one corner, which no set
  // of yaw errors gives alone, was fitted to 0.67 of it; two cameras off by a
  // degree to 0.21-0.25).
  double max_residual_m = 0.015;
  double max_residual_ratio = 0.4;
  double max_step_rad = 3.0 * 3.14159265358979 / 180;    // one correction at most this much ...
  // ... and no camera corrected past this in all: what is farther off is not
  // a drift to refine (the calibration check still names it); the other
  // cameras go on being refined.
  double max_total_rad = 5.0 * 3.14159265358979 / 180;
  void Check() const;
};

class ExtrinsicRefiner {
 public:
  using Options = ExtrinsicRefinerOptions;

  // `points`: per Corner, the vehicle-frame point its calibration check
  // measures at (NearObstacleDetector::agreement_point); `nadirs`: per CameraId, the
  // point under the camera's centre, nullopt where the calibration does not
  // know it (a ground homography): then the refiner never answers.
  ExtrinsicRefiner(const std::array<Eigen::Vector2d, 4>& points,
                   const std::array<std::optional<Eigen::Vector2d>, 4>& nadirs, const Options& options = {});
  bool enabled() const { return enabled_; }

  // One frame's corners (those with agreement_measured count). Returns the
  // errors found now, on top of those returned before (total_rad()): the
  // cameras' yaw errors (per CameraId [rad]: how far the calibration is turned
  // against the real camera; zero for a camera under its gate) when they
  // are clear, and forgets its measurements (they were made with the
  // calibration being corrected).
  std::optional<std::array<double, 4>> Update(const NearObstacleResult& result);
  // The corrected calibration's measuring points (they move with the tables).
  void SetPoints(const std::array<Eigen::Vector2d, 4>& points) { points_ = points; }
  // What it has returned so far, per CameraId [rad]; set back by the
  // pipeline when a correction could not be applied.
  const std::array<double, 4>& total_rad() const { return total_; }
  void SetTotal(const std::array<double, 4>& total_rad) { total_ = total_rad; }
  // Forgets its measurements (the tables they were made with were replaced).
  void Forget() {
    for (auto& h : history_) h.clear();
  }

  // The last solve's RMS residual [m] and corners used (0: no solve yet).
  double last_residual_m() const { return last_residual_m_; }
  int last_corners() const { return last_corners_; }

  // The least-squares solve alone: per corner its measured shift (nullopt:
  // none), the errors and their RMS residual.
  static std::array<double, 4> Solve(const std::array<Eigen::Vector2d, 4>& points,
                                     const std::array<Eigen::Vector2d, 4>& nadirs,
                                     const std::array<std::optional<Eigen::Vector2d>, 4>& shifts, double* residual_m);

 private:
  Options options_;
  std::array<Eigen::Vector2d, 4> points_;
  std::array<Eigen::Vector2d, 4> nadirs_;
  bool enabled_ = false;
  std::array<std::vector<Eigen::Vector2d>, 4> history_;  // per Corner, accepted shifts, oldest first
  std::array<double, 4> total_ = {0, 0, 0, 0};
  double last_residual_m_ = 0;
  int last_corners_ = 0;
};

}  // namespace avm
