#include "sim/render/camera_effects.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace avm::sim {
namespace {

constexpr int kBlurGridPx = 4;     // motion field sampled every this many pixels
constexpr int kBlurSamples = 8;    // time samples over the exposure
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
    if (v > 0) vignette_[i] = cv::Mat(lens.height, lens.width, CV_32F, cv::Scalar(1));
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
          vignette_[i].at<float>(y, x) = static_cast<float>(std::max(0.0, 1.0 - v * a * a));
        }
      }
    }
  }
}

cv::Mat CameraEffects::MotionBlur(CameraId id, const CameraImages& view, const Eigen::Isometry3d& open,
                                  const Eigen::Isometry3d& close, const cv::Mat& image) const {
  const int i = Index(id);
  const KannalaBrandtCamera& lens = rig_.camera(id).lens;
  const int gw = (lens.width + kBlurGridPx - 1) / kBlurGridPx + 1;
  const int gh = (lens.height + kBlurGridPx - 1) / kBlurGridPx + 1;
  // Where the point each pixel sees at the start and end of the exposure lies
  // in the frame-time image.
  cv::Mat start(gh, gw, CV_32FC2), end(gh, gw, CV_32FC2);
  for (int gy = 0; gy < gh; ++gy) {
    for (int gx = 0; gx < gw; ++gx) {
      const int x = std::min(gx * kBlurGridPx, lens.width - 1), y = std::min(gy * kBlurGridPx, lens.height - 1);
      const cv::Vec3f r = rays_[i].at<cv::Vec3f>(y, x);
      const float d = view.distance_m.at<float>(y, x);
      const Eigen::Vector3d p = Eigen::Vector3d(r[0], r[1], r[2]) * (d > 0 ? d : kSkyDistanceM);
      const cv::Vec2f here(static_cast<float>(gx * kBlurGridPx), static_cast<float>(gy * kBlurGridPx));
      cv::Vec2f q[2] = {here, here};
      const Eigen::Isometry3d* poses[2] = {&open, &close};
      for (int k = 0; k < 2; ++k) {
        const auto pix = inside_[i].at<uint8_t>(y, x) ? lens.Project(*poses[k] * p) : std::nullopt;
        if (pix) q[k] = cv::Vec2f(static_cast<float>(pix->x()), static_cast<float>(pix->y()));
      }
      start.at<cv::Vec2f>(gy, gx) = q[0];
      end.at<cv::Vec2f>(gy, gx) = q[1];
    }
  }
  // Grid -> full resolution (grid node n sits on pixel n * kBlurGridPx).
  cv::Mat map_x(lens.height, lens.width, CV_32F), map_y(lens.height, lens.width, CV_32F);
  for (int y = 0; y < lens.height; ++y) {
    map_y.row(y).setTo(static_cast<float>(y) / kBlurGridPx);
  }
  for (int x = 0; x < lens.width; ++x) map_x.col(x).setTo(static_cast<float>(x) / kBlurGridPx);
  cv::Mat s_full, e_full;
  cv::remap(start, s_full, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  cv::remap(end, e_full, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  cv::Mat sum(image.size(), CV_32FC3, cv::Scalar::all(0)), sample, at;
  for (int k = 0; k < kBlurSamples; ++k) {
    const double w = (k + 0.5) / kBlurSamples;
    cv::addWeighted(s_full, 1.0 - w, e_full, w, 0.0, at);
    cv::remap(image, sample, at, cv::noArray(), cv::INTER_LINEAR, cv::BORDER_REPLICATE);
    sum += sample;
  }
  return sum / kBlurSamples;
}

cv::Mat CameraEffects::Apply(CameraId id, int frame, const CameraImages& view, const Eigen::Isometry3d& open,
                             const Eigen::Isometry3d& close) const {
  const int i = Index(id);
  const CameraEffectsSpec& e = specs_[i];
  if (e.Identity()) return view.bgr;
  cv::Mat image;
  view.bgr.convertTo(image, CV_32FC3);
  if (e.exposure_time_s > 0) image = MotionBlur(id, view, open, close, image);
  if (!vignette_[i].empty()) {
    cv::Mat v3;
    cv::merge(std::vector<cv::Mat>{vignette_[i], vignette_[i], vignette_[i]}, v3);
    cv::multiply(image, v3, image);
  }
  // Exposure and white balance (image channels are B, G, R).
  cv::multiply(image, cv::Scalar(e.exposure_gain * e.wb_gain_rgb[2], e.exposure_gain * e.wb_gain_rgb[1],
                                 e.exposure_gain * e.wb_gain_rgb[0]),
               image);
  if (e.noise_sigma > 0 || e.shot_noise > 0) {
    // Seeded per scenario, camera and frame: reruns give identical images.
    cv::RNG rng(static_cast<uint64_t>(seed_) * 0x9E3779B97F4A7C15ull + static_cast<uint64_t>(frame) * 4 + i + 1);
    cv::Mat noise(image.size(), CV_32FC3);
    rng.fill(noise, cv::RNG::NORMAL, 0.0, 1.0);
    cv::Mat sigma;
    cv::max(image, 0.0, sigma);
    sigma = sigma * e.shot_noise + e.noise_sigma * e.noise_sigma;
    cv::sqrt(sigma, sigma);
    image += noise.mul(sigma);
  }
  cv::Mat out;
  image.convertTo(out, CV_8UC3);  // rounds and saturates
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
