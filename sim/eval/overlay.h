#pragma once
// What the near-obstacle detector and the pad aligner said, drawn on a BEV image
// (the report's snapshots, `avmbench process --overlay`).

#include <opencv2/core.hpp>

#include "core/birdseye/ground_projector.h"
#include "core/obstacles/near_obstacles.h"
#include "core/pad/pad_aligner.h"

namespace avm::sim {

// Per corner: the detection region's outline (cyan), the off-ground blobs
// whose foot is in the region (red) and the smears from outside (orange), the
// cells standing above the ground (yellow), the closest point (green circle)
// and a long object's near edge (green line). `detector` holds the frame of
// `result` (its masks are the last frame's); `body` gives the car's sides.
void DrawObstacles(cv::Mat& image, const BevGeometry& bev, const NearObstacleDetector& detector,
                   const NearObstacleResult& result, const BevRig& body);
// The pad's outline and its +x arrow at a pose (vehicle frame) in `colour`.
void DrawPadOutline(cv::Mat& image, const BevGeometry& bev, const Eigen::Vector2d& centre, double yaw,
                    const cv::Scalar& colour);

}  // namespace avm::sim
