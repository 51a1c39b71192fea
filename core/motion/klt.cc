#include "core/motion/klt.h"

#include <algorithm>
#include <cmath>
#include <cfloat>

#include <opencv2/video/tracking.hpp>

#include "core/birdseye/bilinear_taps.h"

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#define AVM_HAVE_X86 1
#endif

namespace avm {
namespace {

// The library's constants (lkpyramid.cpp): 14-bit weights, the window's grey
// kept in 1/32 levels, sums scaled by 2^-20, and its default eigenvalue floor.
constexpr int kWeightBits = 14;
constexpr float kSumScale = 1.f / (1 << 20);
constexpr float kMinEigenvalue = 1e-4f;
constexpr int kLanes = 16;            // one window row per register
constexpr int kMaxVectorWindow = kLanes - 1;  // the 16th lane holds the last pixel's right neighbour

struct Weights {
  int w00, w01, w10, w11;
};

// The library's rounding of the bilinear weights of fraction (a, b).
Weights WeightsAt(float a, float b) {
  Weights w;
  w.w00 = cvRound((1.f - a) * (1.f - b) * (1 << kWeightBits));
  w.w01 = cvRound(a * (1.f - b) * (1 << kWeightBits));
  w.w10 = cvRound((1.f - a) * b * (1 << kWeightBits));
  w.w11 = (1 << kWeightBits) - w.w00 - w.w01 - w.w10;
  return w;
}

// Whether `level` (a level image of a pyramid) has at least `pad` pixels of
// its parent around it.
bool HasPadding(const cv::Mat& level, int pad) {
  if (level.empty()) return false;
  cv::Size whole;
  cv::Point ofs;
  level.locateROI(whole, ofs);
  return ofs.x >= pad && ofs.y >= pad && ofs.x + level.cols + pad <= whole.width && ofs.y + level.rows + pad <= whole.height;
}

#ifdef AVM_HAVE_X86
// Bilinear values of 16-bit lanes: each lane of `t` with the same lane of
// `t1` (its right neighbour) by the weight pair w0, plus the bottom row's by
// w1, descaled by `shift` with rounding. The lanes come out in order: the
// unpacks take lanes 0-3 | 8-11 and 4-7 | 12-15 of each half, the pack puts
// them back.
__attribute__((target("avx2"))) inline __m256i Bilinear16(__m256i t, __m256i t1, __m256i b, __m256i b1, __m256i w0,
                                                          __m256i w1, __m256i round, int shift) {
  __m256i lo = _mm256_add_epi32(_mm256_madd_epi16(_mm256_unpacklo_epi16(t, t1), w0),
                                _mm256_madd_epi16(_mm256_unpacklo_epi16(b, b1), w1));
  __m256i hi = _mm256_add_epi32(_mm256_madd_epi16(_mm256_unpackhi_epi16(t, t1), w0),
                                _mm256_madd_epi16(_mm256_unpackhi_epi16(b, b1), w1));
  lo = _mm256_srai_epi32(_mm256_add_epi32(lo, round), shift);
  hi = _mm256_srai_epi32(_mm256_add_epi32(hi, round), shift);
  return _mm256_packs_epi32(lo, hi);
}

// Per pixel p of the 16 starting at `row0` (and the same in `row1`, the row
// below): the bilinear value of bytes p, p + 1, descaled by `shift`; the 16th
// value is junk (its right neighbour is not loaded).
__attribute__((target("avx2"))) inline __m256i BilinearBytes(const uint8_t* row0, const uint8_t* row1, __m256i w0,
                                                             __m256i w1, __m256i round, int shift) {
  const __m128i t = _mm_loadu_si128(reinterpret_cast<const __m128i*>(row0));
  const __m128i b = _mm_loadu_si128(reinterpret_cast<const __m128i*>(row1));
  return Bilinear16(_mm256_cvtepu8_epi16(t), _mm256_cvtepu8_epi16(_mm_srli_si128(t, 1)), _mm256_cvtepu8_epi16(b),
                    _mm256_cvtepu8_epi16(_mm_srli_si128(b, 1)), w0, w1, round, shift);
}

// The 8 (dx, dy) pairs after those in `v` (pixels 0-7): pixels 1-8, the 9th
// from `next` (pixels 8-15; zero when `next` is zero).
__attribute__((target("avx2"))) inline __m256i NextPixel(__m256i v, __m256i next) {
  return _mm256_alignr_epi8(_mm256_permute2x128_si256(v, next, 0x21), v, 4);
}

__attribute__((target("avx2"))) inline int64_t Sum(__m256i v) {
  const __m256i s = _mm256_add_epi64(_mm256_cvtepi32_epi64(_mm256_castsi256_si128(v)),
                                     _mm256_cvtepi32_epi64(_mm256_extracti128_si256(v, 1)));
  alignas(32) int64_t a[4];
  _mm256_store_si256(reinterpret_cast<__m256i*>(a), s);
  return a[0] + a[1] + a[2] + a[3];
}

__attribute__((target("avx2"))) inline __m256i WeightPair(int a, int b) {
  return _mm256_set1_epi32(static_cast<int32_t>((static_cast<uint32_t>(a) & 0xffffu) | (static_cast<uint32_t>(b) << 16)));
}

// One point through one level: the library's LKTrackerInvoker body.
// `prev` and `next` are in this level's pixels; returns false where the
// library clears the status (at level 0 only).
__attribute__((target("avx2"))) bool TrackLevel(const cv::Mat& I, const cv::Mat& dI, const cv::Mat& J, int w,
                                                cv::Point2f prev_pt, cv::Point2f& next_pt, int max_count,
                                                double epsilon_sq) {
  const cv::Point2f half((w - 1) * 0.5f, (w - 1) * 0.5f);
  prev_pt -= half;
  const int ix = cvFloor(prev_pt.x), iy = cvFloor(prev_pt.y);
  if (ix < -w || ix >= dI.cols || iy < -w || iy >= dI.rows) return false;
  Weights wt = WeightsAt(prev_pt.x - ix, prev_pt.y - iy);
  __m256i w0 = WeightPair(wt.w00, wt.w01), w1 = WeightPair(wt.w10, wt.w11);
  const __m256i round_grey = _mm256_set1_epi32(1 << (kWeightBits - 5 - 1));
  const __m256i round_deriv = _mm256_set1_epi32(1 << (kWeightBits - 1));
  // Pixels of the window: lanes 0..w-1 (as (dx, dy) pairs: 16-bit lanes
  // 0..2w-1 over the two halves).
  const __m256i lane = _mm256_setr_epi16(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
  const __m256i mask_lo = _mm256_cmpgt_epi16(_mm256_set1_epi16(static_cast<int16_t>(2 * w)), lane);
  const __m256i mask_hi = _mm256_cmpgt_epi16(_mm256_set1_epi16(static_cast<int16_t>(2 * w - kLanes)), lane);
  const __m256i even = _mm256_set1_epi32(0xffff);  // the dx of each pair
  const __m256i split = _mm256_setr_epi8(0, 1, 4, 5, 8, 9, 12, 13, 2, 3, 6, 7, 10, 11, 14, 15, 0, 1, 4, 5, 8, 9, 12, 13, 2,
                                         3, 6, 7, 10, 11, 14, 15);
  __m256i grey_rows[kMaxVectorWindow], dx_rows[kMaxVectorWindow], dy_rows[kMaxVectorWindow];
  __m256i a11 = _mm256_setzero_si256(), a12 = a11, a22 = a11;
  const size_t step_i = I.step, step_d = dI.step;
  for (int y = 0; y < w; ++y) {
    const uint8_t* src = I.ptr<uint8_t>(iy + y) + ix;
    grey_rows[y] = BilinearBytes(src, src + step_i, w0, w1, round_grey, kWeightBits - 5);
    const int16_t* d = dI.ptr<int16_t>(iy + y) + 2 * ix;
    const int16_t* e = reinterpret_cast<const int16_t*>(reinterpret_cast<const uint8_t*>(d) + step_d);
    const __m256i t_lo = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(d));
    const __m256i t_hi = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(d + kLanes));
    const __m256i b_lo = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(e));
    const __m256i b_hi = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(e + kLanes));
    const __m256i zero = _mm256_setzero_si256();
    // (dx, dy) of pixels 0-7 and 8-15, in order.
    __m256i p0 = Bilinear16(t_lo, NextPixel(t_lo, t_hi), b_lo, NextPixel(b_lo, b_hi), w0, w1, round_deriv, kWeightBits);
    __m256i p1 = Bilinear16(t_hi, NextPixel(t_hi, zero), b_hi, NextPixel(b_hi, zero), w0, w1, round_deriv, kWeightBits);
    p0 = _mm256_and_si256(p0, mask_lo);
    p1 = _mm256_and_si256(p1, mask_hi);
    // Exact sums of dx^2, dx dy, dy^2 (the library sums them in floats).
    const __m256i x0 = _mm256_and_si256(p0, even), x1 = _mm256_and_si256(p1, even);
    a11 = _mm256_add_epi32(a11, _mm256_add_epi32(_mm256_madd_epi16(x0, p0), _mm256_madd_epi16(x1, p1)));
    const __m256i s0 = _mm256_shufflehi_epi16(_mm256_shufflelo_epi16(p0, 0xB1), 0xB1);
    const __m256i s1 = _mm256_shufflehi_epi16(_mm256_shufflelo_epi16(p1, 0xB1), 0xB1);
    a12 = _mm256_add_epi32(a12, _mm256_add_epi32(_mm256_madd_epi16(x0, s0), _mm256_madd_epi16(x1, s1)));
    a22 = _mm256_add_epi32(a22, _mm256_add_epi32(_mm256_madd_epi16(_mm256_andnot_si256(even, p0), p0),
                                                 _mm256_madd_epi16(_mm256_andnot_si256(even, p1), p1)));
    // dx and dy of the 16 pixels, each in order.
    const __m256i q0 = _mm256_shuffle_epi8(p0, split), q1 = _mm256_shuffle_epi8(p1, split);
    dx_rows[y] = _mm256_permute4x64_epi64(_mm256_unpacklo_epi64(q0, q1), 0xD8);
    dy_rows[y] = _mm256_permute4x64_epi64(_mm256_unpackhi_epi64(q0, q1), 0xD8);
  }
  const float A11 = static_cast<float>(Sum(a11)) * kSumScale;
  const float A12 = static_cast<float>(Sum(a12)) * kSumScale;
  const float A22 = static_cast<float>(Sum(a22)) * kSumScale;
  float D = A11 * A22 - A12 * A12;
  const float min_eig = (A22 + A11 - std::sqrt((A11 - A22) * (A11 - A22) + 4.f * A12 * A12)) / (2 * w * w);
  if (min_eig < kMinEigenvalue || D < FLT_EPSILON) return false;
  D = 1.f / D;
  cv::Point2f pt = next_pt - half;
  cv::Point2f prev_delta;
  const size_t step_j = J.step;
  for (int j = 0; j < max_count; ++j) {
    const int jx = cvFloor(pt.x), jy = cvFloor(pt.y);
    if (jx < -w || jx >= J.cols || jy < -w || jy >= J.rows) return false;
    wt = WeightsAt(pt.x - jx, pt.y - jy);
    w0 = WeightPair(wt.w00, wt.w01);
    w1 = WeightPair(wt.w10, wt.w11);
    __m256i b1 = _mm256_setzero_si256(), b2 = b1;
    const uint8_t* row = J.ptr<uint8_t>(jy) + jx;
    for (int y = 0; y < w; ++y, row += step_j) {
      const __m256i diff = _mm256_subs_epi16(BilinearBytes(row, row + step_j, w0, w1, round_grey, kWeightBits - 5), grey_rows[y]);
      b1 = _mm256_add_epi32(b1, _mm256_madd_epi16(diff, dx_rows[y]));
      b2 = _mm256_add_epi32(b2, _mm256_madd_epi16(diff, dy_rows[y]));
    }
    const float B1 = static_cast<float>(Sum(b1)) * kSumScale, B2 = static_cast<float>(Sum(b2)) * kSumScale;
    const cv::Point2f delta(static_cast<float>((A12 * B2 - A22 * B1) * D), static_cast<float>((A12 * B1 - A11 * B2) * D));
    pt += delta;
    next_pt = pt + half;
    if (delta.ddot(delta) <= epsilon_sq) break;
    if (j > 0 && std::abs(delta.x + prev_delta.x) < 0.01 && std::abs(delta.y + prev_delta.y) < 0.01) {
      next_pt -= delta * 0.5f;
      break;
    }
    prev_delta = delta;
  }
  return true;
}
#endif

}  // namespace

