#include "core/obstacles/near_obstacles.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <tuple>
#include <utility>

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#define AVM_OBSTACLES_X86 1
#endif

#include <Eigen/Eigenvalues>
#include <opencv2/core/hal/intrin.hpp>
#include <opencv2/imgproc.hpp>

#include "core/birdseye/bgr_avx2.h"
#include "core/io/image_input.h"

namespace avm {
namespace {

#if CV_SIMD128
// Universal intrinsics' arithmetic and comparisons: operators up to OpenCV 4.8,
// functions from 4.9 (the operators are gone in later releases).
#if CV_VERSION_MAJOR > 4 || (CV_VERSION_MAJOR == 4 && CV_VERSION_MINOR >= 9)
#define AVM_V_OP(name, fn, op) \
  template <class V>           \
  inline V name(const V& a, const V& b) { return cv::fn(a, b); }
#else
#define AVM_V_OP(name, fn, op) \
  template <class V>           \
  inline V name(const V& a, const V& b) { return a op b; }
#endif
AVM_V_OP(VAdd, v_add, +)  // saturating for 8 and 16 bits
AVM_V_OP(VSub, v_sub, -)  // saturating for 8 and 16 bits
AVM_V_OP(VAnd, v_and, &)
AVM_V_OP(VOr, v_or, |)
AVM_V_OP(VEq, v_eq, ==)
AVM_V_OP(VNe, v_ne, !=)
AVM_V_OP(VLt, v_lt, <)
AVM_V_OP(VLe, v_le, <=)
AVM_V_OP(VGe, v_ge, >=)
#undef AVM_V_OP
#endif

// The layers' marks in a corner's standing and occluding cells (or-ed).
constexpr uint8_t kLocated = 255, kPresenceOnly = 1;

// A camera pixel's bilinear footprint has about this standard deviation [px]
// (the blur of each view: ViewBlur, ExtraBlur).
constexpr double kTapBlurPx = 0.4;
constexpr double kCornerReachM = 0.3;  // the corner box starts this far inside the body's front/rear and sides
constexpr std::array<double, 4> kSmoothSigmas = {0.0, 1.0, 2.0, 3.5};  // extra Gaussian smoothing levels [cells of the ground views]
// A layer's view past the point is softened (NearObstacleOptions::
// soften_past_min_px) with kSoftTaps taps along the blur's direction, of
// equal weight and spaced so that their spread is the blur's, and by at most
// kSoftMaxPx.
constexpr int kSoftTaps = 5;
constexpr double kSoftStep = 0.70710678;  // the taps -2 .. 2 steps out: spread 2 (4 + 1) / 5 = 2 steps squared
constexpr double kSoftMaxPx = 4.0;
constexpr int kSoftStepOne = 4096;  // Layer::SoftPast::step's unit (1/4096 px: kSoftMaxPx's step fits 16 bits)

// Every step-th element of a matrix each way, from the first.
cv::Mat EveryNth(const cv::Mat& m, int step) {
  cv::Mat out((m.rows + step - 1) / step, (m.cols + step - 1) / step, m.type());
  for (int y = 0; y < out.rows; ++y) {
    for (int x = 0; x < out.cols; ++x) std::memcpy(out.ptr(y, x), m.ptr(step * y, step * x), m.elemSize());
  }
  return out;
}

// `r` grown by `by` on every side, clipped to `bounds`.
cv::Rect GrownWithin(const cv::Rect& r, int by, const cv::Rect& bounds) {
  return cv::Rect(r.x - by, r.y - by, r.width + 2 * by, r.height + 2 * by) & bounds;
}

// The vignetting's pairs are taken at every this many cells of a corner's
// search area each way: neighbours say the same.
constexpr int kVignettingStep = 3;

// The cells of `cells` (BEV px of `bev`) inside the footprints (vehicle frame
// [m], convex) scaled by `s` about `about`, 255; empty where none is.
cv::Mat FlatCells(const std::vector<std::vector<Eigen::Vector2d>>& footprints, const BevGeometry& bev,
                  const cv::Rect& cells, const Eigen::Vector2d& about = Eigen::Vector2d::Zero(), double s = 1) {
  cv::Mat mask;
  for (const std::vector<Eigen::Vector2d>& footprint : footprints) {
    std::vector<cv::Point> poly;
    for (const Eigen::Vector2d& g : footprint) {
      const Eigen::Vector2d p = bev.PixelFromVehicle(about + s * (g - about)) - Eigen::Vector2d(cells.x, cells.y);
      poly.emplace_back(cvRound(p.x()), cvRound(p.y()));
    }
    if (poly.size() < 3) continue;
    if (mask.empty()) mask = cv::Mat(cells.size(), CV_8U, cv::Scalar(0));
    cv::fillConvexPoly(mask, poly, cv::Scalar(255));
  }
  return mask;
}

// A projection that landed inside the image (bilinear sampling needs x <= width - 1).
bool InImage(const std::optional<Eigen::Vector2d>& p, const cv::Size& size) {
  return p && p->x() >= 0 && p->y() >= 0 && p->x() <= size.width - 1 && p->y() <= size.height - 1;
}

// The Jacobian of a camera's pixel of the ground at g [px / m], by central
// differences over 1 cm; none where the camera does not see around g.
std::optional<Eigen::Matrix2d> GroundJacobian(const GroundProjector& camera, const Eigen::Vector2d& g) {
  constexpr double d = 0.01;
  Eigen::Matrix2d j;
  for (int i = 0; i < 2; ++i) {
    const Eigen::Vector2d e = Eigen::Vector2d::Unit(i) * d;
    const auto plus = camera.PixelOfGround(g + e), minus = camera.PixelOfGround(g - e);
    if (!plus || !minus) return std::nullopt;
    j.col(i) = (*plus - *minus) / (2 * d);
  }
  return j;
}

// The line blur that makes a camera's view of a ground point as soft as a
// second camera's there, given their Jacobians at it (px / m): along the
// second camera's longest footprint, mapped into the first camera's pixels,
// the standard deviation that footprint has beyond the first camera's own
// (each pixel's bilinear footprint, kTapBlurPx), as a vector
// there [px of the first camera]; zero where the first sees no sharper.
Eigen::Vector2d ExtraBlur(const Eigen::Matrix2d& sharp, const Eigen::Matrix2d& soft) {
  if (!(std::abs(soft.determinant()) > 1e-9)) return Eigen::Vector2d::Zero();
  const Eigen::Matrix2d m = sharp * soft.inverse();  // second camera's px -> first camera's px
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> es(m * m.transpose());
  const double widest = es.eigenvalues()[1];  // (ascending)
  if (!(widest > 1)) return Eigen::Vector2d::Zero();
  return es.eigenvectors().col(1) * (kTapBlurPx * std::sqrt(widest - 1));
}

// The blur of a camera's view at each cell of a lookup [cells]: a camera pixel
// spans 1 / sigma_min(J) cells along its longest direction, J the Jacobian of
// the lookup (camera px per cell); its bilinear footprint has about kTapBlurPx of that as
// standard deviation. Where the 3 x 3 derivative reaches an unseen cell (map
// -1) the Jacobian is meaningless: those cells take the blur of the nearest
// cell whose neighbours are all seen.
cv::Mat ViewBlur(const cv::Mat& map_x, const cv::Mat& map_y) {
  cv::Mat xu, xv, yu, yv;
  cv::Sobel(map_x, xu, CV_32F, 1, 0, 3, 1.0 / 8);
  cv::Sobel(map_x, xv, CV_32F, 0, 1, 3, 1.0 / 8);
  cv::Sobel(map_y, yu, CV_32F, 1, 0, 3, 1.0 / 8);
  cv::Sobel(map_y, yv, CV_32F, 0, 1, 3, 1.0 / 8);
  cv::Mat blur(map_x.size(), CV_32F);
  for (int y = 0; y < blur.rows; ++y) {
    for (int x = 0; x < blur.cols; ++x) {
      const double a = xu.at<float>(y, x), b = xv.at<float>(y, x), c = yu.at<float>(y, x), d = yv.at<float>(y, x);
      // Smallest singular value of [[a, b], [c, d]].
      const double s1 = a * a + b * b + c * c + d * d, det = std::abs(a * d - b * c);
      const double smin = std::sqrt(std::max(0.0, 0.5 * (s1 - std::sqrt(std::max(0.0, s1 * s1 - 4 * det * det)))));
      blur.at<float>(y, x) = static_cast<float>(kTapBlurPx / std::max(smin, 1e-3));
    }
  }
  const cv::Mat seen = map_x >= 0;
  cv::Mat interior;
  cv::erode(seen, interior, cv::Mat(), {-1, -1}, 1, cv::BORDER_CONSTANT, cv::Scalar(0));
  if (cv::countNonZero(interior) == 0) return blur;
  // Each cell's nearest interior cell (the zeros of ~interior, one label each).
  cv::Mat distance, labels;
  cv::distanceTransform(~interior, distance, labels, cv::DIST_L2, cv::DIST_MASK_5, cv::DIST_LABEL_PIXEL);
  double max_label = 0;
  cv::minMaxLoc(labels, nullptr, &max_label);
  std::vector<float> of_label(static_cast<size_t>(max_label) + 1, 0.f);
  for (int y = 0; y < blur.rows; ++y) {
    for (int x = 0; x < blur.cols; ++x) {
      if (interior.at<uint8_t>(y, x)) of_label[labels.at<int>(y, x)] = blur.at<float>(y, x);
    }
  }
  for (int y = 0; y < blur.rows; ++y) {
    for (int x = 0; x < blur.cols; ++x) {
      if (seen.at<uint8_t>(y, x) && !interior.at<uint8_t>(y, x)) blur.at<float>(y, x) = of_label[labels.at<int>(y, x)];
    }
  }
  return blur;
}

// Otsu's threshold of the 8-bit values of `counted` cells, the others zero:
// the zeros of the cells not counted come off the histogram's first bin.
int OtsuThreshold(const cv::Mat& values, int counted) {
  int hist[256] = {0};
  for (int r = 0; r < values.rows; ++r) {
    const uint8_t* v = values.ptr<uint8_t>(r);
    for (int c = 0; c < values.cols; ++c) ++hist[v[c]];
  }
  hist[0] -= static_cast<int>(values.total()) - counted;
  const long n = counted;
  double sum = 0;
  for (int t = 1; t < 256; ++t) sum += static_cast<double>(t) * hist[t];
  if (n == 0) return 255;
  double sum_b = 0, best = -1;
  long w_b = 0;
  int threshold = 0;
  for (int t = 0; t < 256; ++t) {
    w_b += hist[t];
    if (w_b == 0) continue;
    const long w_f = n - w_b;
    if (w_f == 0) break;
    sum_b += static_cast<double>(t) * hist[t];
    const double m_b = sum_b / w_b, m_f = (sum - sum_b) / w_f;
    const double between = static_cast<double>(w_b) * w_f * (m_b - m_f) * (m_b - m_f);
    if (between > best) best = between, threshold = t;
  }
  return threshold;
}

// A long edge from the nearest standing cell of each grid line (row or
// column; +inf where none). It is one when those lines span at least
// `min_lines` and fill at least half of that span; its distance is the
// nearest that holds over `run` consecutive lines (the largest of their
// values, minimised over all such runs), so that a stray cell nearer than the
// object does not decide. NaN otherwise.
double LongEdge(const std::vector<double>& nearest, int min_lines, int run) {
  int first = -1, last = -1, filled = 0;
  for (int i = 0; i < static_cast<int>(nearest.size()); ++i) {
    if (!std::isfinite(nearest[i])) continue;
    if (first < 0) first = i;
    last = i;
    ++filled;
  }
  const int span = last - first + 1;
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  if (first < 0 || span < min_lines || 2 * filled < span) return kNaN;
  double best = std::numeric_limits<double>::infinity();
  for (int i = first; i + run <= last + 1; ++i) {
    double worst = -std::numeric_limits<double>::infinity();
    for (int k = i; k < i + run; ++k) worst = std::max(worst, nearest[k]);  // +inf when a line is empty
    best = std::min(best, worst);
  }
  return std::isfinite(best) ? best : kNaN;
}

#ifdef AVM_OBSTACLES_X86
// The per-cell kernels with AVX2 (raw intrinsics: OpenCV's headers give code
// built for plain x86-64 only the SSE2 form of their universal intrinsics,
// whose 3-channel deinterleave takes some 24 unpacks per 16 cells). Helpers
// are functions, not lambdas: a lambda does not take the target of the
// function it is in.

// Bytes 0-15 at p in the low lane, kGap to kGap + 15 in the high one.
template <int kGap>
__attribute__((target("avx2"), always_inline)) inline __m256i LanesApart(const uint8_t* p) {
  const __m128i lo = _mm_loadu_si128(reinterpret_cast<const __m128i*>(p));
  return _mm256_inserti128_si256(_mm256_castsi128_si256(lo),
                                 _mm_loadu_si128(reinterpret_cast<const __m128i*>(p + kGap)), 1);
}

// In each 128-bit lane, 0xff at bytes kFirst, kFirst + 3, .. (up to 15), 0
// elsewhere: which of three 16-byte runs holds a channel where (Load3x32 and
// Store3x32 blend with them).
template <int kFirst>
__attribute__((target("avx2"), always_inline)) inline __m256i ThirdsFrom() {
  alignas(32) int8_t bytes[32];
  for (int i = 0; i < 32; ++i) bytes[i] = (i % 16) % 3 == kFirst ? -1 : 0;
  return _mm256_load_si256(reinterpret_cast<const __m256i*>(bytes));
}

// 32 cells of three bytes (96 at p) as their three channels, cells 0-15 in the
// low 128-bit lane and 16-31 in the high one: in each lane the blends and
// shuffles of OpenCV's SSE4.1 v_load_deinterleave.
__attribute__((target("avx2"), always_inline)) inline void Load3x32(const uint8_t* p,
                                                                    __m256i c[3]) {
  const __m256i s0 = LanesApart<48>(p), s1 = LanesApart<48>(p + 16), s2 = LanesApart<48>(p + 32);
  // Of a lane's 48 bytes, channel 0 lies at s0's positions 0, 3, .., 15, s1's
  // 2, 5, .., 14 (m0) and s2's 1, 4, .., 13 (m1); channels 1 and 2 likewise, a
  // position on.
  const __m256i m0 = ThirdsFrom<2>(), m1 = ThirdsFrom<1>();
  const __m256i c0 = _mm256_blendv_epi8(_mm256_blendv_epi8(s0, s1, m0), s2, m1);
  const __m256i c1 = _mm256_blendv_epi8(_mm256_blendv_epi8(s1, s2, m0), s0, m1);
  const __m256i c2 = _mm256_blendv_epi8(_mm256_blendv_epi8(s2, s0, m0), s1, m1);
  c[0] = _mm256_shuffle_epi8(
      c0, _mm256_setr_epi8(0, 3, 6, 9, 12, 15, 2, 5, 8, 11, 14, 1, 4, 7, 10, 13, 0, 3, 6, 9, 12, 15,
                           2, 5, 8, 11, 14, 1, 4, 7, 10, 13));
  c[1] = _mm256_shuffle_epi8(
      c1, _mm256_setr_epi8(1, 4, 7, 10, 13, 0, 3, 6, 9, 12, 15, 2, 5, 8, 11, 14, 1, 4, 7, 10, 13, 0,
                           3, 6, 9, 12, 15, 2, 5, 8, 11, 14));
  c[2] = _mm256_shuffle_epi8(
      c2, _mm256_setr_epi8(2, 5, 8, 11, 14, 1, 4, 7, 10, 13, 0, 3, 6, 9, 12, 15, 2, 5, 8, 11, 14, 1,
                           4, 7, 10, 13, 0, 3, 6, 9, 12, 15));
}

// The inverse: three channels of 32 cells (in Load3x32's order) stored as 96
// interleaved bytes at p.
__attribute__((target("avx2"), always_inline)) inline void Store3x32(const __m256i c[3],
                                                                     uint8_t* p) {
  const __m256i a = _mm256_shuffle_epi8(
      c[0], _mm256_setr_epi8(0, 11, 6, 1, 12, 7, 2, 13, 8, 3, 14, 9, 4, 15, 10, 5, 0, 11, 6, 1, 12,
                             7, 2, 13, 8, 3, 14, 9, 4, 15, 10, 5));
  const __m256i b = _mm256_shuffle_epi8(
      c[1], _mm256_setr_epi8(5, 0, 11, 6, 1, 12, 7, 2, 13, 8, 3, 14, 9, 4, 15, 10, 5, 0, 11, 6, 1,
                             12, 7, 2, 13, 8, 3, 14, 9, 4, 15, 10));
  const __m256i d = _mm256_shuffle_epi8(
      c[2], _mm256_setr_epi8(10, 5, 0, 11, 6, 1, 12, 7, 2, 13, 8, 3, 14, 9, 4, 15, 10, 5, 0, 11, 6,
                             1, 12, 7, 2, 13, 8, 3, 14, 9, 4, 15));
  const __m256i m0 = ThirdsFrom<2>(), m1 = ThirdsFrom<1>();
  // Per lane, its 16 cells' bytes 0-15, 16-31 and 32-47.
  const __m256i v0 = _mm256_blendv_epi8(_mm256_blendv_epi8(a, b, m1), d, m0);
  const __m256i v1 = _mm256_blendv_epi8(_mm256_blendv_epi8(b, d, m1), a, m0);
  const __m256i v2 = _mm256_blendv_epi8(_mm256_blendv_epi8(d, a, m1), b, m0);
  _mm256_storeu_si256(reinterpret_cast<__m256i*>(p), _mm256_permute2x128_si256(v0, v1, 0x20));
  _mm256_storeu_si256(reinterpret_cast<__m256i*>(p + 32), _mm256_permute2x128_si256(v2, v0, 0x30));
  _mm256_storeu_si256(reinterpret_cast<__m256i*>(p + 64), _mm256_permute2x128_si256(v1, v2, 0x31));
}

// 32 cells of two bytes (64 at p) as their two channels, in Load3x32's order.
__attribute__((target("avx2"), always_inline)) inline void Load2x32(const uint8_t* p,
                                                                    __m256i c[2]) {
  // Per lane the even bytes, then the odd: of cells 0-7 | 16-23, and 8-15 | 24-31.
  const __m256i split = _mm256_setr_epi8(0, 2, 4, 6, 8, 10, 12, 14, 1, 3, 5, 7, 9, 11, 13, 15, 0, 2,
                                         4, 6, 8, 10, 12, 14, 1, 3, 5, 7, 9, 11, 13, 15);
  const __m256i t0 = _mm256_shuffle_epi8(LanesApart<32>(p), split),
                t1 = _mm256_shuffle_epi8(LanesApart<32>(p + 16), split);
  c[0] = _mm256_unpacklo_epi64(t0, t1);
  c[1] = _mm256_unpackhi_epi64(t0, t1);
}

__attribute__((target("avx2"), always_inline)) inline __m256i Load32(const uint8_t* p) {
  return _mm256_loadu_si256(reinterpret_cast<const __m256i*>(p));
}
__attribute__((target("avx2"), always_inline)) inline void Store32(uint8_t* p, __m256i v) {
  _mm256_storeu_si256(reinterpret_cast<__m256i*>(p), v);
}

// Unsigned byte comparisons, 0xff where true.
__attribute__((target("avx2"), always_inline)) inline __m256i AtMost8(__m256i u, __m256i v) {
  return _mm256_cmpeq_epi8(_mm256_min_epu8(u, v), u);
}
__attribute__((target("avx2"), always_inline)) inline __m256i AtLeast8(__m256i u, __m256i v) {
  return _mm256_cmpeq_epi8(_mm256_max_epu8(u, v), u);
}

// MarkStanding's SSE2 blocks 32 cells at a time (thresholds as bytes, contrast
// at least 1), the same cells; returns how many it did (as CellDifferencesAvx2)
// and or-s into *any whether some cell hides the ground.
__attribute__((target("avx2"))) int MarkStandingAvx2(const uint8_t* diffs, const uint8_t* lo,
                                                     const uint8_t* hi, const uint8_t* valid,
                                                     const uint8_t* on_flat, int n, uint8_t agree,
                                                     uint8_t contrast, uint8_t structure,
                                                     uint8_t* out, uint8_t* best_agree,
                                                     uint8_t* occluding, uint8_t mark, bool* any) {
  const __m256i a = _mm256_set1_epi8(static_cast<char>(agree)),
                c = _mm256_set1_epi8(static_cast<char>(contrast));
  const __m256i s = _mm256_set1_epi8(static_cast<char>(structure)),
                m = _mm256_set1_epi8(static_cast<char>(mark));
  const __m256i zero = _mm256_setzero_si256();
  if (n < 32) return 0;
  __m256i some = zero;
  for (int x = 0;; x += 32) {
    // The last block ends at the run's end, over cells the one before did:
    // they are or-ed and min-ed again with the same values (no output is an input).
    x = std::min(x, n - 32);
    __m256i d[3], l[2], h[2];
    Load3x32(diffs + 3 * x, d);
    Load2x32(lo + 2 * x, l);
    Load2x32(hi + 2 * x, h);
    // valid, d_ab <= agree, min(d_a, d_b) - d_ab >= contrast (saturated at 0)
    __m256i hides = _mm256_andnot_si256(
        _mm256_cmpeq_epi8(Load32(valid + x), zero),
        _mm256_and_si256(AtMost8(d[0], a),
                         AtLeast8(_mm256_subs_epu8(_mm256_min_epu8(d[1], d[2]), d[0]), c)));
    if (on_flat) hides = _mm256_and_si256(hides, _mm256_cmpeq_epi8(Load32(on_flat + x), zero));
    const __m256i range =
        _mm256_min_epu8(_mm256_subs_epu8(h[0], l[0]), _mm256_subs_epu8(h[1], l[1]));
    const __m256i keep = _mm256_and_si256(hides, AtLeast8(range, s));
    Store32(out + x, _mm256_or_si256(Load32(out + x), _mm256_and_si256(keep, m)));
    if (occluding) {
      Store32(occluding + x, _mm256_or_si256(Load32(occluding + x), _mm256_and_si256(hides, m)));
    }
    if (best_agree) {
      Store32(best_agree + x,
              _mm256_min_epu8(Load32(best_agree + x),
                              _mm256_or_si256(d[0], _mm256_cmpeq_epi8(keep, zero))));
    }
    some = _mm256_or_si256(some, hides);
    if (x + 32 == n) break;
  }
  if (!_mm256_testz_si256(some, some)) *any = true;
  return n;
}

__attribute__((target("avx2"), always_inline)) inline __m256i AbsDiff8(__m256i u, __m256i v) {
  return _mm256_or_si256(_mm256_subs_epu8(u, v), _mm256_subs_epu8(v, u));
}

// round((c0 + c1 + c2) / 3) per byte, as CellDifferences' SSE2 form (the sums
// widened within each lane and packed back in order).
__attribute__((target("avx2"), always_inline)) inline __m256i Third8(__m256i c0, __m256i c1,
                                                                     __m256i c2) {
  const __m256i zero = _mm256_setzero_si256(), one = _mm256_set1_epi16(1),
                k = _mm256_set1_epi16(21846);
  const __m256i lo = _mm256_add_epi16(
      _mm256_add_epi16(_mm256_unpacklo_epi8(c0, zero), _mm256_unpacklo_epi8(c1, zero)),
      _mm256_unpacklo_epi8(c2, zero));
  const __m256i hi = _mm256_add_epi16(
      _mm256_add_epi16(_mm256_unpackhi_epi8(c0, zero), _mm256_unpackhi_epi8(c1, zero)),
      _mm256_unpackhi_epi8(c2, zero));
  return _mm256_packus_epi16(_mm256_mulhi_epu16(_mm256_add_epi16(lo, one), k),
                             _mm256_mulhi_epu16(_mm256_add_epi16(hi, one), k));
}

// CellDifferences 32 cells at a time, the same integers; returns how many
// cells it did (all of a run of 32 or more, the last block overlapping the one
// before; none of a shorter run: left to the caller). Session 38: 3 times as
// fast as the SSE2 form below, which took 10 % of a frame.
__attribute__((target("avx2"))) int CellDifferencesAvx2(const uint8_t* a, const uint8_t* b,
                                                        const uint8_t* qa, const uint8_t* qb, int n,
                                                        uint8_t* diffs, uint8_t* greys) {
  if (n < 32) return 0;
  for (int x = 0;; x += 32) {
    x = std::min(x, n - 32);  // the last block ends at the run's end, over cells the one before did
    __m256i va[3], vb[3], vp[3], vq[3];
    Load3x32(a + 3 * x, va);
    Load3x32(b + 3 * x, vb);
    Load3x32(qa + 3 * x, vp);
    Load3x32(qb + 3 * x, vq);
    const __m256i d[3] = {
        Third8(AbsDiff8(va[0], vb[0]), AbsDiff8(va[1], vb[1]), AbsDiff8(va[2], vb[2])),
        Third8(AbsDiff8(va[0], vp[0]), AbsDiff8(va[1], vp[1]), AbsDiff8(va[2], vp[2])),
        Third8(AbsDiff8(vb[0], vq[0]), AbsDiff8(vb[1], vq[1]), AbsDiff8(vb[2], vq[2]))};
    Store3x32(d, diffs + 3 * x);
    const __m256i g_a = Third8(va[0], va[1], va[2]), g_b = Third8(vb[0], vb[1], vb[2]);
    // Interleaved within the lanes (cells 0-7 | 16-23 and 8-15 | 24-31), then in order.
    const __m256i lo = _mm256_unpacklo_epi8(g_a, g_b), hi = _mm256_unpackhi_epi8(g_a, g_b);
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(greys + 2 * x),
                        _mm256_permute2x128_si256(lo, hi, 0x20));
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(greys + 2 * x + 32),
                        _mm256_permute2x128_si256(lo, hi, 0x31));
    if (x + 32 == n) break;
  }
  return n;
}
#endif

}  // namespace

