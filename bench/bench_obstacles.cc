// Near-obstacle detection, all four corners per frame, on one core, on the
// full-size camera frames of scenes/nod/nod_cones.json (cones passing the
// corners) with the BEV's photometric gains.
#include <benchmark/benchmark.h>
#include <opencv2/core.hpp>

#include "core/birdseye/stitcher.h"
#include "core/obstacles/near_obstacles.h"
#include "sim/render/camera_effects.h"
#include "sim/render/renderer.h"
#include "sim/scene/world.h"

namespace {

using namespace avm;

struct Clip {
  BevRig rig;
  BevGeometry geometry;
  std::vector<std::array<cv::Mat, 4>> images;
  std::vector<std::array<cv::Vec3d, 4>> gains;
};

const Clip& Frames() {
  static const Clip clip = [] {
    Clip c;
    const sim::Scenario s = sim::LoadScenario(std::string(AVM_SOURCE_DIR) + "/scenes/nod/nod_cones.json");
    const sim::World world = sim::BuildWorld(s);
    auto context = sim::CreateOsMesaContext();
    sim::Renderer renderer(*context, world, s.rig, s.lighting, sim::RendererOptions::From(s.render));
    const sim::CameraEffects effects(s.rig, s.camera_effects, s.seed);
    c.rig = MakeBevRig(s.rig);
    c.geometry = DefaultBev(s.rig);
    const BevStitcher stitcher(c.rig, c.geometry);
    for (int i = 0; i < s.FrameCount(); i += 4) {  // every 4th frame: the cones at different corners
      const auto cams = sim::RenderSensorFrame(renderer, effects, s, i);
      c.images.push_back({cams[0].bgr, cams[1].bgr, cams[2].bgr, cams[3].bgr});
      c.gains.push_back(stitcher.Stitch(c.images.back()).gains);
    }
    return c;
  }();
  return clip;
}

void BM_NearObstacles(benchmark::State& state) {
  cv::setNumThreads(1);
  const Clip& c = Frames();
  NearObstacleDetector detector(c.rig, c.geometry);
  size_t i = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(detector.Process(c.images[i % c.images.size()], c.gains[i % c.images.size()]));
    ++i;
  }
}
BENCHMARK(BM_NearObstacles)->Unit(benchmark::kMillisecond)->Iterations(52)->Repetitions(5)->ReportAggregatesOnly(true);

}  // namespace

BENCHMARK_MAIN();
