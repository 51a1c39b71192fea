#include "sim/render/faults.h"

#include <cmath>

#include <opencv2/imgproc.hpp>

namespace avm::sim {

FaultInjector::FaultInjector(std::vector<FaultSpec> faults, uint32_t seed)
    : faults_(std::move(faults)), seed_(seed), frozen_(faults_.size()) {}

bool FaultInjector::Dropped(double t) const {
  for (const FaultSpec& f : faults_) {
    if (f.type == FaultSpec::Type::kDrop && f.ActiveAt(t)) return true;
  }
  return false;
}

void FaultInjector::Apply(int frame, double t, std::array<cv::Mat, 4>& images) {
  using T = FaultSpec::Type;
  for (size_t i = 0; i < faults_.size(); ++i) {
    const FaultSpec& f = faults_[i];
    if (f.type == T::kDrop || f.type == T::kCalibrationYaw) continue;
    if (!f.ActiveAt(t)) {
      if (f.type == T::kFrozen) frozen_[i] = {};  // a later freeze starts from its own first frame
      continue;
    }
    for (CameraId id : kAllCameras) {
      if (f.camera && *f.camera != id) continue;
      cv::Mat& image = images[Index(id)];
      if (image.empty()) continue;
      switch (f.type) {
        case T::kBlack:
          image.setTo(cv::Scalar::all(0));
          break;
        case T::kFrozen:
          if (frozen_[i][Index(id)].empty()) frozen_[i][Index(id)] = image.clone();
          frozen_[i][Index(id)].copyTo(image);
          break;
        case T::kNoise: {
          cv::RNG rng(seed_ * 2654435761u + static_cast<uint32_t>(frame) * 40503u + static_cast<uint32_t>(Index(id)) * 977u + 17u);
          cv::Mat noise(image.size(), CV_16SC3);
          rng.fill(noise, cv::RNG::NORMAL, cv::Scalar::all(0), cv::Scalar::all(f.value));
          cv::Mat wide;
          image.convertTo(wide, CV_16SC3);
          wide += noise;
          wide.convertTo(image, CV_8UC3);
          break;
        }
        case T::kExposureJump:
          image.convertTo(image, CV_8UC3, f.value);
          break;
        case T::kLensBlob: {
          // Dirt close to the lens: out of focus, so a soft dark disc that lets a
          // little light through (opacity 0.85 at the centre, a smooth edge).
          const cv::Point2d c(f.u * image.cols, f.v * image.rows);
          const double r = f.radius * image.rows;
          const cv::Vec3f dirt(38, 40, 44);
          for (int y = std::max(0, static_cast<int>(c.y - 1.5 * r)); y < std::min(image.rows, static_cast<int>(c.y + 1.5 * r) + 1); ++y) {
            cv::Vec3b* row = image.ptr<cv::Vec3b>(y);
            for (int x = std::max(0, static_cast<int>(c.x - 1.5 * r)); x < std::min(image.cols, static_cast<int>(c.x + 1.5 * r) + 1); ++x) {
              const double d = std::hypot(x - c.x, y - c.y) / r;
              const double a = 0.85 / (1 + std::exp((d - 1) * 8));
              if (a < 0.004) continue;
              for (int k = 0; k < 3; ++k) row[x][k] = cv::saturate_cast<uint8_t>((1 - a) * row[x][k] + a * dirt[k]);
            }
          }
          break;
        }
        case T::kDrop:
        case T::kCalibrationYaw:
          break;
      }
    }
  }
}

Rig FaultInjector::PipelineRig(const Rig& rig) const {
  Rig out = rig;
  for (const FaultSpec& f : faults_) {
    if (f.type != FaultSpec::Type::kCalibrationYaw) continue;
    RigCamera& cam = out.camera(*f.camera);
    // Yawed about the vehicle's vertical axis through the camera's own centre.
    const Eigen::Matrix3d yaw = Eigen::AngleAxisd(f.value * M_PI / 180, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    cam.vehicle_from_camera.linear() = yaw * cam.vehicle_from_camera.linear();
  }
  return out;
}

std::vector<std::string> FaultInjector::ActiveAt(double t) const {
  std::vector<std::string> out;
  for (const FaultSpec& f : faults_) {
    if (f.type == FaultSpec::Type::kCalibrationYaw || !f.ActiveAt(t)) continue;
    out.push_back(std::string(FaultTypeName(f.type)) + (f.camera ? std::string(" ") + CameraName(*f.camera) : ""));
  }
  return out;
}

}  // namespace avm::sim
