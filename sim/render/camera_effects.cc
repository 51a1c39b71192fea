#include "sim/render/camera_effects.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace avm::sim {
namespace {

constexpr int kBlurGridPx = 4;     // motion field sampled every this many pixels
constexpr int kMaxBlurSamples = 8;  // time samples over the exposure, at most
constexpr double kSkyDistanceM = 1e4;

}  // namespace

CameraEffects::CameraEffects(const Rig& rig, const std::array<CameraEffectsSpec, 4>& specs, uint32_t seed)
    : rig_(rig), specs_(specs), seed_(seed) {
  for (CameraId id : kAllCameras) {
    const int i = Index(id);
    if (!active(id)) continue;
    const KannalaBrandtCamera& lens = rig.camera(id).lens;
    rays_[i] = cv::Mat(lens.height, lens.width, CV_32FC3, cv::Scalar::all(0));
    inside_[i] = cv::Mat(lens.height, lens.width, CV_8U, cv::Scalar(0));
    const double v = specs_[i].vignetting;
    cv::Mat vignette;
    if (v > 0) vignette = cv::Mat(lens.height, lens.width, CV_32F, cv::Scalar(1));
    for (int y = 0; y < lens.height; ++y) {
      for (int x = 0; x < lens.width; ++x) {
        const auto ray = lens.Unproject(Eigen::Vector2d(x, y));
        if (!ray) continue;
        rays_[i].at<cv::Vec3f>(y, x) = cv::Vec3f(static_cast<float>(ray->x()), static_cast<float>(ray->y()),
                                                 static_cast<float>(ray->z()));
        inside_[i].at<uint8_t>(y, x) = 255;
        if (v > 0) {
          // Falls with the square of the off-axis angle, losing `v` at 90 degrees.
          const double theta = std::acos(std::clamp(ray->z(), -1.0, 1.0));
          const double a = theta / (0.5 * M_PI);
          vignette.at<float>(y, x) = static_cast<float>(std::max(0.0, 1.0 - v * a * a));
        }
      }
    }
    const CameraEffectsSpec& e = specs_[i];
    if (v > 0) {
      // Vignetting times the exposure and white-balance gains (channels B, G, R).
      std::vector<cv::Mat> channels(3);
      for (int c = 0; c < 3; ++c) channels[c] = vignette * (e.exposure_gain * e.wb_gain_rgb[2 - c]);
      cv::merge(channels, vignette_[i]);
    }
    if (e.exposure_time_s > 0) {
      // Full-resolution pixel -> motion grid coordinates (node n on pixel n * kBlurGridPx).
      Scratch& w = scratch_[i];
      const int gw = (lens.width + kBlurGridPx - 1) / kBlurGridPx + 1;
      const int gh = (lens.height + kBlurGridPx - 1) / kBlurGridPx + 1;
      w.grid_x.create(lens.height, lens.width, CV_32F);
      w.grid_y.create(lens.height, lens.width, CV_32F);
      for (int y = 0; y < lens.height; ++y) {
        for (int x = 0; x < lens.width; ++x) {
          w.grid_x.at<float>(y, x) = static_cast<float>(x) / kBlurGridPx;
          w.grid_y.at<float>(y, x) = static_cast<float>(y) / kBlurGridPx;
        }
      }
      w.start.create(gh, gw, CV_32FC2);
    }
    if (e.noise_sigma > 0 || e.shot_noise > 0) {
      // Fresh noise every frame, drawn as uniform bytes mapped through the
      // normal quantile function (256 levels; much cheaper than normal draws).
      if (gauss_lut_.empty()) {
        gauss_lut_.create(1, 256, CV_32F);
        for (int k = 0; k < 256; ++k) {
          // The normal quantile of the byte's bin centre, by bisection (once).
          const double p = (k + 0.5) / 256.0;
          double lo = -8, hi = 8;
          for (int it = 0; it < 60; ++it) {
            const double mid = 0.5 * (lo + hi);
            (0.5 * std::erfc(-mid / std::sqrt(2.0)) < p ? lo : hi) = mid;
          }
          gauss_lut_.at<float>(0, k) = static_cast<float>(0.5 * (lo + hi));
        }
        // Unit variance after quantisation.
        cv::Scalar mean, sd;
        cv::meanStdDev(gauss_lut_, mean, sd);
        gauss_lut_ = (gauss_lut_ - mean[0]) / sd[0];
      }
      has_noise_[i] = true;
      sigma_lut_[i].create(1, 256, CV_32FC3);
      for (int k = 0; k < 256; ++k) {
        const float sd = static_cast<float>(std::sqrt(e.noise_sigma * e.noise_sigma + e.shot_noise * k));
        sigma_lut_[i].at<cv::Vec3f>(0, k) = cv::Vec3f(sd, sd, sd);
      }
    }
  }
}

