#include "core/birdseye/ground_projector.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <stdexcept>

#include <opencv2/calib3d.hpp>

namespace avm {
namespace {

[[noreturn]] void Fail(const std::string& file, const std::string& key, const std::string& what) {
  throw std::runtime_error(file + ": " + key + ": " + what);
}

cv::Mat ReadMat(const cv::FileStorage& fs, const std::string& file, const std::string& key, int rows, int cols) {
  const cv::FileNode node = fs[key];
  if (node.empty()) Fail(file, key, "missing");
  CheckMatrixNode(node, file, key);
  cv::Mat m;
  try {
    node >> m;
  } catch (const cv::Exception& e) {
    Fail(file, key, std::string("not a matrix (") + e.what() + ")");
  }
  if (m.empty()) Fail(file, key, "not a matrix");
  m.convertTo(m, CV_64F);
  if (m.total() == static_cast<size_t>(rows * cols) && (rows == 1 || cols == 1)) m = m.reshape(1, rows);
  if (m.rows != rows || m.cols != cols) {
    Fail(file, key, "expected a " + std::to_string(rows) + "x" + std::to_string(cols) + " matrix, got " +
                        std::to_string(m.rows) + "x" + std::to_string(m.cols));
  }
  for (int i = 0; i < rows * cols; ++i) {
    if (!std::isfinite(m.at<double>(i))) Fail(file, key, "element " + std::to_string(i) + " is not finite");
  }
  return m;
}

// The surround-view project's canvas and how each camera's tile sits on it.
constexpr int kCanvasW = 1200, kCanvasH = 1600;
constexpr int kCarX0 = 500, kCarX1 = 700, kCarY0 = 550, kCarY1 = 1050;
constexpr double kCanvasMPerPx = 0.01;

class HomographyGroundProjector final : public GroundProjector {
 public:
  HomographyGroundProjector(CameraId id, const std::string& file) : id_(id) {
    cv::FileStorage fs;
    try {
      if (!fs.open(file, cv::FileStorage::READ)) Fail(file, "(file)", "cannot open");
    } catch (const cv::Exception& e) {
      Fail(file, "(file)", std::string("not valid OpenCV YAML: ") + e.what());
    }
    k_ = ReadMat(fs, file, "camera_matrix", 3, 3);
    d_ = ReadMat(fs, file, "dist_coeffs", 4, 1);
    const cv::Mat res = ReadMat(fs, file, "resolution", 2, 1);
    const cv::Mat h = ReadMat(fs, file, "project_matrix", 3, 3);
    const cv::Mat scale = ReadMat(fs, file, "scale_xy", 2, 1);
    const cv::Mat shift = ReadMat(fs, file, "shift_xy", 2, 1);
    size_ = cv::Size(static_cast<int>(res.at<double>(0)), static_cast<int>(res.at<double>(1)));
    if (size_.width <= 0 || size_.height <= 0) Fail(file, "resolution", "must be positive");
    if (!(k_.at<double>(0, 0) > 0) || !(k_.at<double>(1, 1) > 0)) Fail(file, "camera_matrix", "fx and fy must be > 0");
    const double det = cv::determinant(h);
    if (!(std::abs(det) > 1e-12)) Fail(file, "project_matrix", "not invertible (determinant " + std::to_string(det) + ")");
    canvas_from_undistorted_ = h;
    undistorted_from_canvas_ = h.inv();
    k_new_ = k_.clone();
    k_new_.at<double>(0, 0) *= scale.at<double>(0);
    k_new_.at<double>(1, 1) *= scale.at<double>(1);
    k_new_.at<double>(0, 2) += shift.at<double>(0);
    k_new_.at<double>(1, 2) += shift.at<double>(1);
    if (!(std::abs(cv::determinant(k_new_)) > 1e-12)) Fail(file, "scale_xy", "gives a singular camera matrix");
    k_new_inv_ = cv::Matx33d(k_new_).inv();
  }

  std::optional<Eigen::Vector2d> PixelOfGround(const Eigen::Vector2d& g) const override {
    return PixelsOfGround({g})[0];
  }

  std::vector<std::optional<Eigen::Vector2d>> PixelsOfGround(const std::vector<Eigen::Vector2d>& ground) const override {
    std::vector<cv::Point2d> normalised;
    std::vector<int> index_of(ground.size(), -1);
    for (size_t i = 0; i < ground.size(); ++i) {
      const auto n = Normalised(ground[i]);
      if (!n) continue;
      index_of[i] = static_cast<int>(normalised.size());
      normalised.push_back(*n);
    }
    std::vector<cv::Point2d> distorted;
    if (!normalised.empty()) cv::fisheye::distortPoints(normalised, distorted, k_, d_);
    std::vector<std::optional<Eigen::Vector2d>> out(ground.size());
    for (size_t i = 0; i < ground.size(); ++i) {
      if (index_of[i] < 0) continue;
      const cv::Point2d& p = distorted[static_cast<size_t>(index_of[i])];
      if (std::isfinite(p.x) && std::isfinite(p.y)) out[i] = Eigen::Vector2d(p.x, p.y);
    }
    return out;
  }

