#include "core/birdseye/bilinear_taps.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <stdexcept>
#include <string>

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#define AVM_HAVE_X86 1
#endif

namespace avm {
namespace {

constexpr int kFracBits = BilinearTaps::kFracBits;
constexpr int kOne = 1 << kFracBits;
// A bilinear sample carries 2 * kFracBits fraction bits, a gain 8.
constexpr int kSampleShift = 2 * kFracBits + 8;
constexpr int kBlendShift = 2 * kFracBits;  // gained sample -> 1/256 grey level
constexpr int32_t kWhite = 255 << 8;        // each camera saturates before the blend
// With per-tap factors (1/2^kFactorBits): the gained sample to 1/256 grey
// level (kBlendShift), then times the factor, then to grey levels.
constexpr int kFactorBits = BilinearTaps::kFactorBits;
constexpr int kFactoredShift = 8 + kFactorBits;

std::atomic<bool> force_scalar{false};
std::atomic<bool> force_avx2{false};

// A tap's four neighbour weights (top-left, top-right, bottom-left,
// bottom-right), products of its fractions: the bilinear sum is exactly the
// vector path's (top * wy0 + bottom * wy1).
struct Weights4 {
  int32_t w00, w01, w10, w11;
  explicit Weights4(uint32_t w) {
    const int32_t wx0 = w & 0xff, wx1 = (w >> 8) & 0xff, wy0 = (w >> 16) & 0xff, wy1 = w >> 24;
    w00 = wx0 * wy0, w01 = wx1 * wy0, w10 = wx0 * wy1, w11 = wx1 * wy1;
  }
  // One channel in units of 2^-(2 kFracBits) grey level.
  int32_t operator()(const uint8_t* p, size_t step, int ch) const {
    return p[ch] * w00 + p[ch + 3] * w01 + p[step + ch] * w10 + p[step + ch + 3] * w11;
  }
};

void SampleScalar(const uint8_t* image, size_t step, const int32_t* offset, const uint32_t* weight, int n,
                  const GainQ& gain, uint8_t* dst, const uint16_t* factor) {
  for (int k = 0; k < n; ++k) {
    const uint8_t* p = image + offset[k];
    const Weights4 w(weight[k]);
    for (int ch = 0; ch < 3; ++ch) {
      const uint32_t gained = static_cast<uint32_t>(w(p, step, ch) * gain.bgr[ch]);
      uint32_t v;
      if (factor) {
        const uint32_t g = (gained + (1u << (kBlendShift - 1))) >> kBlendShift;
        v = (g * factor[k] + (1u << (kFactoredShift - 1))) >> kFactoredShift;
      } else {
        v = (gained + (1u << (kSampleShift - 1))) >> kSampleShift;
      }
      dst[3 * k + ch] = static_cast<uint8_t>(std::min<uint32_t>(v, 255));
    }
  }
}

void BlendScalar(const uint8_t* image_a, size_t step_a, const int32_t* offset_a, const uint32_t* weight_a,
                 const GainQ& gain_a, const uint8_t* image_b, size_t step_b, const int32_t* offset_b,
                 const uint32_t* weight_b, const GainQ& gain_b, const uint16_t* blend, int n, uint8_t* dst,
                 const uint16_t* factor_a, const uint16_t* factor_b) {
  // A gained sample in 1/256 grey level, times its factor where there is one.
  auto side = [](int32_t gained, const uint16_t* factor, int k) {
    const int32_t v = (gained + (1 << (kBlendShift - 1))) >> kBlendShift;
    if (!factor) return std::min(v, kWhite);
    return std::min((v * factor[k] + (1 << (kFactorBits - 1))) >> kFactorBits, kWhite);
  };
  for (int k = 0; k < n; ++k) {
    const uint8_t* pa = image_a + offset_a[k];
    const uint8_t* pb = image_b + offset_b[k];
    const Weights4 ua(weight_a[k]), ub(weight_b[k]);
    const int32_t wa = blend[k], wb = 256 - wa;
    for (int ch = 0; ch < 3; ++ch) {
      const int32_t a = side(ua(pa, step_a, ch) * gain_a.bgr[ch], factor_a, k);
      const int32_t b = side(ub(pb, step_b, ch) * gain_b.bgr[ch], factor_b, k);
      const int32_t v = (a * wa + b * wb + (1 << 15)) >> 16;
      dst[3 * k + ch] = static_cast<uint8_t>(std::min(v, 255));
    }
  }
}

#ifdef AVM_HAVE_X86
bool HaveAvx2() {
  static const bool have = __builtin_cpu_supports("avx2");
  return have;
}

// Eight taps: four dword lanes per pixel (B, G, R, junk) in Weights4's units,
// as r0 = pixels 0|4, r1 = 1|5, r2 = 2|6, r3 = 3|7 (the two 128-bit halves).
// Every tap must read 8 bytes from its top-left neighbour in both rows
// (BilinearTaps::wide()): one 8-byte load per row holds both neighbours. Plain
// loads beat a 64-bit gather here (1.29 against 1.46 ns a sample).
__attribute__((target("avx2"), always_inline)) inline void Bilinear8(const uint8_t* image, size_t step, const int32_t* offset,
                                                          const uint32_t* weight, __m256i r[4]) {
  // Tap k's weights sit in dword k % 4 of lane k / 4, so one in-lane shuffle
  // spreads taps i and i + 4 over r[i]'s two lanes.
  const __m256i w = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(weight));
  // A lane holds a tap's 8 bytes of its top row, then 8 of the next: (left,
  // right) byte pairs per channel, top then bottom (bytes 6, 7, 14, 15 junk).
  const __m256i pairs = _mm256_setr_epi8(0, 3, 8, 11, 1, 4, 9, 12, 2, 5, 10, 13, 6, 7, 14, 15, 0, 3, 8, 11, 1, 4, 9, 12,
                                         2, 5, 10, 13, 6, 7, 14, 15);
  const __m256i wx_index = _mm256_setr_epi8(0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0, 1,
                                            0, 1, 0, 1, 0, 1);
  const __m256i wy_index = _mm256_setr_epi8(2, -128, 3, -128, 2, -128, 3, -128, 2, -128, 3, -128, 2, -128, 3, -128, 2,
                                            -128, 3, -128, 2, -128, 3, -128, 2, -128, 3, -128, 2, -128, 3, -128);
  auto rows = [&](int i) {  // tap i's two rows, 8 bytes each
    const uint8_t* p = image + offset[i];
    return _mm_castpd_si128(_mm_loadh_pd(_mm_castsi128_pd(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(p))),
                                         reinterpret_cast<const double*>(p + step)));
  };
  for (int i = 0; i < 4; ++i) {
    const __m256i px = _mm256_inserti128_si256(_mm256_castsi128_si256(rows(i)), rows(i + 4), 1);
    const __m256i tap = _mm256_set1_epi8(static_cast<char>(4 * i));
    const __m256i h = _mm256_maddubs_epi16(_mm256_shuffle_epi8(px, pairs),
                                           _mm256_shuffle_epi8(w, _mm256_add_epi8(wx_index, tap)));
    r[i] = _mm256_madd_epi16(h, _mm256_shuffle_epi8(w, _mm256_or_si256(wy_index, tap)));
  }
}