void CellDifferences(const uint8_t* a, const uint8_t* b, const uint8_t* qa, const uint8_t* qb, int n, uint8_t* diffs,
                     uint8_t* greys) {
  // round(s / 3) = floor((s + 1) / 3) = ((s + 1) * 43691) >> 17 for s <= 765.
  auto third = [](uint32_t s) { return static_cast<uint8_t>(((s + 1) * 43691u) >> 17); };
  auto ad = [](int u, int v) { return static_cast<uint32_t>(u > v ? u - v : v - u); };
  int x = 0;
#ifdef AVM_OBSTACLES_X86
  if (BilinearTaps::UsesVectorPath()) x = CellDifferencesAvx2(a, b, qa, qb, n, diffs, greys);
#endif
#if CV_SIMD128
  // 16 cells at a time, the same integers: floor((s + 1) / 3) is also
  // ((s + 1) * 21846) >> 16 for s <= 765 (the excess, under 766 / 98304, never
  // reaches the next integer).
  const cv::v_uint16x8 one = cv::v_setall_u16(1), k = cv::v_setall_u16(21846);
  auto third16 = [&](const cv::v_uint16x8& lo, const cv::v_uint16x8& hi) {
    return cv::v_pack(cv::v_mul_hi(VAdd(lo, one), k), cv::v_mul_hi(VAdd(hi, one), k));
  };
  // The three channels' sum of c0 + c1 + c2 (bytes), widened.
  auto sum3 = [](const cv::v_uint8x16& c0, const cv::v_uint8x16& c1, const cv::v_uint8x16& c2, cv::v_uint16x8& lo,
                 cv::v_uint16x8& hi) {
    cv::v_uint16x8 l0, h0, l1, h1, l2, h2;
    cv::v_expand(c0, l0, h0);
    cv::v_expand(c1, l1, h1);
    cv::v_expand(c2, l2, h2);
    lo = VAdd(VAdd(l0, l1), l2);
    hi = VAdd(VAdd(h0, h1), h2);
  };
  for (; x + 16 <= n; x += 16) {
    cv::v_uint8x16 a0, a1, a2, b0, b1, b2, p0, p1, p2, q0, q1, q2;
    cv::v_load_deinterleave(a + 3 * x, a0, a1, a2);
    cv::v_load_deinterleave(b + 3 * x, b0, b1, b2);
    cv::v_load_deinterleave(qa + 3 * x, p0, p1, p2);
    cv::v_load_deinterleave(qb + 3 * x, q0, q1, q2);
    cv::v_uint16x8 lo, hi;
    sum3(cv::v_absdiff(a0, b0), cv::v_absdiff(a1, b1), cv::v_absdiff(a2, b2), lo, hi);
    const cv::v_uint8x16 d_ab = third16(lo, hi);
    sum3(cv::v_absdiff(a0, p0), cv::v_absdiff(a1, p1), cv::v_absdiff(a2, p2), lo, hi);
    const cv::v_uint8x16 d_a = third16(lo, hi);
    sum3(cv::v_absdiff(b0, q0), cv::v_absdiff(b1, q1), cv::v_absdiff(b2, q2), lo, hi);
    cv::v_store_interleave(diffs + 3 * x, d_ab, d_a, third16(lo, hi));
    sum3(a0, a1, a2, lo, hi);
    const cv::v_uint8x16 g_a = third16(lo, hi);
    sum3(b0, b1, b2, lo, hi);
    cv::v_store_interleave(greys + 2 * x, g_a, third16(lo, hi));
  }
#endif
  for (; x < n; ++x) {
    const uint8_t *pa = a + 3 * x, *pb = b + 3 * x, *pqa = qa + 3 * x, *pqb = qb + 3 * x;
    diffs[3 * x] = third(ad(pa[0], pb[0]) + ad(pa[1], pb[1]) + ad(pa[2], pb[2]));
    diffs[3 * x + 1] = third(ad(pa[0], pqa[0]) + ad(pa[1], pqa[1]) + ad(pa[2], pqa[2]));
    diffs[3 * x + 2] = third(ad(pb[0], pqb[0]) + ad(pb[1], pqb[1]) + ad(pb[2], pqb[2]));
    greys[2 * x] = third(uint32_t{pa[0]} + pa[1] + pa[2]);
    greys[2 * x + 1] = third(uint32_t{pb[0]} + pb[1] + pb[2]);
  }
}

bool MarkStanding(const uint8_t* diffs, const uint8_t* lo, const uint8_t* hi, const uint8_t* valid, const uint8_t* on_flat,
                  int n, int agree, int contrast, int structure, uint8_t* out, uint8_t* best_agree, uint8_t* occluding,
                  uint8_t mark) {
  int x = 0;
  bool any = false;
#if CV_SIMD128
  // 16 cells at a time where the thresholds fit the bytes' saturating
  // arithmetic (min(d_a, d_b) - d_ab >= contrast, saturated at 0, needs contrast >= 1),
  // 32 first with AVX2.
  if (agree <= 255 && contrast >= 1 && contrast <= 255 && structure <= 255) {
#ifdef AVM_OBSTACLES_X86
    if (BilinearTaps::UsesVectorPath()) {
      x = MarkStandingAvx2(diffs, lo, hi, valid, on_flat, n, static_cast<uint8_t>(agree),
                           static_cast<uint8_t>(contrast), static_cast<uint8_t>(structure), out,
                           best_agree, occluding, mark, &any);
    }
#endif
    const cv::v_uint8x16 a = cv::v_setall_u8(static_cast<uint8_t>(agree));
    const cv::v_uint8x16 c = cv::v_setall_u8(static_cast<uint8_t>(contrast));
    const cv::v_uint8x16 s = cv::v_setall_u8(static_cast<uint8_t>(structure));
    const cv::v_uint8x16 zero = cv::v_setzero_u8(), m = cv::v_setall_u8(mark);
    cv::v_uint8x16 some = zero;  // or of the hiding cells
    for (; x + 16 <= n; x += 16) {
      cv::v_uint8x16 d_ab, d_a, d_b, l0, l1, h0, h1;
      cv::v_load_deinterleave(diffs + 3 * x, d_ab, d_a, d_b);
      cv::v_load_deinterleave(lo + 2 * x, l0, l1);
      cv::v_load_deinterleave(hi + 2 * x, h0, h1);
      cv::v_uint8x16 hides = VAnd(VAnd(VNe(cv::v_load(valid + x), zero), VLe(d_ab, a)), VGe(VSub(cv::v_min(d_a, d_b), d_ab), c));
      if (on_flat) hides = VAnd(hides, VEq(cv::v_load(on_flat + x), zero));
      const cv::v_uint8x16 keep = VAnd(hides, VGe(cv::v_min(VSub(h0, l0), VSub(h1, l1)), s));
      cv::v_store(out + x, VOr(cv::v_load(out + x), VAnd(keep, m)));
      if (occluding) cv::v_store(occluding + x, VOr(cv::v_load(occluding + x), VAnd(hides, m)));
      // (keep ? d_ab : 255: the cells that do not stand leave the value as it is)
      if (best_agree) cv::v_store(best_agree + x, cv::v_min(cv::v_load(best_agree + x), VOr(d_ab, VEq(keep, zero))));
      some = VOr(some, hides);
    }
    any = any || cv::v_check_any(cv::v_reinterpret_as_s8(some));
  }
#endif
  for (; x < n; ++x) {
    const int d_ab = diffs[3 * x], d_a = diffs[3 * x + 1], d_b = diffs[3 * x + 2];
    const int texture = std::min(hi[2 * x] - lo[2 * x], hi[2 * x + 1] - lo[2 * x + 1]);
    if (!valid[x] || (on_flat && on_flat[x]) || d_ab > agree || std::min(d_a, d_b) - d_ab < contrast) continue;
    any = true;
    if (occluding) occluding[x] |= mark;
    if (texture >= structure) {
      out[x] |= mark;
      if (best_agree) best_agree[x] = static_cast<uint8_t>(std::min<int>(best_agree[x], d_ab));
    }
  }
  return any;
}

namespace {

// The neighbours of index i in 0 .. n - 1 under BORDER_REFLECT_101: -1 is 1,
// n is n - 2, and a single index is its own neighbour.
inline std::pair<int, int> Reflect101Neighbours(int i, int n) {
  return {i > 0 ? i - 1 : std::min(1, n - 1), i + 1 < n ? i + 1 : std::max(n - 2, 0)};
}

}  // namespace