 private:
  // Ground point -> normalised undistorted image coordinates of this camera.
  std::optional<cv::Point2d> Normalised(const Eigen::Vector2d& g) const {
    // Vehicle frame (origin at the car rectangle's centre) -> canvas pixel.
    const double cu = (kCarX0 + kCarX1) / 2.0 - 0.5 - g.y() / kCanvasMPerPx;
    const double cv_ = (kCarY0 + kCarY1) / 2.0 - 0.5 - g.x() / kCanvasMPerPx;
    // Canvas pixel -> this camera's tile pixel (the project rotates side and back tiles).
    double tu = 0, tv = 0;
    switch (id_) {
      case CameraId::kFront:
        if (cv_ >= kCarY0) return std::nullopt;
        tu = cu;
        tv = cv_;
        break;
      case CameraId::kRear:
        if (cv_ < kCarY1) return std::nullopt;
        tu = (kCanvasW - 1) - cu;
        tv = (kCanvasH - 1) - cv_;
        break;
      case CameraId::kLeft:  // tile 1600 x 500, transposed then rows flipped
        if (cu >= kCarX0) return std::nullopt;
        tu = (kCanvasH - 1) - cv_;
        tv = cu;
        break;
      case CameraId::kRight:  // tile 1600 x 500, transposed then columns flipped
        if (cu < kCarX1) return std::nullopt;
        tu = cv_;
        tv = (kCanvasW - kCarX1 - 1) - (cu - kCarX1);
        break;
    }
    const cv::Vec3d q = cv::Matx33d(undistorted_from_canvas_) * cv::Vec3d(tu, tv, 1.0);
    if (!(std::abs(q[2]) > 1e-12)) return std::nullopt;
    // Undistorted pixel -> normalised ray (OpenCV fisheye, valid below 90 degrees).
    const cv::Vec3d n = k_new_inv_ * cv::Vec3d(q[0] / q[2], q[1] / q[2], 1.0);
    if (!(n[2] > 0)) return std::nullopt;
    return cv::Point2d(n[0] / n[2], n[1] / n[2]);
  }

 public:
  cv::Size image_size() const override { return size_; }
  std::optional<double> OffAxis(const Eigen::Vector2d& pixel) const override {
    return std::hypot((pixel.x() - k_.at<double>(0, 2)) / k_.at<double>(0, 0),
                      (pixel.y() - k_.at<double>(1, 2)) / k_.at<double>(1, 1));
  }

