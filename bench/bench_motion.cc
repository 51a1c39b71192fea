// Ego-motion (tracking + filtering + RANSAC) per frame on one core, on BEV
// frames of a rendered drive (scenes/suite/drive_20m.json at full size).
#include <benchmark/benchmark.h>
#include <opencv2/core.hpp>

#include "bench/rendered_frames.h"
#include "core/birdseye/stitcher.h"
#include "core/motion/ego_motion.h"
#include "core/pipeline/pipeline.h"
#include "sim/truth/frame_truth.h"

namespace {

using namespace avm;

struct Frames {
  std::vector<BevFrame> bev;
  BevGeometry geometry;
  std::vector<Eigen::Vector3d> roi_camera_centres;  // as the pipeline gives them
};

const Frames& Drive() {
  static const Frames frames = [] {
    Frames f;
    const sim::Scenario s = bench::LoadScene("suite/drive_20m.json");
    f.geometry = DefaultBev(s.rig);
    const BevRig rig = MakeBevRig(s.rig);
    f.roi_camera_centres = MotionRoiCameraCentres(rig);
    const BevStitcher stitcher(rig, f.geometry);
    bench::RenderFrames(s, 24, 1, false,
                        [&](int, const std::array<cv::Mat, 4>& images) { f.bev.push_back(stitcher.Stitch(images)); });
    return f;
  }();
  return frames;
}

void BM_EgoMotion(benchmark::State& state) {
  cv::setNumThreads(1);
  const Frames& f = Drive();
  EgoMotionOptions options;
  options.filter = state.range(0) == 1 ? ObstacleFilter::kHistogram : ObstacleFilter::kMotionField;
  options.roi_camera_centres = f.roi_camera_centres;  // as the pipeline gives them
  if (state.range(0) == 2) options.attitude_terms = AttitudeTerms::kOn;   // --motion-attitude
  if (state.range(0) == 3) options.attitude_terms = AttitudeTerms::kOff;  // --no-motion-attitude
  EgoMotionEstimator estimator(f.geometry, options);
  size_t i = 0;
  for (auto _ : state) {
    if (i % f.bev.size() == 0) estimator = EgoMotionEstimator(f.geometry, options);  // restart the drive
    const BevFrame& frame = f.bev[i % f.bev.size()];
    benchmark::DoNotOptimize(estimator.Process(frame.bgr, frame.unknown));
    ++i;
  }
}
// 0: the motion-field filter (the default: the refit with the attitude terms
// beside the planar one, used while the body rocks), 1: the paper's
// histogram, 2: the attitude terms in every frame, 3: the planar refit alone.
BENCHMARK(BM_EgoMotion)->Arg(0)->Arg(1)->Arg(2)->Arg(3)->Unit(benchmark::kMillisecond)->Iterations(96)->Repetitions(5)->ReportAggregatesOnly(true);

}  // namespace

BENCHMARK_MAIN();
