#pragma once
// Generates a calibration scenario for a rig: one chessboard visiting poses
// spread across each camera's field of view, one camera after the other.

#include <nlohmann/json.hpp>

#include "core/camera/rig.h"

namespace avm::sim {

struct CalibrationSceneOptions {
  int poses_per_camera = 14;   // board poses per camera (>= 12 needed for a stable fit)
  int cols = 10, rows = 7;     // squares of the board (inner corners: cols-1 x rows-1)
  double square_m = 0.06;      // [m]
  double max_theta_deg = 75;   // keep every corner inside the range cv::fisheye models
  double margin_px = 25;       // keep the board this far inside the image
};

// Frame k (at t = k s, 1 Hz) shows the board to camera k / poses_per_camera.
// Throws std::runtime_error when a camera cannot see enough poses.
nlohmann::json MakeCalibrationScenario(const Rig& rig, const std::string& rig_ref,
                                       const CalibrationSceneOptions& options);

}  // namespace avm::sim
