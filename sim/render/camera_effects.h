#pragma once
// What the sensor adds to the rendered radiance: motion blur over the exposure,
// vignetting, exposure and white-balance gain, read and shot noise, 8-bit
// quantisation and an optional JPEG round trip. Per camera, seeded per frame,
// applied to the colour image only: the truth buffers never change.

#include <array>
#include <cstdint>

#include <Eigen/Geometry>
#include <opencv2/core/mat.hpp>

#include "core/camera/rig.h"
#include "sim/render/renderer.h"
#include "sim/scenario/scenario.h"

namespace avm::sim {

class CameraEffects {
 public:
  CameraEffects(const Rig& rig, const std::array<CameraEffectsSpec, 4>& specs, uint32_t seed);

  bool active(CameraId id) const { return !specs_[Index(id)].Identity(); }
  bool needs_motion(CameraId id) const { return specs_[Index(id)].exposure_time_s > 0; }

  // The sensor's image of one rendered view. `cam_from_cam_open` and
  // `cam_from_cam_close` give the camera at the start and end of the exposure in
  // the frame-time camera's frame (identity when still); motion blur integrates
  // along that motion using the view's distance buffer (the scene is treated as
  // rigid: moving objects blur by the car's motion only).
  cv::Mat Apply(CameraId id, int frame, const CameraImages& view, const Eigen::Isometry3d& cam_from_cam_open,
                const Eigen::Isometry3d& cam_from_cam_close) const;

 private:
  // Writes the blurred view into scratch_[id].image; false (nothing written)
  // when the smear is under a quarter pixel.
  bool MotionBlur(CameraId id, const CameraImages& view, const Eigen::Isometry3d& open,
                  const Eigen::Isometry3d& close) const;

  // Per-camera working images, reused frame after frame (no allocation, no page
  // faults): an effects object serves one thread.
  struct Scratch {
    cv::Mat image, level, sigma, noise, uniform;    // working image and noise terms
    cv::Mat grid_x, grid_y;                         // pixel -> motion grid coordinates
    cv::Mat start, end, s_full, e_full, at, sample;  // motion blur
  };
  mutable std::array<Scratch, 4> scratch_;

  Rig rig_;
  std::array<CameraEffectsSpec, 4> specs_;
  uint32_t seed_;
  std::array<cv::Mat, 4> rays_;      // CV_32FC3 unit rays, 0 outside the lens
  std::array<cv::Mat, 4> inside_;    // CV_8U mask of the lens
  std::array<cv::Mat, 4> vignette_;  // CV_32FC3 brightness factor, empty when none
  std::array<bool, 4> has_noise_{};  // read or shot noise asked
  cv::Mat gauss_lut_;                // 1 x 256 CV_32F: byte -> N(0, 1) quantile
  std::array<cv::Mat, 4> sigma_lut_;  // 1 x 256 CV_32FC3: noise sigma of an 8-bit value
};

// All four cameras of frame `frame` of a scenario, rendered and passed through
// the scenario's camera effects.
std::array<CameraImages, 4> RenderSensorFrame(Renderer& renderer, const CameraEffects& effects,
                                              const Scenario& scenario, int frame);

}  // namespace avm::sim