namespace {
// Entries before and after a row in the 3 x 3 filters' row buffers (at least
// the 4 channels the box filter takes).
constexpr int kRowPad = 8;
#ifdef AVM_OBSTACLES_X86
// The 3 x 3 filters' rows with AVX2 (session 38: the compiler's own vectors of
// the loops below took 10 % of a frame), the same bytes. Each takes a row's n
// bytes (cn channels, n >= 32) and a buffer of n + 2 kRowPad entries (two
// for min and max); blocks end at the row's end, over bytes the block before
// did (no output is an input).

// The box filter's row (BORDER_REFLECT_101 across, the caller reflects the
// rows; n >= 2 cn): the column sums of r0, r1, r2, then each sum with its
// neighbours at -cn and +cn, over 9, rounded as BoxFilter3x3.
__attribute__((target("avx2"))) void BoxRowAvx2(const uint8_t* r0, const uint8_t* r1,
                                                const uint8_t* r2, int n, int cn, uint16_t* buffer,
                                                uint8_t* out) {
  uint16_t* v = buffer + kRowPad;
  for (int i = 0;; i += 16) {
    i = std::min(i, n - 16);
    const __m256i s = _mm256_add_epi16(
        _mm256_add_epi16(
            _mm256_cvtepu8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(r0 + i))),
            _mm256_cvtepu8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(r1 + i)))),
        _mm256_cvtepu8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(r2 + i))));
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(v + i), s);
    if (i + 16 == n) break;
  }
  for (int c = 0; c < cn; ++c) {  // column -1 is column 1, column n / cn is n / cn - 2
    v[c - cn] = v[c + cn];
    v[n + c] = v[n - 2 * cn + c];
  }
  const __m256i four = _mm256_set1_epi16(4), ninth = _mm256_set1_epi16(7282);
  for (int i = 0;; i += 16) {
    i = std::min(i, n - 16);
    const __m256i s = _mm256_add_epi16(
        _mm256_add_epi16(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(v + i - cn)),
                         _mm256_loadu_si256(reinterpret_cast<const __m256i*>(v + i))),
        _mm256_add_epi16(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(v + i + cn)), four));
    // (s + 4) / 9 as ((s + 4) 7282) >> 16; packed within the lanes, then the
    // two lanes' low halves together.
    const __m256i mean = _mm256_mulhi_epu16(s, ninth);
    const __m256i bytes = _mm256_permute4x64_epi64(_mm256_packus_epi16(mean, mean), 0x08);
    _mm_storeu_si128(reinterpret_cast<__m128i*>(out + i), _mm256_castsi256_si128(bytes));
    if (i + 16 == n) break;
  }
}

// Of the 32 bytes at each of p, q and r, the least per byte (kMax: the greatest).
template <bool kMax>
__attribute__((target("avx2"), always_inline)) inline __m256i Extreme3(const uint8_t* p,
                                                                       const uint8_t* q,
                                                                       const uint8_t* r) {
  const __m256i a = Load32(p), b = Load32(q), c = Load32(r);
  return kMax ? _mm256_max_epu8(_mm256_max_epu8(a, b), c)
              : _mm256_min_epu8(_mm256_min_epu8(a, b), c);
}

// The erosion's and dilation's row (cells outside take no part: the edge
// cells stand in for them); lo or hi may be null.
__attribute__((target("avx2"))) void MinMaxRowAvx2(const uint8_t* r0, const uint8_t* r1,
                                                   const uint8_t* r2, int n, int cn,
                                                   uint8_t* buffer, uint8_t* lo, uint8_t* hi) {
  uint8_t* vmin = buffer + kRowPad;
  uint8_t* vmax = vmin + n + 2 * kRowPad;
  for (int i = 0;; i += 32) {
    i = std::min(i, n - 32);
    const __m256i a = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(r0 + i));
    const __m256i b = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(r1 + i));
    const __m256i c = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(r2 + i));
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(vmin + i),
                        _mm256_min_epu8(_mm256_min_epu8(a, b), c));
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(vmax + i),
                        _mm256_max_epu8(_mm256_max_epu8(a, b), c));
    if (i + 32 == n) break;
  }
  for (int c = 0; c < cn; ++c) {
    vmin[c - cn] = vmin[c], vmin[n + c] = vmin[n - cn + c];
    vmax[c - cn] = vmax[c], vmax[n + c] = vmax[n - cn + c];
  }
  for (int i = 0;; i += 32) {
    i = std::min(i, n - 32);
    if (lo) Store32(lo + i, Extreme3<false>(vmin + i - cn, vmin + i, vmin + i + cn));
    if (hi) Store32(hi + i, Extreme3<true>(vmax + i - cn, vmax + i, vmax + i + cn));
    if (i + 32 == n) break;
  }
}
#endif
}  // namespace

void BoxFilter3x3(const cv::Mat& src, cv::Mat& dst) {
  CV_Assert(src.depth() == CV_8U && src.channels() <= 4 && (src.empty() || src.data != dst.data));
  dst.create(src.size(), src.type());
  const int rows = src.rows, cn = src.channels(), n = src.cols * cn;
  if (rows == 0 || n == 0) return;
  // Each byte's sum over the three rows (padded for BoxRowAvx2).
  std::vector<uint16_t> column(static_cast<size_t>(n) + 2 * kRowPad);
  uint16_t* vs = column.data();
#ifdef AVM_OBSTACLES_X86
  const bool vector = BilinearTaps::UsesVectorPath() && n >= 32 && src.cols >= 2;
#endif
  for (int y = 0; y < rows; ++y) {
    const auto [up, down] = Reflect101Neighbours(y, rows);
    const uint8_t *r0 = src.ptr<uint8_t>(up), *r1 = src.ptr<uint8_t>(y), *r2 = src.ptr<uint8_t>(down);
#ifdef AVM_OBSTACLES_X86
    if (vector) {
      BoxRowAvx2(r0, r1, r2, n, cn, vs, dst.ptr<uint8_t>(y));
      continue;
    }
#endif
    for (int i = 0; i < n; ++i) vs[i] = static_cast<uint16_t>(r0[i] + r1[i] + r2[i]);
    uint8_t* out = dst.ptr<uint8_t>(y);
    // A sum of nine bytes over 9, rounded (never half way): (s + 4) / 9, which
    // for s <= 2295 is ((s + 4) * 7282) >> 16 (a 16-bit multiply-high).
    auto mean = [](unsigned s) { return static_cast<uint8_t>(((s + 4) * 7282u) >> 16); };
    if (n == cn) {  // one column, its own neighbour on both sides
      for (int c = 0; c < cn; ++c) out[c] = mean(3u * vs[c]);
      continue;
    }
    for (int c = 0; c < cn; ++c) out[c] = mean(2u * vs[cn + c] + vs[c]);
    for (int i = cn; i < n - cn; ++i) {
      const uint16_t s = static_cast<uint16_t>(vs[i - cn] + vs[i] + vs[i + cn] + 4);
      out[i] = static_cast<uint8_t>((uint32_t{s} * 7282u) >> 16);
    }
    for (int i = n - cn; i < n; ++i) out[i] = mean(2u * vs[i - cn] + vs[i]);
  }
}

void Gauss3x3(const cv::Mat& src, cv::Mat& dst) {
  CV_Assert(src.type() == CV_8UC1 && (src.empty() || src.data != dst.data));
  dst.create(src.size(), src.type());
  const int rows = src.rows, n = src.cols;
  if (rows == 0 || n == 0) return;
  std::vector<uint16_t> column(static_cast<size_t>(n));  // r0 + 2 r1 + r2 per column
  uint16_t* vs = column.data();
  for (int y = 0; y < rows; ++y) {
    const auto [up, down] = Reflect101Neighbours(y, rows);
    const uint8_t *r0 = src.ptr<uint8_t>(up), *r1 = src.ptr<uint8_t>(y), *r2 = src.ptr<uint8_t>(down);
    for (int i = 0; i < n; ++i) vs[i] = static_cast<uint16_t>(r0[i] + 2 * r1[i] + r2[i]);
    uint8_t* out = dst.ptr<uint8_t>(y);
    if (n == 1) {
      out[0] = static_cast<uint8_t>((4u * vs[0] + 8) >> 4);
      continue;
    }
    out[0] = static_cast<uint8_t>((2u * vs[1] + 2u * vs[0] + 8) >> 4);
    for (int i = 1; i < n - 1; ++i) out[i] = static_cast<uint8_t>((vs[i - 1] + 2 * vs[i] + vs[i + 1] + 8) >> 4);
    out[n - 1] = static_cast<uint8_t>((2u * vs[n - 2] + 2u * vs[n - 1] + 8) >> 4);
  }
}

void MinMax3x3(const cv::Mat& src, cv::Mat* lo, cv::Mat* hi) {
  CV_Assert(src.depth() == CV_8U &&
            (src.empty() || ((!lo || lo->data != src.data) && (!hi || hi->data != src.data))));
  if (lo) lo->create(src.size(), src.type());
  if (hi) hi->create(src.size(), src.type());
  const int rows = src.rows, cn = src.channels(), n = src.cols * cn;
  if (rows == 0 || n == 0) return;
  // Each byte's min and max over the rows in reach.
  std::vector<uint8_t> column(2 * (static_cast<size_t>(n) + 2 * kRowPad));
  uint8_t *vmin = column.data(), *vmax = vmin + n;
#ifdef AVM_OBSTACLES_X86
  const bool vector = BilinearTaps::UsesVectorPath() && n >= 32 && cn <= kRowPad;
#endif
  for (int y = 0; y < rows; ++y) {
    // Outside the image no cell takes part: the row itself stands in.
    const uint8_t *r0 = src.ptr<uint8_t>(y > 0 ? y - 1 : y), *r1 = src.ptr<uint8_t>(y),
                  *r2 = src.ptr<uint8_t>(y + 1 < rows ? y + 1 : y);
#ifdef AVM_OBSTACLES_X86
    if (vector) {
      MinMaxRowAvx2(r0, r1, r2, n, cn, column.data(), lo ? lo->ptr<uint8_t>(y) : nullptr,
                    hi ? hi->ptr<uint8_t>(y) : nullptr);
      continue;
    }
#endif
    for (int i = 0; i < n; ++i) {
      vmin[i] = std::min(std::min(r0[i], r1[i]), r2[i]);
      vmax[i] = std::max(std::max(r0[i], r1[i]), r2[i]);
    }
    auto across = [&](const uint8_t* v, uint8_t* out, auto pick) {
      if (n == cn) {
        std::memcpy(out, v, static_cast<size_t>(n));
        return;
      }
      for (int c = 0; c < cn; ++c) out[c] = pick(v[c], v[cn + c]);
      for (int i = cn; i < n - cn; ++i) out[i] = pick(pick(v[i - cn], v[i]), v[i + cn]);
      for (int i = n - cn; i < n; ++i) out[i] = pick(v[i - cn], v[i]);
    };
    if (lo) across(vmin, lo->ptr<uint8_t>(y), [](uint8_t a, uint8_t b) { return std::min(a, b); });
    if (hi) across(vmax, hi->ptr<uint8_t>(y), [](uint8_t a, uint8_t b) { return std::max(a, b); });
  }
}

void Open2x2(const cv::Mat& src, cv::Mat& dst) {
  CV_Assert(src.type() == CV_8UC1 && (src.empty() || dst.data != src.data));
  dst.create(src.size(), src.type());
  const int rows = src.rows, cols = src.cols;
  if (rows == 0 || cols == 0) return;
  // The erosion's rows, two at a time: each window of rows y, y + 1 and
  // columns x, x + 1 (the last row and column alone at the far edges).
  std::vector<uint8_t> buffer(2 * static_cast<size_t>(cols));
  uint8_t *above = buffer.data(), *here = above + cols;
  auto erode_row = [&](int y, uint8_t* out) {
    const uint8_t *r0 = src.ptr<uint8_t>(y), *r1 = src.ptr<uint8_t>(std::min(y + 1, rows - 1));
    for (int x = 0; x + 1 < cols; ++x) out[x] = std::min(std::min(r0[x], r0[x + 1]), std::min(r1[x], r1[x + 1]));
    out[cols - 1] = std::min(r0[cols - 1], r1[cols - 1]);
  };
  for (int y = 0; y < rows; ++y) {
    erode_row(y, here);
    // The dilation: the windows whose corner is at rows y - 1, y and columns
    // x - 1, x (the first row and column alone at the near edges).
    const uint8_t* up = y > 0 ? above : here;
    uint8_t* out = dst.ptr<uint8_t>(y);
    out[0] = std::max(up[0], here[0]);
    for (int x = 1; x < cols; ++x) out[x] = std::max(std::max(up[x - 1], up[x]), std::max(here[x - 1], here[x]));
    std::swap(above, here);
  }
}

void ShiftTolerantDifference(const cv::Mat& z0, const cv::Mat& lo0, const cv::Mat& hi0, const cv::Mat& z1,
                             const cv::Mat& lo1, const cv::Mat& hi1, const cv::Mat& mask, cv::Mat& dst) {
  for (const cv::Mat* m : {&lo0, &hi0, &z1, &lo1, &hi1, &mask}) {
    CV_Assert(m->type() == CV_8UC1 && m->size() == z0.size());
  }
  CV_Assert(z0.type() == CV_8UC1);
  dst.create(z0.size(), CV_8UC1);
  auto below = [](uint8_t a, uint8_t b) { return static_cast<uint8_t>(a > b ? a - b : 0); };  // a - b, saturated
  for (int y = 0; y < z0.rows; ++y) {
    const uint8_t *a = z0.ptr<uint8_t>(y), *la = lo0.ptr<uint8_t>(y), *ha = hi0.ptr<uint8_t>(y);
    const uint8_t *b = z1.ptr<uint8_t>(y), *lb = lo1.ptr<uint8_t>(y), *hb = hi1.ptr<uint8_t>(y);
    const uint8_t* m = mask.ptr<uint8_t>(y);
    uint8_t* out = dst.ptr<uint8_t>(y);
    int x = 0;
#if CV_SIMD128
    for (; x + 16 <= z0.cols; x += 16) {  // (VSub saturates)
      const cv::v_uint8x16 va = cv::v_load(a + x), vb = cv::v_load(b + x);
      const cv::v_uint8x16 v01 = cv::v_max(VSub(va, cv::v_load(hb + x)), VSub(cv::v_load(lb + x), va));
      const cv::v_uint8x16 v10 = cv::v_max(VSub(vb, cv::v_load(ha + x)), VSub(cv::v_load(la + x), vb));
      cv::v_store(out + x, VAnd(cv::v_min(v01, v10), cv::v_load(m + x)));
    }
#endif
    for (; x < z0.cols; ++x) {
      const uint8_t d01 = std::max(below(a[x], hb[x]), below(lb[x], a[x]));
      const uint8_t d10 = std::max(below(b[x], ha[x]), below(la[x], b[x]));
      out[x] = static_cast<uint8_t>(std::min(d01, d10) & m[x]);
    }
  }
}

namespace {

template <bool kMasked>
inline void GainedGreyLoop(const uint8_t* bgr, int n, const float m[3], uint8_t* grey, const uint8_t* mask,
                           int64_t& sum, int64_t& sum_sq) {
  const float m0 = m[0], m1 = m[1], m2 = m[2];
  int64_t s = 0, q = 0;
  for (int k = 0; k < n; ++k) {
    const float b = bgr[3 * k], g = bgr[3 * k + 1], r = bgr[3 * k + 2];
    const float v = std::fma(m2, r, std::fma(m0, b, m1 * g));
    // Round half to even and saturate, as saturate_cast<uchar> does.
    const int i = static_cast<int>(std::nearbyint(std::min(std::max(v, 0.f), 255.f)));
    grey[k] = static_cast<uint8_t>(i);
    if constexpr (kMasked) {
      const int w = mask[k] ? i : 0;
      s += w;
      q += w * w;
    }
  }
  sum += s;
  sum_sq += q;
}

#ifdef AVM_OBSTACLES_X86
// The 32-bit lanes into the 64-bit sums, and the lanes cleared (a lane gains
// at most 255 and 65025 an iteration: 16384 of them fit).
__attribute__((target("avx2"))) inline void FlushSums(__m256i& s, __m256i& q, int64_t& sum, int64_t& sum_sq) {
  alignas(32) int32_t ls[8], lq[8];
  _mm256_store_si256(reinterpret_cast<__m256i*>(ls), s);
  _mm256_store_si256(reinterpret_cast<__m256i*>(lq), q);
  for (int i = 0; i < 8; ++i) sum += ls[i], sum_sq += lq[i];
  s = q = _mm256_setzero_si256();
}

// Eight pixels at a time: the channels as floats (Bgr8ToFloats), the same two
// fused multiply-adds, rounded to nearest even (cvtps) and saturated by the
// packs, as the scalar loop does.
__attribute__((target("avx2,fma"))) void GainedGreyFma(const uint8_t* bgr, int n, const float m[3], uint8_t* grey,
                                                       const uint8_t* mask, int64_t& sum, int64_t& sum_sq) {
  const __m256 m0 = _mm256_set1_ps(m[0]), m1 = _mm256_set1_ps(m[1]), m2 = _mm256_set1_ps(m[2]);
  __m256i s = _mm256_setzero_si256(), q = _mm256_setzero_si256();
  int k = 0, blocks = 0;
  for (; k + 8 <= n; k += 8) {
    __m256 c[3];  // B, G, R
    Bgr8ToFloats(bgr + 3 * k, c);
    const __m256 v = _mm256_fmadd_ps(m2, c[2], _mm256_fmadd_ps(m0, c[0], _mm256_mul_ps(m1, c[1])));
    const __m256i i32 = _mm256_cvtps_epi32(v);
    const __m128i i16 = _mm_packs_epi32(_mm256_castsi256_si128(i32), _mm256_extracti128_si256(i32, 1));
    const __m128i u8 = _mm_packus_epi16(i16, i16);
    _mm_storel_epi64(reinterpret_cast<__m128i*>(grey + k), u8);
    if (mask) {
      const __m128i on = _mm_cmpeq_epi8(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(mask + k)), _mm_setzero_si128());
      const __m256i w = _mm256_cvtepu8_epi32(_mm_andnot_si128(on, u8));
      s = _mm256_add_epi32(s, w);
      q = _mm256_add_epi32(q, _mm256_mullo_epi32(w, w));
      if (++blocks == 16384) FlushSums(s, q, sum, sum_sq), blocks = 0;
    }
  }
  FlushSums(s, q, sum, sum_sq);
  if (mask) {
    GainedGreyLoop<true>(bgr + 3 * k, n - k, m, grey + k, mask + k, sum, sum_sq);
  } else {
    GainedGreyLoop<false>(bgr + 3 * k, n - k, m, grey + k, mask, sum, sum_sq);
  }
}
#endif

}  // namespace

