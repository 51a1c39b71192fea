#include "sim/scenario/calibration_scene.h"

#include <cmath>
#include <stdexcept>

#include "core/geometry/pose.h"

namespace avm::sim {
namespace {

constexpr double kDeg = M_PI / 180.0;

// Board pose whose +z faces the camera along `ray` (camera frame), tilted.
Eigen::Isometry3d BoardPose(const RigCamera& cam, const Eigen::Vector3d& ray, double distance,
                            double tilt_x, double tilt_y) {
  const Eigen::Vector3d centre_cam = ray.normalized() * distance;
  Eigen::Matrix3d r;
  const Eigen::Vector3d z = -ray.normalized();
  Eigen::Vector3d x = Eigen::Vector3d::UnitX() - z * z.x();
  if (x.norm() < 1e-3) x = Eigen::Vector3d::UnitY() - z * z.y();
  x.normalize();
  r.col(0) = x;
  r.col(1) = z.cross(x);
  r.col(2) = z;
  const Eigen::Matrix3d tilt = (Eigen::AngleAxisd(tilt_x, Eigen::Vector3d::UnitX()) *
                                Eigen::AngleAxisd(tilt_y, Eigen::Vector3d::UnitY()))
                                   .toRotationMatrix();
  Eigen::Isometry3d cam_from_board = Eigen::Isometry3d::Identity();
  cam_from_board.linear() = r * tilt;
  cam_from_board.translation() = centre_cam;
  return cam.vehicle_from_camera * cam_from_board;
}

bool Acceptable(const RigCamera& cam, const Eigen::Isometry3d& vehicle_from_board,
                const CalibrationSceneOptions& o) {
  const double hx = (o.cols + 2) * o.square_m / 2, hy = (o.rows + 2) * o.square_m / 2;
  const Eigen::Isometry3d cam_from_board = cam.vehicle_from_camera.inverse() * vehicle_from_board;
  for (double sx : {-1.0, 1.0}) {
    for (double sy : {-1.0, 1.0}) {
      const Eigen::Vector3d corner(sx * hx, sy * hy, 0.0);
      const Eigen::Vector3d in_vehicle = vehicle_from_board * corner;
      if (in_vehicle.z() < 0.05) return false;  // above the ground
      const Eigen::Vector3d in_cam = cam_from_board * corner;
      if (std::atan2(in_cam.head<2>().norm(), in_cam.z()) > o.max_theta_deg * kDeg) return false;
      const auto px = cam.lens.Project(in_cam);
      if (!px || px->x() < o.margin_px || px->y() < o.margin_px || px->x() > cam.lens.width - 1 - o.margin_px ||
          px->y() > cam.lens.height - 1 - o.margin_px) {
        return false;
      }
    }
  }
  // The board must face the camera clearly (not edge-on).
  const Eigen::Vector3d normal = cam_from_board.linear().col(2);
  const Eigen::Vector3d to_cam = -cam_from_board.translation().normalized();
  return normal.dot(to_cam) > std::cos(55 * kDeg);
}

nlohmann::json PoseJson(const Eigen::Isometry3d& t) {
  const Pose6 p = ToPose6(t);
  return {{"x_m", p.x_m}, {"y_m", p.y_m}, {"z_m", p.z_m},
          {"roll_deg", p.roll_rad / kDeg}, {"pitch_deg", p.pitch_rad / kDeg}, {"yaw_deg", p.yaw_rad / kDeg}};
}

}  // namespace

nlohmann::json MakeCalibrationScenario(const Rig& rig, const std::string& rig_ref,
                                       const CalibrationSceneOptions& o) {
  // Candidate directions (theta, azimuth) and tilts, from the centre outwards.
  std::vector<std::array<double, 4>> candidates;
  const double thetas[] = {0, 22, 22, 22, 22, 40, 40, 40, 40, 52, 52, 52, 52, 30, 30, 30, 30, 60, 60, 60, 60};
  const double azimuths[] = {0, 0, 90, 180, 270, 45, 135, 225, 315, 0, 90, 180, 270, 20, 110, 200, 290, 45, 135, 225, 315};
  for (size_t i = 0; i < std::size(thetas); ++i) {
    const double tx = (i % 2 ? 1 : -1) * 22.0, ty = (i % 3 == 0 ? 1 : -1) * 18.0;
    candidates.push_back({thetas[i], azimuths[i], tx, ty});
  }
  nlohmann::json keyframes = nlohmann::json::array();
  int frame = 0;
  for (CameraId id : kAllCameras) {
    const RigCamera& cam = rig.camera(id);
    int found = 0;
    for (const auto& [theta, az, tx, ty] : candidates) {
      if (found == o.poses_per_camera) break;
      const Eigen::Vector3d ray(std::sin(theta * kDeg) * std::cos(az * kDeg), std::sin(theta * kDeg) * std::sin(az * kDeg),
                                std::cos(theta * kDeg));
      std::optional<Eigen::Isometry3d> pose;
      for (double d = 0.45; d <= 2.0 && !pose; d += 0.05) {
        for (double tilt_scale : {1.0, 0.5, 0.0}) {
          const Eigen::Isometry3d p = BoardPose(cam, ray, d, tilt_scale * tx * kDeg, tilt_scale * ty * kDeg);
          if (Acceptable(cam, p, o)) {
            pose = p;
            break;
          }
        }
      }
      if (!pose) continue;
      keyframes.push_back({{"t_s", static_cast<double>(frame)}, {"pose", PoseJson(*pose)}});
      ++frame;
      ++found;
    }
    if (found < o.poses_per_camera) {
      throw std::runtime_error(std::string("calibration scene: camera ") + CameraName(id) + " sees only " +
                               std::to_string(found) + " acceptable board poses");
    }
  }
  return {
      {"name", "calibration_checkerboard"},
      {"description", "A chessboard at " + std::to_string(o.poses_per_camera) +
                          " poses across each camera's field of view; frame k shows it to camera k / " +
                          std::to_string(o.poses_per_camera) + " (front, rear, left, right). Written by avmbench make-calibration."},
      {"seed", 1},
      {"frame_rate_hz", 1.0},
      {"rig", rig_ref},
      {"duration_s", static_cast<double>(frame - 1)},
      {"ground", {{"material", "asphalt"}, {"tile_m", 4.0}, {"m_per_px", 0.002}}},
      {"objects", {{{"shape", "checkerboard"}, {"squares", {o.cols, o.rows}}, {"square_m", o.square_m}, {"keyframes", keyframes}}}},
      {"expect", {{"poses_per_camera", o.poses_per_camera}}},
  };
}

}  // namespace avm::sim
