#pragma once
// Near-obstacle detection in the four overlap corners (NOD-AVM): each of the two
// cameras that see a corner projected onto the ground separately, normalised,
// differenced; what is not on the ground disagrees between the two views.

#include <array>
#include <string>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "core/birdseye/bev_geometry.h"
#include "core/birdseye/ground_projector.h"
#include "core/pipeline/stage_status.h"

namespace avm {

enum class Corner { kFrontLeft = 0, kFrontRight = 1, kRearLeft = 2, kRearRight = 3 };
inline constexpr std::array<Corner, 4> kAllCorners = {Corner::kFrontLeft, Corner::kFrontRight, Corner::kRearLeft,
                                                      Corner::kRearRight};
const char* CornerName(Corner c);  // "front_left", ...
// The two cameras that see a corner.
std::array<CameraId, 2> CornerCameras(Corner c);

struct NearObstacleOptions {
  double max_distance_m = 1.5;   // the region reaches this far from the body [m]
  double min_distance_m = 0.05;  // and starts this far out (the body's own edge) [m]
  int threshold_floor = 24;      // Otsu's threshold on the grey difference, never below this [grey levels]
  int on_pixels = 120;           // present from this many off-ground pixels ...
  int off_pixels = 60;           // ... until fewer than this (hysteresis; >= 1)
  void Check() const;
};

struct CornerResult {
  StageStatus status = StageStatus::kUnavailable;  // unavailable: a camera missing or dead
  std::string reason;
  bool present = false;
  int pixels = 0;                                  // off-ground pixels after the opening
  int threshold = 0;                               // the threshold used (8 bit)
  Eigen::Vector2d closest_m = Eigen::Vector2d::Zero();  // nearest off-ground point to the body, vehicle frame
  double distance_m = 0;                           // its distance from the body [m]
};

struct NearObstacleResult {
  std::array<CornerResult, 4> corners;  // indexed by Corner
  double ms = 0;
};

class NearObstacleDetector {
 public:
  NearObstacleDetector(const BevRig& rig, const BevGeometry& bev, const NearObstacleOptions& options = {});
  // The four camera images (empty = missing) and the BEV's photometric gains
  // per camera (B, G, R; the stitcher's, solved from all four overlaps), which
  // normalise the two views' intensities.
  NearObstacleResult Process(const std::array<cv::Mat, 4>& images, const std::array<cv::Vec3d, 4>& gains);

  // The corner's detection region: a rectangle of the BEV and its mask there.
  const cv::Rect& region(Corner c) const { return corners_[static_cast<int>(c)].rect; }
  const cv::Mat& region_mask(Corner c) const { return corners_[static_cast<int>(c)].mask; }
  // The last frame's off-ground pixels of a corner (CV_8U over region()), for overlays.
  const cv::Mat& off_ground(Corner c) const { return corners_[static_cast<int>(c)].off; }

 private:
  struct CornerTable {
    cv::Rect rect;
    cv::Mat mask;                      // CV_8U over rect
    std::array<cv::Mat, 2> map_x, map_y;  // per camera, CV_32F over rect
    cv::Mat distance;                  // CV_32F distance from the body [m] over rect
    cv::Mat off;                       // last off-ground mask
    bool present = false;
  };
  BevRig rig_;
  BevGeometry bev_;
  NearObstacleOptions options_;
  std::array<CornerTable, 4> corners_;
};

}  // namespace avm