void GainedGrey(const uint8_t* bgr, int n, const float m[3], uint8_t* grey, const uint8_t* mask, int64_t& sum,
                int64_t& sum_sq) {
#ifdef AVM_OBSTACLES_X86
  static const bool fma = __builtin_cpu_supports("fma");
  if (fma && BilinearTaps::UsesVectorPath()) return GainedGreyFma(bgr, n, m, grey, mask, sum, sum_sq);
#endif
  if (mask) {
    GainedGreyLoop<true>(bgr, n, m, grey, mask, sum, sum_sq);
  } else {
    GainedGreyLoop<false>(bgr, n, m, grey, mask, sum, sum_sq);
  }
}

namespace {
void ScaleBytesLoop(uint8_t* bytes, const uint16_t* factor, int n) {
  for (int i = 0; i < n; ++i) {
    const uint32_t v = (bytes[i] * static_cast<uint32_t>(factor[i]) + 128) >> 8;
    bytes[i] = static_cast<uint8_t>(v > 255 ? 255 : v);
  }
}

#ifdef AVM_OBSTACLES_X86
// 16 bytes a step: (b * 2^7) * f with rounding >> 15 (pmulhrsw) is (b f + 128) >> 8.
__attribute__((target("avx2"))) void ScaleBytesAvx2(uint8_t* bytes, const uint16_t* factor, int n) {
  int i = 0;
  for (; i + 16 <= n; i += 16) {
    const __m256i b = _mm256_slli_epi16(_mm256_cvtepu8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(bytes + i))), 7);
    const __m256i f = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(factor + i));
    const __m256i v = _mm256_mulhrs_epi16(b, f);
    const __m128i packed = _mm_packus_epi16(_mm256_castsi256_si128(v), _mm256_extracti128_si256(v, 1));
    _mm_storeu_si128(reinterpret_cast<__m128i*>(bytes + i), packed);
  }
  ScaleBytesLoop(bytes + i, factor + i, n - i);
}
#endif
}  // namespace

void ScaleBytes(uint8_t* bytes, const uint16_t* factor, int n) {
#ifdef AVM_OBSTACLES_X86
  if (BilinearTaps::UsesVectorPath()) return ScaleBytesAvx2(bytes, factor, n);
#endif
  ScaleBytesLoop(bytes, factor, n);
}

namespace {
// BT.601 luma weights times a camera's gains per channel (B, G, R), in the
// form GainedGrey takes them.
std::array<float, 3> LumaWeights(const cv::Vec3d& g) {
  return {static_cast<float>(0.114 * g[0]), static_cast<float>(0.587 * g[1]), static_cast<float>(0.299 * g[2])};
}
// A view whose greys spread less than this is flat: a dead camera's or plain
// ground (Process tells them apart) [grey levels].
constexpr double kFlatViewSd = 1.5;
// The standard deviation of n greys from their sum and sum of squares (as
// cv::meanStdDev forms it).
double GreySd(int64_t sum, int64_t sum_sq, int64_t n) {
  const double scale = 1.0 / std::max<int64_t>(1, n), mean = sum * scale;
  return std::sqrt(std::max(0.0, sum_sq * scale - mean * mean));
}
// ln of each grey level (0 for 0).
const std::array<float, 256>& LogGreys() {
  static const std::array<float, 256> table = [] {
    std::array<float, 256> l{};
    for (int i = 1; i < 256; ++i) l[i] = static_cast<float>(std::log(i));
    return l;
  }();
  return table;
}
constexpr int kRatioBins = 81;
constexpr float kRatioBin = 0.01f, kRatioHalf = 0.405f;

// GroundRatio's mode from its histogram (smoothed; the bin's centre), none
// when the histogram is empty.
std::optional<float> RatioMode(const std::array<int, kRatioBins>& hist) {
  int best = -1, best_count = 0;
  for (int i = 0; i < kRatioBins; ++i) {
    const int c = 2 * hist[i] + (i > 0 ? hist[i - 1] : 0) + (i + 1 < kRatioBins ? hist[i + 1] : 0);
    if (c > best_count) best = i, best_count = c;
  }
  if (best < 0) return std::nullopt;
  return (best + 0.5f) * kRatioBin - kRatioHalf;
}

// One cell of GroundRatio: its log ratio `r` (of greys u over v, seen where
// `seen` is non-zero) and its bin, kRatioBins where it takes no part.
inline int RatioCell(uint8_t u, uint8_t v, uint8_t seen, const float* log_grey, float* r) {
  *r = log_grey[u] - log_grey[v];
  if (!seen || u < 20 || v < 20 || u > 250 || v > 250 || !(std::abs(*r) < kRatioHalf)) {
    return kRatioBins;
  }
  return std::min(static_cast<int>((*r + kRatioHalf) / kRatioBin), kRatioBins - 1);
}

double GroundRatioPlain(const cv::Mat& a, const cv::Mat& b, const cv::Mat& mask) {
  const std::array<float, 256>& kLog = LogGreys();
  std::array<int, kRatioBins> hist{};
  std::vector<float> ratios;
  ratios.reserve(a.total() / 4);
  for (int y = 0; y < a.rows; y += 2) {
    const uint8_t *pa = a.ptr<uint8_t>(y), *pb = b.ptr<uint8_t>(y), *m = mask.ptr<uint8_t>(y);
    for (int x = 0; x < a.cols; x += 2) {
      float r;
      const int bin = RatioCell(pa[x], pb[x], m[x], kLog.data(), &r);
      if (bin == kRatioBins) continue;
      ++hist[bin];
      ratios.push_back(r);
    }
  }
  const std::optional<float> mode = RatioMode(hist);
  if (!mode) return 0;
  double sum = 0;
  int n = 0;
  for (const float r : ratios) {
    if (std::abs(r - *mode) <= 0.02f) sum += r, ++n;
  }
  return n >= 100 ? sum / n : 0.0;
}

#ifdef AVM_OBSTACLES_X86
// Bytes 0, 2, .., 14 at p as 32-bit lanes.
__attribute__((target("avx2"), always_inline)) inline __m256i EvenBytes(const uint8_t* p) {
  const __m128i even =
      _mm_setr_epi8(0, 2, 4, 6, 8, 10, 12, 14, -128, -128, -128, -128, -128, -128, -128, -128);
  return _mm256_cvtepu8_epi32(
      _mm_shuffle_epi8(_mm_loadu_si128(reinterpret_cast<const __m128i*>(p)), even));
}

// GroundRatioPlain without jumps on the cells (which take part is as good as
// random: mispredicted jumps made it 2.4 % of a frame, session 38), the same
// ratios, bins, order and sum. Every cell looked at gets its ratio and bin,
// kRatioBins where it takes no part; the ratios and bins of 8 cells at a time
// while 16 bytes from x are in the row.
__attribute__((target("avx2"))) double GroundRatioAvx2(const cv::Mat& a, const cv::Mat& b,
                                                       const cv::Mat& mask) {
  const std::array<float, 256>& kLog = LogGreys();
  constexpr int kOut = kRatioBins;
  const size_t looked =
      static_cast<size_t>((a.rows + 1) / 2) * static_cast<size_t>((a.cols + 1) / 2);
  std::vector<float> ratio(looked);
  std::vector<int32_t> bin(looked);
  const __m256i dark = _mm256_set1_epi32(19), bright = _mm256_set1_epi32(251),
                zero = _mm256_setzero_si256();
  const __m256i last = _mm256_set1_epi32(kRatioBins - 1), out = _mm256_set1_epi32(kOut);
  const __m256 half = _mm256_set1_ps(kRatioHalf), width = _mm256_set1_ps(kRatioBin);
  const __m256 magnitude = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fffffff));
  size_t n = 0;
  for (int y = 0; y < a.rows; y += 2) {
    const uint8_t *pa = a.ptr<uint8_t>(y), *pb = b.ptr<uint8_t>(y), *m = mask.ptr<uint8_t>(y);
    int x = 0;
    for (; x + 16 <= a.cols; x += 16, n += 8) {
      const __m256i u = EvenBytes(pa + x), v = EvenBytes(pb + x), seen = EvenBytes(m + x);
      const __m256 r = _mm256_sub_ps(_mm256_i32gather_ps(kLog.data(), u, 4),
                                     _mm256_i32gather_ps(kLog.data(), v, 4));
      // seen, both greys from 20 to 250, |r| < half
      __m256i takes = _mm256_andnot_si256(
          _mm256_cmpeq_epi32(seen, zero),
          _mm256_and_si256(_mm256_cmpgt_epi32(u, dark), _mm256_cmpgt_epi32(v, dark)));
      takes = _mm256_and_si256(
          takes, _mm256_and_si256(_mm256_cmpgt_epi32(bright, u), _mm256_cmpgt_epi32(bright, v)));
      takes = _mm256_and_si256(
          takes, _mm256_castps_si256(_mm256_cmp_ps(_mm256_and_ps(r, magnitude), half, _CMP_LT_OQ)));
      const __m256i in =
          _mm256_min_epi32(_mm256_cvttps_epi32(_mm256_div_ps(_mm256_add_ps(r, half), width)), last);
      _mm256_storeu_ps(ratio.data() + n, r);
      _mm256_storeu_si256(reinterpret_cast<__m256i*>(bin.data() + n),
                          _mm256_blendv_epi8(out, in, takes));
    }
    for (; x < a.cols; x += 2, ++n) bin[n] = RatioCell(pa[x], pb[x], m[x], kLog.data(), &ratio[n]);
  }
  // Four histograms, so that cells of one bin in a row do not wait on each other.
  std::array<std::array<int, kRatioBins + 1>, 4> counts{};
  for (size_t i = 0; i < n; ++i) ++counts[i & 3][static_cast<size_t>(bin[i])];
  std::array<int, kRatioBins> hist{};
  for (int i = 0; i < kRatioBins; ++i) {
    hist[i] = counts[0][i] + counts[1][i] + counts[2][i] + counts[3][i];
  }
  const std::optional<float> mode = RatioMode(hist);
  if (!mode) return 0;
  // The sum of the ratios within 0.02 of the mode in eight running sums (one
  // chain of dependent additions took most of the time), exact in any order:
  // each ratio is the difference of two logs of 20 to 250 (floats from 2.99
  // to 5.53, so it is exact and a multiple of 2^-22), under 0.41 in size, so
  // every partial sum of fewer than 2^20 of them (a corner's cells are far
  // fewer) is a multiple of 2^-22 under 2^19, which a double holds exactly (41
  // of its 53 bits).
  const __m256 centre = _mm256_set1_ps(*mode), reach = _mm256_set1_ps(0.02f);
  __m256d sum_lo = _mm256_setzero_pd(), sum_hi = _mm256_setzero_pd();
  int near = 0;
  size_t i = 0;
  for (; i + 8 <= n; i += 8) {
    const __m256 r = _mm256_loadu_ps(ratio.data() + i);
    const __m256i in = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(bin.data() + i));
    const __m256 close = _mm256_and_ps(
        _mm256_castsi256_ps(_mm256_xor_si256(_mm256_cmpeq_epi32(in, out), _mm256_set1_epi32(-1))),
        _mm256_cmp_ps(_mm256_and_ps(_mm256_sub_ps(r, centre), magnitude), reach, _CMP_LE_OQ));
    near += __builtin_popcount(static_cast<unsigned>(_mm256_movemask_ps(close)));
    const __m256 kept = _mm256_and_ps(r, close);  // (0 elsewhere)
    sum_lo = _mm256_add_pd(sum_lo, _mm256_cvtps_pd(_mm256_castps256_ps128(kept)));
    sum_hi = _mm256_add_pd(sum_hi, _mm256_cvtps_pd(_mm256_extractf128_ps(kept, 1)));
  }
  alignas(32) double lanes[4];
  _mm256_store_pd(lanes, _mm256_add_pd(sum_lo, sum_hi));
  double sum = (lanes[0] + lanes[1]) + (lanes[2] + lanes[3]);
  for (; i < n; ++i) {
    if (bin[i] != kOut && std::abs(ratio[i] - *mode) <= 0.02f) sum += ratio[i], ++near;
  }
  return near >= 100 ? sum / near : 0.0;
}
#endif

}  // namespace

double GroundRatio(const cv::Mat& a, const cv::Mat& b, const cv::Mat& mask) {
  CV_Assert(a.type() == CV_8UC1 && b.type() == CV_8UC1 && mask.type() == CV_8UC1 &&
            b.size() == a.size() && mask.size() == a.size());
#ifdef AVM_OBSTACLES_X86
  if (BilinearTaps::UsesVectorPath()) return GroundRatioAvx2(a, b, mask);
#endif
  return GroundRatioPlain(a, b, mask);
}

const char* CornerName(Corner c) {
  switch (c) {
    case Corner::kFrontLeft: return "front_left";
    case Corner::kFrontRight: return "front_right";
    case Corner::kRearLeft: return "rear_left";
    case Corner::kRearRight: return "rear_right";
  }
  return "?";
}

std::array<CameraId, 2> CornerCameras(Corner c) {
  switch (c) {
    case Corner::kFrontLeft: return {CameraId::kFront, CameraId::kLeft};
    case Corner::kFrontRight: return {CameraId::kFront, CameraId::kRight};
    case Corner::kRearLeft: return {CameraId::kRear, CameraId::kLeft};
    case Corner::kRearRight: return {CameraId::kRear, CameraId::kRight};
  }
  return {CameraId::kFront, CameraId::kLeft};
}

double LateralOffset(const BevRig& rig, Corner c, const Eigen::Vector2d& g) {
  return IsLeft(c) ? g.y() - rig.body_y_max_m : rig.body_y_min_m - g.y();
}

double LongitudinalOffset(const BevRig& rig, Corner c, const Eigen::Vector2d& g) {
  return IsFront(c) ? g.x() - rig.body_x_max_m : rig.body_x_min_m - g.x();
}

void NearObstacleOptions::Check() const {
  if (!(max_distance_m > min_distance_m && min_distance_m >= 0)) {
    throw std::invalid_argument("obstacles: need 0 <= min_distance_m < max_distance_m");
  }
  if (threshold_floor < 1 || threshold_floor > 254) throw std::invalid_argument("obstacles.threshold_floor must be in [1, 254]");
  if (!(off_area_m2 > 0 && off_area_m2 <= on_area_m2)) {
    throw std::invalid_argument("obstacles: need 0 < off_area_m2 <= on_area_m2");
  }
  if (!(search_margin_m >= 0)) throw std::invalid_argument("obstacles.search_margin_m must be >= 0");
  if (!(cut_margin_m >= 0)) throw std::invalid_argument("obstacles.cut_margin_m must be >= 0");
  if (agreement_every < 0) throw std::invalid_argument("obstacles.agreement_every must be >= 0");
  for (double h : layer_heights_m) {
    if (!(h > 0 && h < 5)) throw std::invalid_argument("obstacles.layer_heights_m: each must be in (0, 5) m");
  }
  for (double h : presence_layer_heights_m) {
    if (!(h > 0 && h < 5)) throw std::invalid_argument("obstacles.presence_layer_heights_m: each must be in (0, 5) m");
  }
  if (layer_agree < 0 || layer_contrast < 0 || layer_structure < 0) {
    throw std::invalid_argument("obstacles: layer_agree, layer_contrast and layer_structure must be >= 0");
  }
  if (!(flat_layer_max_m >= 0)) throw std::invalid_argument("obstacles.flat_layer_max_m must be >= 0");
  if (!(soften_past_min_px > 0)) throw std::invalid_argument("obstacles.soften_past_min_px must be > 0 (infinity: never)");
  if (!(reference_height_m >= 0 && reference_height_m < 5)) {
    throw std::invalid_argument("obstacles.reference_height_m must be in [0, 5) m");
  }
  if (!(standing_off_m2 > 0 && standing_off_m2 <= standing_on_m2)) {
    throw std::invalid_argument("obstacles: need 0 < standing_off_m2 <= standing_on_m2");
  }
  if (!(occluding_off_m2 > 0 && occluding_off_m2 <= occluding_on_m2)) {
    throw std::invalid_argument("obstacles: need 0 < occluding_off_m2 <= occluding_on_m2");
  }
  if (carry_min_cells < 0) throw std::invalid_argument("obstacles: need carry_min_cells >= 0");
  if (!(long_min_m > 0)) throw std::invalid_argument("obstacles.long_min_m must be > 0");
  if (!(long_run_m > 0)) throw std::invalid_argument("obstacles.long_run_m must be > 0");
  if (!(long_reach_m >= 0 && std::isfinite(long_reach_m))) throw std::invalid_argument("obstacles.long_reach_m must be finite and >= 0");
  if (vignetting_every < 0) throw std::invalid_argument("obstacles.vignetting_every must be >= 0");
  if (ground_step < 1 || ground_step > 4) throw std::invalid_argument("obstacles.ground_step must be in [1, 4]");
  vignetting.Check();
}