bool CameraEffects::MotionBlur(CameraId id, const CameraImages& view, const Eigen::Isometry3d& open,
                               const Eigen::Isometry3d& close) const {
  const int i = Index(id);
  Scratch& w = scratch_[i];
  const KannalaBrandtCamera& lens = rig_.camera(id).lens;
  // Where the point each pixel sees at the start and end of the exposure lies
  // in the frame-time image, on a coarse grid (sized in the constructor).
  const int gw = w.start.cols;
  w.end.create(w.start.size(), CV_32FC2);
  double longest = 0;
  for (int gy = 0; gy < w.start.rows; ++gy) {
    for (int gx = 0; gx < gw; ++gx) {
      const int x = std::min(gx * kBlurGridPx, lens.width - 1), y = std::min(gy * kBlurGridPx, lens.height - 1);
      const cv::Vec3f r = rays_[i].at<cv::Vec3f>(y, x);
      const float d = view.distance_m.at<float>(y, x);
      const Eigen::Vector3d p = Eigen::Vector3d(r[0], r[1], r[2]) * (d > 0 ? d : kSkyDistanceM);
      const cv::Vec2f here(static_cast<float>(gx * kBlurGridPx), static_cast<float>(gy * kBlurGridPx));
      cv::Vec2f q[2] = {here, here};
      const Eigen::Isometry3d* poses[2] = {&open, &close};
      // The ego body moves with the camera: it does not smear.
      const bool still = !inside_[i].at<uint8_t>(y, x) || view.instance_id.at<uint16_t>(y, x) == kEgoId;
      for (int k = 0; k < 2; ++k) {
        const auto pix = still ? std::nullopt : lens.Project(*poses[k] * p);
        if (pix) q[k] = cv::Vec2f(static_cast<float>(pix->x()), static_cast<float>(pix->y()));
      }
      w.start.at<cv::Vec2f>(gy, gx) = q[0];
      w.end.at<cv::Vec2f>(gy, gx) = q[1];
      longest = std::max(longest, static_cast<double>(cv::norm(q[1] - q[0])));
    }
  }
  if (longest < 0.25) return false;
  // Grid -> full resolution, then as many time samples as the longest smear
  // has pixels (2 to 8), averaged.
  cv::remap(w.start, w.s_full, w.grid_x, w.grid_y, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  cv::remap(w.end, w.e_full, w.grid_x, w.grid_y, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  const int samples = std::clamp(static_cast<int>(std::ceil(longest)), 2, kMaxBlurSamples);
  w.image.create(view.bgr.size(), CV_32FC3);
  w.image.setTo(cv::Scalar::all(0));
  for (int k = 0; k < samples; ++k) {
    const double t = (k + 0.5) / samples;
    cv::addWeighted(w.s_full, 1.0 - t, w.e_full, t, 0.0, w.at);
    cv::remap(view.bgr, w.sample, w.at, cv::noArray(), cv::INTER_LINEAR, cv::BORDER_REPLICATE);
    cv::accumulate(w.sample, w.image);
  }
  w.image.convertTo(w.image, -1, 1.0 / samples);
  return true;
}

cv::Mat CameraEffects::Apply(CameraId id, int frame, const CameraImages& view, const Eigen::Isometry3d& open,
                             const Eigen::Isometry3d& close) const {
  const int i = Index(id);
  const CameraEffectsSpec& e = specs_[i];
  if (e.Identity()) return view.bgr;
  Scratch& w = scratch_[i];
  if (!(e.exposure_time_s > 0 && MotionBlur(id, view, open, close))) view.bgr.convertTo(w.image, CV_32FC3);
  // Vignetting, exposure and white balance in one product (channels B, G, R).
  const cv::Scalar gains(e.exposure_gain * e.wb_gain_rgb[2], e.exposure_gain * e.wb_gain_rgb[1],
                         e.exposure_gain * e.wb_gain_rgb[0]);
  if (!vignette_[i].empty()) cv::multiply(w.image, vignette_[i], w.image);
  else cv::multiply(w.image, gains, w.image);
  if (has_noise_[i]) {
    // Seeded per scenario, camera and frame: reruns give identical images, and
    // consecutive frames independent noise.
    cv::RNG rng(static_cast<uint64_t>(seed_) * 0x9E3779B97F4A7C15ull + static_cast<uint64_t>(frame) * 4 + i + 1);
    w.uniform.create(w.image.size(), CV_8UC3);
    rng.fill(w.uniform, cv::RNG::UNIFORM, 0, 256);
    cv::LUT(w.uniform, gauss_lut_, w.noise);
    w.image.convertTo(w.level, CV_8UC3);
    cv::LUT(w.level, sigma_lut_[i], w.sigma);
    cv::multiply(w.noise, w.sigma, w.sigma);
    cv::add(w.image, w.sigma, w.image);
  }
  cv::Mat out;
  w.image.convertTo(out, CV_8UC3);  // rounds and saturates
  out.setTo(cv::Scalar::all(0), ~inside_[i]);
  if (e.jpeg_quality > 0) {
    std::vector<uint8_t> bytes;
    cv::imencode(".jpg", out, bytes, {cv::IMWRITE_JPEG_QUALITY, e.jpeg_quality});
    out = cv::imdecode(bytes, cv::IMREAD_COLOR);
  }
  return out;
}

std::array<CameraImages, 4> RenderSensorFrame(Renderer& renderer, const CameraEffects& effects,
                                              const Scenario& scenario, int frame) {
  const double t = scenario.FrameTime(frame);
  const Eigen::Isometry3d world_from_vehicle = scenario.WorldFromVehicleAt(t);
  std::array<CameraImages, 4> out = renderer.RenderRig(world_from_vehicle, t);
  for (CameraId id : kAllCameras) {
    if (!effects.active(id)) continue;
    Eigen::Isometry3d open = Eigen::Isometry3d::Identity(), close = Eigen::Isometry3d::Identity();
    if (effects.needs_motion(id)) {
      const double half = 0.5 * scenario.camera_effects[Index(id)].exposure_time_s;
      const Eigen::Isometry3d& vehicle_from_cam = scenario.rig.camera(id).vehicle_from_camera;
      const Eigen::Isometry3d cam_from_world = (world_from_vehicle * vehicle_from_cam).inverse();
      open = cam_from_world * scenario.WorldFromVehicleAt(t - half) * vehicle_from_cam;
      close = cam_from_world * scenario.WorldFromVehicleAt(t + half) * vehicle_from_cam;
    }
    out[Index(id)].bgr = effects.Apply(id, frame, out[Index(id)], open, close);
  }
  return out;
}

}  // namespace avm::sim