__attribute__((target("avx2"), always_inline)) inline __m256i GainVector(const GainQ& g) {
  return _mm256_setr_epi32(g.bgr[0], g.bgr[1], g.bgr[2], 0, g.bgr[0], g.bgr[1], g.bgr[2], 0);
}

// Packs r0..r3 (values 0..255 or more, saturated) to 8 BGR pixels: 24 bytes at
// dst, and the 4 bytes past them overwritten with junk, so a chunk is stored in
// place only where the run has room for 28 bytes (10 pixels) from its start.
constexpr int kChunkRoom = 10;
__attribute__((target("avx2"), always_inline)) inline void Store8(const __m256i r[4], uint8_t* dst) {
  const __m256i bytes = _mm256_packus_epi16(_mm256_packus_epi32(r[0], r[1]), _mm256_packus_epi32(r[2], r[3]));
  const char z = static_cast<char>(0x80);
  const __m256i bgr = _mm256_shuffle_epi8(
      bytes, _mm256_setr_epi8(0, 1, 2, 4, 5, 6, 8, 9, 10, 12, 13, 14, z, z, z, z, 0, 1, 2, 4, 5, 6, 8, 9, 10, 12, 13, 14,
                              z, z, z, z));
  _mm_storeu_si128(reinterpret_cast<__m128i*>(dst), _mm256_castsi256_si128(bgr));
  _mm_storeu_si128(reinterpret_cast<__m128i*>(dst + 12), _mm256_extracti128_si256(bgr, 1));
}

