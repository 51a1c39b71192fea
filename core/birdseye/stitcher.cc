#include "core/birdseye/stitcher.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <cstring>

#include <Eigen/Dense>
#include <opencv2/imgproc.hpp>

namespace avm {
namespace {

constexpr int kPackWidth = 1024;  // columns of the packed remap tables

int PackedRows(size_t count) { return std::max<int>(1, static_cast<int>((count + kPackWidth - 1) / kPackWidth)); }

}  // namespace

void StitchOptions::Check() const {
  if (!(narrow_band_px > 0)) throw std::invalid_argument("stitch narrow_band_px must be > 0");
  if (!(border_margin_px >= 0)) throw std::invalid_argument("stitch border_margin_px must be >= 0");
  if (!(gain_sigma_n > 0) || !(gain_sigma_g > 0)) throw std::invalid_argument("stitch gain sigmas must be > 0");
  if (!(gain_agreement_levels > 0)) throw std::invalid_argument("stitch gain_agreement_levels must be > 0");
  if (gain_stride < 1) throw std::invalid_argument("stitch gain_stride must be >= 1");
}

BevStitcher::BevStitcher(const BevRig& rig, const BevGeometry& bev, const StitchOptions& options)
    : bev_(bev), options_(options) {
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
  std::array<cv::Mat, 4> map_x, map_y, valid, distance;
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
    tables_[c].image_size = size;
  }
  unknown_ = cv::Mat(h, w, CV_8U, cv::Scalar(255));
  dominant_ = cv::Mat(h, w, CV_8U, cv::Scalar(255));
  std::array<std::vector<float>, 4> pack_x, pack_y;
  // Appends camera c's source pixel for BEV pixel i to its packed table.
  auto add_sample = [&](int c, int i) {
    pack_x[c].push_back(reinterpret_cast<const float*>(map_x[c].data)[i]);
    pack_y[c].push_back(reinterpret_cast<const float*>(map_y[c].data)[i]);
    return static_cast<int32_t>(pack_x[c].size()) - 1;
  };
  for (int i = 0; i < w * h; ++i) {
    int seen[4], n = 0;
    for (int c = 0; c < 4; ++c) {
      if (coverage_[c].data[i]) seen[n++] = c;
    }
    if (n == 0) continue;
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
      exclusive_[seen[0]].emplace_back(i, add_sample(seen[0], i));
      continue;
    }
    Overlap o;
    o.bev_index = i;
    o.cam_a = static_cast<uint8_t>(seen[0]);
    o.cam_b = static_cast<uint8_t>(seen[1]);
    o.sample_a = add_sample(seen[0], i);
    o.sample_b = add_sample(seen[1], i);
    o.weight_a = weight_a;
    overlaps_.push_back(o);
  }
  for (int c = 0; c < 4; ++c) {
    const size_t count = pack_x[c].size();
    const int rows = PackedRows(count);
    cv::Mat fx(rows, kPackWidth, CV_32F, cv::Scalar(-1.f)), fy(rows, kPackWidth, CV_32F, cv::Scalar(-1.f));
    std::copy(pack_x[c].begin(), pack_x[c].end(), reinterpret_cast<float*>(fx.data));
    std::copy(pack_y[c].begin(), pack_y[c].end(), reinterpret_cast<float*>(fy.data));
    cv::convertMaps(fx, fy, tables_[c].map_xy, tables_[c].map_frac, CV_16SC2);
    tables_[c].samples.create(rows, kPackWidth, CV_8UC3);
  }
}