int KltPyramidPadding(int window_px) { return std::max(window_px, kLanes); }

bool KltUsesVectorPath(int window_px) {
#ifdef AVM_HAVE_X86
  return window_px >= 3 && window_px <= kMaxVectorWindow && BilinearTaps::UsesVectorPath();
#else
  (void)window_px;
  return false;
#endif
}

void TrackKlt(const std::vector<cv::Mat>& from_pyramid, const std::vector<cv::Mat>& to_pyramid,
              const std::vector<cv::Point2f>& from, std::vector<cv::Point2f>& to, std::vector<uint8_t>& status,
              int window_px, int levels, const cv::TermCriteria& term) {
  CV_Assert(from.size() == to.size());
  // Pyramids as the library lays them out: per level the image, then (when
  // built with derivatives) its derivatives.
  auto step_of = [](const std::vector<cv::Mat>& p) {
    return p.size() >= 2 && p.size() % 2 == 0 && p[1].type() == CV_16SC2 ? 2 : 1;
  };
  const int from_step = step_of(from_pyramid), to_step = step_of(to_pyramid);
  const int max_level = std::min({levels, static_cast<int>(from_pyramid.size()) / from_step - 1,
                                  static_cast<int>(to_pyramid.size()) / to_step - 1});
  bool vector_path = KltUsesVectorPath(window_px) && from_step == 2 && max_level >= 0;
  const int pad = KltPyramidPadding(window_px);
  for (int level = 0; vector_path && level <= max_level; ++level) {
    const cv::Mat &image = from_pyramid[2 * level], &deriv = from_pyramid[2 * level + 1];
    const cv::Mat& next = to_pyramid[to_step * level];
    vector_path = image.type() == CV_8UC1 && next.type() == CV_8UC1 && deriv.size() == image.size() &&
                  HasPadding(image, pad) && HasPadding(deriv, pad) && HasPadding(next, pad);
  }
#ifdef AVM_HAVE_X86
  if (vector_path) {
    // The library's reading of the criteria.
    const int max_count = (term.type & cv::TermCriteria::COUNT) ? std::clamp(term.maxCount, 0, 100) : 30;
    const double epsilon = (term.type & cv::TermCriteria::EPS) ? std::clamp(term.epsilon, 0.0, 10.0) : 0.01;
    status.assign(from.size(), 1);
    for (size_t i = 0; i < from.size(); ++i) {
      cv::Point2f next;
      for (int level = max_level; level >= 0; --level) {
        const float scale = 1.f / static_cast<float>(1 << level);
        next = level == max_level ? to[i] * scale : next * 2.f;
        const bool ok = TrackLevel(from_pyramid[2 * level], from_pyramid[2 * level + 1], to_pyramid[to_step * level],
                                   window_px, from[i] * scale, next, max_count, epsilon * epsilon);
        if (!ok && level == 0) status[i] = 0;
      }
      to[i] = next;
    }
    return;
  }
#endif
  cv::calcOpticalFlowPyrLK(from_pyramid, to_pyramid, from, to, status, cv::noArray(), cv::Size(window_px, window_px),
                           levels, term, cv::OPTFLOW_USE_INITIAL_FLOW);
}

}  // namespace avm
