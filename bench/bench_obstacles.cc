// Near-obstacle detection, all four corners per frame, on one core, on the
// full-size camera frames of scenes/nod/nod_cones.json (cones passing the
// corners) with the BEV's photometric gains.
#include <algorithm>
#include <limits>
#include <vector>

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

// The time is the mean over a repetition's frames; `frame_median_ms` is the
// median of the frames' own times (NearObstacleResult::ms), which the
// calibration check and the vignetting estimate of every 5th frame
// (NearObstacleOptions::agreement_every, vignetting_every) hardly move.
void Cold(benchmark::State& state, const NearObstacleOptions& options) {
  cv::setNumThreads(1);
  const Clip& c = Frames();
  NearObstacleDetector detector(c.rig, c.geometry, options);
  std::vector<double> frame_ms;
  size_t i = 0;
  for (auto _ : state) {
    const NearObstacleResult r = detector.Process(c.images[i % c.images.size()], c.gains[i % c.images.size()]);
    benchmark::DoNotOptimize(r);
    frame_ms.push_back(r.ms);
    ++i;
  }
  std::nth_element(frame_ms.begin(), frame_ms.begin() + frame_ms.size() / 2, frame_ms.end());
  state.counters["frame_median_ms"] = frame_ms.empty() ? 0.0 : frame_ms[frame_ms.size() / 2];
}
void BM_NearObstacles(benchmark::State& state) { Cold(state, {}); }
BENCHMARK(BM_NearObstacles)->Unit(benchmark::kMillisecond)->Iterations(52)->Repetitions(5)->ReportAggregatesOnly(true);

// The same without the views past the point softened (session 34's step:
// NearObstacleOptions::soften_past_min_px), for its cost in one run (with
// --benchmark_enable_random_interleaving the two alternate).
void BM_NearObstaclesPastUnsoftened(benchmark::State& state) {
  NearObstacleOptions options;
  options.soften_past_min_px = std::numeric_limits<double>::infinity();
  Cold(state, options);
}
BENCHMARK(BM_NearObstaclesPastUnsoftened)->Unit(benchmark::kMillisecond)->Iterations(52)->Repetitions(5)->ReportAggregatesOnly(true);

// Where the time goes: the same frames, with what the caches hold changed.
// Each iteration first runs something untimed on the frame, then the detector.
template <class Before>
void TimedAfter(benchmark::State& state, NearObstacleDetector& detector, Before&& before) {
  cv::setNumThreads(1);
  const Clip& c = Frames();
  size_t i = 0;
  for (auto _ : state) {
    const size_t f = i++ % c.images.size();
    state.PauseTiming();
    before(c.images[f], c.gains[f]);
    state.ResumeTiming();
    benchmark::DoNotOptimize(detector.Process(c.images[f], c.gains[f]));
  }
}

// In the pipeline's order: the stitcher has just read the frame's four images.
// (In the pipeline the motion, the under-vehicle view and the pad search also
// run between the two, so a car's case is this one or worse.)
void BM_NearObstaclesAfterStitch(benchmark::State& state) {
  const Clip& c = Frames();
  const BevStitcher stitcher(c.rig, c.geometry);
  NearObstacleDetector detector(c.rig, c.geometry);
  BevFrame bev;
  TimedAfter(state, detector, [&](const std::array<cv::Mat, 4>& images, const std::array<cv::Vec3d, 4>&) {
    stitcher.StitchInto(images, &bev);
  });
}
BENCHMARK(BM_NearObstaclesAfterStitch)->Unit(benchmark::kMillisecond)->Iterations(52)->Repetitions(5)->ReportAggregatesOnly(true);

// The images warm (a second detector has just read them); the timed
// detector's own tables and buffers pushed out of the nearer caches by the
// other's (both sets together fit in the L3).
void BM_NearObstaclesImagesWarm(benchmark::State& state) {
  const Clip& c = Frames();
  NearObstacleDetector other(c.rig, c.geometry);
  NearObstacleDetector detector(c.rig, c.geometry);
  TimedAfter(state, detector, [&](const std::array<cv::Mat, 4>& images, const std::array<cv::Vec3d, 4>& gains) {
    benchmark::DoNotOptimize(other.Process(images, gains));
  });
}
BENCHMARK(BM_NearObstaclesImagesWarm)->Unit(benchmark::kMillisecond)->Iterations(52)->Repetitions(5)->ReportAggregatesOnly(true);

// Everything warm (the same detector has just run on the same frame): about
// what the arithmetic costs. Its timed calls are the odd ones of its run, so
// 10 of 52 include the calibration check (every 5th call) where the others
// have 11, and each starts from the hysteresis the same frame left.
void BM_NearObstaclesWarm(benchmark::State& state) {
  const Clip& c = Frames();
  NearObstacleDetector detector(c.rig, c.geometry);
  TimedAfter(state, detector, [&](const std::array<cv::Mat, 4>& images, const std::array<cv::Vec3d, 4>& gains) {
    benchmark::DoNotOptimize(detector.Process(images, gains));
  });
}
BENCHMARK(BM_NearObstaclesWarm)->Unit(benchmark::kMillisecond)->Iterations(52)->Repetitions(5)->ReportAggregatesOnly(true);

}  // namespace

BENCHMARK_MAIN();
