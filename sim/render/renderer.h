#pragma once
// Four fisheye views and orthographic top views of a World, with point-sampled
// truth buffers (distance along the ray, instance id).

#include <array>
#include <memory>

#include <Eigen/Geometry>
#include <opencv2/core/mat.hpp>

#include "core/birdseye/bev_geometry.h"
#include "core/camera/rig.h"
#include "sim/gl/gl_context.h"
#include "sim/scenario/scenario.h"
#include "sim/scene/world.h"

namespace avm::sim {

inline constexpr uint16_t kSkyId = 65535;  // instance id where a ray hits nothing
inline constexpr uint16_t kGroundId = 0;
inline constexpr uint16_t kEgoId = 65534;  // the ego car's own body in the camera views

struct CameraImages {
  cv::Mat bgr;          // CV_8UC3; black outside the lens
  cv::Mat distance_m;   // CV_32F distance from the optical centre along the ray [m]; 0 = no hit
  cv::Mat instance_id;  // CV_16U; 0 = ground, kSkyId = nothing / outside the lens
};

struct TopView {
  cv::Mat bgr;          // CV_8UC3 at the BEV geometry
  cv::Mat instance_id;  // CV_16U
};

struct RendererOptions {
  int cube_face_px = 0;    // 0: chosen from the lens (>= 1.2 x the centre's px/rad)
  int anisotropy = 1;      // texture anisotropic filtering
  std::array<double, 3> sky_rgb = {0.70, 0.78, 0.88};
  static RendererOptions From(const RenderSpec& spec);
};

class Renderer {
 public:
  // Uploads the world; `context` must outlive the renderer and be current.
  Renderer(GlContext& context, const World& world, const Rig& rig, const LightingSpec& lighting,
           const RendererOptions& options);
  ~Renderer();
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;

  // One camera of the rig with the ego car at `world_from_vehicle`, objects at time t.
  CameraImages RenderCamera(CameraId camera, const Eigen::Isometry3d& world_from_vehicle, double t_s);
  // All four cameras, indexed by CameraId.
  std::array<CameraImages, 4> RenderRig(const Eigen::Isometry3d& world_from_vehicle, double t_s);

  // Orthographic view straight down onto the ground frame of the vehicle (its
  // planar pose: x, y, yaw) at `bev`; objects drawn only when with_objects. The
  // ego car is never drawn; its shadow only when ego_shadow (the ground under
  // the car as history shows it, lit as it was before the car covered it, wants
  // it off).
  TopView RenderTopView(const BevGeometry& bev, const Eigen::Isometry3d& world_from_vehicle, double t_s,
                        bool with_objects, bool ego_shadow = true);

  int cube_face_px() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace avm::sim