// One side of a sampling pass: an image and the taps into it.
struct Side {
  const uint8_t* image;
  size_t step;
  const int32_t* offset;
  const uint32_t* weight;
  const uint16_t* factor = nullptr;  // per tap (1/2^kFactorBits), or none
};

// Eight taps' factors, each repeated over its pixel's four lanes in r's order
// (f[0] for pixels 0|4, f[1] for 1|5, ...).
__attribute__((target("avx2"), always_inline)) inline void Factors8(const uint16_t* factor, __m256i f[4]) {
  const __m256i v = _mm256_cvtepu16_epi32(_mm_loadu_si128(reinterpret_cast<const __m128i*>(factor)));
  f[0] = _mm256_shuffle_epi32(v, 0x00);
  f[1] = _mm256_shuffle_epi32(v, 0x55);
  f[2] = _mm256_shuffle_epi32(v, 0xAA);
  f[3] = _mm256_shuffle_epi32(v, 0xFF);
}

// No software prefetch of the taps' image rows: asking for every other tap's
// two rows 16 taps ahead (sessions 8-22) cost more instructions than it saved
// in waits, warm images or cold (paired runs in one process, session 23).
__attribute__((target("avx2"), always_inline)) inline void Gather8(const Side& s, int k, __m256i r[4]) {
  Bilinear8(s.image, s.step, s.offset + k, s.weight + k, r);
}

template <bool kFactored>
__attribute__((target("avx2"), always_inline)) inline void SampleChunk(const Side& side, int k, __m256i gain, uint8_t* dst) {
  __m256i r[4];
  Gather8(side, k, r);
  if constexpr (kFactored) {
    const __m256i round = _mm256_set1_epi32(1 << (kBlendShift - 1));
    const __m256i round_f = _mm256_set1_epi32(1 << (kFactoredShift - 1));
    __m256i f[4];
    Factors8(side.factor + k, f);
    for (int i = 0; i < 4; ++i) {
      const __m256i g = _mm256_srli_epi32(_mm256_add_epi32(_mm256_mullo_epi32(r[i], gain), round), kBlendShift);
      r[i] = _mm256_srli_epi32(_mm256_add_epi32(_mm256_mullo_epi32(g, f[i]), round_f), kFactoredShift);
    }
  } else {
    const __m256i round = _mm256_set1_epi32(1 << (kSampleShift - 1));
    for (__m256i& v : r) v = _mm256_srli_epi32(_mm256_add_epi32(_mm256_mullo_epi32(v, gain), round), kSampleShift);
  }
  Store8(r, dst);
}

template <bool kFactored>
__attribute__((target("avx2"))) void SampleAvx2(const Side& side, int n, const GainQ& gain, uint8_t* dst) {
  const __m256i g = GainVector(gain);
  int k = 0;
  for (; k + kChunkRoom <= n; k += 8) SampleChunk<kFactored>(side, k, g, dst + 3 * k);
  for (; k < n; k += 8) {  // the last pixels through a buffer: nothing past the run is written
    uint8_t buffer[32];
    SampleChunk<kFactored>(side, k, g, buffer);
    std::memcpy(dst + 3 * k, buffer, 3 * static_cast<size_t>(std::min(8, n - k)));
  }
}

