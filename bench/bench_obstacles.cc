// Near-obstacle detection, all four corners per frame, on one core, on the
// full-size camera frames of scenes/nod/nod_cones.json (cones passing the
// corners) with the BEV's photometric gains.
#include <algorithm>
#include <limits>
#include <vector>

#include <benchmark/benchmark.h>
#include <opencv2/core.hpp>

#include "bench/rendered_frames.h"
#include "core/birdseye/bilinear_taps.h"
#include "core/birdseye/stitcher.h"
#include "core/obstacles/near_obstacles.h"
#include "core/pipeline/attitude_estimator.h"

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

// One measurement of the body's attitude (AttitudeEstimator::Measure: the four
// corners' plane sweeps and the plane through them), which the pipeline makes
// every 5th frame, on the same frames.
void BM_AttitudeMeasure(benchmark::State& state) {
  cv::setNumThreads(1);
  const Clip& c = Frames();
  const NearObstacleDetector detector(c.rig, c.geometry);
  std::array<Eigen::Vector2d, 4> points;
  for (Corner k : kAllCorners) points[static_cast<int>(k)] = detector.agreement_point(k);
  const AttitudeEstimator estimator(c.rig, points);
  size_t i = 0;
  for (auto _ : state) {
    const AttitudeMeasurement m = estimator.Measure(c.images[i % c.images.size()], {true, true, true, true});
    benchmark::DoNotOptimize(m);
    ++i;
  }
}
BENCHMARK(BM_AttitudeMeasure)->Unit(benchmark::kMillisecond)->Iterations(13)->Repetitions(5)->ReportAggregatesOnly(true);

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

// The per-cell kernels on a zone of 60 x 60 cells (3600), random bytes, warm:
// Arg(0) the AVX2 path where the CPU has it, Arg(1) without
// (BilinearTaps::ForceScalar), in one process for their ratio.
struct KernelPath {
  explicit KernelPath(benchmark::State& state) { BilinearTaps::ForceScalar(state.range(0) != 0); }
  ~KernelPath() { BilinearTaps::ForceScalar(false); }
};
cv::Mat RandomCells(int cols, int rows, int channels) {
  cv::Mat m(rows, cols, CV_8UC(channels));
  cv::randu(m, 0, 256);
  return m;
}
void BM_KernelCellDifferences(benchmark::State& state) {
  const KernelPath path(state);
  const cv::Mat a = RandomCells(60, 60, 3), b = RandomCells(60, 60, 3), qa = RandomCells(60, 60, 3),
                qb = RandomCells(60, 60, 3);
  cv::Mat diffs(60, 60, CV_8UC3), greys(60, 60, CV_8UC2);
  for (auto _ : state) {
    CellDifferences(a.data, b.data, qa.data, qb.data, 3600, diffs.data, greys.data);
    benchmark::DoNotOptimize(diffs.data);
  }
}
BENCHMARK(BM_KernelCellDifferences)->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);
void BM_KernelMarkStanding(benchmark::State& state) {
  const KernelPath path(state);
  const cv::Mat diffs = RandomCells(60, 60, 3), lo = RandomCells(60, 60, 2),
                hi = RandomCells(60, 60, 2);
  const cv::Mat valid = RandomCells(60, 60, 1);
  cv::Mat out(60, 60, CV_8U, cv::Scalar(0)), best(60, 60, CV_8U, cv::Scalar(255)),
      occluding(60, 60, CV_8U, cv::Scalar(0));
  for (auto _ : state) {
    benchmark::DoNotOptimize(MarkStanding(diffs.data, lo.data, hi.data, valid.data, nullptr, 3600,
                                          16, 8, 8, out.data, best.data, occluding.data));
  }
}
BENCHMARK(BM_KernelMarkStanding)->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);
void BM_KernelBoxFilter3x3(benchmark::State& state) {
  const KernelPath path(state);
  const cv::Mat src = RandomCells(60, 60, 3);
  cv::Mat dst;
  for (auto _ : state) {
    BoxFilter3x3(src, dst);
    benchmark::DoNotOptimize(dst.data);
  }
}
BENCHMARK(BM_KernelBoxFilter3x3)->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);
void BM_KernelMinMax3x3(benchmark::State& state) {
  const KernelPath path(state);
  const cv::Mat src = RandomCells(60, 60, 2);
  cv::Mat lo, hi;
  for (auto _ : state) {
    MinMax3x3(src, &lo, &hi);
    benchmark::DoNotOptimize(lo.data);
  }
}
BENCHMARK(BM_KernelMinMax3x3)->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);
void BM_KernelGroundRatio(benchmark::State& state) {
  const KernelPath path(state);
  // Two views of one ground, the second 10 % darker, as a corner's 4 cm cells.
  cv::Mat a(62, 62, CV_8U), b, mask(62, 62, CV_8U, cv::Scalar(255));
  cv::RNG rng(3);
  rng.fill(a, cv::RNG::NORMAL, 90, 12);
  a.convertTo(b, CV_8U, 1 / 1.1);
  for (auto _ : state) benchmark::DoNotOptimize(GroundRatio(a, b, mask));
}
BENCHMARK(BM_KernelGroundRatio)->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
