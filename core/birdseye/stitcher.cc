#include "core/birdseye/stitcher.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <cstring>
#include <optional>

#include <Eigen/Dense>
#include <opencv2/imgproc.hpp>

#include "core/birdseye/bgr_avx2.h"

namespace avm {

namespace {

// The prefetch schedule (StitchInto): the work in blocks of this many BEV
// pixels, and each block's lines asked for this many pixels ahead.
// (StitchInto walks the runs in BuildPrefetch's order: keep the two in step.)
// bench_stitch's cold frames (session 28, alternating runs): 2.53-2.94 ->
// 2.00-2.05 ms; blocks of 2048-16384 pixels read alike, 1024 slower. The
// gain solve's lines asked for first: 2.02-2.29 -> 1.95-2.05 ms (ten pairs).
constexpr int64_t kPrefetchBlockPx = 4096;
constexpr int64_t kPrefetchLeadPx = 8192;

// Appends each camera's distinct lines, as camera << 30 | byte offset, and
// empties the lists. (A hint: a line past 1 GB into an image is not asked for.)
void AppendTagged(std::array<std::vector<int32_t>, 4>& by_camera, std::vector<uint32_t>* out) {
  for (uint32_t c = 0; c < 4; ++c) {
    std::vector<int32_t>& lines = by_camera[c];
    std::sort(lines.begin(), lines.end());
    lines.erase(std::unique(lines.begin(), lines.end()), lines.end());
    for (const int32_t line : lines) {
      if (line < (1 << 30)) out->push_back(c << 30 | static_cast<uint32_t>(line));
    }
    lines.clear();
  }
}

}  // namespace

void StitchOptions::Check() const {
  if (!(narrow_band_px > 0)) throw std::invalid_argument("stitch narrow_band_px must be > 0");
  if (!(border_margin_px >= 0)) throw std::invalid_argument("stitch border_margin_px must be >= 0");
  if (!(gain_sigma_n > 0) || !(gain_sigma_g > 0)) throw std::invalid_argument("stitch gain sigmas must be > 0");
  if (!(gain_agreement_levels > 0)) throw std::invalid_argument("stitch gain_agreement_levels must be > 0");
  if (gain_stride < 1) throw std::invalid_argument("stitch gain_stride must be >= 1");
  if (mip_levels < 1 || mip_levels > 6) throw std::invalid_argument("stitch mip_levels must be in 1..6");
}

BevStitcher::BevStitcher(const BevRig& rig, const BevGeometry& bev, const StitchOptions& options)
    : bev_(bev), options_(options), cameras_(rig.cameras) {
  bev_.Check();
  options_.Check();
  const int w = bev_.width_px(), h = bev_.height_px();
  std::vector<Eigen::Vector2d> ground(static_cast<size_t>(w) * h);
  body_ = cv::Mat(h, w, CV_8U, cv::Scalar(0));
  for (int v = 0; v < h; ++v) {
    for (int u = 0; u < w; ++u) {
      const Eigen::Vector2d g = bev_.VehicleFromPixel(Eigen::Vector2d(u, v));
      ground[static_cast<size_t>(v) * w + u] = g;
      body_.at<uint8_t>(v, u) = rig.InBody(g) ? 255 : 0;
    }
  }
  // Per camera: where it sees the ground, and the source pixel there.
  auto in_sector = [&](CameraId id, const Eigen::Vector2d& g) {
    if (!options_.sectors) return true;
    switch (id) {
      case CameraId::kFront: return g.x() > rig.body_x_max_m;
      case CameraId::kRear: return g.x() < rig.body_x_min_m;
      case CameraId::kLeft: return g.y() > rig.body_y_max_m;
      case CameraId::kRight: return g.y() < rig.body_y_min_m;
    }
    return true;
  };
  std::array<cv::Mat, 4> map_x, map_y, valid, distance, level;
  // Every level at least 2 x 2 px, the smallest image the taps sample: fewer
  // levels for tiny images.
  levels_ = options_.mip_levels;
  for (const auto& camera : rig.cameras) {
    if (!camera) continue;  // an error below
    const cv::Size size = camera->image_size();
    while (levels_ > 1 && (std::min(size.width, size.height) >> (levels_ - 1)) < 2) --levels_;
  }
  for (CameraId id : kAllCameras) {
    const int c = Index(id);
    if (!rig.cameras[c]) throw std::invalid_argument(std::string("bev rig: camera ") + CameraName(id) + " is missing");
    const cv::Size size = rig.cameras[c]->image_size();
    const double m = options_.border_margin_px;
    const auto pixels = rig.cameras[c]->PixelsOfGround(ground);
    map_x[c].create(h, w, CV_32F);
    map_y[c].create(h, w, CV_32F);
    valid[c] = cv::Mat(h, w, CV_8U, cv::Scalar(0));
    for (int i = 0; i < w * h; ++i) {
      const auto& px = pixels[static_cast<size_t>(i)];
      const bool ok = px && px->x() >= m && px->y() >= m && px->x() <= size.width - 1 - m &&
                      px->y() <= size.height - 1 - m && in_sector(id, ground[static_cast<size_t>(i)]);
      valid[c].data[i] = ok ? 255 : 0;
      reinterpret_cast<float*>(map_x[c].data)[i] = ok ? static_cast<float>(px->x()) : -1.f;
      reinterpret_cast<float*>(map_y[c].data)[i] = ok ? static_cast<float>(px->y()) : -1.f;
    }
    // Blend weights fall off towards the camera's own border (distance to the edge
    // of its valid region and sector; the car's footprint is not an edge).
    cv::Mat padded;
    cv::copyMakeBorder(valid[c], padded, 1, 1, 1, 1, cv::BORDER_CONSTANT, cv::Scalar(0));
    cv::distanceTransform(padded, distance[c], cv::DIST_L2, cv::DIST_MASK_5);
    distance[c] = distance[c](cv::Rect(1, 1, w, h)).clone();
    coverage_[c] = valid[c] & (body_ == 0);
    full_map_x_[c] = map_x[c];
    full_map_y_[c] = map_y[c];
    image_size_[c] = size;
    // The mip level of each BEV pixel: the coarsest level at which neither
    // axis of its footprint in the image (the map's Jacobian, central
    // differences where both neighbours see the ground) is shorter than a
    // pixel, so no axis is blurred past its footprint. Full size, under the
    // car (median / worst frame): the footprint's area instead (its axes'
    // geometric mean) gave parking_lot 31.85 / 31.61 dB against 31.95 / 31.78,
    // pad_approach (motion blur) 28.41 / 28.35 against 28.55 / 28.50.
    level[c] = cv::Mat(h, w, CV_8U, cv::Scalar(0));
    if (levels_ > 1) {
      auto at = [&](int u, int v) -> const std::optional<Eigen::Vector2d>& {
        return pixels[static_cast<size_t>(v) * w + u];
      };
      auto derivative = [&](int u, int v, int du, int dv) -> Eigen::Vector2d {
        const bool ahead = u + du < w && v + dv < h && at(u + du, v + dv);
        const bool behind = u - du >= 0 && v - dv >= 0 && at(u - du, v - dv);
        if (ahead && behind) return 0.5 * (*at(u + du, v + dv) - *at(u - du, v - dv));
        if (ahead) return *at(u + du, v + dv) - *at(u, v);
        if (behind) return *at(u, v) - *at(u - du, v - dv);
        return Eigen::Vector2d::Zero();
      };
      for (int v = 0; v < h; ++v) {
        for (int u = 0; u < w; ++u) {
          if (!valid[c].at<uint8_t>(v, u)) continue;
          const Eigen::Vector2d ju = derivative(u, v, 1, 0), jv = derivative(u, v, 0, 1);
          const double shorter = std::min(ju.norm(), jv.norm());  // image px per BEV px
          if (!(shorter >= 2)) continue;  // level 0
          level[c].at<uint8_t>(v, u) =
              static_cast<uint8_t>(std::min(static_cast<int>(std::floor(std::log2(shorter))), levels_ - 1));
        }
      }
    }
  }
  taps_.clear();
  exclusive_.assign(static_cast<size_t>(4 * levels_), {});
  level_size_.clear();
  for (int c = 0; c < 4; ++c) {
    cv::Size size = image_size_[c];
    for (int l = 0; l < levels_; ++l) {
      taps_.emplace_back(size);
      level_size_.push_back(size);
      size = cv::Size(size.width / 2, size.height / 2);
    }
  }
  unknown_ = cv::Mat(h, w, CV_8U, cv::Scalar(255));
  unknown_row_.resize(3 * static_cast<size_t>(w));
  for (int u = 0; u < w; ++u) std::memcpy(&unknown_row_[3 * static_cast<size_t>(u)], &options_.unknown_bgr[0], 3);
  dominant_ = cv::Mat(h, w, CV_8U, cv::Scalar(255));
  // Camera c's source pixel for BEV pixel i in its level's image. Level l
  // pixel x covers level l - 1 pixels 2x and 2x + 1: x_l = (x_0 + 0.5) / 2^l - 0.5.
  auto level_point = [&](int c, int i) {
    const float scale = 1.0f / static_cast<float>(1 << level[c].data[i]), shift = 0.5f * scale - 0.5f;
    return cv::Point2f(reinterpret_cast<const float*>(map_x[c].data)[i] * scale + shift,
                       reinterpret_cast<const float*>(map_y[c].data)[i] * scale + shift);
  };
  // Appends that pixel to the taps of its level; returns the source and the sample.
  auto add_sample = [&](int c, int i) {
    const int src = Source(c, level[c].data[i]);
    const cv::Point2f p = level_point(c, i);
    taps_[src].Add(p.x, p.y);
    return std::pair<int, int32_t>(src, static_cast<int32_t>(taps_[src].size()) - 1);
  };
  auto add_exclusive = [&](int src, int i, int32_t sample) {
    std::vector<Run>& runs = exclusive_[src];
    if (!runs.empty() && runs.back().bev + runs.back().length == i && runs.back().sample + runs.back().length == sample) {
      ++runs.back().length;
    } else {
      runs.push_back(Run{i, sample, 1});
    }
  };
  auto add_overlap = [&](int src_a, int src_b, int i, int32_t sample_a, int32_t sample_b, uint16_t weight_a) {
    overlap_weight_.push_back(weight_a);
    if (!overlaps_.empty()) {
      OverlapRun& r = overlaps_.back();
      if (r.src_a == src_a && r.src_b == src_b && r.bev + r.length == i && r.sample_a + r.length == sample_a &&
          r.sample_b + r.length == sample_b) {
        ++r.length;
        return;
      }
    }
    overlaps_.push_back(OverlapRun{i, sample_a, sample_b, 1, static_cast<int32_t>(overlap_weight_.size()) - 1,
                                   static_cast<uint8_t>(src_a), static_cast<uint8_t>(src_b)});
  };
  size_t overlap_count = 0;
  for (int i = 0; i < w * h; ++i) {
    int seen[4], n = 0;
    for (int c = 0; c < 4; ++c) {
      if (coverage_[c].data[i]) seen[n++] = c;
    }
    if (n == 0) {
      if (!unknown_runs_.empty() && unknown_runs_.back().bev + unknown_runs_.back().length == i) {
        ++unknown_runs_.back().length;
      } else {
        unknown_runs_.push_back(Run{i, 0, 1});
      }
      continue;
    }
    unknown_.data[i] = 0;
    // Keep the two cameras that see the pixel best (more than two only at odd rigs).
    std::sort(seen, seen + n, [&](int a, int b) {
      return reinterpret_cast<const float*>(distance[a].data)[i] > reinterpret_cast<const float*>(distance[b].data)[i];
    });
    double wa = 1.0;  // weight of seen[0]
    if (n >= 2) {
      const double da = reinterpret_cast<const float*>(distance[seen[0]].data)[i];
      const double db = reinterpret_cast<const float*>(distance[seen[1]].data)[i];
      wa = std::clamp(options_.blend == SeamBlend::kWeighted ? da / std::max(da + db, 1e-9)
                                                             : 0.5 + (da - db) / options_.narrow_band_px,
                      0.0, 1.0);
    }
    dominant_.data[i] = static_cast<uint8_t>(wa >= 0.5 ? seen[0] : seen[1]);
    uint16_t weight_a = static_cast<uint16_t>(std::lround(wa * 256));
    if (weight_a == 0) {  // the second camera decides alone
      std::swap(seen[0], seen[1]);
      weight_a = 256;
    }
    if (weight_a == 256) {  // one camera: no second sample
      const auto [src, sample] = add_sample(seen[0], i);
      add_exclusive(src, i, sample);
      continue;
    }
    const auto [src_a, sample_a] = add_sample(seen[0], i);
    const auto [src_b, sample_b] = add_sample(seen[1], i);
    add_overlap(src_a, src_b, i, sample_a, sample_b, weight_a);
    if (overlap_count++ % options_.gain_stride == 0) {
      const bool in_order = seen[0] < seen[1];
      const int lo = in_order ? seen[0] : seen[1], hi = in_order ? seen[1] : seen[0];
      auto pair = std::find_if(gain_pairs_.begin(), gain_pairs_.end(),
                               [&](const GainPair& p) { return p.cam_a == lo && p.cam_b == hi; });
      if (pair == gain_pairs_.end()) {
        gain_pairs_.emplace_back();
        pair = gain_pairs_.end() - 1;
        pair->cam_a = static_cast<uint8_t>(lo);
        pair->cam_b = static_cast<uint8_t>(hi);
        pair->taps_a = BilinearTaps(image_size_[lo]);
        pair->taps_b = BilinearTaps(image_size_[hi]);
      }
      // The solve samples the full images.
      pair->taps_a.Add(reinterpret_cast<const float*>(map_x[lo].data)[i], reinterpret_cast<const float*>(map_y[lo].data)[i]);
      pair->taps_b.Add(reinterpret_cast<const float*>(map_x[hi].data)[i], reinterpret_cast<const float*>(map_y[hi].data)[i]);
      pair->bev.push_back(i);
    }
  }
  // The part of each level above the full image that its taps, and the levels
  // above it, read (level l - 1 rows 2y and 2y + 1 make level l row y).
  level_rows_.assign(taps_.size(), cv::Rect());
  for (int c = 0; c < 4; ++c) {
    cv::Rect above;  // what level l + 1 needs, in its own pixels
    for (int l = levels_ - 1; l >= 1; --l) {
      const int src = Source(c, l);
      const cv::Size size = level_size_[static_cast<size_t>(src)];
      cv::Rect need;
      for (int i = 0; i < w * h; ++i) {
        if (level[c].data[i] != l || !coverage_[c].data[i]) continue;
        const cv::Point2f p = level_point(c, i);
        need |= cv::Rect(static_cast<int>(p.x) - 1, static_cast<int>(p.y) - 1, 4, 4);
      }
      if (!above.empty()) need |= cv::Rect(2 * above.x, 2 * above.y, 2 * above.width, 2 * above.height);
      need &= cv::Rect(cv::Point(0, 0), size);
      level_rows_[static_cast<size_t>(src)] = need;
      above = need;
    }
  }
  overlap_weight_.resize(overlap_weight_.size() + BilinearTaps::kPad, 0);  // the vector path reads past a run
  BuildPrefetch();
}

void BevStitcher::BuildPrefetch() {
  prefetch_lines_.clear();
  prefetch_begin_.assign(1, 0);
  prefetch_at_.assign(1, 0);
  int64_t done = 0;
  std::array<std::vector<int32_t>, 4> lines;
  auto close = [&] {
    AppendTagged(lines, &prefetch_lines_);
    prefetch_begin_.push_back(prefetch_lines_.size());
    prefetch_at_.push_back(done);
  };
  auto add = [&](int src, int32_t first, int32_t n) {
    if (src != Source(CameraOf(src), 0)) return;  // a mip level: made this frame, before the solve, so in the cache
    taps_[static_cast<size_t>(src)].AppendCacheLines(static_cast<size_t>(first), static_cast<size_t>(n),
                                                     &lines[CameraOf(src)]);
  };
  auto advance = [&](int32_t length) {
    done += length;
    if (done >= prefetch_at_.back() + kPrefetchBlockPx) close();
  };
  for (int src = 0; src < static_cast<int>(taps_.size()); ++src) {
    for (const Run& r : exclusive_[static_cast<size_t>(src)]) {
      add(src, r.sample, r.length);
      advance(r.length);
    }
  }
  for (const OverlapRun& r : overlaps_) {
    add(r.src_a, r.sample_a, r.length);
    add(r.src_b, r.sample_b, r.length);
    advance(r.length);
  }
  if (done > prefetch_at_.back()) close();
  // The gain solve's samples, first of all.
  gain_lines_.clear();
  if (!options_.equalize) return;
  for (const GainPair& p : gain_pairs_) {
    p.taps_a.AppendCacheLines(0, p.taps_a.size(), &lines[p.cam_a]);
    p.taps_b.AppendCacheLines(0, p.taps_b.size(), &lines[p.cam_b]);
  }
  AppendTagged(lines, &gain_lines_);
}

namespace {

// n BGR pixels to three planes of floats. (The compiler's vectorisation of the
// stride-3 loop took about 0.7 ns a value, as long as the sampling itself.)
#if defined(__x86_64__) || defined(__i386__)
// The whole chunks of 8 pixels; returns how many pixels it did.
__attribute__((target("avx2"))) size_t ToFloatPlanesAvx2(const uint8_t* bgr, size_t n, float* b, float* g, float* r) {
  size_t k = 0;
  for (; k + 8 <= n; k += 8) {
    __m256 v[3];
    Bgr8ToFloats(bgr + 3 * k, v);
    _mm256_storeu_ps(b + k, v[0]);
    _mm256_storeu_ps(g + k, v[1]);
    _mm256_storeu_ps(r + k, v[2]);
  }
  return k;
}
#endif

void ToFloatPlanes(const uint8_t* bgr, size_t n, float* b, float* g, float* r) {
  size_t k = 0;
#if defined(__x86_64__) || defined(__i386__)
  if (BilinearTaps::UsesVectorPath()) k = ToFloatPlanesAvx2(bgr, n, b, g, r);
#endif
  for (; k < n; ++k) b[k] = bgr[3 * k], g[k] = bgr[3 * k + 1], r[k] = bgr[3 * k + 2];
}

// One gain-solve pass over a camera pair's samples: the sums of the kept
// samples per side and channel (a's B, G, R, then b's) and how many were kept.
struct PassSums {
  int64_t sum[6] = {};
  int64_t used = 0;
};

// Both loops are branch-free over planes of floats (disagreement is not rare),
// so that the compiler vectorises them; the samples are whole grey levels, and
// a block's sums stay exact in 32-bit integers.
constexpr size_t kPassBlock = size_t{1} << 16;  // 2^16 * 255 < 2^31

template <typename Keep>
PassSums Judge(const std::array<std::vector<float>, 6>& planes, size_t n, Keep keep) {
  PassSums out;
  const float *a0 = planes[0].data(), *a1 = planes[1].data(), *a2 = planes[2].data();
  const float *b0 = planes[3].data(), *b1 = planes[4].data(), *b2 = planes[5].data();
  for (size_t start = 0; start < n; start += kPassBlock) {
    const size_t end = std::min(n, start + kPassBlock);
    int32_t sum[6] = {}, used = 0;
    for (size_t k = start; k < end; ++k) {
      const int32_t ok = keep(a0[k], a1[k], a2[k], b0[k], b1[k], b2[k]);
      const int32_t mask = -ok;
      sum[0] += static_cast<int32_t>(a0[k]) & mask;
      sum[1] += static_cast<int32_t>(a1[k]) & mask;
      sum[2] += static_cast<int32_t>(a2[k]) & mask;
      sum[3] += static_cast<int32_t>(b0[k]) & mask;
      sum[4] += static_cast<int32_t>(b1[k]) & mask;
      sum[5] += static_cast<int32_t>(b2[k]) & mask;
      used += ok;
    }
    for (int i = 0; i < 6; ++i) out.sum[i] += sum[i];
    out.used += used;
  }
  return out;
}

// Without a prior: both views within a factor of 2 in every channel, give or
// take 8 grey levels.
PassSums JudgeByRatio(const std::array<std::vector<float>, 6>& planes, size_t n) {
  return Judge(planes, n, [](float a0, float a1, float a2, float b0, float b1, float b2) {
    auto within = [](float a, float b) { return static_cast<int32_t>((a <= 2 * b + 8) & (b <= 2 * a + 8)); };
    return within(a0, b0) & within(a1, b1) & within(a2, b2);
  });
}

// The gain-corrected views agree within `agree` grey levels in every channel.
PassSums JudgeByAgreement(const std::array<std::vector<float>, 6>& planes, size_t n, const float ga[3],
                          const float gb[3], float agree) {
  const float ga0 = ga[0], ga1 = ga[1], ga2 = ga[2], gb0 = gb[0], gb1 = gb[1], gb2 = gb[2];
  return Judge(planes, n, [=](float a0, float a1, float a2, float b0, float b1, float b2) {
    return static_cast<int32_t>(std::abs(ga0 * a0 - gb0 * b0) < agree) &
           static_cast<int32_t>(std::abs(ga1 * a1 - gb1 * b1) < agree) &
           static_cast<int32_t>(std::abs(ga2 * a2 - gb2 * b2) < agree);
  });
}

}  // namespace

// Per-channel gains from the overlaps, OpenCV's GainCompensator objective
// (cv::detail::GainCompensator::feed) solved on samples of the overlaps: the
// library entry point wants full warped images and masks and recomputes the
// overlaps every call, which costs more than the whole stitch.
void BevStitcher::SolveGains(const std::array<const uint8_t*, 4>& images, const std::array<bool, 4>& available,
                             const std::array<cv::Vec3d, 4>* prior, std::array<cv::Vec3d, 4>* gains) const {
  // Robust to what is not ground: an obstacle in an overlap projects differently
  // into the two cameras, and matching its two views would tint the whole BEV.
  // Re-solve on the overlap pixels whose two gain-corrected views agree.
  for (auto& g : *gains) g = cv::Vec3d(1, 1, 1);
  if (prior) *gains = *prior;
  const double alpha = 1.0 / (options_.gain_sigma_n * options_.gain_sigma_n);
  const double beta = 1.0 / (options_.gain_sigma_g * options_.gain_sigma_g);
  const double agree = options_.gain_agreement_levels;
  // This frame's samples of the solve, gathered once (3 passes read them).
  for (const GainPair& p : gain_pairs_) {
    if (!available[p.cam_a] || !available[p.cam_b]) continue;
    const size_t n = p.taps_a.size();
    p.bgr.resize(3 * n);
    for (int side = 0; side < 2; ++side) {
      const BilinearTaps& taps = side == 0 ? p.taps_a : p.taps_b;
      const std::vector<uint16_t>& factor = side == 0 ? p.factor_a : p.factor_b;
      taps.Sample(images[side == 0 ? p.cam_a : p.cam_b], 0, static_cast<int>(n), GainQ{}, p.bgr.data(),
                  factor.empty() ? nullptr : factor.data());
      for (int ch = 0; ch < 3; ++ch) p.planes[static_cast<size_t>(3 * side + ch)].resize(n);
      ToFloatPlanes(p.bgr.data(), n, p.planes[static_cast<size_t>(3 * side)].data(),
                    p.planes[static_cast<size_t>(3 * side + 1)].data(), p.planes[static_cast<size_t>(3 * side + 2)].data());
    }
  }
  // Every pass judges the samples, the first one too: an obstacle filling the
  // overlaps in the first frame (parked cars beside the corners) must not take
  // part even once. Solved over all samples, the objective shrinks every gain
  // of the channels the obstacles colour (nod_parked_cars' first frame: blue
  // and green 0.2-0.3), and the next frames, judged against those, kept them
  // for 14 frames. Without a prior the first pass keeps the samples whose two
  // views are within a factor of 2 in every channel, give or take 8 grey
  // levels for the noise of dark pixels (what no exposure or white balance
  // explains is not ground: red paint against grey asphalt); the other passes,
  // those whose gain-corrected views agree within gain_agreement_levels.
  const int passes = prior ? 2 : 3;
  for (int pass = 0; pass < passes; ++pass) {
    double sum[4][4][3] = {}, count[4][4] = {};
    for (const GainPair& p : gain_pairs_) {
      if (!available[p.cam_a] || !available[p.cam_b]) continue;
      float ga[3], gb[3];
      for (int ch = 0; ch < 3; ++ch) {
        ga[ch] = static_cast<float>((*gains)[p.cam_a][ch]);
        gb[ch] = static_cast<float>((*gains)[p.cam_b][ch]);
      }
      const bool by_ratio = pass == 0 && !prior;
      const PassSums s = by_ratio ? JudgeByRatio(p.planes, p.taps_a.size())
                                  : JudgeByAgreement(p.planes, p.taps_a.size(), ga, gb, static_cast<float>(agree));
      for (int ch = 0; ch < 3; ++ch) {
        sum[p.cam_a][p.cam_b][ch] += static_cast<double>(s.sum[ch]);
        sum[p.cam_b][p.cam_a][ch] += static_cast<double>(s.sum[3 + ch]);
      }
      count[p.cam_a][p.cam_b] += static_cast<double>(s.used);
      count[p.cam_b][p.cam_a] += static_cast<double>(s.used);
    }
    for (int ch = 0; ch < 3; ++ch) {
      Eigen::Matrix4d m = Eigen::Matrix4d::Zero();
      Eigen::Vector4d r = Eigen::Vector4d::Zero();
      for (int i = 0; i < 4; ++i) {
        for (int j = 0; j < 4; ++j) {
          const double n = count[i][j];
          if (i == j || n == 0) continue;
          const double iij = sum[i][j][ch] / n, iji = sum[j][i][ch] / n;
          r(i) += beta * n;
          m(i, i) += beta * n + 2 * alpha * iij * iij * n;
          m(i, j) -= 2 * alpha * iij * iji * n;
        }
        if (m(i, i) == 0) {  // a camera without usable overlaps keeps its gain
          m(i, i) = 1;
          r(i) = 1;
        }
      }
      const Eigen::Vector4d g = m.ldlt().solve(r);
      for (int i = 0; i < 4; ++i) (*gains)[i][ch] = std::isfinite(g(i)) && g(i) > 0 ? g(i) : 1.0;
    }
  }
}

void BevStitcher::StitchInto(const std::array<cv::Mat, 4>& images, BevFrame* out,
                             const std::array<bool, 4>& available, const std::array<cv::Vec3d, 4>* prior_gains) const {
  std::array<cv::Mat, 4> continuous;  // the taps address continuous images
  std::array<const uint8_t*, 4> data = {};
  for (CameraId id : kAllCameras) {
    const int c = Index(id);
    if (!available[c]) continue;
    const cv::Mat& image = images[c];
    CheckCameraImage("stitch", id, image, image_size_[c]);
    continuous[c] = image.isContinuous() ? image : image.clone();
    data[c] = continuous[c].data;
  }
  // The images arrive cold: the lines each block of the sampling reads are
  // asked for 8192 pixels (about two blocks) ahead of the work, and the gain
  // solve's before the mip levels are made (the sampling's first blocks' then
  // after the solve, or now without one). The walk over the runs below must
  // keep BuildPrefetch's order.
  // (The lines are 64-byte blocks from each image's start: cache lines for
  // images aligned to 64 bytes, as cv::Mat allocates them. A helper that also
  // asked for each block's second line in an unaligned image, as the
  // near-obstacle detector does, made the cold stitch 2.0 -> 2.5-2.8 ms with
  // aligned images, for a cause not found; an unaligned image only loses
  // some of the prefetch.)
  auto ask = [&](const uint32_t* lines, size_t n) {
    for (size_t i = 0; i < n; ++i) {
      const uint8_t* image = data[lines[i] >> 30];
      if (image) __builtin_prefetch(image + (lines[i] & ((1u << 30) - 1)), 0, 3);
    }
  };
  size_t next_block = 0;
  int64_t worked = 0;  // BEV pixels sampled so far
  auto prefetch = [&](int32_t length) {
    for (; next_block + 1 < prefetch_begin_.size() && prefetch_at_[next_block] <= worked + kPrefetchLeadPx; ++next_block) {
      ask(prefetch_lines_.data() + prefetch_begin_[next_block], prefetch_begin_[next_block + 1] - prefetch_begin_[next_block]);
    }
    worked += length;
  };
  if (options_.equalize) {
    ask(gain_lines_.data(), gain_lines_.size());
  } else {
    prefetch(0);
  }
  // Every source's image: the full ones, and the mip levels where their taps read.
  std::vector<const uint8_t*> source_data(taps_.size(), nullptr);
  levels_scratch_.resize(taps_.size());
  for (int c = 0; c < 4; ++c) {
    if (!available[c]) continue;
    source_data[static_cast<size_t>(Source(c, 0))] = data[c];
    for (int l = 1; l < levels_; ++l) {
      const size_t src = static_cast<size_t>(Source(c, l));
      cv::Mat& m = levels_scratch_[src];
      m.create(level_size_[src], CV_8UC3);
      const cv::Rect r = level_rows_[src];
      if (!r.empty()) {
        const cv::Mat below = l == 1 ? continuous[c] : levels_scratch_[src - 1];
        cv::resize(below(cv::Rect(2 * r.x, 2 * r.y, 2 * r.width, 2 * r.height)), m(r), r.size(), 0, 0, cv::INTER_AREA);
      }
      source_data[src] = m.data;
    }
  }
  for (auto& g : out->gains) g = cv::Vec3d(1, 1, 1);
  if (options_.equalize) {
    SolveGains(data, available, prior_gains, &out->gains);
    prefetch(0);
  }
  std::array<GainQ, 4> gain;
  for (int c = 0; c < 4; ++c) gain[c] = QuantizeGain(out->gains[c]);
  out->bgr.create(bev_.height_px(), bev_.width_px(), CV_8UC3);
  unknown_.copyTo(out->unknown);
  uint8_t* dst = out->bgr.data;
  // From a row of the unknown colour, a BEV row at a time (a run may span rows).
  auto fill_unknown = [&](int32_t bev, int32_t length) {
    for (int32_t done = 0; done < length; done += bev_.width_px()) {
      const size_t n = static_cast<size_t>(std::min(length - done, bev_.width_px()));
      std::memcpy(dst + 3 * static_cast<size_t>(bev + done), unknown_row_.data(), 3 * n);
    }
  };
  for (const Run& r : unknown_runs_) fill_unknown(r.bev, r.length);
  // Pixels of an unavailable camera: unknown in both images.
  auto mark_unknown = [&](int32_t bev, int32_t length) {
    fill_unknown(bev, length);
    std::memset(out->unknown.data + bev, 255, static_cast<size_t>(length));
  };
  // Each source's factors from `first` on (SetVignetting), or none.
  auto factor = [&](int src, int32_t first) -> const uint16_t* {
    return factor_.empty() ? nullptr : factor_[static_cast<size_t>(src)].data() + first;
  };
  // One camera's gained samples into the BEV.
  auto sample = [&](int src, int32_t first, int32_t bev, int32_t length) {
    taps_[static_cast<size_t>(src)].Sample(source_data[static_cast<size_t>(src)], static_cast<size_t>(first), length,
                                           gain[CameraOf(src)], dst + 3 * static_cast<size_t>(bev), factor(src, first));
  };
  for (int src = 0; src < static_cast<int>(taps_.size()); ++src) {
    for (const Run& r : exclusive_[static_cast<size_t>(src)]) {
      prefetch(r.length);
      if (available[CameraOf(src)]) {
        sample(src, r.sample, r.bev, r.length);
      } else {
        mark_unknown(r.bev, r.length);
      }
    }
  }
  for (const OverlapRun& r : overlaps_) {
    prefetch(r.length);
    const int cam_a = CameraOf(r.src_a), cam_b = CameraOf(r.src_b);
    if (!available[cam_a] || !available[cam_b]) {
      if (available[cam_a]) {
        sample(r.src_a, r.sample_a, r.bev, r.length);
      } else if (available[cam_b]) {
        sample(r.src_b, r.sample_b, r.bev, r.length);
      } else {
        mark_unknown(r.bev, r.length);
      }
      continue;
    }
    taps_[r.src_a].Blend(source_data[r.src_a], static_cast<size_t>(r.sample_a), gain[cam_a], taps_[r.src_b],
                         source_data[r.src_b], static_cast<size_t>(r.sample_b), gain[cam_b],
                         overlap_weight_.data() + r.weight, r.length, dst + 3 * static_cast<size_t>(r.bev),
                         factor(r.src_a, r.sample_a), factor(r.src_b, r.sample_b));
  }
}

bool BevStitcher::SetVignetting(const Vignetting& v, double widest_rad) {
  const bool intrinsics = std::all_of(cameras_.begin(), cameras_.end(), [](const auto& c) {
    return c && c->OffAxis(Eigen::Vector2d(0, 0)).has_value();
  });
  auto off = [&] {
    factor_.clear();
    for (GainPair& p : gain_pairs_) p.factor_a.clear(), p.factor_b.clear();
    vignetting_ = Vignetting{};
    return false;
  };
  if (!options_.undo_vignetting || !intrinsics || !std::isfinite(v.a2) || !std::isfinite(v.a4) ||
      !std::isfinite(widest_rad) || !(widest_rad > 0)) {
    return off();
  }
  const int w = bev_.width_px();
  auto angle_at = [&](int c, int32_t i) {
    const Eigen::Vector2d px(full_map_x_[c].at<float>(i / w, i % w), full_map_y_[c].at<float>(i / w, i % w));
    return OffAxisCode(cameras_[c]->OffAxis(px).value_or(0.0));
  };
  if (off_axis_.empty()) {  // once: each tap's angle, from the BEV pixel it serves
    off_axis_.assign(taps_.size(), {});
    for (size_t src = 0; src < taps_.size(); ++src) off_axis_[src].assign(taps_[src].size(), 0);
    for (size_t src = 0; src < taps_.size(); ++src) {
      const int c = CameraOf(static_cast<int>(src));
      for (const Run& r : exclusive_[src]) {
        for (int32_t k = 0; k < r.length; ++k) off_axis_[src][static_cast<size_t>(r.sample + k)] = angle_at(c, r.bev + k);
      }
    }
    for (const OverlapRun& r : overlaps_) {
      for (int32_t k = 0; k < r.length; ++k) {
        off_axis_[r.src_a][static_cast<size_t>(r.sample_a + k)] = angle_at(CameraOf(r.src_a), r.bev + k);
        off_axis_[r.src_b][static_cast<size_t>(r.sample_b + k)] = angle_at(CameraOf(r.src_b), r.bev + k);
      }
    }
    pair_off_axis_.assign(gain_pairs_.size(), {});
    for (size_t p = 0; p < gain_pairs_.size(); ++p) {
      for (int side = 0; side < 2; ++side) {
        const int c = side == 0 ? gain_pairs_[p].cam_a : gain_pairs_[p].cam_b;
        for (const int32_t i : gain_pairs_[p].bev) pair_off_axis_[p][side].push_back(angle_at(c, i));
      }
    }
  }
  const std::vector<uint16_t> table = UndoFactors(v, widest_rad);
  // Off unless some sample the BEV takes changes by the dead band or more.
  const double band = 256.0 * kVignettingDeadBand;
  auto matters = [&](const std::vector<uint16_t>& angles) {
    return std::any_of(angles.begin(), angles.end(), [&](uint16_t a) {
      return std::abs(table[a >> kUndoShift] - 256.0) >= band;
    });
  };
  if (!std::any_of(off_axis_.begin(), off_axis_.end(), matters)) return off();
  auto factors = [&](const std::vector<uint16_t>& angles, size_t pad) {
    std::vector<uint16_t> f(angles.size() + pad, 256);
    for (size_t k = 0; k < angles.size(); ++k) f[k] = table[angles[k] >> kUndoShift];
    return f;
  };
  factor_.assign(taps_.size(), {});
  for (size_t src = 0; src < taps_.size(); ++src) factor_[src] = factors(off_axis_[src], BilinearTaps::kPad);
  for (size_t p = 0; p < gain_pairs_.size(); ++p) {
    gain_pairs_[p].factor_a = factors(pair_off_axis_[p][0], BilinearTaps::kPad);
    gain_pairs_[p].factor_b = factors(pair_off_axis_[p][1], BilinearTaps::kPad);
  }
  vignetting_ = v;
  return true;
}

cv::Mat BevStitcher::ProjectCamera(CameraId camera, const cv::Mat& image, int interpolation) const {
  const int c = Index(camera);
  cv::Mat out;
  cv::remap(image, out, full_map_x_[c], full_map_y_[c], interpolation, cv::BORDER_CONSTANT);
  out.setTo(cv::Scalar::all(0), coverage_[c] == 0);
  return out;
}

cv::Mat BevStitcher::ImageCellsUsed(CameraId camera, cv::Size grid) const {
  const int c = Index(camera);
  const cv::Size image = image_size_[c];
  cv::Mat cells(grid, CV_8U, cv::Scalar(0));
  if (grid.width <= 0 || grid.height <= 0 || image.width <= 0 || image.height <= 0) return cells;
  for (int y = 0; y < coverage_[c].rows; ++y) {
    const uint8_t* seen = coverage_[c].ptr<uint8_t>(y);
    const float* mx = full_map_x_[c].ptr<float>(y);
    const float* my = full_map_y_[c].ptr<float>(y);
    for (int x = 0; x < coverage_[c].cols; ++x) {
      if (!seen[x]) continue;
      const int gx = std::clamp(static_cast<int>(mx[x] * grid.width / image.width), 0, grid.width - 1);
      const int gy = std::clamp(static_cast<int>(my[x] * grid.height / image.height), 0, grid.height - 1);
      cells.at<uint8_t>(gy, gx) = 255;
    }
  }
  return cells;
}

BevFrame BevStitcher::Stitch(const std::array<cv::Mat, 4>& images) const {
  BevFrame out;
  StitchInto(images, &out);
  return out;
}

}  // namespace avm