// Per-channel gains from the overlaps, OpenCV's GainCompensator objective
// (cv::detail::GainCompensator::feed) solved on our packed overlap samples: the
// library entry point wants full warped images and masks and recomputes the
// overlaps every call, which costs more than the whole stitch.
void BevStitcher::SolveGains(const std::array<bool, 4>& available, const std::array<cv::Vec3d, 4>* prior,
                             std::array<cv::Vec3d, 4>* gains) const {
  // Robust to what is not ground: an obstacle in an overlap projects differently
  // into the two cameras, and matching its two views would tint the whole BEV.
  // Re-solve on the overlap pixels whose two gain-corrected views agree.
  for (auto& g : *gains) g = cv::Vec3d(1, 1, 1);
  if (prior) *gains = *prior;
  const double alpha = 1.0 / (options_.gain_sigma_n * options_.gain_sigma_n);
  const double beta = 1.0 / (options_.gain_sigma_g * options_.gain_sigma_g);
  const double agree = options_.gain_agreement_levels;
  for (int pass = prior ? 1 : 0; pass < 3; ++pass) {
    double sum[4][4][3] = {}, count[4][4] = {};
    for (size_t k = 0; k < overlaps_.size(); k += static_cast<size_t>(options_.gain_stride)) {
      const Overlap& o = overlaps_[k];
      if (!available[o.cam_a] || !available[o.cam_b]) continue;
      const cv::Vec3b a = tables_[o.cam_a].samples.at<cv::Vec3b>(o.sample_a);
      const cv::Vec3b b = tables_[o.cam_b].samples.at<cv::Vec3b>(o.sample_b);
      if (pass > 0) {
        bool ok = true;
        for (int ch = 0; ch < 3 && ok; ++ch) {
          ok = std::abs((*gains)[o.cam_a][ch] * a[ch] - (*gains)[o.cam_b][ch] * b[ch]) < agree;
        }
        if (!ok) continue;
      }
      for (int ch = 0; ch < 3; ++ch) {
        sum[o.cam_a][o.cam_b][ch] += a[ch];
        sum[o.cam_b][o.cam_a][ch] += b[ch];
      }
      count[o.cam_a][o.cam_b] += 1;
      count[o.cam_b][o.cam_a] += 1;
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
  for (CameraId id : kAllCameras) {
    if (!available[Index(id)]) continue;
    const cv::Mat& image = images[Index(id)];
    const cv::Size want = tables_[Index(id)].image_size;
    if (image.type() != CV_8UC3 || image.size() != want) {
      throw std::invalid_argument(std::string("stitch: ") + CameraName(id) + " image is " +
                                  std::to_string(image.cols) + "x" + std::to_string(image.rows) + " type " +
                                  std::to_string(image.type()) + ", expected " + std::to_string(want.width) + "x" +
                                  std::to_string(want.height) + " CV_8UC3");
    }
  }
  for (int c = 0; c < 4; ++c) {
    if (!available[c]) continue;
    cv::remap(images[c], tables_[c].samples, tables_[c].map_xy, tables_[c].map_frac, cv::INTER_LINEAR,
              cv::BORDER_CONSTANT);
  }
  for (auto& g : out->gains) g = cv::Vec3d(1, 1, 1);
  if (options_.equalize) SolveGains(available, prior_gains, &out->gains);
  uint8_t lut[4][3][256];
  for (int c = 0; c < 4; ++c) {
    for (int ch = 0; ch < 3; ++ch) {
      for (int v = 0; v < 256; ++v) lut[c][ch][v] = cv::saturate_cast<uint8_t>(v * out->gains[c][ch]);
    }
  }
  out->bgr.create(bev_.height_px(), bev_.width_px(), CV_8UC3);
  out->bgr.setTo(cv::Scalar(options_.unknown_bgr[0], options_.unknown_bgr[1], options_.unknown_bgr[2]), unknown_);
  unknown_.copyTo(out->unknown);
  uint8_t* dst = out->bgr.data;
  const cv::Vec3b unknown_bgr = options_.unknown_bgr;
  for (int c = 0; c < 4; ++c) {
    if (!available[c]) {
      for (const auto& entry : exclusive_[c]) {
        std::memcpy(dst + 3 * entry.first, &unknown_bgr[0], 3);
        out->unknown.data[entry.first] = 255;
      }
      continue;
    }
    const uint8_t* src = tables_[c].samples.data;
    for (const auto& [bev_index, sample] : exclusive_[c]) {
      const uint8_t* s = src + 3 * sample;
      uint8_t* d = dst + 3 * bev_index;
      d[0] = lut[c][0][s[0]];
      d[1] = lut[c][1][s[1]];
      d[2] = lut[c][2][s[2]];
    }
  }
  for (const Overlap& o : overlaps_) {
    const uint8_t* a = tables_[o.cam_a].samples.data + 3 * o.sample_a;
    const uint8_t* b = tables_[o.cam_b].samples.data + 3 * o.sample_b;
    uint8_t* d = dst + 3 * o.bev_index;
    int wa = o.weight_a, wb = 256 - o.weight_a;
    if (!available[o.cam_a] || !available[o.cam_b]) {
      if (!available[o.cam_a] && !available[o.cam_b]) {
        std::memcpy(d, &unknown_bgr[0], 3);
        out->unknown.data[o.bev_index] = 255;
        continue;
      }
      wa = available[o.cam_a] ? 256 : 0;
      wb = 256 - wa;
    }
    for (int ch = 0; ch < 3; ++ch) {
      d[ch] = static_cast<uint8_t>((lut[o.cam_a][ch][a[ch]] * wa + lut[o.cam_b][ch][b[ch]] * wb + 128) >> 8);
    }
  }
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
  const cv::Size image = tables_[c].image_size;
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
