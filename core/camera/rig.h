#pragma once
// The four-camera AVM rig: lenses, mounting and the vehicle body, and its YAML file.

#include <array>
#include <string>

#include <opencv2/core.hpp>

#include <Eigen/Geometry>

#include "core/camera/kannala_brandt.h"

namespace avm {

enum class CameraId { kFront = 0, kRear = 1, kLeft = 2, kRight = 3 };
inline constexpr std::array<CameraId, 4> kAllCameras = {CameraId::kFront, CameraId::kRear,
                                                        CameraId::kLeft, CameraId::kRight};
// "front", "rear", "left", "right".
const char* CameraName(CameraId id);
inline int Index(CameraId id) { return static_cast<int>(id); }
// Throws std::invalid_argument "<who>: <camera> image is WxH type T, expected
// WxH CV_8UC3" unless `image` is CV_8UC3 of `want`.
void CheckCameraImage(const std::string& who, CameraId id, const cv::Mat& image, cv::Size want);

// One mounted camera.
struct RigCamera {
  KannalaBrandtCamera lens;
  Eigen::Isometry3d vehicle_from_camera = Eigen::Isometry3d::Identity();
};

// Vehicle body in the ISO 8855 vehicle frame (origin on the ground under the
// rear-axle centre, x forward, y left, z up).
struct VehicleBody {
  double length_m = 4.6;
  double width_m = 1.85;
  double height_m = 1.5;
  double wheelbase_m = 2.8;
  double rear_overhang_m = 0.95;  // rear bumper to rear axle
  Eigen::Vector3d receiver_coil_in_vehicle = Eigen::Vector3d(1.4, 0.0, 0.15);  // coil centre [m]

  double FrontX() const { return length_m - rear_overhang_m; }  // front bumper x [m]
  double RearX() const { return -rear_overhang_m; }             // rear bumper x [m]
  void Check() const;
};

struct Rig {
  std::array<RigCamera, 4> cameras;  // indexed by CameraId
  VehicleBody vehicle;

  const RigCamera& camera(CameraId id) const { return cameras[Index(id)]; }
  RigCamera& camera(CameraId id) { return cameras[Index(id)]; }
  // Same mounting, every lens rescaled (for reduced-resolution CI runs).
  Rig Scaled(double scale) const;
  void Check() const;
};

// The default rig: 1280x800, ~190 degree lenses on the grille, tailgate and
// both mirrors, pitched down like production AVM cameras.
Rig DefaultRig();

// Reads a rig file (OpenCV FileStorage YAML). Throws std::runtime_error naming
// the file, the key and the bad value.
// Before OpenCV reads a matrix node: an opencv-matrix map must have small
// integer rows and cols (1..64) and as many data elements, a sequence at most
// 4096 elements; otherwise a std::runtime_error "FILE: KEY: why". (OpenCV's
// reader allocates rows x cols first: a garbled "cols" asked for 48 GB.)
void CheckMatrixNode(const cv::FileNode& node, const std::string& file, const std::string& key);

Rig LoadRig(const std::string& path);
void SaveRig(const Rig& rig, const std::string& path);

}  // namespace avm
