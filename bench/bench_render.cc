// Median time of one four-camera 1280x800 frame with truth buffers (default
// scenario): the render without and with shadows, and with the scenario's camera effects.
#include <benchmark/benchmark.h>

#include "sim/render/camera_effects.h"
#include "sim/render/renderer.h"
#include "sim/scenario/scenario.h"
#include "sim/scene/world.h"

namespace {

void BM_RenderRig(benchmark::State& state) {
  using namespace avm::sim;
  const bool with_effects = state.range(0) != 0;
  Scenario scenario = LoadScenario(std::string(AVM_SOURCE_DIR) + "/scenes/default.json");
  scenario.lighting.shadows = state.range(1) != 0;
  const World world = BuildWorld(scenario);
  auto context = CreateOsMesaContext();
  Renderer renderer(*context, world, scenario.rig, scenario.lighting, RendererOptions::From(scenario.render));
  const CameraEffects effects(scenario.rig, with_effects ? scenario.camera_effects : std::array<CameraEffectsSpec, 4>{},
                              scenario.seed);
  int frame = 0;
  for (auto _ : state) {
    auto images = RenderSensorFrame(renderer, effects, scenario, frame % scenario.FrameCount());
    benchmark::DoNotOptimize(images);
    ++frame;
  }
  state.counters["cube_face_px"] = renderer.cube_face_px();
  state.counters["width"] = scenario.rig.cameras[0].lens.width;
  state.counters["shadows"] = scenario.lighting.shadows ? 1 : 0;
}
BENCHMARK(BM_RenderRig)->ArgNames({"effects", "shadows"})->Args({0, 0})->Args({0, 1})->Args({1, 1})->Unit(benchmark::kMillisecond)->Iterations(5)->Repetitions(3)->ReportAggregatesOnly(true);

}  // namespace

BENCHMARK_MAIN();