NearObstacleDetector::NearObstacleDetector(const BevRig& rig, const BevGeometry& bev, const NearObstacleOptions& options)
    : rig_(rig), bev_(bev), options_(options) {
  options_.Check();
  vignetting_ = VignettingEstimator(options_.vignetting);
  bev_.Check();
  if (options_.grid_m_per_px > bev_.m_per_px) {
    BevGeometry coarse = bev_;
    coarse.m_per_px = options_.grid_m_per_px;
    try {
      coarse.Check();
      bev_ = coarse;
    } catch (const std::invalid_argument&) {
      // The extent is not a whole number of cells at that pitch: keep the BEV's.
    }
  }
  const double grow = options_.search_margin_m;
  for (Corner corner : kAllCorners) {
    CornerTable& t = corners_[static_cast<int>(corner)];
    const bool front = IsFront(corner), left = IsLeft(corner);
    const auto cams = CornerCameras(corner);
    cv::Mat region(bev_.size(), CV_8U, cv::Scalar(0)), search(bev_.size(), CV_8U, cv::Scalar(0));
    std::array<cv::Mat, 2> mx, my;
    for (int k = 0; k < 2; ++k) {
      mx[k] = cv::Mat(bev_.size(), CV_32F, cv::Scalar(-1));
      my[k] = cv::Mat(bev_.size(), CV_32F, cv::Scalar(-1));
    }
    cv::Mat dist(bev_.size(), CV_32F, cv::Scalar(0));
    // How far inside the corner box a ground point lies along x and y (> 0: inside).
    auto inside_x = [&](const Eigen::Vector2d& g) {
      return front ? g.x() - (rig_.body_x_max_m - kCornerReachM) : (rig_.body_x_min_m + kCornerReachM) - g.x();
    };
    auto inside_y = [&](const Eigen::Vector2d& g) {
      return left ? g.y() - (rig_.body_y_max_m - kCornerReachM) : (rig_.body_y_min_m + kCornerReachM) - g.y();
    };
    for (int v = 0; v < bev_.height_px(); ++v) {
      for (int u = 0; u < bev_.width_px(); ++u) {
        const Eigen::Vector2d g = bev_.VehicleFromPixel(Eigen::Vector2d(u, v));
        if (rig_.InBody(g)) continue;
        const double ix = inside_x(g), iy = inside_y(g);
        if (ix < -grow || iy < -grow) continue;
        const double d = rig_.DistanceToBody(g);
        if (d < options_.min_distance_m || d > options_.max_distance_m + grow) continue;
        bool both = true;
        for (int k = 0; k < 2 && both; ++k) {
          const auto& proj = rig_.cameras[Index(cams[k])];
          const auto p = proj ? proj->PixelOfGround(g) : std::nullopt;
          const cv::Size size = proj ? proj->image_size() : cv::Size();
          if (!InImage(p, size)) {
            both = false;
            break;
          }
          mx[k].at<float>(v, u) = static_cast<float>(p->x());
          my[k].at<float>(v, u) = static_cast<float>(p->y());
        }
        if (!both) continue;
        search.at<uint8_t>(v, u) = 255;
        dist.at<float>(v, u) = static_cast<float>(d);
        if (ix >= 0 && iy >= 0 && d <= options_.max_distance_m) region.at<uint8_t>(v, u) = 255;
      }
    }
    t.rect = cv::boundingRect(region);
    if (t.rect.empty()) continue;  // no overlap there: the corner stays unavailable
    t.mask = region(t.rect).clone();
    t.search = cv::boundingRect(search) | t.rect;
    t.search_mask = search(t.search).clone();
    {  // Where the calibration check measures: a Hann window over the search box (the same
       // shape at whatever pitch the check correlates) over the cells both cameras see.
      double sum = 0, su = 0, sv = 0;
      const int w = t.search.width, h = t.search.height;
      for (int v = 0; v < h; ++v) {
        const double wv = 0.5 - 0.5 * std::cos(2 * M_PI * (v + 0.5) / h);
        for (int u = 0; u < w; ++u) {
          if (!t.search_mask.at<uint8_t>(v, u)) continue;
          const double wt = wv * (0.5 - 0.5 * std::cos(2 * M_PI * (u + 0.5) / w));
          sum += wt, su += wt * u, sv += wt * v;
        }
      }
      if (sum > 0) t.agreement_point = bev_.VehicleFromPixel(Eigen::Vector2d(t.search.x + su / sum, t.search.y + sv / sum));
    }
    t.in_region = region(t.search).clone();
    t.sparse_mask = EveryNth(t.search_mask, kVignettingStep);
    std::array<cv::Mat, 2> map_x, map_y;
    for (int k = 0; k < 2; ++k) {
      map_x[k] = mx[k](t.search).clone();
      map_y[k] = my[k](t.search).clone();
      t.sparse[k] = CellTaps::From(EveryNth(map_x[k], kVignettingStep), EveryNth(map_y[k], kVignettingStep),
                                   *rig_.cameras[Index(cams[k])]);
    }
    t.distance = dist(t.search).clone();
    t.off = cv::Mat(t.search.size(), CV_8U, cv::Scalar(0));
    t.standing = cv::Mat(t.search.size(), CV_8U, cv::Scalar(0));
    t.above_reference = cv::Mat(t.search.size(), CV_8U, cv::Scalar(0));
    t.occluding = cv::Mat(t.search.size(), CV_8U, cv::Scalar(0));
    BuildLayers(cams, t);
    BuildGroundViews(map_x, map_y, cams, t.layers.empty() ? 1 : options_.ground_step, t);
    {
      // The ground views are read whole; the layers over a zone, so their
      // lines by tiles of 16 x 16 cells (32 cm on the 2 cm grid; against
      // tiles of 8 or 32 cells, or groups of 4-32 whole rows: the same within
      // the noise). The reference plane's taps, sampled only around standing
      // cells, are left out.
      std::vector<const CellTaps*> layer_taps[2];
      for (const CornerTable::Layer& layer : t.layers) {
        if (!layer.locates) continue;
        for (int k = 0; k < 2; ++k) layer_taps[k].insert(layer_taps[k].end(), {&layer.at[k], &layer.past[k]});
      }
      for (int k = 0; k < 2; ++k) {
        t.ground_lines[k] = CacheLines::Of({&t.ground.views[k]}, std::max(t.ground.mask.rows, t.ground.mask.cols));
        t.layer_lines[k] = CacheLines::Of(layer_taps[k], 16);
      }
    }
    // The edge of the search area where one camera stops seeing (the body or the
    // lens hides the ground), not where it ends by distance: a blob whose foot
    // lies there may go on into ground only one camera sees, so its foot is
    // unknown. It is a smear of something beside the car, or too close to tell.
    cv::Mat inner;
    cv::erode(t.search_mask, inner, cv::getStructuringElement(cv::MORPH_RECT, {5, 5}), {-1, -1}, 1, cv::BORDER_CONSTANT,
              cv::Scalar(0));
    t.cut = t.search_mask & ~inner;
    const double band = 3 * bev_.m_per_px;
    for (int y = 0; y < t.cut.rows; ++y) {
      for (int x = 0; x < t.cut.cols; ++x) {
        const float d = t.distance.at<float>(y, x);
        if (d < options_.min_distance_m + band || d > options_.max_distance_m + grow - band) t.cut.at<uint8_t>(y, x) = 0;
      }
    }
    cv::distanceTransform(~t.cut, t.from_cut, cv::DIST_L2, cv::DIST_MASK_PRECISE);
    t.from_cut *= bev_.m_per_px;
  }
  bool any = false;
  has_intrinsics_ = true;
  for (const CornerTable& t : corners_) {
    if (t.rect.empty()) continue;
    any = true;
    for (const CellTaps& g : t.sparse) has_intrinsics_ = has_intrinsics_ && !g.off_axis.empty();
  }
  has_intrinsics_ = has_intrinsics_ && any;
}

void NearObstacleDetector::ApplyVignetting(const Vignetting& v, double widest_rad) {
  // Undone towards the axis: the views as a lens without vignetting would
  // give them, so the layers' tests in grey levels mean what they mean there
  // (towards the corners' mean falloff instead, CI size: parked cars with 30 %
  // lost at 90 degrees 0.740 accuracy, against 0.784 this way).
  const std::vector<uint16_t> table = UndoFactors(v, widest_rad);
  for (CornerTable& t : corners_) {
    if (t.rect.empty()) continue;
    for (CellTaps& g : t.sparse) g.SetFalloff(table);
    for (CellTaps& g : t.ground.views) g.SetFalloff(table);
    for (CornerTable::Layer& layer : t.layers) {
      for (CellTaps& c : layer.at) c.SetFalloff(table);
      for (CellTaps& c : layer.past) c.SetFalloff(table);
    }
    for (CellTaps& c : t.reference.at) c.SetFalloff(table);
  }
  applied_ = v;
  applied_widest_rad_ = widest_rad;
  // What the tables undo, as the pairs must put it back: the log falloff
  // each factor undoes, as rounded (the factor is 1 / falloff).
  applied_log_.resize(table.size());
  for (size_t i = 0; i < table.size(); ++i) applied_log_[i] = static_cast<float>(std::log(256.0 / std::max<int>(table[i], 1)));
}

void NearObstacleDetector::UpdateVignetting(const std::array<cv::Mat, 4>& images, const std::array<cv::Vec3d, 4>& gains) {
  const std::array<float, 256>& kLog = LogGreys();  // (the pairs are limited to 20..250)
  std::vector<std::vector<VignettingPair>> groups;
  double widest = 0;  // the largest off-axis angle among the pairs [rad]
  for (Corner corner : kAllCorners) {
    CornerTable& t = corners_[static_cast<int>(corner)];
    if (t.rect.empty()) continue;
    const auto cams = CornerCameras(corner);
    // (EstimateVignetting has checked the images' size and type.)
    if (images[Index(cams[0])].empty() || images[Index(cams[1])].empty()) continue;
    std::vector<VignettingPair> pairs;
    std::array<int64_t, 2> sum{}, sum_sq{};
    const cv::Mat& mask = t.sparse_mask;
    std::array<cv::Mat, 2> colour, grey;
    for (int k = 0; k < 2; ++k) {
      t.sparse[k].Sample(images[Index(cams[k])], cv::Rect(cv::Point(0, 0), mask.size()), colour[k]);
      grey[k].create(mask.size(), CV_8U);
      GainedGrey(colour[k].ptr<uint8_t>(), static_cast<int>(mask.total()), LumaWeights(gains[Index(cams[k])]).data(),
                 grey[k].ptr<uint8_t>(), mask.ptr<uint8_t>(), sum[k], sum_sq[k]);
    }
    const int64_t counted = cv::countNonZero(mask);
    const uint8_t *ga = grey[0].ptr<uint8_t>(), *gb = grey[1].ptr<uint8_t>(), *seen = mask.ptr<uint8_t>();
    for (size_t i = 0; i < mask.total(); ++i) {
      if (!seen[i] || ga[i] < 20 || gb[i] < 20 || ga[i] > 250 || gb[i] > 250) continue;
      VignettingPair p;
      p.off_axis_a = static_cast<float>(t.sparse[0].off_axis[i] * kOffAxisUnitRad);
      p.off_axis_b = static_cast<float>(t.sparse[1].off_axis[i] * kOffAxisUnitRad);
      // The views as sampled carry the falloff undone so far: put it back.
      p.log_ratio = kLog[ga[i]] - kLog[gb[i]];
      if (!applied_log_.empty()) {
        p.log_ratio += applied_log_[t.sparse[0].off_axis[i] >> kUndoShift] -
                       applied_log_[t.sparse[1].off_axis[i] >> kUndoShift];
      }
      widest = std::max<double>(widest, std::max(p.off_axis_a, p.off_axis_b));
      pairs.push_back(p);
    }
    // A dead (black, flat) view says nothing about the lens: as Process
    // judges it, by the grey's standard deviation over the cells sampled.
    if (GreySd(sum[0], sum_sq[0], counted) >= kFlatViewSd && GreySd(sum[1], sum_sq[1], counted) >= kFlatViewSd) {
      groups.push_back(std::move(pairs));
    }
  }
  if (!vignetting_.Update(groups)) return;
  // Re-made only where the new estimate moves some view by 0.4 % (a grey
  // level at 255) or more.
  const Vignetting& v = vignetting_.estimate();
  double moved = 0;
  for (int i = 0; i <= 64; ++i) {
    const double angle = widest * i / 64;
    moved = std::max(moved, std::abs(v.LogFalloff(angle) - applied_.LogFalloff(angle)));
  }
  if (moved >= 0.004) ApplyVignetting(v, widest);
}

NearObstacleDetector::CellTaps NearObstacleDetector::CellTaps::From(const cv::Mat& map_x, const cv::Mat& map_y,
                                                                   const GroundProjector& camera) {
  CellTaps c;
  c.taps = BilinearTaps(camera.image_size());
  const bool intrinsics = camera.OffAxis(Eigen::Vector2d(0, 0)).has_value();
  if (intrinsics) c.off_axis.assign(map_x.total(), 0);
  c.grid = map_x.size();
  c.unseen = cv::Mat(c.grid, CV_8U, cv::Scalar(0));
  c.unseen_span.assign(static_cast<size_t>(c.grid.height), cv::Vec2i(c.grid.width, -1));
  c.seen_span.assign(static_cast<size_t>(c.grid.height), cv::Vec2i(c.grid.width, -1));
  for (int y = 0; y < c.grid.height; ++y) {
    cv::Vec2i& span = c.unseen_span[static_cast<size_t>(y)];
    cv::Vec2i& seen_span = c.seen_span[static_cast<size_t>(y)];
    for (int x = 0; x < c.grid.width; ++x) {
      const float u = map_x.at<float>(y, x), v = map_y.at<float>(y, x);
      const bool seen = u >= 0 && v >= 0;
      // Rounded to the taps' grid as cv::convertMaps does (ties to even), so
      // the samples are cv::remap's.
      constexpr float one = 1 << BilinearTaps::kFracBits;
      c.taps.Add(seen ? static_cast<float>(cvRound(u * one)) / one : 0.f, seen ? static_cast<float>(cvRound(v * one)) / one : 0.f);
      if (seen && intrinsics) {
        c.off_axis[static_cast<size_t>(y) * c.grid.width + x] = OffAxisCode(camera.OffAxis(Eigen::Vector2d(u, v)).value_or(0.0));
      }
      if (seen) {
        seen_span[0] = std::min(seen_span[0], x);
        seen_span[1] = x;
        continue;
      }
      c.unseen.at<uint8_t>(y, x) = 255;
    }
    // Only the unseen cells between the first and last seen ones need blacking
    // out after sampling: those outside are not sampled.
    for (int x = seen_span[0]; x <= seen_span[1]; ++x) {
      if (!c.unseen.at<uint8_t>(y, x)) continue;
      span[0] = std::min(span[0], x);
      span[1] = x;
    }
  }
  return c;
}

void NearObstacleDetector::CellTaps::SetFalloff(const std::vector<uint16_t>& table) {
  if (off_axis.empty()) return;
  falloff.resize(3 * off_axis.size());
  for (size_t i = 0; i < off_axis.size(); ++i) {
    const uint16_t f = table[off_axis[i] >> kUndoShift];
    falloff[3 * i] = falloff[3 * i + 1] = falloff[3 * i + 2] = f;
  }
}

void NearObstacleDetector::CellTaps::Sample(const cv::Mat& image, const cv::Rect& zone, cv::Mat& out,
                                           const GainQ& gain, const std::vector<cv::Vec2i>* within) const {
  const cv::Mat src = image.isContinuous() ? image : image.clone();
  out.create(zone.size(), CV_8UC3);
  auto row_span = [&](int y) {  // of grid row y, the columns [first, last] sampled
    cv::Vec2i span = SeenWithin(y, zone.x, zone.x + zone.width - 1);
    if (within) {
      const cv::Vec2i& wanted = (*within)[static_cast<size_t>(y)];
      span = {std::max(span[0], wanted[0]), std::min(span[1], wanted[1])};
    }
    return span;
  };
  auto ask = [&](int y) {
    if (y >= zone.y + zone.height) return;
    const cv::Vec2i span = row_span(y);
    if (span[0] <= span[1]) taps.PrefetchTable(static_cast<size_t>(y) * grid.width + span[0], span[1] - span[0] + 1);
  };
  // The table's rows asked for 4 rows ahead (bench_obstacles, runs
  // alternating with and without in one process, session 31: after the
  // stitcher, which pushes the tables out of the caches, 0.92-0.93 of the
  // time without; cold images alone 0.97-0.99; 2 or 8 rows ahead the same
  // within the noise).
  constexpr int kAhead = 4;
  for (int i = 0; i < kAhead; ++i) ask(zone.y + i);
  for (int y = 0; y < zone.height; ++y) {
    ask(zone.y + y + kAhead);
    uint8_t* row = out.ptr<uint8_t>(y);
    // Unseen cells black, as cv::remap's constant border gave them: those
    // before the first and after the last seen cell of the row without
    // sampling, those between after it.
    const cv::Vec2i sampled = row_span(zone.y + y);
    const int from = sampled[0], to = sampled[1];
    if (from > to) {
      std::memset(row, 0, 3 * static_cast<size_t>(zone.width));
      continue;
    }
    std::memset(row, 0, 3 * static_cast<size_t>(from - zone.x));
    const size_t first_tap = static_cast<size_t>(zone.y + y) * grid.width + from;
    taps.Sample(src.data, first_tap, to - from + 1, gain, row + 3 * (from - zone.x));
    if (!falloff.empty()) ScaleBytes(row + 3 * (from - zone.x), falloff.data() + 3 * first_tap, 3 * (to - from + 1));
    std::memset(row + 3 * (to + 1 - zone.x), 0, 3 * static_cast<size_t>(zone.x + zone.width - 1 - to));
    const cv::Vec2i& span = unseen_span[static_cast<size_t>(zone.y + y)];
    const int first = std::max(span[0], from), last = std::min(span[1], to);
    const uint8_t* u = unseen.ptr<uint8_t>(zone.y + y);
    for (int x = first; x <= last; ++x) {
      if (u[x]) std::memset(row + 3 * (x - zone.x), 0, 3);
    }
  }
}