template <bool kFactored>
__attribute__((target("avx2"), always_inline)) inline void BlendChunk(const Side& sa, const Side& sb, int k, __m256i ga,
                                                        __m256i gb, const uint16_t* blend, uint8_t* dst) {
  const __m256i round = _mm256_set1_epi32(1 << (kBlendShift - 1));
  const __m256i round_blend = _mm256_set1_epi32(1 << 15);
  const __m256i full = _mm256_set1_epi32(256);
  const __m256i white = _mm256_set1_epi32(kWhite);
  __m256i a[4], b[4];
  Gather8(sa, k, a);
  Gather8(sb, k, b);
  const __m256i wa = _mm256_cvtepu16_epi32(_mm_loadu_si128(reinterpret_cast<const __m128i*>(blend + k)));
  const __m256i was[4] = {_mm256_shuffle_epi32(wa, 0x00), _mm256_shuffle_epi32(wa, 0x55),
                          _mm256_shuffle_epi32(wa, 0xAA), _mm256_shuffle_epi32(wa, 0xFF)};
  __m256i fa[4], fb[4];
  if constexpr (kFactored) {
    Factors8(sa.factor + k, fa);
    Factors8(sb.factor + k, fb);
  }
  const __m256i round_f = _mm256_set1_epi32(1 << (kFactorBits - 1));
  for (int i = 0; i < 4; ++i) {
    __m256i va = _mm256_srli_epi32(_mm256_add_epi32(_mm256_mullo_epi32(a[i], ga), round), kBlendShift);
    __m256i vb = _mm256_srli_epi32(_mm256_add_epi32(_mm256_mullo_epi32(b[i], gb), round), kBlendShift);
    if constexpr (kFactored) {
      va = _mm256_srli_epi32(_mm256_add_epi32(_mm256_mullo_epi32(va, fa[i]), round_f), kFactorBits);
      vb = _mm256_srli_epi32(_mm256_add_epi32(_mm256_mullo_epi32(vb, fb[i]), round_f), kFactorBits);
    }
    va = _mm256_min_epi32(va, white);
    vb = _mm256_min_epi32(vb, white);
    const __m256i sum =
        _mm256_add_epi32(_mm256_mullo_epi32(va, was[i]), _mm256_mullo_epi32(vb, _mm256_sub_epi32(full, was[i])));
    a[i] = _mm256_srli_epi32(_mm256_add_epi32(sum, round_blend), 16);
  }
  Store8(a, dst);
}

template <bool kFactored>
__attribute__((target("avx2"))) void BlendAvx2(const Side& sa, const GainQ& gain_a, const Side& sb,
                                               const GainQ& gain_b, const uint16_t* blend, int n, uint8_t* dst) {
  const __m256i ga = GainVector(gain_a), gb = GainVector(gain_b);
  int k = 0;
  for (; k + kChunkRoom <= n; k += 8) BlendChunk<kFactored>(sa, sb, k, ga, gb, blend, dst + 3 * k);
  for (; k < n; k += 8) {
    uint8_t buffer[32];
    BlendChunk<kFactored>(sa, sb, k, ga, gb, blend, buffer);
    std::memcpy(dst + 3 * k, buffer, 3 * static_cast<size_t>(std::min(8, n - k)));
  }
}

__attribute__((target("avx2"))) void LineTapsAvx2(int32_t x, int32_t y, int32_t dx, int32_t dy, int n, int32_t step,
                                                  int32_t* offset, uint32_t* weight) {
  const __m256i lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
  __m256i vx = _mm256_add_epi32(_mm256_set1_epi32(x), _mm256_mullo_epi32(lane, _mm256_set1_epi32(dx)));
  __m256i vy = _mm256_add_epi32(_mm256_set1_epi32(y), _mm256_mullo_epi32(lane, _mm256_set1_epi32(dy)));
  const __m256i dx8 = _mm256_set1_epi32(8 * dx), dy8 = _mm256_set1_epi32(8 * dy);
  const __m256i half = _mm256_set1_epi32(1 << (15 - kFracBits)), frac = _mm256_set1_epi32(kOne - 1);
  const __m256i one = _mm256_set1_epi32(kOne), vstep = _mm256_set1_epi32(step);
  for (int k = 0; k < n; k += 8) {
    const __m256i tx = _mm256_srai_epi32(_mm256_add_epi32(vx, half), 16 - kFracBits);
    const __m256i ty = _mm256_srai_epi32(_mm256_add_epi32(vy, half), 16 - kFracBits);
    const __m256i fx = _mm256_and_si256(tx, frac), fy = _mm256_and_si256(ty, frac);
    const __m256i x0 = _mm256_srai_epi32(tx, kFracBits), y0 = _mm256_srai_epi32(ty, kFracBits);
    const __m256i off = _mm256_add_epi32(_mm256_mullo_epi32(y0, vstep), _mm256_add_epi32(x0, _mm256_add_epi32(x0, x0)));
    const __m256i w = _mm256_or_si256(_mm256_or_si256(_mm256_sub_epi32(one, fx), _mm256_slli_epi32(fx, 8)),
                                      _mm256_or_si256(_mm256_slli_epi32(_mm256_sub_epi32(one, fy), 16), _mm256_slli_epi32(fy, 24)));
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(offset + k), off);
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(weight + k), w);
    vx = _mm256_add_epi32(vx, dx8);
    vy = _mm256_add_epi32(vy, dy8);
  }
}

