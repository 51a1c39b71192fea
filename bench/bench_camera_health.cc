// Camera health per frame (dead / frozen check and the lens-dirt monitor), four
// full-size cameras, one core, on the rendered frames of scenes/suite/
// parked_both_sides.json (a moving car, parked cars on both sides).
#include <benchmark/benchmark.h>
#include <opencv2/core.hpp>

#include "bench/rendered_frames.h"
#include "core/birdseye/stitcher.h"
#include "core/pipeline/camera_health.h"

namespace {

using namespace avm;

struct Clip {
  std::array<cv::Mat, 4> used;
  std::vector<std::array<cv::Mat, 4>> images;
};

const Clip& Frames() {
  static const Clip clip = [] {
    Clip c;
    const sim::Scenario s = bench::LoadScene("suite/parked_both_sides.json");
    const BevStitcher stitcher(MakeBevRig(s.rig), DefaultBev(s.rig));
    for (CameraId id : kAllCameras) c.used[Index(id)] = stitcher.ImageCellsUsed(id, LensMonitor::Options{}.grid);
    bench::RenderFrames(s, 16, 1, true, [&](int, const std::array<cv::Mat, 4>& images) { c.images.push_back(images); });
    return c;
  }();
  return clip;
}

// The monitor as the pipeline runs it: moving, 0.2 m a frame.
void BM_CameraHealth(benchmark::State& state) {
  cv::setNumThreads(1);
  const Clip& c = Frames();
  CameraMonitor monitor(c.used);
  size_t i = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(monitor.Check(c.images[i % c.images.size()], true, 0.2));
    ++i;
  }
}
BENCHMARK(BM_CameraHealth)->Unit(benchmark::kMillisecond)->Iterations(64)->Repetitions(5)->ReportAggregatesOnly(true);

// Without the lens-dirt monitor (dead and frozen checks only), for the ratio.
void BM_CameraHealthWithoutLens(benchmark::State& state) {
  cv::setNumThreads(1);
  const Clip& c = Frames();
  CameraMonitor monitor;
  size_t i = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(monitor.Check(c.images[i % c.images.size()], true, 0.2));
    ++i;
  }
}
BENCHMARK(BM_CameraHealthWithoutLens)->Unit(benchmark::kMillisecond)->Iterations(64)->Repetitions(5)->ReportAggregatesOnly(true);

}  // namespace

BENCHMARK_MAIN();