 private:
  cv::Matx33d k_new_inv_;
  CameraId id_;
  cv::Mat k_, d_, k_new_, canvas_from_undistorted_, undistorted_from_canvas_;
  cv::Size size_;
};

// True when the open segment from a to b passes through the box (slab test).
bool SegmentHitsBox(const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::AlignedBox3d& box) {
  double t0 = 0.0, t1 = 1.0 - 1e-9;
  const Eigen::Vector3d d = b - a;
  for (int k = 0; k < 3; ++k) {
    if (std::abs(d[k]) < 1e-15) {
      if (a[k] < box.min()[k] || a[k] > box.max()[k]) return false;
      continue;
    }
    double ta = (box.min()[k] - a[k]) / d[k], tb = (box.max()[k] - a[k]) / d[k];
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
    if (t0 > t1) return false;
  }
  return true;
}

}  // namespace

RigGroundProjector::RigGroundProjector(const RigCamera& camera, std::optional<VehicleBody> body)
    : camera_(camera), camera_from_vehicle_(camera.vehicle_from_camera.inverse()) {
  if (body) {
    const Eigen::AlignedBox3d box(Eigen::Vector3d(body->RearX(), -body->width_m / 2, 0.0),
                                  Eigen::Vector3d(body->FrontX(), body->width_m / 2, body->height_m));
    // A camera mounted inside the box (a rig whose body numbers are rough) would
    // see nothing; it keeps its full view instead.
    if (!box.contains(camera.vehicle_from_camera.translation())) body_box_ = box;
  }
}

std::optional<Eigen::Vector2d> RigGroundProjector::PixelOfGround(const Eigen::Vector2d& g) const {
  return PixelOfPoint(Eigen::Vector3d(g.x(), g.y(), 0.0));
}

std::optional<Eigen::Vector2d> RigGroundProjector::PixelOfPoint(const Eigen::Vector3d& point) const {
  if (body_box_ && SegmentHitsBox(camera_.vehicle_from_camera.translation(), point, *body_box_)) return std::nullopt;
  return camera_.lens.Project(camera_from_vehicle_ * point);
}

std::optional<double> RigGroundProjector::OffAxis(const Eigen::Vector2d& pixel) const {
  const KannalaBrandtCamera& lens = camera_.lens;
  return std::hypot((pixel.x() - lens.cx) / lens.fx, (pixel.y() - lens.cy) / lens.fy);
}

std::shared_ptr<const GroundProjector> RigGroundProjector::YawCorrected(double error_rad) const {
  if (!std::isfinite(error_rad)) throw std::invalid_argument("yaw correction: error " + std::to_string(error_rad) + " rad");
  // The calibration's rotation is the real one turned by the error about the
  // vertical (vehicle z) through the centre: turn it back.
  auto out = std::make_shared<RigGroundProjector>(*this);
  out->camera_.vehicle_from_camera.linear() =
      Eigen::AngleAxisd(-error_rad, Eigen::Vector3d::UnitZ()).toRotationMatrix() * camera_.vehicle_from_camera.linear();
  out->camera_from_vehicle_ = out->camera_.vehicle_from_camera.inverse();
  return out;
}

bool BevRig::InBody(const Eigen::Vector2d& g) const {
  return g.x() >= body_x_min_m && g.x() <= body_x_max_m && g.y() >= body_y_min_m && g.y() <= body_y_max_m;
}

double BevRig::DistanceToBody(const Eigen::Vector2d& g) const {
  const double dx = std::max({body_x_min_m - g.x(), 0.0, g.x() - body_x_max_m});
  const double dy = std::max({body_y_min_m - g.y(), 0.0, g.y() - body_y_max_m});
  return std::hypot(dx, dy);
}

BevGeometry DefaultBev(const Rig& rig) {
  return BevGeometry::Centred(0.5 * (rig.vehicle.FrontX() + rig.vehicle.RearX()), 0.0, 10.0, 0.01);
}

BevRig GroundOnly(BevRig rig) {
  for (auto& camera : rig.cameras) camera = std::make_shared<GroundOnlyProjector>(camera);
  return rig;
}

BevRig MakeBevRig(const Rig& rig) {
  rig.Check();
  BevRig out;
  for (CameraId id : kAllCameras) out.cameras[Index(id)] = std::make_shared<RigGroundProjector>(rig.camera(id), rig.vehicle);
  out.body_x_min_m = rig.vehicle.RearX();
  out.body_x_max_m = rig.vehicle.FrontX();
  out.body_y_min_m = -rig.vehicle.width_m / 2;
  out.body_y_max_m = rig.vehicle.width_m / 2;
  out.default_bev = DefaultBev(rig);
  out.receiver_coil_m = rig.vehicle.receiver_coil_in_vehicle.head<2>();
  out.rear_axle_x_m = 0.0;  // the vehicle frame's origin
  return out;
}

bool IsSurroundViewRigFolder(const std::string& path) {
  namespace fs = std::filesystem;
  return fs::is_directory(path) && fs::exists(fs::path(path) / "front.yaml");
}

BevRig LoadSurroundViewRig(const std::string& folder) {
  namespace fs = std::filesystem;
  BevRig out;
  const std::pair<CameraId, const char*> files[] = {
      {CameraId::kFront, "front.yaml"}, {CameraId::kRear, "back.yaml"}, {CameraId::kLeft, "left.yaml"}, {CameraId::kRight, "right.yaml"}};
  for (const auto& [id, name] : files) {
    const std::string file = (fs::path(folder) / name).string();
    if (!fs::exists(file)) Fail(file, "(file)", std::string("missing: a surround-view rig needs front, back, left and right yaml"));
    out.cameras[Index(id)] = std::make_shared<HomographyGroundProjector>(id, file);
  }
  // Vehicle frame at the car rectangle's centre; the canvas spans +-8 m, +-6 m.
  out.body_x_min_m = -(kCarY1 - kCarY0) / 2.0 * kCanvasMPerPx;
  out.body_x_max_m = (kCarY1 - kCarY0) / 2.0 * kCanvasMPerPx;
  out.body_y_min_m = -(kCarX1 - kCarX0) / 2.0 * kCanvasMPerPx;
  out.body_y_max_m = (kCarX1 - kCarX0) / 2.0 * kCanvasMPerPx;
  out.default_bev.x_min_m = -kCanvasH / 2.0 * kCanvasMPerPx;
  out.default_bev.x_max_m = kCanvasH / 2.0 * kCanvasMPerPx;
  out.default_bev.y_min_m = -kCanvasW / 2.0 * kCanvasMPerPx;
  out.default_bev.y_max_m = kCanvasW / 2.0 * kCanvasMPerPx;
  out.default_bev.m_per_px = kCanvasMPerPx;
  return out;
}

}  // namespace avm