// The blend sixteen taps at a time where the CPU has AVX-512 (F and BW):
// Bilinear8's scheme over four 128-bit lanes, the same arithmetic, the same
// bytes. On this project's box (AMD EPYC, Zen 5) the wider registers, and
// twice as many, make the blend kernel 1.4x as fast with its data in the
// caches (bench_stitch BM_BlendKernelHot/0 against /1), and a stitch of cold
// frames about 4 % faster, where it waits on memory more than on arithmetic.
// Sampling alone gained 8 % in the kernel and lost in the near-obstacle
// detector's short runs (each split into 16s and a tail), so it stays AVX2.
#define AVM_AVX512 target("avx2,avx512f,avx512bw")
// GCC 12's AVX-512 headers initialise their "undefined" vectors from
// themselves, which -Wuninitialized reports in every intrinsic that takes one
// (GCC bug 105593).
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wuninitialized"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"

bool HaveAvx512() {
  static const bool have = __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw");
  return have;
}

// r[i] holds taps i, 4 + i, 8 + i and 12 + i in its four lanes (four dword
// lanes per pixel: B, G, R, junk); every tap must read 8 bytes from its
// top-left neighbour in both rows, as for Bilinear8.
__attribute__((AVM_AVX512, always_inline)) inline void Bilinear16(const uint8_t* image, size_t step,
                                                                  const int32_t* offset,
                                                                  const uint32_t* weight,
                                                                  __m512i r[4]) {
  const __m512i w = _mm512_loadu_si512(weight);
  const __m512i pairs =
      _mm512_broadcast_i32x4(_mm_setr_epi8(0, 3, 8, 11, 1, 4, 9, 12, 2, 5, 10, 13, 6, 7, 14, 15));
  const __m512i wx_index =
      _mm512_broadcast_i32x4(_mm_setr_epi8(0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 0, 1));
  const __m512i wy_index = _mm512_broadcast_i32x4(
      _mm_setr_epi8(2, -128, 3, -128, 2, -128, 3, -128, 2, -128, 3, -128, 2, -128, 3, -128));
  auto rows = [&](int i) {  // tap i's two rows, 8 bytes each (SSE2 alone)
    const uint8_t* p = image + offset[i];
    return _mm_castpd_si128(
        _mm_loadh_pd(_mm_castsi128_pd(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(p))),
                     reinterpret_cast<const double*>(p + step)));
  };
  for (int i = 0; i < 4; ++i) {
    const __m256i low = _mm256_inserti128_si256(_mm256_castsi128_si256(rows(i)), rows(i + 4), 1);
    const __m256i high =
        _mm256_inserti128_si256(_mm256_castsi128_si256(rows(i + 8)), rows(i + 12), 1);
    const __m512i px = _mm512_inserti64x4(_mm512_castsi256_si512(low), high, 1);
    const __m512i tap = _mm512_set1_epi8(static_cast<char>(4 * i));
    const __m512i h = _mm512_maddubs_epi16(_mm512_shuffle_epi8(px, pairs),
                                           _mm512_shuffle_epi8(w, _mm512_add_epi8(wx_index, tap)));
    r[i] = _mm512_madd_epi16(h, _mm512_shuffle_epi8(w, _mm512_or_si512(wy_index, tap)));
  }
}

__attribute__((AVM_AVX512, always_inline)) inline __m512i GainVector16(const GainQ& g) {
  return _mm512_broadcast_i32x4(_mm_setr_epi32(g.bgr[0], g.bgr[1], g.bgr[2], 0));
}

// Of a per-tap array of 16 (factors or blend weights, 16-bit), each tap's
// value over its pixel's four dword lanes in r's order.
__attribute__((AVM_AVX512, always_inline)) inline void Spread16(const uint16_t* values,
                                                                __m512i f[4]) {
  const __m512i v =
      _mm512_cvtepu16_epi32(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(values)));
  f[0] = _mm512_shuffle_epi32(v, static_cast<_MM_PERM_ENUM>(0x00));
  f[1] = _mm512_shuffle_epi32(v, static_cast<_MM_PERM_ENUM>(0x55));
  f[2] = _mm512_shuffle_epi32(v, static_cast<_MM_PERM_ENUM>(0xAA));
  f[3] = _mm512_shuffle_epi32(v, static_cast<_MM_PERM_ENUM>(0xFF));
}

