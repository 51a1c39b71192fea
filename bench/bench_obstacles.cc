// Near-obstacle detection, all four corners per frame, on one core, on the
// full-size camera frames of scenes/nod/nod_cones.json (cones passing the
// corners) with the BEV's photometric gains.
#include <benchmark/benchmark.h>
#include <opencv2/core.hpp>

#include "bench/rendered_frames.h"
#include "core/birdseye/stitcher.h"
#include "core/obstacles/near_obstacles.h"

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
    const sim::Scenario s = bench::LoadScene("nod/nod_cones.json");
    c.rig = MakeBevRig(s.rig);
    c.geometry = DefaultBev(s.rig);
    const BevStitcher stitcher(c.rig, c.geometry);
    // Every 4th frame: the cones at different corners.
    bench::RenderFrames(s, s.FrameCount(), 4, true, [&](int, const std::array<cv::Mat, 4>& images) {
      c.images.push_back(images);
      c.gains.push_back(stitcher.Stitch(images).gains);
    });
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
