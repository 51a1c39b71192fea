#include "core/camera/rig.h"

#include <cmath>
#include <sstream>
#include <stdexcept>

#include <opencv2/core.hpp>
#include <opencv2/core/eigen.hpp>

namespace avm {
namespace {

constexpr double kDegToRad = M_PI / 180.0;
constexpr double kDefaultFovDeg = 190.0;

[[noreturn]] void Fail(const std::string& file, const std::string& key, const std::string& what) {
  throw std::runtime_error(file + ": " + key + ": " + what);
}

std::string Describe(const cv::Mat& m) {
  std::ostringstream s;
  s << m.rows << "x" << m.cols;
  return s.str();
}

// Reads a matrix node as doubles and checks its size and finiteness.
cv::Mat ReadMatrix(const cv::FileNode& parent, const std::string& file, const std::string& cam,
                   const std::string& key, int rows, int cols) {
  const std::string path = cam + "." + key;
  const cv::FileNode node = parent[key];
  if (node.empty()) Fail(file, path, "missing");
  CheckMatrixNode(node, file, path);
  cv::Mat m;
  try {
    if (node.isSeq()) {
      std::vector<double> values;
      node >> values;
      m = cv::Mat(values, true).reshape(1, static_cast<int>(values.size()) / std::max(cols, 1));
    } else {
      node >> m;
    }
  } catch (const cv::Exception& e) {
    Fail(file, path, "not a matrix (" + std::string(e.what()) + ")");
  }
  if (m.empty()) Fail(file, path, "not a matrix");
  m.convertTo(m, CV_64F);
  if (m.rows * m.cols == rows * cols && (m.rows != rows || m.cols != cols) && (rows == 1 || cols == 1)) {
    m = m.reshape(1, rows);
  }
  if (m.rows != rows || m.cols != cols) {
    Fail(file, path,
         "expected a " + std::to_string(rows) + "x" + std::to_string(cols) + " matrix, got " + Describe(m));
  }
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < cols; ++c) {
      if (!std::isfinite(m.at<double>(r, c))) {
        Fail(file, path, "element (" + std::to_string(r) + "," + std::to_string(c) + ") is not finite");
      }
    }
  }
  return m;
}

double ReadScalar(const cv::FileNode& parent, const std::string& file, const std::string& section,
                  const std::string& key, std::optional<double> fallback) {
  const cv::FileNode node = parent[key];
  if (node.empty()) {
    if (fallback) return *fallback;
    Fail(file, section + "." + key, "missing");
  }
  if (!node.isReal() && !node.isInt()) Fail(file, section + "." + key, "expected a number");
  const double v = static_cast<double>(node);
  if (!std::isfinite(v)) Fail(file, section + "." + key, "not finite");
  return v;
}

RigCamera ReadCamera(const cv::FileNode& root, const std::string& file, const std::string& name) {
  const cv::FileNode node = root[name];
  if (node.empty() || !node.isMap()) Fail(file, name, "missing camera node");
  RigCamera cam;
  const cv::Mat k = ReadMatrix(node, file, name, "camera_matrix", 3, 3);
  const cv::Mat d = ReadMatrix(node, file, name, "dist_coeffs", 4, 1);
  const cv::Mat res = ReadMatrix(node, file, name, "resolution", 2, 1);
  const cv::Mat t = ReadMatrix(node, file, name, "vehicle_from_camera", 4, 4);

  auto& lens = cam.lens;
  lens.fx = k.at<double>(0, 0);
  lens.fy = k.at<double>(1, 1);
  lens.cx = k.at<double>(0, 2);
  lens.cy = k.at<double>(1, 2);
  if (lens.fx <= 0) Fail(file, name + ".camera_matrix", "fx must be > 0, got " + std::to_string(lens.fx));
  if (lens.fy <= 0) Fail(file, name + ".camera_matrix", "fy must be > 0, got " + std::to_string(lens.fy));
  if (k.at<double>(0, 1) != 0 || k.at<double>(1, 0) != 0 || k.at<double>(2, 0) != 0 ||
      k.at<double>(2, 1) != 0 || k.at<double>(2, 2) != 1) {
    Fail(file, name + ".camera_matrix", "expected [fx 0 cx; 0 fy cy; 0 0 1] (no skew)");
  }
  lens.k1 = d.at<double>(0);
  lens.k2 = d.at<double>(1);
  lens.k3 = d.at<double>(2);
  lens.k4 = d.at<double>(3);
  lens.width = static_cast<int>(res.at<double>(0));
  lens.height = static_cast<int>(res.at<double>(1));
  if (lens.width <= 0 || lens.height <= 0 || lens.width != res.at<double>(0) ||
      lens.height != res.at<double>(1)) {
    Fail(file, name + ".resolution",
         "expected positive integers (width, height), got (" + std::to_string(res.at<double>(0)) +
             ", " + std::to_string(res.at<double>(1)) + ")");
  }
  const double fov_deg = ReadScalar(node, file, name, "fov_deg", kDefaultFovDeg);
  if (fov_deg <= 0 || fov_deg > 360) {
    Fail(file, name + ".fov_deg", "must be in (0, 360], got " + std::to_string(fov_deg));
  }
  lens.max_theta_rad = 0.5 * fov_deg * kDegToRad;
  if (lens.MonotonicLimit() < lens.max_theta_rad) {
    Fail(file, name + ".dist_coeffs",
         "distortion is not monotonic within fov_deg " + std::to_string(fov_deg) +
             " (turns at " + std::to_string(2.0 * lens.MonotonicLimit() / kDegToRad) + " deg)");
  }

  Eigen::Matrix4d m;
  cv::cv2eigen(t, m);
  const Eigen::Matrix3d r = m.topLeftCorner<3, 3>();
  if ((r.transpose() * r - Eigen::Matrix3d::Identity()).norm() > 1e-6 || r.determinant() < 0) {
    Fail(file, name + ".vehicle_from_camera", "top-left 3x3 is not a rotation");
  }
  if (m.row(3) != Eigen::RowVector4d(0, 0, 0, 1)) {
    Fail(file, name + ".vehicle_from_camera", "last row must be [0 0 0 1]");
  }
  cam.vehicle_from_camera.matrix() = m;
  return cam;
}