// Packs r0..r3 (saturated) to 16 BGR pixels: exactly the 48 bytes at dst.
__attribute__((AVM_AVX512, always_inline)) inline void Store16(const __m512i r[4], uint8_t* dst) {
  const __m512i bytes =
      _mm512_packus_epi16(_mm512_packus_epi32(r[0], r[1]), _mm512_packus_epi32(r[2], r[3]));
  const char z = static_cast<char>(0x80);
  const __m512i bgr = _mm512_shuffle_epi8(
      bytes,
      _mm512_broadcast_i32x4(_mm_setr_epi8(0, 1, 2, 4, 5, 6, 8, 9, 10, 12, 13, 14, z, z, z, z)));
  // Each lane's 12 bytes, one after another.
  const __m512i packed = _mm512_permutexvar_epi32(
      _mm512_setr_epi32(0, 1, 2, 4, 5, 6, 8, 9, 10, 12, 13, 14, 3, 7, 11, 15), bgr);
  _mm256_storeu_si256(reinterpret_cast<__m256i*>(dst), _mm512_castsi512_si256(packed));
  _mm_storeu_si128(reinterpret_cast<__m128i*>(dst + 32), _mm512_extracti32x4_epi32(packed, 2));
}

// The side's taps from k on.
Side From(const Side& s, int k) {
  return {s.image, s.step, s.offset + k, s.weight + k, s.factor ? s.factor + k : nullptr};
}

template <bool kFactored>
__attribute__((AVM_AVX512, always_inline)) inline void BlendChunk16(const Side& sa, const Side& sb,
                                                                    int k, __m512i ga, __m512i gb,
                                                                    const uint16_t* blend,
                                                                    uint8_t* dst) {
  const __m512i round = _mm512_set1_epi32(1 << (kBlendShift - 1));
  const __m512i round_blend = _mm512_set1_epi32(1 << 15);
  const __m512i full = _mm512_set1_epi32(256);
  const __m512i white = _mm512_set1_epi32(kWhite);
  const __m512i round_f = _mm512_set1_epi32(1 << (kFactorBits - 1));
  __m512i a[4], b[4], was[4], fa[4], fb[4];
  Bilinear16(sa.image, sa.step, sa.offset + k, sa.weight + k, a);
  Bilinear16(sb.image, sb.step, sb.offset + k, sb.weight + k, b);
  Spread16(blend + k, was);
  if constexpr (kFactored) {
    Spread16(sa.factor + k, fa);
    Spread16(sb.factor + k, fb);
  }
  for (int i = 0; i < 4; ++i) {
    __m512i va =
        _mm512_srli_epi32(_mm512_add_epi32(_mm512_mullo_epi32(a[i], ga), round), kBlendShift);
    __m512i vb =
        _mm512_srli_epi32(_mm512_add_epi32(_mm512_mullo_epi32(b[i], gb), round), kBlendShift);
    if constexpr (kFactored) {
      va = _mm512_srli_epi32(_mm512_add_epi32(_mm512_mullo_epi32(va, fa[i]), round_f), kFactorBits);
      vb = _mm512_srli_epi32(_mm512_add_epi32(_mm512_mullo_epi32(vb, fb[i]), round_f), kFactorBits);
    }
    va = _mm512_min_epi32(va, white);
    vb = _mm512_min_epi32(vb, white);
    const __m512i sum = _mm512_add_epi32(_mm512_mullo_epi32(va, was[i]),
                                         _mm512_mullo_epi32(vb, _mm512_sub_epi32(full, was[i])));
    a[i] = _mm512_srli_epi32(_mm512_add_epi32(sum, round_blend), 16);
  }
  Store16(a, dst);
}

template <bool kFactored>
__attribute__((AVM_AVX512)) void BlendAvx512(const Side& sa, const GainQ& gain_a, const Side& sb,
                                             const GainQ& gain_b, const uint16_t* blend, int n,
                                             uint8_t* dst) {
  const __m512i ga = GainVector16(gain_a), gb = GainVector16(gain_b);
  int k = 0;
  for (; k + 16 <= n; k += 16) BlendChunk16<kFactored>(sa, sb, k, ga, gb, blend, dst + 3 * k);
  if (k < n) {  // the rest, under 16 taps
    BlendAvx2<kFactored>(From(sa, k), gain_a, From(sb, k), gain_b, blend + k, n - k, dst + 3 * k);
  }
}
#pragma GCC diagnostic pop
#undef AVM_AVX512
#endif

