// The stitcher's sampling kernel: against a double-precision bilinear sample, the
// vector paths (AVX2; AVX-512 where the CPU has it) against the scalar one bit
// for bit, and the edges of the image.
#include <cmath>
#include <random>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "core/birdseye/bilinear_taps.h"

namespace avm {
namespace {

cv::Mat RandomImage(cv::Size size, int seed) {
  cv::Mat image(size, CV_8UC3);
  cv::RNG rng(seed);
  rng.fill(image, cv::RNG::UNIFORM, 0, 256);
  return image;
}

double Reference(const cv::Mat& image, double x, double y, int ch) {
  const int x0 = std::min(static_cast<int>(std::floor(x)), image.cols - 2);
  const int y0 = std::min(static_cast<int>(std::floor(y)), image.rows - 2);
  const double fx = x - x0, fy = y - y0;
  auto at = [&](int u, int v) { return static_cast<double>(image.at<cv::Vec3b>(v, u)[ch]); };
  return (1 - fy) * ((1 - fx) * at(x0, y0) + fx * at(x0 + 1, y0)) + fy * ((1 - fx) * at(x0, y0 + 1) + fx * at(x0 + 1, y0 + 1));
}

struct Points {
  std::vector<cv::Point2f> xy;
  BilinearTaps taps;
};

// Random points; with `corners`, the image's four corners and edges too (a tap at
// the bottom-right corner cannot be read 8 bytes a row: the scalar path then).
Points MakePoints(cv::Size size, int n, int seed, bool corners = true) {
  Points p{{}, BilinearTaps(size)};
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> ux(0.f, static_cast<float>(size.width - 1)),
      uy(0.f, static_cast<float>(size.height - 1));
  const float w = static_cast<float>(size.width - 1), h = static_cast<float>(size.height - 1);
  for (const cv::Point2f& c : {cv::Point2f(0, 0), cv::Point2f(w, 0), cv::Point2f(0, h), cv::Point2f(w, h),
                               cv::Point2f(w - 0.3f, h - 0.7f), cv::Point2f(w, 0.5f * h), cv::Point2f(0.5f * w, h)}) {
    if (corners) p.xy.push_back(c);
  }
  while (static_cast<int>(p.xy.size()) < n) p.xy.emplace_back(ux(rng), uy(rng));
  for (const cv::Point2f& q : p.xy) p.taps.Add(q.x, q.y);
  return p;
}

TEST(BilinearTaps, PointsAreWhereTheTapsSample) {
  // Random points, the image's corners and its last row and column: each
  // tap's point is the one added, on the 1/32 px grid and in the image.
  const Points p = MakePoints(cv::Size(37, 23), 301, 9);
  ASSERT_EQ(p.taps.size(), p.xy.size());
  for (size_t k = 0; k < p.xy.size(); ++k) {
    const cv::Point2f q = p.taps.Point(k);
    EXPECT_NEAR(q.x, p.xy[k].x, 0.5 / 32 + 1e-6) << "tap " << k;
    EXPECT_NEAR(q.y, p.xy[k].y, 0.5 / 32 + 1e-6) << "tap " << k;
    EXPECT_EQ(std::round(q.x * 32), q.x * 32) << "tap " << k;
    EXPECT_EQ(std::round(q.y * 32), q.y * 32) << "tap " << k;
  }
}

TEST(BilinearTaps, SamplesMatchDoublePrecision) {
  const cv::Mat image = RandomImage(cv::Size(97, 61), 1);
  const Points p = MakePoints(image.size(), 1003, 2);
  const cv::Vec3d gain(0.8, 1.0, 1.23);
  std::vector<uint8_t> out(3 * p.xy.size());
  p.taps.Sample(image.data, 0, static_cast<int>(p.xy.size()), QuantizeGain(gain), out.data());
  double worst = 0;
  for (size_t k = 0; k < p.xy.size(); ++k) {
    for (int ch = 0; ch < 3; ++ch) {
      const double want = std::min(255.0, gain[ch] * Reference(image, p.xy[k].x, p.xy[k].y, ch));
      worst = std::max(worst, std::abs(out[3 * k + ch] - want));
    }
  }
  // Fractions rounded to 1/64 px per axis on a random image (neighbours up to 255
  // apart), gains to 1/256, the result to a grey level: at most 2 * 255 / 64 * 1.23
  // + 0.5 + 0.5 = 10.8; a wrong neighbour or weight costs up to 255.
  EXPECT_LE(worst, 10.8) << "worst difference from the double-precision sample";
  // A smooth image: within a grey level.
  cv::Mat smooth;
  cv::GaussianBlur(image, smooth, cv::Size(0, 0), 3.0);
  p.taps.Sample(smooth.data, 0, static_cast<int>(p.xy.size()), GainQ{}, out.data());
  double worst_smooth = 0;
  for (size_t k = 0; k < p.xy.size(); ++k) {
    for (int ch = 0; ch < 3; ++ch) {
      worst_smooth = std::max(worst_smooth, std::abs(out[3 * k + ch] - Reference(smooth, p.xy[k].x, p.xy[k].y, ch)));
    }
  }
  EXPECT_LE(worst_smooth, 1.0);
}

class VectorPath : public testing::TestWithParam<bool> {};

TEST_P(VectorPath, AgreesWithTheScalarPathBitForBit) {
  const bool corners = GetParam();
  const cv::Mat a = RandomImage(cv::Size(131, 77), 3), b = RandomImage(cv::Size(64, 40), 4);
  const Points pa = MakePoints(a.size(), 517, 5, corners), pb = MakePoints(b.size(), 517, 6, corners);
  EXPECT_EQ(pa.taps.wide(), !corners);
  EXPECT_EQ(pb.taps.wide(), !corners);
  std::vector<uint16_t> weight(pa.xy.size() + BilinearTaps::kPad, 0);
  std::mt19937 rng(7);
  for (size_t k = 0; k < pa.xy.size(); ++k) weight[k] = static_cast<uint16_t>(rng() % 257);
  const GainQ ga = QuantizeGain({0.7, 1.1, 8.5}), gb = QuantizeGain({1.2, 0.9, 1.0});
  // Per-tap factors (the stitcher's vignetting), 0 to the most, 8 readable past the end.
  std::vector<uint16_t> fa(pa.xy.size() + 8), fb(pb.xy.size() + 8);
  for (auto& f : fa) f = static_cast<uint16_t>(rng() % (BilinearTaps::kMaxFactor + 1));
  for (auto& f : fb) f = static_cast<uint16_t>(rng() % (BilinearTaps::kMaxFactor + 1));
  // Runs of every length from 1 to 40 at every start, so each tail case is covered.
  // kBest: AVX-512 where the CPU has it, else AVX2 (or scalar without).
  enum Path { kScalar, kAvx2, kBest };
  auto run = [&](Path path, std::vector<uint8_t>* sample, std::vector<uint8_t>* blend,
                 bool factored) {
    BilinearTaps::ForceScalar(path == kScalar);
    BilinearTaps::ForceAvx2(path == kAvx2);
    sample->assign(3 * pa.xy.size() + 3, 77);
    blend->assign(3 * pa.xy.size() + 3, 77);
    std::vector<std::pair<size_t, int>> runs;
    for (size_t first = 0; first < pa.xy.size();) {
      const int n = std::min<int>(1 + static_cast<int>(runs.size() % 40), static_cast<int>(pa.xy.size() - first));
      runs.emplace_back(first, n);
      first += static_cast<size_t>(n);
    }
    // Last run first: a run that wrote past its end would spoil one written before.
    for (auto r = runs.rbegin(); r != runs.rend(); ++r) {
      const auto [first, n] = *r;
      const uint16_t* f_a = factored ? fa.data() + first : nullptr;
      const uint16_t* f_b = factored ? fb.data() + first : nullptr;
      pa.taps.Sample(a.data, first, n, ga, sample->data() + 3 * first, f_a);
      pa.taps.Blend(a.data, first, ga, pb.taps, b.data, first, gb, weight.data() + first, n, blend->data() + 3 * first,
                    f_a, f_b);
    }
    BilinearTaps::ForceScalar(false);
    BilinearTaps::ForceAvx2(false);
  };
  // (kBest is kAvx2 on a CPU without AVX-512: the property says which ran.)
  RecordProperty("avx512_blend", BilinearTaps::UsesAvx512() ? "yes" : "no");
  // The three paths over the same runs: AVX2's and the best path's bytes are
  // the scalar path's, and AVX2 wrote nothing past the last run; the best
  // path's bytes are returned.
  auto all_paths = [&](bool factored, std::vector<uint8_t>* sample, std::vector<uint8_t>* blend) {
    std::vector<uint8_t> sample_s, blend_s, sample_2, blend_2;
    run(kScalar, &sample_s, &blend_s, factored);
    run(kAvx2, &sample_2, &blend_2, factored);
    run(kBest, sample, blend, factored);
    EXPECT_EQ(sample_s, sample_2);
    EXPECT_EQ(blend_s, blend_2);
    EXPECT_EQ(sample_s, *sample);
    EXPECT_EQ(blend_s, *blend);
    EXPECT_EQ(sample_2.back(), 77);
    EXPECT_EQ(blend_2.back(), 77);
  };
  std::vector<uint8_t> sample_v, blend_v;
  all_paths(false, &sample_v, &blend_v);
  // With factors: the paths agree too, and each sample is the plain one
  // scaled by its factor (up to the rounding of both, and the saturation).
  std::vector<uint8_t> fsample_v, fblend_v;
  all_paths(true, &fsample_v, &fblend_v);
  EXPECT_EQ(fsample_v.back(), 77);
  EXPECT_EQ(fblend_v.back(), 77);
  {
    std::vector<uint8_t> only_b(3 * pb.xy.size());
    pb.taps.Sample(b.data, 0, static_cast<int>(pb.xy.size()), gb, only_b.data());
    for (size_t k = 0; k < pa.xy.size(); ++k) {
      const double f = fa[k] / 256.0, g = fb[k] / 256.0;
      for (int ch = 0; ch < 3; ++ch) {
        const double plain = sample_v[3 * k + ch];  // rounded once already: up to 0.5 off, times f
        if (plain < 255) {
          ASSERT_NEAR(fsample_v[3 * k + ch], std::min(255.0, plain * f), 0.5 * f + 0.51)
              << "pixel " << k << " channel " << ch << " factor " << fa[k];
        }
        if (plain < 255 && only_b[3 * k + ch] < 255) {
          const double want =
              (weight[k] * std::min(255.0, plain * f) + (256 - weight[k]) * std::min(255.0, only_b[3 * k + ch] * g)) / 256.0;
          ASSERT_NEAR(fblend_v[3 * k + ch], want, 0.5 * std::max(f, g) + 1.01) << "pixel " << k << " channel " << ch;
        }
      }
    }
  }
  // Factor 256 is the plain sample, within the one rounding more.
  {
    std::vector<uint16_t> unit(pa.xy.size() + 8, 256);
    std::vector<uint8_t> with_unit(3 * pa.xy.size());
    pa.taps.Sample(a.data, 0, static_cast<int>(pa.xy.size()), ga, with_unit.data(), unit.data());
    for (size_t i = 0; i < with_unit.size(); ++i) ASSERT_NEAR(with_unit[i], sample_v[i], 1) << "byte " << i;
  }
  EXPECT_THROW(pa.taps.Blend(a.data, 0, ga, pb.taps, b.data, 0, gb, weight.data(), 4, blend_v.data(), fa.data(), nullptr),
               std::invalid_argument);
  // Nothing written past the last run.
  EXPECT_EQ(sample_v.back(), 77);
  EXPECT_EQ(blend_v.back(), 77);
  // Each run alone, into a buffer of its own size: the same pixels.
  std::vector<uint8_t> alone(3 * 40 + 3);
  for (size_t first = 0, n = 1; first + n <= pa.xy.size(); first += n, n = n % 40 + 1) {
    alone.assign(alone.size(), 77);
    pa.taps.Sample(a.data, first, static_cast<int>(n), ga, alone.data());
    ASSERT_TRUE(std::equal(alone.begin(), alone.begin() + 3 * static_cast<long>(n), sample_v.begin() + 3 * static_cast<long>(first)));
    ASSERT_EQ(alone[3 * n], 77) << "a run of " << n << " wrote past its end";
  }
  // The blend is the weighted mean of the two gained samples.
  std::vector<uint8_t> only_a(3 * pa.xy.size()), only_b(3 * pb.xy.size());
  pa.taps.Sample(a.data, 0, static_cast<int>(pa.xy.size()), ga, only_a.data());
  pb.taps.Sample(b.data, 0, static_cast<int>(pb.xy.size()), gb, only_b.data());
  for (size_t k = 0; k < pa.xy.size(); ++k) {
    for (int ch = 0; ch < 3; ++ch) {
      const double want = (weight[k] * only_a[3 * k + ch] + (256 - weight[k]) * only_b[3 * k + ch]) / 256.0;
      ASSERT_NEAR(blend_v[3 * k + ch], want, 1.01) << "pixel " << k << " channel " << ch;
    }
  }
}

// Taps made on the fly (the under-vehicle view's): raw arrays into an image
// whose rows are longer than its width (a crop), vector and scalar paths alike.
TEST(BilinearTaps, ArraysSampleAnyRowStep) {
  const cv::Mat big = RandomImage(cv::Size(120, 70), 8);
  const cv::Mat crop = big(cv::Rect(10, 5, 90, 60));  // every neighbour's 8 bytes stay inside `big`
  std::mt19937 rng(9);
  std::uniform_real_distribution<double> ux(0.0, crop.cols - 1.001), uy(0.0, crop.rows - 1.001);
  constexpr int kOne = 1 << BilinearTaps::kFracBits;
  const int n = 301;
  std::vector<int32_t> offset(n + BilinearTaps::kPad, 0);
  std::vector<uint32_t> weight(n + BilinearTaps::kPad, BilinearTaps::Weight(0, 0));
  std::vector<cv::Point2d> xy;
  for (int k = 0; k < n; ++k) {
    // Points on the 1/32 px grid, so the reference needs no rounding.
    const int x = static_cast<int>(ux(rng) * kOne), y = static_cast<int>(uy(rng) * kOne);
    xy.emplace_back(static_cast<double>(x) / kOne, static_cast<double>(y) / kOne);
    offset[k] = static_cast<int32_t>((y / kOne) * crop.step[0] + 3 * (x / kOne));
    weight[k] = BilinearTaps::Weight(static_cast<uint32_t>(x % kOne), static_cast<uint32_t>(y % kOne));
  }
  std::vector<uint8_t> vec(3 * n), scalar(3 * n);
  BilinearTaps::SampleArrays(crop.data, crop.step[0], offset.data(), weight.data(), n, GainQ{}, vec.data());
  BilinearTaps::ForceScalar(true);
  BilinearTaps::SampleArrays(crop.data, crop.step[0], offset.data(), weight.data(), n, GainQ{}, scalar.data());
  BilinearTaps::ForceScalar(false);
  EXPECT_EQ(vec, scalar);
  for (int k = 0; k < n; ++k) {
    for (int ch = 0; ch < 3; ++ch) {
      ASSERT_NEAR(vec[3 * k + ch], Reference(crop, xy[k].x, xy[k].y, ch), 0.5 + 1e-9) << "tap " << k;
    }
  }
}

// Taps along a line (the under-vehicle view's runs): the vector and scalar
// paths agree bit for bit with each point rounded to its nearest 1/32 px, for
// lines in every direction and of any length.
TEST(BilinearTaps, LineTapsRoundEachPointToTheNearestTap) {
  constexpr int kOne = 1 << BilinearTaps::kFracBits;
  const size_t step = 3 * 700 + 16;
  std::mt19937 rng(4);
  // Lines from 60 px in, at most 0.14 px a step over at most 344 steps: all inside the image.
  std::uniform_int_distribution<int64_t> start(int64_t{60} << 16, int64_t{600} << 16), slope(-70000, 70000);
  for (int line = 0; line < 50; ++line) {
    const int n = 1 + line * 7;
    const int64_t x = start(rng), y = start(rng), dx = slope(rng) / 8, dy = slope(rng) / 8;
    std::vector<int32_t> vec_offset(n + 7), scalar_offset(n + 7);
    std::vector<uint32_t> vec_weight(n + 7), scalar_weight(n + 7);
    BilinearTaps::LineTaps(x, y, dx, dy, n, step, vec_offset.data(), vec_weight.data());
    BilinearTaps::ForceScalar(true);
    BilinearTaps::LineTaps(x, y, dx, dy, n, step, scalar_offset.data(), scalar_weight.data());
    BilinearTaps::ForceScalar(false);
    for (int k = 0; k < n; ++k) {
      const double px = static_cast<double>(x + k * dx) / 65536, py = static_cast<double>(y + k * dy) / 65536;
      const long tx = std::lround(std::floor(px * kOne + 0.5)), ty = std::lround(std::floor(py * kOne + 0.5));  // ties up
      ASSERT_EQ(vec_offset[k], scalar_offset[k]) << "line " << line << " point " << k;
      ASSERT_EQ(vec_weight[k], scalar_weight[k]) << "line " << line << " point " << k;
      ASSERT_EQ(scalar_offset[k], static_cast<int32_t>((ty / kOne) * static_cast<long>(step) + 3 * (tx / kOne)));
      ASSERT_EQ(scalar_weight[k], BilinearTaps::Weight(static_cast<uint32_t>(tx % kOne), static_cast<uint32_t>(ty % kOne)));
    }
  }
}

// With the image corners a table cannot be read 8 bytes a row (the scalar path
// samples it); without, the vector path does.
INSTANTIATE_TEST_SUITE_P(BilinearTaps, VectorPath, testing::Values(true, false),
                         [](const testing::TestParamInfo<bool>& param) { return param.param ? "Narrow" : "Wide"; });

TEST(BilinearTaps, GainsSaturateAndStayInRange) {
  EXPECT_EQ(QuantizeGain({1.0, 0.0, -3.0}).bgr[2], 0);
  EXPECT_EQ(QuantizeGain({100.0, 1.0, 1.0}).bgr[0], kMaxGainQ);
  EXPECT_EQ(QuantizeGain({NAN, 1.0, 1.0}).bgr[0], 256);
  const cv::Mat white(8, 8, CV_8UC3, cv::Scalar::all(255));
  BilinearTaps taps(white.size());
  taps.Add(3.5f, 3.5f);
  uint8_t out[3];
  taps.Sample(white.data, 0, 1, QuantizeGain({8.0, 8.0, 8.0}), out);
  EXPECT_EQ(out[0], 255);
  EXPECT_THROW(BilinearTaps(cv::Size(1, 5)), std::invalid_argument);
  EXPECT_THROW(BilinearTaps(cv::Size(40000, 20000)), std::invalid_argument);
}

}  // namespace
}  // namespace avm
