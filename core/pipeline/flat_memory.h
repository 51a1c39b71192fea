#pragma once
// Pads the pipeline's pad finder saw lately, for the near-obstacle detector: a
// pad does not vanish when the finder misses it for a frame.

#include <optional>
#include <vector>

#include <Eigen/Core>

#include "core/geometry/pose.h"

namespace avm {

class FlatMemory {
 public:
  using Footprint = std::vector<Eigen::Vector2d>;  // vehicle frame [m], convex, corners 0 and 2 opposite
  // A footprint last found more than `keep_s` ago is forgotten.
  explicit FlatMemory(double keep_s) : keep_s_(keep_s) {}
  // This frame's footprints as found, at time `t_s`, with the motion since the
  // last frame (the current vehicle's pose in the last frame's; nullopt: none
  // known, and what is remembered is forgotten). Returns those found, each pad
  // once (centres within 0.2 m are one pad; the first is kept), and after them
  // the remembered ones not found again, carried into this frame's vehicle
  // frame.
  std::vector<Footprint> Update(double t_s, const std::vector<Footprint>& found, const std::optional<Motion2>& motion);

 private:
  struct Entry {
    Footprint footprint;
    double seen_t_s;
  };
  double keep_s_;
  std::vector<Entry> entries_;
};

}  // namespace avm