RigCamera MakeCamera(const KannalaBrandtCamera& lens, const Eigen::Vector3d& position,
                     double heading_rad, double pitch_down_rad) {
  // Camera axes in the vehicle frame: z along the view, x to the image's right.
  const Eigen::Vector3d z(std::cos(pitch_down_rad) * std::cos(heading_rad),
                          std::cos(pitch_down_rad) * std::sin(heading_rad), -std::sin(pitch_down_rad));
  const Eigen::Vector3d x(std::sin(heading_rad), -std::cos(heading_rad), 0.0);
  const Eigen::Vector3d y = z.cross(x);
  RigCamera cam;
  cam.lens = lens;
  cam.vehicle_from_camera.linear().col(0) = x;
  cam.vehicle_from_camera.linear().col(1) = y;
  cam.vehicle_from_camera.linear().col(2) = z;
  cam.vehicle_from_camera.translation() = position;
  return cam;
}

}  // namespace

const char* CameraName(CameraId id) {
  switch (id) {
    case CameraId::kFront: return "front";
    case CameraId::kRear: return "rear";
    case CameraId::kLeft: return "left";
    case CameraId::kRight: return "right";
  }
  return "?";
}

void CheckCameraImage(const std::string& who, CameraId id, const cv::Mat& image, cv::Size want) {
  if (image.type() == CV_8UC3 && image.size() == want) return;
  throw std::invalid_argument(who + ": " + CameraName(id) + " image is " + std::to_string(image.cols) + "x" +
                              std::to_string(image.rows) + " type " + std::to_string(image.type()) + ", expected " +
                              std::to_string(want.width) + "x" + std::to_string(want.height) + " CV_8UC3");
}

void VehicleBody::Check() const {
  auto positive = [](const char* name, double v) {
    if (!(v > 0) || !std::isfinite(v)) {
      throw std::invalid_argument(std::string("vehicle.") + name + " must be > 0, got " + std::to_string(v));
    }
  };
  positive("length_m", length_m);
  positive("width_m", width_m);
  positive("height_m", height_m);
  positive("wheelbase_m", wheelbase_m);
  positive("rear_overhang_m", rear_overhang_m);
  if (wheelbase_m + rear_overhang_m >= length_m) {
    throw std::invalid_argument("vehicle.wheelbase_m + rear_overhang_m must be < length_m");
  }
}

void Rig::Check() const {
  for (CameraId id : kAllCameras) {
    try {
      camera(id).lens.Check();
    } catch (const std::invalid_argument& e) {
      throw std::invalid_argument(std::string(CameraName(id)) + ": " + e.what());
    }
  }
  vehicle.Check();
}

Rig Rig::Scaled(double scale) const {
  Rig out = *this;
  for (auto& cam : out.cameras) cam.lens = cam.lens.Scaled(scale);
  return out;
}

void CheckMatrixNode(const cv::FileNode& node, const std::string& file, const std::string& key) {
  auto fail = [&](const std::string& why) { throw std::runtime_error(file + ": " + key + ": " + why); };
  if (node.isSeq()) {
    if (node.size() > 4096) fail("a sequence of " + std::to_string(node.size()) + " elements (at most 4096)");
    return;
  }
  if (!node.isMap()) return;  // OpenCV says "not a matrix"
  const cv::FileNode rows = node["rows"], cols = node["cols"], data = node["data"];
  if (!rows.isInt() || !cols.isInt()) fail("rows and cols must be integers");
  const int r = static_cast<int>(rows), c = static_cast<int>(cols);
  if (r < 1 || r > 64 || c < 1 || c > 64) fail("rows and cols must be in 1..64, got " + std::to_string(r) + "x" + std::to_string(c));
  if (!data.isSeq()) fail("data must be a sequence");
  if (data.size() != static_cast<size_t>(r) * static_cast<size_t>(c)) {
    fail(std::to_string(data.size()) + " data elements for a " + std::to_string(r) + "x" + std::to_string(c) + " matrix");
  }
}