NearObstacleDetector::CacheLines NearObstacleDetector::CacheLines::Of(const std::vector<const CellTaps*>& taps, int tile) {
  CacheLines c;
  if (taps.empty()) return c;
  const cv::Size grid = taps.front()->grid;
  c.tile = std::max(1, tile);
  c.tiles_x = (grid.width + c.tile - 1) / c.tile;
  c.tiles_y = (grid.height + c.tile - 1) / c.tile;
  c.begin.assign(1, 0);
  std::vector<int32_t> group;
  std::vector<int> last_tile;  // per line (offset / 64), the last tile that took it
  int tile_index = 0;
  for (int ty = 0; ty < c.tiles_y; ++ty) {
    for (int tx = 0; tx < c.tiles_x; ++tx, ++tile_index) {
      group.clear();
      const int x0 = tx * c.tile, x1 = std::min(x0 + c.tile, grid.width) - 1;
      for (int y = ty * c.tile; y < std::min((ty + 1) * c.tile, grid.height); ++y) {
        for (const CellTaps* t : taps) {
          const cv::Vec2i span = t->SeenWithin(y, x0, x1);
          if (span[0] > span[1]) continue;
          t->taps.AppendCacheLines(static_cast<size_t>(y) * grid.width + span[0], span[1] - span[0] + 1, &group);
        }
      }
      // Each line once (in the order first read; a sort per tile made the
      // detector's construction 0.15 -> 0.21 s).
      for (const int32_t line : group) {
        const size_t i = static_cast<size_t>(line) / 64;
        if (i >= last_tile.size()) last_tile.resize(2 * i + 1, -1);
        if (last_tile[i] == tile_index) continue;
        last_tile[i] = tile_index;
        c.lines.push_back(line);
      }
      c.begin.push_back(c.lines.size());
    }
  }
  return c;
}

void NearObstacleDetector::CacheLines::Ask(const cv::Mat& image, const cv::Rect& zone) const {
  if (image.empty() || !image.isContinuous() || tiles_x == 0) return;
  const cv::Rect cells = zone & cv::Rect(0, 0, tiles_x * tile, tiles_y * tile);
  if (cells.empty()) return;
  const int x0 = cells.x / tile, x1 = (cells.x + cells.width - 1) / tile;
  const int y0 = cells.y / tile, y1 = (cells.y + cells.height - 1) / tile;
  for (int ty = y0; ty <= y1; ++ty) {
    const size_t row = static_cast<size_t>(ty) * tiles_x;
    for (size_t i = begin[row + x0]; i < begin[row + x1 + 1]; ++i) __builtin_prefetch(image.data + lines[i], 0, 3);
  }
}

void NearObstacleDetector::BuildLayers(const std::array<CameraId, 2>& cams, CornerTable& t) const {
  std::array<std::shared_ptr<const GroundProjector>, 2> proj;
  std::array<Eigen::Vector3d, 2> centre;
  for (int k = 0; k < 2; ++k) {
    proj[k] = rig_.cameras[Index(cams[k])];
    const auto c = proj[k] ? proj[k]->Centre() : std::nullopt;
    if (!c) return;  // a ground-only calibration: no layers
    centre[k] = *c;
  }
  t.centres = centre;
  // Only over the region's box: FindStanding's zones never leave it.
  const cv::Rect box = t.rect - t.search.tl();
  std::vector<std::pair<double, bool>> heights;  // and whether the layer locates
  const bool reference = options_.reference_height_m > 0;
  if (reference) heights.emplace_back(options_.reference_height_m, true);
  for (double h : options_.layer_heights_m) heights.emplace_back(h, true);
  for (double h : options_.presence_layer_heights_m) heights.emplace_back(h, false);
  for (size_t i = 0; i < heights.size(); ++i) {
    const double h = heights[i].first;
    if (!(h > 0 && h < 0.9 * std::min(centre[0].z(), centre[1].z()))) continue;
    std::array<cv::Mat, 2> ax, ay, px, py;
    for (int k = 0; k < 2; ++k) {
      ax[k] = cv::Mat(t.search.size(), CV_32F, cv::Scalar(-1));
      ay[k] = ax[k].clone();
      px[k] = ax[k].clone();
      py[k] = ax[k].clone();
    }
    CornerTable::Layer layer;
    layer.height_m = h;
    layer.locates = heights[i].second;
    layer.valid = cv::Mat(t.search.size(), CV_8U, cv::Scalar(0));
    // (The reference plane compares the two views alone: no taps past the point.)
    const bool is_reference = reference && i == 0;
    for (int k = 0; k < 2 && !is_reference; ++k) layer.soft[k].step = cv::Mat(box.size(), CV_16SC2, cv::Scalar(0, 0));
    for (int y = box.y; y < box.y + box.height; ++y) {
      for (int x = box.x; x < box.x + box.width; ++x) {
        if (!t.search_mask.at<uint8_t>(y, x)) continue;
        const Eigen::Vector2d g = bev_.VehicleFromPixel(Eigen::Vector2d(x + t.search.x, y + t.search.y));
        const Eigen::Vector3d point(g.x(), g.y(), h);
        std::array<Eigen::Vector2d, 2> lands;  // where each camera's ray through the point meets the ground
        for (int k = 0; k < 2; ++k) {
          lands[k] = (centre[k] + (point - centre[k]) * (centre[k].z() / (centre[k].z() - h))).head<2>();
        }
        bool ok = true;
        for (int k = 0; k < 2 && ok; ++k) {
          const cv::Size size = proj[k]->image_size();
          const auto at = proj[k]->PixelOfPoint(point);
          const auto past = proj[k]->PixelOfGround(lands[1 - k]);
          ok = InImage(at, size) && InImage(past, size);
          if (!ok) continue;
          ax[k].at<float>(y, x) = static_cast<float>(at->x());
          ay[k].at<float>(y, x) = static_cast<float>(at->y());
          px[k].at<float>(y, x) = static_cast<float>(past->x());
          py[k].at<float>(y, x) = static_cast<float>(past->y());
        }
        if (!(ok && t.in_region.at<uint8_t>(y, x))) continue;
        layer.valid.at<uint8_t>(y, x) = 255;
        if (is_reference) continue;
        // Camera k's view past the point is of the ground where the other
        // camera's ray lands, which that camera may see far coarser (its ray
        // through an upper layer lands metres out): a line sharp in one view
        // and smeared in the other differs although nothing stands there.
        for (int k = 0; k < 2; ++k) {
          const Eigen::Vector2d& land = lands[1 - k];
          const auto own = GroundJacobian(*proj[k], land), other = GroundJacobian(*proj[1 - k], land);
          if (!own || !other) continue;
          Eigen::Vector2d blur = ExtraBlur(*own, *other);
          const double sigma = blur.norm();
          if (!(sigma >= options_.soften_past_min_px) || !std::isfinite(sigma)) continue;
          if (sigma > kSoftMaxPx) blur *= kSoftMaxPx / sigma;
          const Eigen::Vector2d step = blur * (kSoftStep * kSoftStepOne);
          layer.soft[k].step.at<cv::Vec2s>(y - box.y, x - box.x) =
              cv::Vec2s(static_cast<int16_t>(std::lround(step.x())), static_cast<int16_t>(std::lround(step.y())));
          ++layer.soft[k].cells;
        }
      }
    }
    for (int k = 0; k < 2; ++k) {
      layer.at[k] = CellTaps::From(ax[k], ay[k], *proj[k]);
      if (!is_reference) layer.past[k] = CellTaps::From(px[k], py[k], *proj[k]);
    }
    if (is_reference) {
      t.reference = std::move(layer);
    } else {
      t.layers.push_back(std::move(layer));
    }
  }
  // Where the reference plane can be compared: at the cell and its
  // neighbours (over the whole search area, so that a zone's edge cells see
  // their neighbours outside it).
  if (!t.reference.valid.empty()) MinMax3x3(t.reference.valid, &t.reference_comparable, nullptr);
  // The spans the locating layers' cells reach, and the presence layers'.
  for (const bool locating : {true, false}) {
    cv::Mat valid(t.search.size(), CV_8U, cv::Scalar(0)), reached;
    for (const CornerTable::Layer& layer : t.layers) {
      if (layer.locates == locating) valid |= layer.valid;
    }
    MinMax3x3(valid, nullptr, &reached);
    std::vector<cv::Vec2i>& span = locating ? t.layer_span : t.presence_span;
    span.assign(static_cast<size_t>(reached.rows), cv::Vec2i(reached.cols, -1));
    for (int y = 0; y < reached.rows; ++y) {
      const uint8_t* r = reached.ptr<uint8_t>(y);
      for (int x = 0; x < reached.cols; ++x) {
        if (!r[x]) continue;
        span[static_cast<size_t>(y)][0] = std::min(span[static_cast<size_t>(y)][0], x);
        span[static_cast<size_t>(y)][1] = x;
      }
    }
  }
}

void NearObstacleDetector::BuildGroundViews(const std::array<cv::Mat, 2>& map_x, const std::array<cv::Mat, 2>& map_y,
                                            const std::array<CameraId, 2>& cams, int step, CornerTable& t) const {
  CornerTable::GroundViews& g = t.ground;
  g.step = step;
  g.mask = EveryNth(t.search_mask, step);
  g.cells = cv::countNonZero(g.mask);
  const cv::Size size = g.mask.size();
  std::array<cv::Mat, 2> gx, gy;
  for (int k = 0; k < 2; ++k) {
    gx[k] = EveryNth(map_x[k], step);
    gy[k] = EveryNth(map_y[k], step);
    g.views[k] = CellTaps::From(gx[k], gy[k], *rig_.cameras[Index(cams[k])]);
  }
  const std::array<cv::Mat, 2> blur = {ViewBlur(gx[0], gy[0]), ViewBlur(gx[1], gy[1])};
  for (int k = 0; k < 2; ++k) {
    cv::Mat level(size, CV_8U, cv::Scalar(0));  // per cell, the index of the level that does it
    for (int y = 0; y < size.height; ++y) {
      for (int x = 0; x < size.width; ++x) {
        if (!g.mask.at<uint8_t>(y, x)) continue;  // unseen: no view to smooth (level 0)
        const double self = blur[k].at<float>(y, x), other = blur[1 - k].at<float>(y, x);
        const double extra = std::sqrt(std::max(0.0, other * other - self * self));
        int best = 0;
        for (int i = 1; i < static_cast<int>(kSmoothSigmas.size()); ++i) {
          if (std::abs(kSmoothSigmas[i] - extra) < std::abs(kSmoothSigmas[best] - extra)) best = i;
        }
        level.at<uint8_t>(y, x) = static_cast<uint8_t>(best);
      }
    }
    for (int i = 1; i < static_cast<int>(kSmoothSigmas.size()); ++i) {
      const cv::Mat at = level == i;
      const cv::Rect box = cv::boundingRect(at);
      if (box.empty()) continue;
      const int reach = static_cast<int>(std::ceil(3 * kSmoothSigmas[i]));
      g.smooth_rect[k][i] = GrownWithin(box, reach, cv::Rect(cv::Point(0, 0), size));
      g.smooth_mask[k][i] = at(g.smooth_rect[k][i]).clone();
    }
  }
  // The calibration check correlates the views at 2 cells of the grid or
  // coarser: these cells when they are, else means of 2 x 2 of them. Under 4
  // each way says nothing about the calibration.
  const cv::Size correlated = step == 1 ? cv::Size(size.width / 2, size.height / 2) : size;
  if (correlated.width >= 4 && correlated.height >= 4) cv::createHanningWindow(g.window, correlated, CV_32F);
}

namespace {
// A continuous header of `size` and `type` over `storage` (a CV_8U row), which
// first grows to hold it when it is too small. The header does not own the
// bytes: it lives no longer than the storage's next growth.
cv::Mat Over(cv::Mat& storage, cv::Size size, int type) {
  const size_t bytes = static_cast<size_t>(size.area()) * CV_ELEM_SIZE(type);
  if (storage.total() < bytes) storage.create(1, static_cast<int>(bytes), CV_8U);
  return cv::Mat(size, type, storage.data);
}
}  // namespace

void NearObstacleDetector::FindStanding(const std::array<cv::Mat, 4>& images, const std::array<cv::Vec3d, 4>& gains,
                                        const std::array<CameraId, 2>& cams, const cv::Rect& zone,
                                        const std::vector<std::vector<Eigen::Vector2d>>& flat, CornerTable& t) const {
  t.ClearLayerCells();
  if (t.layers.empty() || zone.empty()) return;
  // The known flat objects' cells over the zone (empty: none).
  const cv::Rect zone_px = zone + t.search.tl();
  const cv::Mat on_flat = FlatCells(flat, bev_, zone_px);
  cv::Mat standing = t.standing(zone), above = t.above_reference(zone), occluding = t.occluding(zone);
  // The BEV's gains, applied as the views are sampled (the stitcher's fixed point).
  const GainQ gain_a = QuantizeGain(gains[Index(cams[0])]), gain_b = QuantizeGain(gains[Index(cams[1])]);
  const cv::Mat& image_a = images[Index(cams[0])];
  const cv::Mat& image_b = images[Index(cams[1])];
  // The zone's buffers, over the table's scratch storage (continuous).
  CornerTable::Scratch::Zone& store = t.scratch.zone;
  cv::Mat a = Over(store.a, zone.size(), CV_8UC3), b = Over(store.b, zone.size(), CV_8UC3);
  cv::Mat a_past = Over(store.a_past, zone.size(), CV_8UC3);
  cv::Mat b_past = Over(store.b_past, zone.size(), CV_8UC3);
  // Per cell: the views' difference and each view's difference from the ground
  // past the point (three channels), each view's grey (two channels).
  cv::Mat diffs = Over(store.diffs, zone.size(), CV_8UC3);
  cv::Mat greys = Over(store.greys, zone.size(), CV_8UC2);
  cv::Mat box = Over(store.box, zone.size(), CV_8UC3);
  cv::Mat lo = Over(store.lo, zone.size(), CV_8UC2), hi = Over(store.hi, zone.size(), CV_8UC2);
  // With softened views past the point (Layer::soft): the cells that hide the
  // ground as sampled, and around them (store.box_rows: over some of the
  // zone's rows, made where it is used).
  cv::Mat hide_cells = Over(store.hide_cells, zone.size(), CV_8U);
  std::vector<cv::Vec2i>& softened = t.scratch.softened;  // per row SoftenPast read, the columns it changed
  // Per cell, with a reference plane: the views' least box-filtered
  // difference over the layers where the cell stands (255: none).
  const bool reference = !t.reference.valid.empty();
  cv::Mat best_agree;
  if (reference) {
    best_agree = Over(store.best_agree, zone.size(), CV_8U);
    std::memset(best_agree.data, 255, best_agree.total());  // (continuous)
  }
  for (const CornerTable::Layer& layer : t.layers) {
    // (The locating layers come first.) The presence layers only where the
    // locating ones found something hiding the ground, and only while the
    // corner is absent: they locate nothing, so once it is present they
    // would add nothing.
    if (!layer.locates) {
      const int hiding = cv::countNonZero(occluding);
      if (hiding == 0 || Present(t, cv::countNonZero(standing), hiding)) break;
    }
    // The cells a known flat object explains on this layer: through which
    // both cameras' rays land on its footprint (each camera's such cells are
    // the footprint scaled about its nadir), and on the low layers the
    // footprint itself.
    cv::Mat flat_here;
    if (!on_flat.empty()) {
      for (int k = 0; k < 2; ++k) {
        const Eigen::Vector3d& c = t.centres[static_cast<size_t>(k)];
        const cv::Mat seen = FlatCells(flat, bev_, zone_px, c.head<2>(), (c.z() - layer.height_m) / c.z());
        if (k == 0) flat_here = seen;
        else flat_here &= seen;
      }
      if (layer.height_m <= options_.flat_layer_max_m) flat_here |= on_flat;
      if (cv::countNonZero(flat_here) == 0) flat_here.release();  // (none here: no mask to read)
    }
    const std::vector<cv::Vec2i>* span = layer.locates ? &t.layer_span : &t.presence_span;
    layer.at[0].Sample(image_a, zone, a, gain_a, span);
    layer.at[1].Sample(image_b, zone, b, gain_b, span);
    layer.past[0].Sample(image_a, zone, a_past, gain_a, span);
    layer.past[1].Sample(image_b, zone, b_past, gain_b, span);
    // Per cell: how unlike the two views are (mean absolute colour difference of
    // the three channels), how unlike each view is to its own view of the
    // ground past the point, and each view's grey (the channels' mean); the
    // buffers are continuous, so one run over the zone's cells.
    CellDifferences(a.ptr<uint8_t>(), b.ptr<uint8_t>(), a_past.ptr<uint8_t>(), b_past.ptr<uint8_t>(), zone.area(),
                    diffs.ptr<uint8_t>(), greys.ptr<uint8_t>());
    // Differences summed over 3 x 3 cells, so that single cells that agree by
    // chance (two shifted copies of a white pad overlapping) do not count; and
    // the grey range over 3 x 3 of each view: agreement on a plain surface says
    // nothing about where it is (two rays through a point in front of a plain
    // wall both meet the wall).
    BoxFilter3x3(diffs, box);
    MinMax3x3(greys, &lo, &hi);
    // Where a camera sees the ground past the point much sharper than the
    // other camera does, the cells that hide the ground are tested again with
    // that view softened to the other's (its samples at the cells and their
    // neighbours): only those cells can still stand, so only the rows that
    // hold them are marked.
    cv::Mat valid_here = layer.valid(zone);
    cv::Range rows(0, zone.height);
    if (layer.soft[0].cells + layer.soft[1].cells > 0) {
      std::memset(hide_cells.data, 0, hide_cells.total());  // (continuous)
      int first_row = zone.height, last_row = -1;
      for (int y = 0; y < zone.height; ++y) {
        const uint8_t* flat_cell = flat_here.empty() ? nullptr : flat_here.ptr<uint8_t>(y);
        // (The standing cells hide the ground too: both marks in one buffer.)
        if (MarkStanding(box.ptr<uint8_t>(y), lo.ptr<uint8_t>(y), hi.ptr<uint8_t>(y), valid_here.ptr<uint8_t>(y),
                         flat_cell, zone.width, options_.layer_agree, options_.layer_contrast, options_.layer_structure,
                         hide_cells.ptr<uint8_t>(y), nullptr, hide_cells.ptr<uint8_t>(y), 255)) {
          first_row = std::min(first_row, y);
          last_row = y;
        }
      }
      rows = last_row < 0 ? cv::Range(0, 0) : cv::Range(first_row, last_row + 1);
      // The rows the hiding cells' 3 x 3 sums read.
      const cv::Range read(std::max(0, rows.start - 1), std::min(zone.height, rows.end + 1));
      if (rows.size() > 0 && SoftenPast(layer, t.rect.tl() - t.search.tl(), zone, read, hide_cells, {&image_a, &image_b}, {gain_a, gain_b},
                                         {&a_past, &b_past}, &softened)) {
        for (int y = read.start; y < read.end; ++y) {
          const cv::Vec2i& cols = softened[static_cast<size_t>(y - read.start)];
          if (cols[0] > cols[1]) continue;
          const size_t first = static_cast<size_t>(y) * zone.width + cols[0];
          CellDifferences(a.ptr<uint8_t>() + 3 * first, b.ptr<uint8_t>() + 3 * first, a_past.ptr<uint8_t>() + 3 * first,
                          b_past.ptr<uint8_t>() + 3 * first, cols[1] + 1 - cols[0], diffs.ptr<uint8_t>() + 3 * first,
                          greys.ptr<uint8_t>() + 2 * first);
        }
        // The sums over the hiding cells' rows, from the rows around them
        // (at the zone's edges reflected as over the whole zone).
        cv::Mat box_rows = Over(store.box_rows, cv::Size(zone.width, read.size()), CV_8UC3);
        BoxFilter3x3(diffs.rowRange(read), box_rows);
        box_rows.rowRange(rows.start - read.start, rows.end - read.start).copyTo(box.rowRange(rows));
        valid_here = hide_cells;
      }
    }
    for (int y = rows.start; y < rows.end; ++y) {
      const uint8_t* d = box.ptr<uint8_t>(y);
      const uint8_t *l = lo.ptr<uint8_t>(y), *h = hi.ptr<uint8_t>(y);
      const uint8_t* valid = valid_here.ptr<uint8_t>(y);
      const uint8_t* flat_cell = flat_here.empty() ? nullptr : flat_here.ptr<uint8_t>(y);
      MarkStanding(d, l, h, valid, flat_cell, zone.width, options_.layer_agree, options_.layer_contrast,
                   options_.layer_structure, standing.ptr<uint8_t>(y),
                   reference && layer.locates ? best_agree.ptr<uint8_t>(y) : nullptr, occluding.ptr<uint8_t>(y),
                   layer.locates ? kLocated : kPresenceOnly);
    }
  }
  if (!reference) return;
  // The located standing cells whose views agree better on some layer than
  // on the reference plane. The plane's difference is box-filtered as on the
  // layers, and only around the standing cells (their 3 x 3 neighbourhoods;
  // at the zone's edges the filter reflects as over the whole zone): most
  // zones have none.
  const cv::Rect stands = cv::boundingRect(standing);
  if (stands.empty()) return;
  const cv::Rect around = GrownWithin(stands, 1, cv::Rect(cv::Point(0, 0), zone.size()));
  const cv::Rect plane = around + zone.tl();
  a = Over(store.a, plane.size(), CV_8UC3);  // (within the zone: the storage holds it)
  b = Over(store.b, plane.size(), CV_8UC3);
  t.reference.at[0].Sample(image_a, plane, a, gain_a, &t.layer_span);
  t.reference.at[1].Sample(image_b, plane, b, gain_b, &t.layer_span);
  // (Each view as its own ground: only the views' difference is used. The
  // buffers are continuous: one run over the cells.)
  cv::Mat plane_diffs(plane.size(), CV_8UC3), plane_greys(plane.size(), CV_8UC2), views, on_plane;
  CellDifferences(a.ptr<uint8_t>(), b.ptr<uint8_t>(), a.ptr<uint8_t>(), b.ptr<uint8_t>(), plane.area(),
                  plane_diffs.ptr<uint8_t>(), plane_greys.ptr<uint8_t>());
  cv::extractChannel(plane_diffs, views, 0);
  BoxFilter3x3(views, on_plane);
  // Where the plane cannot be compared (at the cell or a neighbour, whose
  // black samples the box filter took in), nothing is taken out of the location.
  on_plane.setTo(255, ~t.reference_comparable(plane));
  for (int y = 0; y < around.height; ++y) {
    const uint8_t* s = standing.ptr<uint8_t>(around.y + y) + around.x;
    const uint8_t* best = best_agree.ptr<uint8_t>(around.y + y) + around.x;
    const uint8_t* p = on_plane.ptr<uint8_t>(y);
    uint8_t* u = above.ptr<uint8_t>(around.y + y) + around.x;
    for (int x = 0; x < around.width; ++x) {
      if (s[x] == kLocated && best[x] < p[x]) u[x] = 255;
    }
  }
}

