#pragma once
// Eight interleaved BGR pixels (24 bytes) as three vectors of floats, one per
// channel: the AVX2 step the stitcher's gain solve and the near-obstacle
// detector's grey views share. x86 only; callers check the CPU
// (BilinearTaps::UsesVectorPath()) and guard their own AVX2 code the same way.

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>

#include <cstdint>

namespace avm {

// out[0..2] = the B, G and R bytes of pixels 0..7 at `bgr` (reads 24 bytes).
__attribute__((target("avx2"))) inline void Bgr8ToFloats(const uint8_t* bgr, __m256 out[3]) {
  const char z = static_cast<char>(0x80);  // pshufb: a zero byte
  // Bytes 0..15 and 16..23 of the 8 pixels: each channel's 8 bytes from the two.
  const __m128i from_lo[3] = {_mm_setr_epi8(0, 3, 6, 9, 12, 15, z, z, z, z, z, z, z, z, z, z),
                              _mm_setr_epi8(1, 4, 7, 10, 13, z, z, z, z, z, z, z, z, z, z, z),
                              _mm_setr_epi8(2, 5, 8, 11, 14, z, z, z, z, z, z, z, z, z, z, z)};
  const __m128i from_hi[3] = {_mm_setr_epi8(z, z, z, z, z, z, 2, 5, z, z, z, z, z, z, z, z),
                              _mm_setr_epi8(z, z, z, z, z, 0, 3, 6, z, z, z, z, z, z, z, z),
                              _mm_setr_epi8(z, z, z, z, z, 1, 4, 7, z, z, z, z, z, z, z, z)};
  const __m128i lo = _mm_loadu_si128(reinterpret_cast<const __m128i*>(bgr));
  const __m128i hi = _mm_loadl_epi64(reinterpret_cast<const __m128i*>(bgr + 16));
  for (int c = 0; c < 3; ++c) {
    const __m128i bytes = _mm_or_si128(_mm_shuffle_epi8(lo, from_lo[c]), _mm_shuffle_epi8(hi, from_hi[c]));
    out[c] = _mm256_cvtepi32_ps(_mm256_cvtepu8_epi32(bytes));
  }
}

}  // namespace avm
#endif