bool UseVector() {
#ifdef AVM_HAVE_X86
  return HaveAvx2() && !force_scalar.load(std::memory_order_relaxed);
#else
  return false;
#endif
}

bool UseAvx512() {
#ifdef AVM_HAVE_X86
  return UseVector() && HaveAvx512() && !force_avx2.load(std::memory_order_relaxed);
#else
  return false;
#endif
}

}  // namespace

GainQ QuantizeGain(const cv::Vec3d& gain) {
  GainQ q;
  for (int ch = 0; ch < 3; ++ch) {
    const double g = std::isfinite(gain[ch]) ? gain[ch] : 1.0;
    q.bgr[ch] = static_cast<int32_t>(std::clamp<long>(std::lround(g * 256), 0, kMaxGainQ));
  }
  return q;
}

BilinearTaps::BilinearTaps(cv::Size size) : size_(size) {
  if (size.width < 2 || size.height < 2) throw std::invalid_argument("bilinear taps: image must be at least 2x2");
  // Byte offsets are 32-bit.
  if (3.0 * size.width * size.height + 64 > 2147483647.0) {
    throw std::invalid_argument("bilinear taps: image of " + std::to_string(size.width) + "x" +
                                std::to_string(size.height) + " is too large (2 GB at most)");
  }
}

void BilinearTaps::Add(float x, float y) {
  // Top-left neighbour at most (w-2, h-2), so both neighbours lie in the image.
  auto split = [](float v, int last, int32_t* base, uint32_t* frac) {
    const double c = std::clamp(static_cast<double>(std::isfinite(v) ? v : 0.f), 0.0, static_cast<double>(last));
    int32_t i = std::min(static_cast<int32_t>(std::floor(c)), last - 1);
    int32_t f = static_cast<int32_t>(std::lround((c - i) * kOne));
    if (f == kOne && i < last - 1) ++i, f = 0;
    *base = i;
    *frac = static_cast<uint32_t>(f);
  };
  int32_t x0, y0;
  uint32_t fx, fy;
  split(x, size_.width - 1, &x0, &fx);
  split(y, size_.height - 1, &y0, &fy);
  Push(static_cast<int32_t>(static_cast<size_t>(y0) * image_step() + 3 * static_cast<size_t>(x0)), Weight(fx, fy));
}

cv::Point2f BilinearTaps::Point(size_t k) const {
  const size_t row = image_step();
  const auto offset = static_cast<size_t>(offset_[k]);
  const uint32_t w = weight_[k];
  constexpr float one = kOne;
  return {static_cast<float>(offset % row / 3) + static_cast<float>((w >> 8) & 0xff) / one,
          static_cast<float>(offset / row) + static_cast<float>(w >> 24) / one};
}

void BilinearTaps::AddFrom(const BilinearTaps& other, size_t k) { Push(other.offset_[k], other.weight_[k]); }

void BilinearTaps::Push(int32_t offset, uint32_t weight) {
  const auto at = static_cast<std::ptrdiff_t>(offset_.size() - kPad);
  offset_.insert(offset_.begin() + at, offset);
  weight_.insert(weight_.begin() + at, weight);
  // 8 bytes from the top-left neighbour in its row and the next stay in the image.
  const size_t end = static_cast<size_t>(offset) + image_step() + 8;
  if (end > image_step() * static_cast<size_t>(size_.height)) wide_ = false;
}

void BilinearTaps::AppendCacheLines(size_t first, size_t n, std::vector<int32_t>* lines) const {
  const auto step = static_cast<int32_t>(image_step());
  for (size_t k = first; k < first + n; ++k) {
    for (const int32_t row : {offset_[k], offset_[k] + step}) {
      lines->push_back(row & ~63);
      lines->push_back((row + 7) & ~63);
    }
  }
}

void BilinearTaps::PrefetchTable(size_t first, size_t n) const {
  if (n == 0 || first + n > size()) return;
  // The 64-byte lines that hold entries first .. first + n - 1 of each array.
  auto ask = [n](const auto* start) {
    const auto from = reinterpret_cast<uintptr_t>(start);
    for (uintptr_t line = from & ~uintptr_t{63}; line < from + n * sizeof(*start); line += 64) {
      __builtin_prefetch(reinterpret_cast<const void*>(line), 0, 3);
    }
  };
  ask(offset_.data() + first);
  ask(weight_.data() + first);
}