bool NearObstacleDetector::SoftenPast(const CornerTable::Layer& layer, cv::Point box, const cv::Rect& zone, const cv::Range& rows,
                                      const cv::Mat& hiding, const std::array<const cv::Mat*, 2>& images,
                                      const std::array<GainQ, 2>& gains, const std::array<cv::Mat*, 2>& past,
                                      std::vector<cv::Vec2i>* changed_columns) {
  bool changed = false;
  changed_columns->assign(static_cast<size_t>(rows.size()), cv::Vec2i(zone.width, -1));
  // Per row, the cells' taps (kSoftTaps a cell, then BilinearTaps::kPad
  // harmless ones) and samples (kept from call to call: a frame makes some
  // tens of these calls).
  const size_t most = static_cast<size_t>(kSoftTaps) * zone.width;
  thread_local std::vector<uint8_t> near;  // per column (1 + x), whether rows y - 1 .. y + 1 hold a hiding cell
  thread_local std::vector<int32_t> offset;
  thread_local std::vector<uint32_t> weight;
  thread_local std::vector<uint8_t> samples;
  thread_local std::vector<int> run_cells;  // the row's softened cells (columns of the zone)
  if (offset.size() < most + BilinearTaps::kPad) {
    offset.resize(most + BilinearTaps::kPad);
    weight.resize(most + BilinearTaps::kPad);
    samples.resize(3 * most);
  }
  near.assign(static_cast<size_t>(zone.width) + 2, 0);
  std::array<cv::Mat, 2> src;
  for (int k = 0; k < 2; ++k) {
    if (layer.soft[k].cells > 0) src[k] = images[k]->isContinuous() ? *images[k] : images[k]->clone();
  }
  constexpr double to_fixed = 65536.0 / kSoftStepOne;
  // The rows of the steps (in the region's box) asked for two rows ahead: read
  // cell by cell near the hiding cells, they came cold (session 38: a third
  // of this function's time waited on them).
  auto ask = [&](int zy) {
    const int by = zone.y + zy - box.y;
    const int from = std::max(0, zone.x - box.x);
    for (int k = 0; k < 2; ++k) {
      const cv::Mat& step = layer.soft[k].step;
      if (src[k].empty() || zy >= rows.end || by < 0 || by >= step.rows || from >= step.cols) {
        continue;
      }
      const int to = std::min(step.cols, zone.x + zone.width - box.x);
      const auto* first = reinterpret_cast<const char*>(step.ptr<cv::Vec2s>(by) + from);
      const auto* end = reinterpret_cast<const char*>(step.ptr<cv::Vec2s>(by) + to);
      for (const char* line = first; line < end; line += 64) __builtin_prefetch(line, 0, 3);
      __builtin_prefetch(end - 1, 0, 3);
    }
  };
  ask(rows.start);
  ask(rows.start + 1);
  for (int zy = rows.start; zy < rows.end; ++zy) {
    ask(zy + 2);
    const int by = zone.y + zy - box.y;
    if (by < 0 || by >= layer.soft[0].step.rows) continue;
    const uint8_t* up = hiding.ptr<uint8_t>(std::max(0, zy - 1));
    const uint8_t* mid = hiding.ptr<uint8_t>(zy);
    const uint8_t* down = hiding.ptr<uint8_t>(std::min(zone.height - 1, zy + 1));
    for (int x = 0; x < zone.width; ++x) near[1 + static_cast<size_t>(x)] = up[x] | mid[x] | down[x];
    cv::Vec2i& span = (*changed_columns)[static_cast<size_t>(zy - rows.start)];
    const size_t row_cells = static_cast<size_t>(zone.y + zy) * layer.past[0].grid.width + zone.x;  // (the row's first in the grid)
    for (int k = 0; k < 2; ++k) {
      if (src[k].empty()) continue;
      const BilinearTaps& taps = layer.past[k].taps;
      const size_t row_step = taps.image_step();
      // A line's taps must read 8 bytes of their row and the next (SampleArrays).
      const float last_x = static_cast<float>(taps.image_size().width - 3);
      const float last_y = static_cast<float>(taps.image_size().height - 2);
      const cv::Vec2s* steps = layer.soft[k].step.ptr<cv::Vec2s>(by);
      run_cells.clear();
      for (int zx = 0; zx < zone.width; ++zx) {
        const int bx = zone.x + zx - box.x;
        if (!(near[zx] | near[zx + 1] | near[zx + 2]) || bx < 0 || bx >= layer.soft[k].step.cols) continue;
        const cv::Vec2s s = steps[bx];
        if (s[0] == 0 && s[1] == 0) continue;
        const cv::Point2f centre = taps.Point(row_cells + zx);
        // (The line from -reach to +reach around the view's tap.)
        const float reach_x = 0.5f * (kSoftTaps - 1) * s[0] / kSoftStepOne;
        const float reach_y = 0.5f * (kSoftTaps - 1) * s[1] / kSoftStepOne;
        if (std::min(centre.x - std::abs(reach_x), centre.y - std::abs(reach_y)) < 0 ||
            centre.x + std::abs(reach_x) > last_x || centre.y + std::abs(reach_y) > last_y) {
          continue;  // (a line leaving the image: the view stays as it is)
        }
        const size_t at = static_cast<size_t>(kSoftTaps) * run_cells.size();
        BilinearTaps::LineTaps(std::llround((centre.x - reach_x) * 65536.0), std::llround((centre.y - reach_y) * 65536.0),
                               std::llround(s[0] * to_fixed), std::llround(s[1] * to_fixed), kSoftTaps, row_step,
                               &offset[at], &weight[at]);
        run_cells.push_back(zx);
      }
      if (run_cells.empty()) continue;
      span = {std::min(span[0], run_cells.front()), std::max(span[1], run_cells.back())};
      const size_t n = static_cast<size_t>(kSoftTaps) * run_cells.size();
      // (LineTaps may leave junk past its taps: the padding harmless again.)
      std::fill(offset.begin() + n, offset.begin() + n + BilinearTaps::kPad, 0);
      std::fill(weight.begin() + n, weight.begin() + n + BilinearTaps::kPad, BilinearTaps::Weight(0, 0));
      BilinearTaps::SampleArrays(src[k].data, row_step, offset.data(), weight.data(), static_cast<int>(n), gains[k],
                                 samples.data());
      const std::vector<uint16_t>& falloff = layer.past[k].falloff;
      uint8_t* out = past[k]->ptr<uint8_t>(zy);
      for (size_t i = 0; i < run_cells.size(); ++i) {
        const int zx = run_cells[i];
        const uint8_t* t = samples.data() + 3 * kSoftTaps * i;
        for (int ch = 0; ch < 3; ++ch) {
          int sum = 0;
          for (int j = 0; j < kSoftTaps; ++j) sum += t[3 * j + ch];
          out[3 * zx + ch] = static_cast<uint8_t>((sum + kSoftTaps / 2) / kSoftTaps);
        }
        // (The vignetting undone as CellTaps::Sample undoes it.)
        if (!falloff.empty()) ScaleBytesLoop(out + 3 * zx, falloff.data() + 3 * (row_cells + zx), 3);
      }
      changed = true;
    }
  }
  return changed;
}

bool NearObstacleDetector::Present(const CornerTable& t, int standing, int occluding) const {
  const double cell_m2 = bev_.m_per_px * bev_.m_per_px;
  const double area_m2 = standing * cell_m2, occluding_m2 = occluding * cell_m2;
  return t.present ? area_m2 >= options_.standing_off_m2 || occluding_m2 >= options_.occluding_off_m2
                   : area_m2 >= options_.standing_on_m2 || occluding_m2 >= options_.occluding_on_m2;
}

NearObstacleDetector::Blobs NearObstacleDetector::MarkBlobs(const CornerTable& t) const {
  // Blobs, each followed to its foot: the pixel nearest the body. A blob
  // counts when its foot lies in the region and is not explained by the edge
  // where one camera stops seeing: its nearest pixel away from that edge must
  // be (about) as near as its nearest pixel overall. A smear of something
  // beside the car comes nearest at the edge; a curb along the flank is as near
  // everywhere.
  cv::Mat off = t.raw_off;
  if (t.ground.step > 1) {  // each coarse cell over the cells it stands for
    off = cv::Mat(t.search.size(), CV_8U);
    for (int y = 0; y < off.rows; ++y) {
      const uint8_t* coarse = t.raw_off.ptr<uint8_t>(y / t.ground.step);
      uint8_t* o = off.ptr<uint8_t>(y);
      for (int x = 0; x < off.cols; ++x) o[x] = coarse[x / t.ground.step];
    }
    off &= t.search_mask;  // (a cell's block may reach past what both cameras see)
  }
  cv::Mat labels;
  const int n = cv::connectedComponents(off, labels, 8, CV_32S);
  std::vector<float> near_d(n, 1e9f), foot_d(n, 1e9f);
  std::vector<cv::Point> foot(n);
  std::vector<int> area(n, 0);
  for (int y = 0; y < off.rows; ++y) {
    const int* l = labels.ptr<int>(y);
    const float* d = t.distance.ptr<float>(y);
    const float* c = t.from_cut.ptr<float>(y);
    for (int x = 0; x < off.cols; ++x) {
      if (l[x] == 0) continue;
      ++area[l[x]];
      near_d[l[x]] = std::min(near_d[l[x]], d[x]);
      if (c[x] > options_.cut_margin_m && d[x] < foot_d[l[x]]) foot_d[l[x]] = d[x], foot[l[x]] = {x, y};
    }
  }
  const float tolerance = static_cast<float>(2 * bev_.m_per_px);
  std::vector<uint8_t> counts(n, 0);
  Blobs blobs;
  int best = -1;
  for (int i = 1; i < n; ++i) {
    counts[i] = foot_d[i] < near_d[i] + tolerance && t.in_region.at<uint8_t>(foot[i]) != 0;
    if (!counts[i]) continue;
    blobs.pixels += area[i];
    if (best < 0 || foot_d[i] < foot_d[best]) best = i;
  }
  if (best >= 0) blobs.nearest_m = foot_d[best], blobs.foot = foot[best];
  t.off.setTo(0);
  for (int y = 0; y < off.rows; ++y) {
    const int* l = labels.ptr<int>(y);
    uint8_t* o = t.off.ptr<uint8_t>(y);
    for (int x = 0; x < off.cols; ++x) {
      if (l[x]) o[x] = counts[l[x]] ? 255 : 128;
    }
  }
  t.off_marked = true;
  return blobs;
}

const cv::Mat& NearObstacleDetector::off_ground(Corner c) const {
  const CornerTable& t = corners_[static_cast<int>(c)];
  if (!t.off_marked && !t.raw_off.empty()) MarkBlobs(t);
  return t.off;
}

void NearObstacleDetector::CheckImages(const std::array<cv::Mat, 4>& images) const {
  for (CameraId id : kAllCameras) {
    const cv::Mat& image = images[Index(id)];
    const auto& proj = rig_.cameras[Index(id)];
    if (!image.empty() && proj) CheckCameraImage("NearObstacleDetector", id, image, proj->image_size());
  }
}

void NearObstacleDetector::TakeStateFrom(const NearObstacleDetector& old) {
  frame_ = old.frame_;
  estimated_frame_ = old.estimated_frame_;
  vignetting_ = old.vignetting_;
  if (old.applied_.a2 != 0 || old.applied_.a4 != 0) ApplyVignetting(old.applied_, old.applied_widest_rad_);
  for (size_t c = 0; c < corners_.size(); ++c) {
    corners_[c].present = old.corners_[c].present;
    corners_[c].last_located = old.corners_[c].last_located;  // (vehicle frame: whatever the rig)
  }
}

bool NearObstacleDetector::EstimateVignetting(const std::array<cv::Mat, 4>& images,
                                              const std::array<cv::Vec3d, 4>& gains) {
  CheckImages(images);
  if (estimated_frame_ == frame_) return false;
  estimated_frame_ = frame_;
  if (options_.vignetting_every <= 0 || !has_intrinsics_ || frame_ % options_.vignetting_every != 0) return false;
  UpdateVignetting(images, gains);
  return true;
}