Rig DefaultRig() {
  KannalaBrandtCamera lens;
  lens.width = 1280;
  lens.height = 800;
  lens.fx = 330.0;
  lens.fy = 330.0;
  lens.cx = 639.5;
  lens.cy = 399.5;
  lens.k1 = 0.03;
  lens.k2 = -0.01;
  lens.k3 = 0.002;
  lens.k4 = -0.0002;
  lens.max_theta_rad = 0.5 * kDefaultFovDeg * kDegToRad;
  Rig rig;
  const VehicleBody& v = rig.vehicle;
  const double half_w = 0.5 * v.width_m;
  rig.camera(CameraId::kFront) = MakeCamera(lens, {v.FrontX() + 0.02, 0.0, 0.65}, 0.0, 25.0 * kDegToRad);
  rig.camera(CameraId::kRear) = MakeCamera(lens, {v.RearX() - 0.02, 0.0, 0.95}, M_PI, 35.0 * kDegToRad);
  rig.camera(CameraId::kLeft) = MakeCamera(lens, {2.05, half_w + 0.12, 1.05}, 0.5 * M_PI, 55.0 * kDegToRad);
  rig.camera(CameraId::kRight) = MakeCamera(lens, {2.05, -half_w - 0.12, 1.05}, -0.5 * M_PI, 55.0 * kDegToRad);
  return rig;
}

Rig LoadRig(const std::string& path) {
  cv::FileStorage fs;
  try {
    if (!fs.open(path, cv::FileStorage::READ)) Fail(path, "(file)", "cannot open");
  } catch (const cv::Exception& e) {
    Fail(path, "(file)", std::string("not valid OpenCV YAML: ") + e.what());
  }
  const cv::FileNode root = fs.root();
  Rig rig;
  for (CameraId id : kAllCameras) rig.camera(id) = ReadCamera(root, path, CameraName(id));
  const cv::FileNode v = root["vehicle"];
  if (v.empty() || !v.isMap()) Fail(path, "vehicle", "missing node");
  VehicleBody& body = rig.vehicle;
  body.length_m = ReadScalar(v, path, "vehicle", "length_m", std::nullopt);
  body.width_m = ReadScalar(v, path, "vehicle", "width_m", std::nullopt);
  body.height_m = ReadScalar(v, path, "vehicle", "height_m", 1.5);
  body.wheelbase_m = ReadScalar(v, path, "vehicle", "wheelbase_m", std::nullopt);
  body.rear_overhang_m = ReadScalar(v, path, "vehicle", "rear_overhang_m", std::nullopt);
  if (!v["receiver_coil"].empty()) {
    const cv::Mat c = ReadMatrix(v, path, "vehicle", "receiver_coil", 3, 1);
    body.receiver_coil_in_vehicle = Eigen::Vector3d(c.at<double>(0), c.at<double>(1), c.at<double>(2));
  }
  try {
    body.Check();
  } catch (const std::invalid_argument& e) {
    Fail(path, "vehicle", e.what());
  }
  return rig;
}

void SaveRig(const Rig& rig, const std::string& path) {
  cv::FileStorage fs(path, cv::FileStorage::WRITE);
  if (!fs.isOpened()) throw std::runtime_error(path + ": cannot open for writing");
  for (CameraId id : kAllCameras) {
    const RigCamera& cam = rig.camera(id);
    const auto& l = cam.lens;
    fs << CameraName(id) << "{";
    fs << "camera_matrix" << (cv::Mat_<double>(3, 3) << l.fx, 0, l.cx, 0, l.fy, l.cy, 0, 0, 1);
    fs << "dist_coeffs" << (cv::Mat_<double>(4, 1) << l.k1, l.k2, l.k3, l.k4);
    fs << "resolution" << (cv::Mat_<int>(2, 1) << l.width, l.height);
    fs << "fov_deg" << 2.0 * l.max_theta_rad / kDegToRad;
    cv::Mat t;
    cv::eigen2cv(Eigen::Matrix4d(cam.vehicle_from_camera.matrix()), t);
    fs << "vehicle_from_camera" << t;
    fs << "}";
  }
  const VehicleBody& v = rig.vehicle;
  fs << "vehicle" << "{";
  fs << "length_m" << v.length_m << "width_m" << v.width_m << "height_m" << v.height_m;
  fs << "wheelbase_m" << v.wheelbase_m << "rear_overhang_m" << v.rear_overhang_m;
  const Eigen::Vector3d& c = v.receiver_coil_in_vehicle;
  fs << "receiver_coil" << (cv::Mat_<double>(3, 1) << c.x(), c.y(), c.z());
  fs << "}";
}

}  // namespace avm
