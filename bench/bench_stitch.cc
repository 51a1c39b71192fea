// Stitching four 1280x800 frames into a 1000x1000 BEV on one thread: our one-pass
// sampler (AVX2, and its scalar path) against the textbook way (per camera undistort remap +
// warpPerspective + float blending, as the open surround-view project does).
#include <cmath>
#include <cstdint>
#include <vector>

#include <benchmark/benchmark.h>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "core/birdseye/stitcher.h"
#include "sim/truth/frame_truth.h"

namespace {

using namespace avm;

std::array<cv::Mat, 4> Frames(const Rig& rig, uint64_t seed = 3) {
  std::array<cv::Mat, 4> images;
  cv::RNG rng(seed);
  for (int c = 0; c < 4; ++c) {
    images[c].create(rig.cameras[c].lens.height, rig.cameras[c].lens.width, CV_8UC3);
    rng.fill(images[c], cv::RNG::UNIFORM, 0, 255);
  }
  return images;
}

void StitchLoop(benchmark::State& state, const StitchOptions& options, const Vignetting* vignetting = nullptr) {
  cv::setNumThreads(1);
  const Rig rig = DefaultRig();
  BevStitcher stitcher(MakeBevRig(rig), DefaultBev(rig), options);
  if (vignetting && !stitcher.SetVignetting(*vignetting, 1.8)) state.SkipWithError("vignetting not taken");
  const auto images = Frames(rig);
  BevFrame out;
  for (auto _ : state) {
    stitcher.StitchInto(images, &out);
    benchmark::DoNotOptimize(out.bgr.data);
  }
}

// Every whole-stitch benchmark: ms, 2 s a repetition, the aggregates of five.
#define STITCH_BENCHMARK(f) \
  BENCHMARK(f)->Unit(benchmark::kMillisecond)->MinTime(2.0)->Repetitions(5)->ReportAggregatesOnly(true)

void BM_StitchPacked(benchmark::State& state) { StitchLoop(state, StitchOptions{}); }
STITCH_BENCHMARK(BM_StitchPacked);

// With the lenses' vignetting undone in every sample (a lens losing 40 % at
// 90 degrees; SetVignetting): a factor per sample, on both paths of the blend.
void BM_StitchVignetting(benchmark::State& state) {
  const Vignetting v{0.8 * std::log(0.6), 0.2 * std::log(0.6)};
  StitchLoop(state, StitchOptions{}, &v);
}
STITCH_BENCHMARK(BM_StitchVignetting);

// As in a car: every frame's images arrive fresh from the cameras, so none of
// their lines is in the caches. Ten frames in turn (123 MB, more than the L3);
// the loop above stitches the same four images every time (12 MB, which
// mostly stay in the L3 beside the 10.8 MB of taps).
void BM_StitchColdFrames(benchmark::State& state) {
  cv::setNumThreads(1);
  const Rig rig = DefaultRig();
  const BevStitcher stitcher(MakeBevRig(rig), DefaultBev(rig), StitchOptions{});
  static const std::vector<std::array<cv::Mat, 4>> frames = [&] {
    std::vector<std::array<cv::Mat, 4>> f;
    for (uint64_t k = 0; k < 10; ++k) f.push_back(Frames(rig, 3 + k));
    return f;
  }();
  BevFrame out;
  size_t i = 0;
  for (auto _ : state) {
    stitcher.StitchInto(frames[i++ % frames.size()], &out);
    benchmark::DoNotOptimize(out.bgr.data);
  }
}
STITCH_BENCHMARK(BM_StitchColdFrames);

// `bench` with AVX2's 8 taps at a time where the CPU also has AVX-512
// (BilinearTaps::ForceAvx2): the 16-tap kernels' share, in one run.
void Avx2Alone(benchmark::State& state, void (*bench)(benchmark::State&)) {
  BilinearTaps::ForceAvx2(true);
  bench(state);
  BilinearTaps::ForceAvx2(false);
}
void BM_StitchPackedAvx2(benchmark::State& state) { Avx2Alone(state, BM_StitchPacked); }
STITCH_BENCHMARK(BM_StitchPackedAvx2);
void BM_StitchColdFramesAvx2(benchmark::State& state) { Avx2Alone(state, BM_StitchColdFrames); }
STITCH_BENCHMARK(BM_StitchColdFramesAvx2);

// Without the mip levels: every pixel one bilinear sample of the full images
// (aliases the near ground; the stitcher's way before session 13).
void BM_StitchPointSampling(benchmark::State& state) {
  StitchOptions options;
  options.mip_levels = 1;
  StitchLoop(state, options);
}
STITCH_BENCHMARK(BM_StitchPointSampling);

// The same with the sampler's scalar path (what a CPU without AVX2 runs).
void BM_StitchPackedScalar(benchmark::State& state) {
  BilinearTaps::ForceScalar(true);
  BM_StitchPacked(state);
  BilinearTaps::ForceScalar(false);
}
STITCH_BENCHMARK(BM_StitchPackedScalar);

// The textbook pipeline. Per camera, computed once: an undistortion map to a
// 1280x800 pinhole view (120 degrees across) and the ground homography from that
// view to the BEV; per frame: remap, warpPerspective, float weights, sum.
struct Textbook {
  std::array<cv::Mat, 4> undistort_x, undistort_y, homography, weight;
  cv::Size bev_size;
};

Textbook MakeTextbook(const Rig& rig, const BevGeometry& bev) {
  Textbook t;
  t.bev_size = bev.size();
  const BevStitcher stitcher(MakeBevRig(rig), bev);
  for (int c = 0; c < 4; ++c) {
    const RigCamera& cam = rig.cameras[c];
    const int w = cam.lens.width, h = cam.lens.height;
    const double f = 0.5 * w / std::tan(60.0 * M_PI / 180.0);
    t.undistort_x[c].create(h, w, CV_32F);
    t.undistort_y[c].create(h, w, CV_32F);
    for (int v = 0; v < h; ++v) {
      for (int u = 0; u < w; ++u) {
        const auto px = cam.lens.Project(Eigen::Vector3d((u - 0.5 * w) / f, (v - 0.5 * h) / f, 1.0));
        t.undistort_x[c].at<float>(v, u) = px ? static_cast<float>(px->x()) : -1.f;
        t.undistort_y[c].at<float>(v, u) = px ? static_cast<float>(px->y()) : -1.f;
      }
    }
    // Homography undistorted view -> BEV from four ground points in front of the camera.
    std::vector<cv::Point2f> src, dst;
    const Eigen::Isometry3d camera_from_vehicle = cam.vehicle_from_camera.inverse();
    const Eigen::Vector3d axis = cam.vehicle_from_camera.linear().col(2);
    const Eigen::Vector2d ahead = cam.vehicle_from_camera.translation().head<2>() + 2.0 * axis.head<2>().normalized();
    const Eigen::Vector2d side(-axis.y(), axis.x());
    for (const Eigen::Vector2d& g : {Eigen::Vector2d(ahead + side.normalized()), Eigen::Vector2d(ahead - side.normalized()),
                                     Eigen::Vector2d(ahead + 1.5 * axis.head<2>().normalized() + side.normalized()),
                                     Eigen::Vector2d(ahead + 1.5 * axis.head<2>().normalized() - side.normalized())}) {
      const Eigen::Vector3d p = camera_from_vehicle * Eigen::Vector3d(g.x(), g.y(), 0);
      src.emplace_back(static_cast<float>(f * p.x() / p.z() + 0.5 * w), static_cast<float>(f * p.y() / p.z() + 0.5 * h));
      const Eigen::Vector2d q = bev.PixelFromVehicle(g);
      dst.emplace_back(static_cast<float>(q.x()), static_cast<float>(q.y()));
    }
    t.homography[c] = cv::getPerspectiveTransform(src, dst);
    cv::Mat cov;
    stitcher.coverage()[c].convertTo(cov, CV_32F, 1.0 / 255);
    cv::Mat three[] = {cov, cov, cov};
    cv::merge(three, 3, t.weight[c]);
  }
  // Normalise the weights so that they sum to one where any camera sees.
  cv::Mat sum = t.weight[0] + t.weight[1] + t.weight[2] + t.weight[3];
  cv::max(sum, 1e-6, sum);
  for (auto& w : t.weight) cv::divide(w, sum, w);
  return t;
}

void BM_StitchTextbook(benchmark::State& state) {
  cv::setNumThreads(1);
  const Rig rig = DefaultRig();
  const Textbook t = MakeTextbook(rig, DefaultBev(rig));
  const auto images = Frames(rig);
  cv::Mat undistorted, warped, warped_f, acc, out;
  for (auto _ : state) {
    acc = cv::Mat::zeros(t.bev_size, CV_32FC3);
    for (int c = 0; c < 4; ++c) {
      cv::remap(images[c], undistorted, t.undistort_x[c], t.undistort_y[c], cv::INTER_LINEAR);
      cv::warpPerspective(undistorted, warped, t.homography[c], t.bev_size);
      warped.convertTo(warped_f, CV_32FC3);
      acc += warped_f.mul(t.weight[c]);
    }
    acc.convertTo(out, CV_8UC3);
    benchmark::DoNotOptimize(out.data);
  }
}
STITCH_BENCHMARK(BM_StitchTextbook);

// The sampling kernels alone, on a 60 x 40 image and 4000 taps (with the output
// and blend weights about 60 KB, in the L1 and L2 caches): what the arithmetic
// costs without the memory traffic of a real stitch. Items: samples for
// Sample, blended pixels (two samples each) for Blend.
void KernelHot(benchmark::State& state, bool blend) {
  cv::Mat image(40, 60, CV_8UC3);
  cv::RNG rng(1);
  rng.fill(image, cv::RNG::UNIFORM, 0, 255);
  BilinearTaps taps(image.size());
  constexpr int n = 4000;
  for (int i = 0; i < n; ++i) taps.Add(1.3f + static_cast<float>(i % 50), 1.6f + static_cast<float>(i / 50 % 30));
  std::vector<uint8_t> out(3 * n);
  std::vector<uint16_t> weight(n + BilinearTaps::kPad, 100);
  const GainQ gain = QuantizeGain({0.9, 1.0, 1.1});
  for (auto _ : state) {
    if (blend) {
      taps.Blend(image.data, 0, gain, taps, image.data, 0, gain, weight.data(), n, out.data());
    } else {
      taps.Sample(image.data, 0, n, gain, out.data());
    }
    benchmark::DoNotOptimize(out.data());
  }
  state.SetItemsProcessed(state.iterations() * n);
}
void BM_SampleKernelHot(benchmark::State& state) { KernelHot(state, false); }
BENCHMARK(BM_SampleKernelHot)->Repetitions(5)->ReportAggregatesOnly(true);
// Arg 0: the best vector path the CPU has (AVX-512's 16 taps at a time where
// it has them); 1: AVX2's 8 (BilinearTaps::ForceAvx2), in the same process.
void BM_BlendKernelHot(benchmark::State& state) {
  BilinearTaps::ForceAvx2(state.range(0) == 1);
  KernelHot(state, true);
  BilinearTaps::ForceAvx2(false);
}
BENCHMARK(BM_BlendKernelHot)->Arg(0)->Arg(1)->Repetitions(5)->ReportAggregatesOnly(true);

}  // namespace

BENCHMARK_MAIN();