void BilinearTaps::Sample(const uint8_t* image, size_t first, int n, const GainQ& gain, uint8_t* dst,
                          const uint16_t* factor) const {
#ifdef AVM_HAVE_X86
  if (factor && wide_ && UseVector()) {
    return SampleAvx2<true>({image, image_step(), &offset_[first], &weight_[first], factor}, n, gain, dst);
  }
#endif
  if (wide_ && !factor) return SampleArrays(image, image_step(), &offset_[first], &weight_[first], n, gain, dst);
  SampleScalar(image, image_step(), &offset_[first], &weight_[first], n, gain, dst, factor);
}

void BilinearTaps::SampleArrays(const uint8_t* image, size_t step, const int32_t* offset, const uint32_t* weight, int n,
                                const GainQ& gain, uint8_t* dst) {
#ifdef AVM_HAVE_X86
  if (UseVector()) return SampleAvx2<false>({image, step, offset, weight}, n, gain, dst);
#endif
  SampleScalar(image, step, offset, weight, n, gain, dst, nullptr);
}

void BilinearTaps::LineTaps(int64_t x, int64_t y, int64_t dx, int64_t dy, int n, size_t step, int32_t* offset,
                            uint32_t* weight) {
  // Inside 2^14 px the coordinates, 8 steps on and their rounding fit 32 bits.
#ifdef AVM_HAVE_X86
  if (UseVector()) {
    return LineTapsAvx2(static_cast<int32_t>(x), static_cast<int32_t>(y), static_cast<int32_t>(dx),
                        static_cast<int32_t>(dy), n, static_cast<int32_t>(step), offset, weight);
  }
#endif
  constexpr int64_t half = int64_t{1} << (15 - kFracBits);
  for (int k = 0; k < n; ++k, x += dx, y += dy) {
    const int64_t tx = (x + half) >> (16 - kFracBits), ty = (y + half) >> (16 - kFracBits);
    offset[k] = static_cast<int32_t>((ty >> kFracBits) * static_cast<int64_t>(step) + 3 * (tx >> kFracBits));
    weight[k] = Weight(static_cast<uint32_t>(tx) & (kOne - 1), static_cast<uint32_t>(ty) & (kOne - 1));
  }
}

void BilinearTaps::Blend(const uint8_t* image_a, size_t first_a, const GainQ& gain_a, const BilinearTaps& b_taps,
                         const uint8_t* image_b, size_t first_b, const GainQ& gain_b, const uint16_t* weight_a, int n,
                         uint8_t* dst, const uint16_t* factor_a, const uint16_t* factor_b) const {
  if (!factor_a != !factor_b) throw std::invalid_argument("bilinear taps: blend with factors on one side only");
#ifdef AVM_HAVE_X86
  if (UseVector() && wide_ && b_taps.wide_) {
    const Side a{image_a, image_step(), &offset_[first_a], &weight_[first_a], factor_a};
    const Side b{image_b, b_taps.image_step(), &b_taps.offset_[first_b], &b_taps.weight_[first_b], factor_b};
    if (UseAvx512()) {
      if (factor_a) return BlendAvx512<true>(a, gain_a, b, gain_b, weight_a, n, dst);
      return BlendAvx512<false>(a, gain_a, b, gain_b, weight_a, n, dst);
    }
    if (factor_a) return BlendAvx2<true>(a, gain_a, b, gain_b, weight_a, n, dst);
    return BlendAvx2<false>(a, gain_a, b, gain_b, weight_a, n, dst);
  }
#endif
  BlendScalar(image_a, image_step(), &offset_[first_a], &weight_[first_a], gain_a, image_b, b_taps.image_step(),
              &b_taps.offset_[first_b], &b_taps.weight_[first_b], gain_b, weight_a, n, dst, factor_a, factor_b);
}

void BilinearTaps::ForceScalar(bool scalar) { force_scalar.store(scalar, std::memory_order_relaxed); }

bool BilinearTaps::UsesVectorPath() { return UseVector(); }

void BilinearTaps::ForceAvx2(bool avx2) { force_avx2.store(avx2, std::memory_order_relaxed); }

bool BilinearTaps::UsesAvx512() { return UseAvx512(); }

}  // namespace avm
