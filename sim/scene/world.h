#pragma once
// The renderable world of a scenario: the ground and every object's model.

#include <limits>
#include <optional>
#include <vector>

#include "sim/scenario/scenario.h"
#include "sim/scene/mesh.h"

namespace avm::sim {

struct World {
  Model ground;                       // at world z = 0, id 0
  std::vector<ObjectSpec> objects;    // as in the scenario
  std::vector<Model> object_models;   // one per object, in the object's frame (scale applied)
  std::optional<Model> ego_body;      // the ego car, in its own frame; none: not drawn
  Eigen::Isometry3d vehicle_from_ego_body = Eigen::Isometry3d::Identity();

  // Ground footprint (convex hull, world x/y) and top height of object i at
  // time t. With `above_m`, the footprint of its parts at or above that height
  // (its triangles clipped there): a cone's body without its low base plate, a
  // speed bump's crest; fewer than 3 points where nothing is so high. The
  // height is the whole object's top either way.
  std::vector<Eigen::Vector2d> FootprintAt(size_t i, double t_s, double* height_m,
                                           double above_m = -std::numeric_limits<double>::infinity()) const;
};

// Generates textures and loads assets; throws ScenarioError for unreadable assets.
World BuildWorld(const Scenario& scenario);

}  // namespace avm::sim
