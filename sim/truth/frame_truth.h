#pragma once
// Exact per-frame ground truth: time, ego pose, objects with footprints.

#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <nlohmann/json.hpp>

#include "core/birdseye/ground_projector.h"
#include "core/camera/rig.h"
#include "core/geometry/pose.h"
#include "sim/scenario/scenario.h"
#include "sim/scene/world.h"

namespace avm::sim {

struct ObjectTruth {
  int id = 0;
  std::string class_name;
  Pose6 world_from_object;
  std::vector<Eigen::Vector2d> footprint_world;  // convex hull on the ground, counter-clockwise [m]
  double height_m = 0;                           // top of the object above the ground [m]
};

struct FrameTruth {
  int frame = 0;
  double t_s = 0;
  Pose6 world_from_vehicle;
  std::vector<ObjectTruth> objects;
};

FrameTruth MakeFrameTruth(const Scenario& scenario, const World& world, int frame);
nlohmann::json ToJson(const FrameTruth& truth);

// "t tx ty tz qx qy qz qw" (TUM trajectory format).
std::string TumLine(double t_s, const Eigen::Isometry3d& world_from_vehicle);

}  // namespace avm::sim
