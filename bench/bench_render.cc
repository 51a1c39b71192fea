// Median time of one four-camera 1280x800 frame with truth buffers (default scenario).
#include <benchmark/benchmark.h>

#include "sim/render/renderer.h"
#include "sim/scenario/scenario.h"
#include "sim/scene/world.h"

namespace {

void BM_RenderRig(benchmark::State& state) {
  using namespace avm::sim;
  const Scenario scenario = LoadScenario(std::string(AVM_SOURCE_DIR) + "/scenes/default.json");
  const World world = BuildWorld(scenario);
  auto context = CreateOsMesaContext();
  Renderer renderer(*context, world, scenario.rig, scenario.lighting, RendererOptions::From(scenario.render));
  int frame = 0;
  for (auto _ : state) {
    const double t = scenario.FrameTime(frame % scenario.FrameCount());
    auto images = renderer.RenderRig(scenario.WorldFromVehicleAt(t), t);
    benchmark::DoNotOptimize(images);
    ++frame;
  }
  state.counters["cube_face_px"] = renderer.cube_face_px();
  state.counters["width"] = scenario.rig.cameras[0].lens.width;
}
BENCHMARK(BM_RenderRig)->Unit(benchmark::kMillisecond)->Iterations(5)->Repetitions(3)->ReportAggregatesOnly(true);

}  // namespace

BENCHMARK_MAIN();
