#pragma once
// The benchmarks' inputs: a scenario of scenes/ rendered frame by frame, once,
// before anything is timed.

#include <algorithm>
#include <array>
#include <string>

#include <opencv2/core.hpp>

#include "sim/render/camera_effects.h"
#include "sim/render/renderer.h"
#include "sim/scenario/scenario.h"
#include "sim/scene/world.h"

namespace avm::bench {

// scenes/`file` (relative to the source tree).
inline sim::Scenario LoadScene(const std::string& file) {
  return sim::LoadScenario(std::string(AVM_SOURCE_DIR) + "/scenes/" + file);
}

// Renders frames 0, stride, 2 stride, ... of `s` below `end` (at most its
// frame count) and hands each to `use(frame, images)`, the four images indexed
// by CameraId. `sensor`: through the scenario's camera effects, as
// `avmbench run` sees them; otherwise the renderer's clean images.
template <class Use>
void RenderFrames(const sim::Scenario& s, int end, int stride, bool sensor, Use&& use) {
  const sim::World world = sim::BuildWorld(s);
  auto context = sim::CreateOsMesaContext();
  sim::Renderer renderer(*context, world, s.rig, s.lighting, sim::RendererOptions::From(s.render));
  const sim::CameraEffects effects(s.rig, s.camera_effects, s.seed);
  for (int i = 0; i < std::min(end, s.FrameCount()); i += stride) {
    const double t = s.FrameTime(i);
    const auto cams = sensor ? sim::RenderSensorFrame(renderer, effects, s, i) : renderer.RenderRig(s.WorldFromVehicleAt(t), t);
    use(i, std::array<cv::Mat, 4>{cams[0].bgr, cams[1].bgr, cams[2].bgr, cams[3].bgr});
  }
}

}  // namespace avm::bench
