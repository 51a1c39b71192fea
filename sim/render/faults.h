#pragma once
// Injected faults (scenario key "faults"): applied to the rendered camera images
// before the pipeline sees them, to the frame stream (dropped frames) and to the
// calibration the pipeline is given. Truth never changes.

#include <array>
#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

#include "core/camera/rig.h"
#include "sim/scenario/scenario.h"

namespace avm::sim {

class FaultInjector {
 public:
  FaultInjector(std::vector<FaultSpec> faults, uint32_t seed);

  // True when no frame is delivered at t (a drop fault is active).
  bool Dropped(double t_s) const;
  // The faults active at t applied to the four images in place (frame: the
  // frame's index, seeds the noise).
  void Apply(int frame, double t_s, std::array<cv::Mat, 4>& images);
  // The calibration the pipeline is given: the rig with the calibration errors.
  Rig PipelineRig(const Rig& rig) const;
  // Names of the faults active at t ("black left", ...), for the results.
  std::vector<std::string> ActiveAt(double t_s) const;

 private:
  std::vector<FaultSpec> faults_;
  uint32_t seed_;
  std::vector<std::array<cv::Mat, 4>> frozen_;  // per fault: the image it keeps delivering
};

}  // namespace avm::sim