NearObstacleResult NearObstacleDetector::Process(const std::array<cv::Mat, 4>& images,
                                                 const std::array<cv::Vec3d, 4>& gains,
                                                 const std::vector<std::vector<Eigen::Vector2d>>& flat,
                                                 const std::optional<Motion2>& motion) {
  const auto start = std::chrono::steady_clock::now();
  NearObstacleResult out;
  const double px_area = bev_.m_per_px * bev_.m_per_px;
  EstimateVignetting(images, gains);  // (and the images' check: an error before anything changes)
  out.vignetting_at_90 = applied_.At90();
  // The frames arrive cold: each corner's ground views' image lines are asked
  // for a corner ahead (the first corner's now), and the layers' over their
  // zone as soon as it is known. (See CacheLines; bench_obstacles: about
  // 0.89-0.93 of the time without, in runs alternating the two, session 31.)
  auto ask_ground = [&](int c) {
    if (c >= static_cast<int>(corners_.size()) || corners_[static_cast<size_t>(c)].rect.empty()) return;
    const CornerTable& t = corners_[static_cast<size_t>(c)];
    const auto cams = CornerCameras(static_cast<Corner>(c));
    for (int k = 0; k < 2; ++k) {
      t.ground_lines[k].Ask(images[Index(cams[k])], cv::Rect(cv::Point(0, 0), t.ground.mask.size()));
    }
  };
  ask_ground(0);
  // Whether a camera shows no image at all, looked at only when a corner's
  // view of it is flat (once a frame).
  std::array<std::optional<bool>, 4> no_image;
  auto shows_no_image = [&](CameraId id) {
    std::optional<bool>& known = no_image[Index(id)];
    if (!known) known = ImageSpread(images[Index(id)]) < kNoImageSpread;
    return *known;
  };
  for (Corner corner : kAllCorners) {
    ask_ground(static_cast<int>(corner) + 1);
    CornerTable& t = corners_[static_cast<int>(corner)];
    CornerResult& r = out.corners[static_cast<int>(corner)];
    if (t.rect.empty()) {
      r.reason = "the two cameras do not overlap here";
      continue;
    }
    const auto cams = CornerCameras(corner);
    const CornerTable::GroundViews& ground = t.ground;
    // Gain-corrected grey views over ground's cells (z lightly smoothed), and
    // the colour views they are made from (the table's buffers).
    std::array<cv::Mat, 2>& z = t.scratch.z;
    std::array<cv::Mat, 2>& grey = t.scratch.grey;
    std::array<cv::Mat, 2>& colour = t.scratch.colour;
    // The BEV's gains, and after the normalisation below this corner's.
    std::array<cv::Vec3d, 2> view_gain = {gains[Index(cams[0])], gains[Index(cams[1])]};
    // Gain-corrected grey in one pass (the gains per channel, then BT.601
    // luma); returns the grey's standard deviation over the cells both cameras
    // see (as cv::meanStdDev forms it).
    auto grey_view = [&](int k) {
      grey[k].create(ground.mask.size(), CV_8U);
      int64_t sum = 0, sum_sq = 0;
      GainedGrey(colour[k].ptr<uint8_t>(), static_cast<int>(colour[k].total()), LumaWeights(view_gain[k]).data(),
                 grey[k].ptr<uint8_t>(), ground.mask.ptr<uint8_t>(), sum, sum_sq);
      return GreySd(sum, sum_sq, ground.cells);
    };
    bool usable = true;
    for (int k = 0; k < 2 && usable; ++k) {
      const cv::Mat& image = images[Index(cams[k])];
      if (image.empty()) {
        r.reason = std::string(CameraName(cams[k])) + " camera missing";
        usable = false;
        break;
      }
      ground.views[k].Sample(image, cv::Rect(cv::Point(0, 0), ground.mask.size()), colour[k]);
      // A dead (black, flat) camera: nothing to compare; not "absent". A flat
      // view of a working camera is plain ground (an epoxy floor), which the
      // two views compare as any other: the image as a whole tells them apart.
      // (Nor is a flat view next to a textured one a blocked lens: there the
      // other camera often sees an object this one does not, session 32.)
      if (grey_view(k) < kFlatViewSd && shows_no_image(cams[k])) {
        r.reason = std::string(CameraName(cams[k])) + " camera shows no image";
        usable = false;
        break;
      }
    }
    if (usable && options_.normalise_views) {
      // The two views' intensities normalised over the corner's ground: the
      // BEV's gains match the cameras over all four overlaps at once.
      const double offset = GroundRatio(grey[0], grey[1], ground.mask);
      r.view_ratio = std::exp(offset);
      if (offset != 0) {
        view_gain[0] *= std::exp(-offset / 2);
        view_gain[1] *= std::exp(offset / 2);
        for (int k = 0; k < 2; ++k) grey_view(k);
      }
    }
    for (int k = 0; k < 2 && usable; ++k) {
      // As soft as the other view, level by level.
      Gauss3x3(grey[k], z[k]);
      for (int i = 1; i < static_cast<int>(kSmoothSigmas.size()); ++i) {
        const cv::Rect& box = ground.smooth_rect[k][i];
        if (box.empty()) continue;
        cv::Mat soft;
        cv::GaussianBlur(z[k](box), soft, {0, 0}, kSmoothSigmas[i]);
        soft.copyTo(z[k](box), ground.smooth_mask[k][i]);
      }
    }
    if (!usable) {
      t.present = false;
      t.last_located.clear();
      t.raw_off.release();
      t.off.setTo(0);
      t.off_marked = true;
      t.ClearLayerCells();
      continue;
    }
    // A difference that forgives a shift of one cell (of ground's) and the two
    // lenses' different sharpness: how far each view lies outside the other's
    // 3 x 3 range, the smaller of the two.
    std::array<cv::Mat, 2>& lo = t.scratch.lo;
    std::array<cv::Mat, 2>& hi = t.scratch.hi;
    for (int k = 0; k < 2; ++k) {
      MinMax3x3(z[k], &lo[k], &hi[k]);
    }
    // (Over the ground's cells: the mask is 0 or 255.)
    cv::Mat& diff8 = t.scratch.diff8;
    ShiftTolerantDifference(z[0], lo[0], hi[0], z[1], lo[1], hi[1], ground.mask, diff8);
    // (A search area too small to correlate has no window.)
    if (options_.agreement_every > 0 && frame_ % options_.agreement_every == 0 && !ground.window.empty()) {
      // The ground's texture lines up when both calibrations are right.
      std::array<cv::Mat, 2> f;
      r.agreement_texture = 1e9;
      for (int k = 0; k < 2; ++k) {
        z[k].convertTo(f[k], CV_32F);
        cv::Scalar mean, sd;
        cv::meanStdDev(f[k], mean, sd, ground.mask);
        r.agreement_texture = std::min(r.agreement_texture, sd[0]);
        f[k] -= mean;
        f[k].setTo(0, ~ground.mask);
      }
      // Correlated at 2 cells of the grid or coarser (ground's cells when
      // they are, else means of 2 x 2 of them): a calibration's shift spans
      // centimetres, and the transforms cost a twentieth of those over the
      // whole 2 cm grid here (session 19: 0.06 against 1.2-1.9 ms a corner
      // for 61 x 58 against 123 x 117, one core).
      std::array<cv::Mat, 2> coarse = f;
      int pitch = ground.step;  // of `coarse`, in cells of the grid
      if (pitch == 1) {
        const cv::Rect even(0, 0, f[0].cols & ~1, f[0].rows & ~1);
        for (int k = 0; k < 2; ++k) cv::resize(f[k](even), coarse[k], {even.width / 2, even.height / 2}, 0, 0, cv::INTER_AREA);
        pitch = 2;
      }
      double peak = 0;
      const cv::Point2d shift = cv::phaseCorrelate(coarse[0], coarse[1], ground.window, &peak) * pitch;
      // Grid rows run against vehicle x, columns against vehicle y.
      r.agreement_shift_m = Eigen::Vector2d(-shift.y, -shift.x) * bev_.m_per_px;
      r.agreement_peak = std::isfinite(peak) ? peak : 0.0;
      r.agreement_measured = true;
    }
    r.threshold = std::max(OtsuThreshold(diff8, ground.cells), options_.threshold_floor);
    // The cells over a threshold (a buffer of their own), opened over 3 x 3
    // cells of the grid (6 cm), or on ground's coarser cells over as many of
    // them as span that (2 x 2 at 4 cm).
    auto off_ground = [&](int threshold, bool opened) {
      cv::Mat cells, eroded;
      cv::threshold(diff8, cells, threshold, 255, cv::THRESH_BINARY);
      if (!opened) return cells;
      if (ground.step == 1) {
        MinMax3x3(cells, &eroded, nullptr);
        MinMax3x3(eroded, nullptr, &cells);
      } else if (const int span = (3 + ground.step - 1) / ground.step; span == 2) {
        Open2x2(cells, eroded);
        cells = eroded;
      } else if (span > 1) {
        // (Anchored at opposite corners: cv::morphologyEx's opening with an even
        // kernel moves the result a cell towards +x, +y.)
        const cv::Mat square = cv::Mat::ones(span, span, CV_8U);
        cv::erode(cells, eroded, square, {0, 0});
        cv::dilate(eroded, cells, square, {span - 1, span - 1});
      }
      return cells;
    };
    const cv::Mat off = off_ground(r.threshold, true);
    r.off_fraction = static_cast<double>(cv::countNonZero(off)) / std::max(1, ground.cells);
    t.raw_off = off;
    t.off_marked = false;
    r.status = StageStatus::kOk;
    if (t.layers.empty()) {
      t.last_located.clear();  // (nothing is carried without layers)
      // A ground-only calibration decides by the blobs whose foot is in the
      // region. What differs inside a known flat object is its raised top, and
      // with no heights to tell, all of it is left out (off_fraction above
      // still counts it).
      if (const cv::Mat on_flat = FlatCells(flat, bev_, t.search); !on_flat.empty()) t.raw_off.setTo(0, on_flat);
      const Blobs blobs = MarkBlobs(t);
      r.pixels = blobs.pixels;
      const double area_m2 = r.pixels * px_area;
      t.present = t.present ? area_m2 >= options_.off_area_m2 : area_m2 >= options_.on_area_m2;
      r.present = t.present && blobs.pixels > 0;
      t.present = r.present;
      if (r.present) {
        r.distance_m = blobs.nearest_m;
        r.closest_m = bev_.VehicleFromPixel(Eigen::Vector2d(blobs.foot.x + t.search.x, blobs.foot.y + t.search.y));
      }
      continue;
    }
    // A 3-D calibration: present when points of the region stand above the
    // ground (the off-ground pixels only show where to look; their blobs,
    // which show what smears, are marked only when an overlay asks).
    // Only near what the ground view already finds off the ground: an object
    // in the region shows there, and the layers cost more than the rest. Off
    // the ground by the threshold's floor, not by Otsu's threshold: something
    // bright elsewhere in the search box (a parked car's windows) lifts that
    // above what a plain dark object in the region differs by, and the layers
    // then never looked at it (session 26, on the 2 cm grid with the opening;
    // CI size: 67 -> 63 wrong corner-frames of the issue's 11 scenarios; full
    // size 73 -> 70; the time within the noise). On ground's coarser cells
    // they are not opened: where to look, not what counts (see
    // NearObstacleOptions::ground_step).
    const bool open_zone = ground.step == 1;
    const bool reuse = open_zone && r.threshold == options_.threshold_floor;  // `off` is those cells
    const cv::Rect off_box =
        ground.InSearch(cv::boundingRect(reuse ? off : off_ground(options_.threshold_floor, open_zone)));
    const int reach = static_cast<int>(std::lround(options_.layer_reach_m / bev_.m_per_px));
    const cv::Rect zone = off_box.empty() ? cv::Rect() : GrownWithin(off_box, reach, t.rect - t.search.tl());
    std::array<cv::Vec3d, 4> corner_gains = gains;
    for (int k = 0; k < 2; ++k) corner_gains[Index(cams[k])] = view_gain[k];
    if (!zone.empty()) {
      for (int k = 0; k < 2; ++k) t.layer_lines[k].Ask(images[Index(cams[k])], zone);
    }
    FindStanding(images, corner_gains, cams, zone, flat, t);
    r.pixels = cv::countNonZero(t.standing);
    r.occluding_pixels = cv::countNonZero(t.occluding);
    const bool was_present = t.present;
    t.present = Present(t, r.pixels, r.occluding_pixels);
    if (!t.present && was_present && r.occluding_pixels > 0 && motion && options_.carry_min_cells > 0) {
      // Still present where enough of the last frame's located cells, carried
      // by the motion, lie in the region (NearObstacleOptions::carry_min_cells).
      int inside = 0;
      for (const Eigen::Vector2d& g : t.last_located) {
        const Eigen::Vector2d p = bev_.PixelFromVehicle(IntoCurrentFrame(*motion, g));
        const cv::Point cell(static_cast<int>(std::lround(p.x())) - t.search.x,
                             static_cast<int>(std::lround(p.y())) - t.search.y);
        if (cell.inside(cv::Rect(cv::Point(0, 0), t.in_region.size())) && t.in_region.at<uint8_t>(cell)) ++inside;
      }
      t.present = inside >= options_.carry_min_cells;
      r.carried = t.present;
    }
    t.last_located.clear();  // (refilled below from a present corner's located cells)
    r.present = t.present;
    if (r.present) {
      // Located by the locating layers' cells alone (the presence layers run
      // only where some of those occlude, so there is always one). Of those,
      // by the occluding cells when fewer stand than would switch the corner
      // on (whatever the hysteresis: a plain surface, where the few that
      // stand were stray cells, 0.3-0.8 m off in nod_parked_cars at CI size);
      // else by the standing cells above the reference plane when there are
      // any, else by all standing cells.
      cv::Mat standing, occluding;
      cv::compare(t.standing, kLocated, standing, cv::CMP_EQ);
      cv::compare(t.occluding, kLocated, occluding, cv::CMP_EQ);
      // What the next frame may carry; a frame carried keeps nothing to carry
      // on: at most one frame in a row (else one stray located cell and some
      // occluding cell would hold a standing car's corner for ever).
      if (!r.carried) {
        std::vector<cv::Point> cells;
        cv::findNonZero(standing, cells);
        for (const cv::Point& c : cells) {
          t.last_located.push_back(bev_.VehicleFromPixel(Eigen::Vector2d(c.x + t.search.x, c.y + t.search.y)));
        }
      }
      const cv::Mat& locate = cv::countNonZero(standing) * px_area < options_.standing_on_m2 ? occluding
                              : cv::countNonZero(t.above_reference) > 0                      ? t.above_reference
                                                                                             : standing;
      float nearest = 1e9f;
      cv::Point at;
      for (int y = zone.y; y < zone.y + zone.height; ++y) {
        const uint8_t* s = locate.ptr<uint8_t>(y);
        const float* d = t.distance.ptr<float>(y);
        for (int x = zone.x; x < zone.x + zone.width; ++x) {
          if (s[x] && d[x] < nearest) nearest = d[x], at = {x, y};
        }
      }
      r.distance_m = nearest;
      r.closest_m = bev_.VehicleFromPixel(Eigen::Vector2d(at.x + t.search.x, at.y + t.search.y));
      // A long object: the nearest located cell of each grid row (rows run
      // along x: offsets out from the side) and of each column (offsets out
      // from the bumper); by the cells that locate the point where they make
      // an edge (the occluding ones, else those above the reference plane),
      // else by all standing cells (a face down to the ground, like a curb's,
      // agrees as well on the reference plane as on the layers).
      const int lines = static_cast<int>(std::ceil(options_.long_min_m / bev_.m_per_px - 1e-9));
      const int run = std::max(1, static_cast<int>(std::lround(options_.long_run_m / bev_.m_per_px)));
      auto edges = [&](const cv::Mat& cells) {
        constexpr double kNone = std::numeric_limits<double>::infinity();
        std::vector<double> row_nearest(zone.height, kNone), col_nearest(zone.width, kNone);
        bool beside = false, ahead = false;
        for (int y = zone.y; y < zone.y + zone.height; ++y) {
          const uint8_t* s = cells.ptr<uint8_t>(y);
          const uint8_t* in = t.in_region.ptr<uint8_t>(y);
          for (int x = zone.x; x < zone.x + zone.width; ++x) {
            if (!s[x] || !in[x]) continue;
            const Eigen::Vector2d g = bev_.VehicleFromPixel(Eigen::Vector2d(x + t.search.x, y + t.search.y));
            const double lateral = LateralOffset(rig_, corner, g), longitudinal = LongitudinalOffset(rig_, corner, g);
            row_nearest[y - zone.y] = std::min(row_nearest[y - zone.y], lateral);
            col_nearest[x - zone.x] = std::min(col_nearest[x - zone.x], longitudinal);
            // Only an edge that reaches along the body (NearObstacleOptions::long_reach_m).
            beside = beside || longitudinal <= options_.long_reach_m;
            ahead = ahead || lateral <= options_.long_reach_m;
          }
        }
        constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
        return std::pair{beside ? LongEdge(row_nearest, lines, run) : kNaN, ahead ? LongEdge(col_nearest, lines, run) : kNaN};
      };
      std::tie(r.lateral_m, r.longitudinal_m) = edges(locate);
      if (&locate != &standing && !(std::isfinite(r.lateral_m) && std::isfinite(r.longitudinal_m))) {
        const auto [lateral, longitudinal] = edges(standing);
        if (!std::isfinite(r.lateral_m)) r.lateral_m = lateral;
        if (!std::isfinite(r.longitudinal_m)) r.longitudinal_m = longitudinal;
      }
    }
  }
  ++frame_;
  out.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  return out;
}

}  // namespace avm
