#pragma once
// Bilinear sampling of 8-bit BGR images at points fixed in advance, the per-frame
// work of the stitcher: each point is a tap (the byte offset of its top-left
// neighbour and 5-bit fractions, the precision of cv::remap's fixed-point
// tables), and a run of taps is sampled, scaled by per-channel gains and
// optionally blended with a second run in one pass.
//
// cv::remap does the sampling alone; it needs an output image per camera that a
// second pass then gains and blends, and its gather costs about 4 ns a sample
// here. The AVX2 path samples eight taps at a time (about 1 ns); a scalar path
// with the same integer arithmetic gives bit-identical results on other CPUs
// and for tables the vector path cannot read (wide()).

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

namespace avm {

// Per-channel (B, G, R) gains in units of 1/256, 0 to kMaxGainQ.
struct GainQ {
  int32_t bgr[3] = {256, 256, 256};
};
constexpr int32_t kMaxGainQ = 2047;  // gain 8.0: keeps the products inside 31 bits
GainQ QuantizeGain(const cv::Vec3d& gain);

class BilinearTaps {
 public:
  BilinearTaps() = default;
  // Taps into continuous CV_8UC3 images of `size` (at least 2x2).
  explicit BilinearTaps(cv::Size size);

  // Appends the point (x, y), clamped into the image.
  void Add(float x, float y);
  // Appends tap k of `other` (same image size).
  void AddFrom(const BilinearTaps& other, size_t k);
  size_t size() const { return offset_.size() - kPad; }
  // Where tap k samples (as Add rounded and clamped it) [px].
  cv::Point2f Point(size_t k) const;
  cv::Size image_size() const { return size_; }
  size_t image_step() const { return static_cast<size_t>(size_.width) * 3; }

  // dst[3k .. 3k+2] = gain * bilinear sample of `image` at tap first + k, k < n.
  // `image` is CV_8UC3, continuous, of image_size() (not checked here).
  // With `factor`, each sample is also scaled by factor[k] / 2^kFactorBits
  // (at most kMaxFactor: how the stitcher undoes vignetting); the array must be
  // readable for 8 entries past n. Without, the bytes are those of the
  // unfactored arithmetic, not those of factor 1.
  void Sample(const uint8_t* image, size_t first, int n, const GainQ& gain, uint8_t* dst,
              const uint16_t* factor = nullptr) const;
  // dst = (wa * a + (256 - wa) * b) / 256 per pixel, a and b gained samples of
  // this and `b_taps`, wa = weight_a[k] in 0..256; with factors (both sides or
  // neither, each readable for 8 entries past n), a and b scaled as Sample's
  // before the blend.
  void Blend(const uint8_t* image_a, size_t first_a, const GainQ& gain_a, const BilinearTaps& b_taps,
             const uint8_t* image_b, size_t first_b, const GainQ& gain_b, const uint16_t* weight_a, int n,
             uint8_t* dst, const uint16_t* factor_a = nullptr, const uint16_t* factor_b = nullptr) const;

  // Whether every tap can be read as two 8-byte rows (all but taps at the image's
  // bottom-right corner, which a border margin of a pixel or more keeps out):
  // the vector path needs it, and tables without it take the scalar path.
  bool wide() const { return wide_; }
  // The byte offsets, from the image's start, of the 64-byte blocks that taps
  // first .. first + n - 1 read (8 bytes from each top-left neighbour in its
  // row and the next), appended unsorted (with repeats): what to prefetch
  // before sampling an image that arrives cold.
  void AppendCacheLines(size_t first, size_t n, std::vector<int32_t>* lines) const;
  // Asks for (prefetches) the table entries of taps first .. first + n - 1,
  // some time before they are sampled (the near-obstacle detector: 4 grid
  // rows ahead): after other work has pushed the table out of the caches,
  // its short runs wait on memory. Nothing for a range past the table.
  void PrefetchTable(size_t first, size_t n) const;

  // Taps made on the fly, for images and points that change every frame (the
  // under-vehicle view's): dst[3k .. 3k+2] = gain * bilinear sample of the
  // CV_8UC3 image at `image` (row step `step`) at tap k, k < n, with offset[k]
  // (bytes) and weight[k] (Weight()) in this class's form. The arrays must be
  // readable, and valid taps, for kPad entries past n, and every
  // tap must read 8 bytes from its top-left neighbour in its row and the next
  // inside the allocation.
  static void SampleArrays(const uint8_t* image, size_t step, const int32_t* offset, const uint32_t* weight, int n,
                           const GainQ& gain, uint8_t* dst);
  // The taps of n points along a line, for SampleArrays: point k lies at
  // ((x + k dx) / 2^16, (y + k dy) / 2^16) px (16.16 fixed point), rounded to
  // the nearest 1/2^kFracBits px, in an image of row step `step`. Every point
  // must lie in 0 .. 2^14 px on both axes (not checked here). Writes n entries
  // of `offset` and `weight`, and may write junk into the 7 after them.
  static void LineTaps(int64_t x, int64_t y, int64_t dx, int64_t dy, int n, size_t step, int32_t* offset,
                       uint32_t* weight);
  // The packed weight of fractions fx, fy in 0 .. 2^kFracBits (2^kFracBits: all
  // of it on the right or lower neighbour).
  static uint32_t Weight(uint32_t fx, uint32_t fy) {
    constexpr uint32_t one = 1u << kFracBits;
    return (one - fx) | (fx << 8) | ((one - fy) << 16) | (fy << 24);
  }

  // The scalar path alone (tests compare it with the vector path).
  static void ForceScalar(bool scalar);
  // Whether the vector path runs: the CPU has AVX2 and ForceScalar is off.
  // (Other per-frame loops that have one follow it.)
  static bool UsesVectorPath();
  // Where the CPU also has AVX-512 (F and BW), the vector path blends 16 taps
  // at a time, with the same bytes; ForceAvx2 keeps it to AVX2's 8 (tests and
  // benchmarks compare the two). UsesAvx512: whether the 16-tap blend runs.
  static void ForceAvx2(bool avx2);
  static bool UsesAvx512();

  // The vector path reads up to this many taps (and blend weights) past a run
  // (8 a chunk).
  static constexpr size_t kPad = 8;
  // Sub-pixel precision: 1/32 px, as cv::remap's INTER_TAB_SIZE. (A 1/64 px
  // variant changed no PSNR in the BEV tests and moved the phase correlation
  // of single tiles by a few hundredths of a pixel either way.)
  static constexpr int kFracBits = 5;
  // Per-tap factors (Sample, Blend): 1/256, up to 4 (keeps the products inside 31 bits).
  static constexpr int kFactorBits = 8;
  static constexpr uint16_t kMaxFactor = 1023;

 private:
  void Push(int32_t offset, uint32_t weight);

  cv::Size size_;
  bool wide_ = true;
  // kPad harmless taps always sit at the end (offset 0).
  std::vector<int32_t> offset_ = std::vector<int32_t>(kPad, 0);
  // Per tap wx0 | wx1 << 8 | wy0 << 16 | wy1 << 24, each pair summing to 2^kFracBits.
  std::vector<uint32_t> weight_ = std::vector<uint32_t>(kPad, (1u << kFracBits) | (1u << (kFracBits + 16)));
};

}  // namespace avm
