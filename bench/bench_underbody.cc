// The under-vehicle update and the pad search per frame on one core, on the
// BEV frames and ego-motion of scenes/default.json at full size (the parking
// manoeuvre over the pad).
#include <benchmark/benchmark.h>
#include <opencv2/core.hpp>

#include "bench/rendered_frames.h"
#include "core/birdseye/stitcher.h"
#include "core/motion/ego_motion.h"
#include "core/pad/pad_aligner.h"
#include "core/underbody/underbody.h"

namespace {

using namespace avm;

struct Drive {
  BevGeometry geometry;
  cv::Mat body;
  std::vector<BevFrame> bev;
  std::vector<EgoMotionResult> motion;
  std::vector<cv::Mat> composite;  // after the under-vehicle update
  Eigen::Vector2d coil, centre;
};

const Drive& Frames() {
  static const Drive drive = [] {
    Drive d;
    const sim::Scenario s = bench::LoadScene("default.json");
    d.geometry = DefaultBev(s.rig);
    const BevRig rig = MakeBevRig(s.rig);
    const BevStitcher stitcher(rig, d.geometry);
    d.body = stitcher.body_mask();
    d.coil = *rig.receiver_coil_m;
    d.centre = Eigen::Vector2d(0.5 * (rig.body_x_min_m + rig.body_x_max_m), 0.0);
    EgoMotionEstimator motion(d.geometry, EgoMotionOptions{});
    UnderbodyView view(d.geometry, d.body);
    bench::RenderFrames(s, s.FrameCount(), 1, true, [&](int i, const std::array<cv::Mat, 4>& images) {
      d.bev.push_back(stitcher.Stitch(images));
      d.motion.push_back(motion.Process(d.bev.back().bgr, d.bev.back().unknown));
      BevFrame copy{d.bev.back().bgr.clone(), d.bev.back().unknown, {}};
      d.composite.push_back(view.Update(s.FrameTime(i), copy, d.motion.back()).composite);
    });
    return d;
  }();
  return drive;
}

void BM_UnderbodyUpdate(benchmark::State& state) {
  cv::setNumThreads(1);
  const Drive& d = Frames();
  UnderbodyView view(d.geometry, d.body);
  size_t i = 0;
  BevFrame frame;
  for (auto _ : state) {
    state.PauseTiming();
    if (i % d.bev.size() == 0) view = UnderbodyView(d.geometry, d.body);  // restart the drive
    const BevFrame& source = d.bev[i % d.bev.size()];
    source.bgr.copyTo(frame.bgr);
    frame.unknown = source.unknown;
    state.ResumeTiming();
    benchmark::DoNotOptimize(view.Update(0.1 * static_cast<double>(i % d.bev.size()), frame, d.motion[i % d.bev.size()]));
    ++i;
  }
}
BENCHMARK(BM_UnderbodyUpdate)->Unit(benchmark::kMillisecond)->Iterations(140)->Repetitions(5)->ReportAggregatesOnly(true);

// range(0) = 0: a fresh aligner every frame (the whole search window); 1: one
// aligner over the drive (searching around the last find).
void BM_PadFind(benchmark::State& state) {
  cv::setNumThreads(1);
  const Drive& d = Frames();
  const bool track = state.range(0) != 0;
  PadAligner aligner(d.geometry, d.coil, d.centre);
  size_t i = 0;
  int found = 0;
  for (auto _ : state) {
    if (!track) aligner = PadAligner(d.geometry, d.coil, d.centre);
    const size_t k = i % d.bev.size();
    found += aligner.Find(d.composite[k], cv::Mat()).status == StageStatus::kOk;
    ++i;
  }
  state.counters["found_fraction"] = static_cast<double>(found) / static_cast<double>(i);
}
BENCHMARK(BM_PadFind)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->Iterations(140)->Repetitions(5)->ReportAggregatesOnly(true);

}  // namespace

BENCHMARK_MAIN();
