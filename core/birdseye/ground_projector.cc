#include "core/birdseye/ground_projector.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <stdexcept>

#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>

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
// The canvas pixel of the vehicle frame's origin (the car rectangle's centre).
constexpr double kCanvasU0 = (kCarX0 + kCarX1) / 2.0 - 0.5, kCanvasV0 = (kCarY0 + kCarY1) / 2.0 - 0.5;

class HomographyGroundProjector final : public GroundHomographyProjector {
 public:
  HomographyGroundProjector(CameraId id, const std::string& file) : id_(id) {
    cv::FileStorage fs;
    try {
      if (!fs.open(file, cv::FileStorage::READ)) Fail(file, "(file)", "cannot open");
    } catch (const cv::Exception& e) {
      Fail(file, "(file)", std::string("not valid OpenCV YAML: ") + e.what());
    }
    const cv::Mat k = ReadMat(fs, file, "camera_matrix", 3, 3);
    const cv::Mat d = ReadMat(fs, file, "dist_coeffs", 4, 1);
    const cv::Mat res = ReadMat(fs, file, "resolution", 2, 1);
    const cv::Mat h = ReadMat(fs, file, "project_matrix", 3, 3);
    const cv::Mat scale = ReadMat(fs, file, "scale_xy", 2, 1);
    const cv::Mat shift = ReadMat(fs, file, "shift_xy", 2, 1);
    size_ = cv::Size(static_cast<int>(res.at<double>(0)), static_cast<int>(res.at<double>(1)));
    if (size_.width <= 0 || size_.height <= 0) Fail(file, "resolution", "must be positive");
    if (!(k.at<double>(0, 0) > 0) || !(k.at<double>(1, 1) > 0)) Fail(file, "camera_matrix", "fx and fy must be > 0");
    const double det = cv::determinant(h);
    if (!(std::abs(det) > 1e-12)) Fail(file, "project_matrix", "not invertible (determinant " + std::to_string(det) + ")");
    cv::Matx33d k_new(k);
    k_new(0, 0) *= scale.at<double>(0);
    k_new(1, 1) *= scale.at<double>(1);
    k_new(0, 2) += shift.at<double>(0);
    k_new(1, 2) += shift.at<double>(1);
    if (!(std::abs(cv::determinant(k_new)) > 1e-12)) Fail(file, "scale_xy", "gives a singular camera matrix");
    k_ = cv::Matx33d(k);
    d_ = cv::Vec4d(d.at<double>(0), d.at<double>(1), d.at<double>(2), d.at<double>(3));
    cv::cv2eigen(k_new.inv() * cv::Matx33d(cv::Mat(h.inv())) * TileFromGround(), ray_from_ground_);
  }

 protected:
  std::shared_ptr<GroundHomographyProjector> Copy() const override { return std::make_shared<HomographyGroundProjector>(*this); }

  // Whether the ground point lies on this camera's tile of the canvas.
  bool Sees(const Eigen::Vector2d& g) const override {
    const double cu = kCanvasU0 - g.y() / kCanvasMPerPx, cv_ = kCanvasV0 - g.x() / kCanvasMPerPx;
    switch (id_) {
      case CameraId::kFront: return cv_ < kCarY0;
      case CameraId::kRear: return cv_ >= kCarY1;
      case CameraId::kLeft: return cu < kCarX0;
      case CameraId::kRight: return cu >= kCarX1;
    }
    return false;
  }

 private:
  // Vehicle ground point (x, y, 1) -> this camera's tile pixel (homogeneous;
  // the canvas and the tile are affine in the ground point).
  cv::Matx33d TileFromGround() const {
    // Vehicle frame (origin at the car rectangle's centre) -> canvas pixel.
    const double s = 1.0 / kCanvasMPerPx;
    const cv::Matx33d canvas(0, -s, kCanvasU0, -s, 0, kCanvasV0, 0, 0, 1);
    // Canvas pixel -> this camera's tile pixel (the project rotates side and back tiles).
    cv::Matx33d tile = cv::Matx33d::eye();
    switch (id_) {
      case CameraId::kFront: break;
      case CameraId::kRear: tile = cv::Matx33d(-1, 0, kCanvasW - 1, 0, -1, kCanvasH - 1, 0, 0, 1); break;
      case CameraId::kLeft: tile = cv::Matx33d(0, -1, kCanvasH - 1, 1, 0, 0, 0, 0, 1); break;  // transposed, rows flipped
      case CameraId::kRight: tile = cv::Matx33d(0, 1, 0, -1, 0, kCanvasW - 1, 0, 0, 1); break;  // transposed, columns flipped
    }
    return tile * canvas;
  }

  CameraId id_;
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

// A camera calibrated as a homography rig is: its lens (OpenCV fisheye) and
// the homography from a ground point to its undistorted ray. Where it sees
// the ground is `seen`'s say (the body and the lens's edge, which a homography
// rig's tiles stand for).
class FittedHomographyProjector final : public GroundHomographyProjector {
 public:
  FittedHomographyProjector(std::shared_ptr<const GroundProjector> seen, const cv::Matx33d& k, const cv::Vec4d& d,
                            const Eigen::Matrix3d& ray_from_ground, int front)
      : seen_(std::move(seen)) {
    k_ = k;
    d_ = d;
    size_ = seen_->image_size();
    ray_from_ground_ = ray_from_ground;
    front_ = front;
  }

 protected:
  std::shared_ptr<GroundHomographyProjector> Copy() const override { return std::make_shared<FittedHomographyProjector>(*this); }
  bool Sees(const Eigen::Vector2d& g) const override { return seen_->PixelOfGround(g).has_value(); }

 private:
  std::shared_ptr<const GroundProjector> seen_;
};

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
  if (body_box_) {
    // (The box is the body's: tested in the body's frame, which a body
    // correction turns against the vehicle frame.)
    const Eigen::Vector3d c = camera_.vehicle_from_camera.translation();
    if (SegmentHitsBox(body_from_vehicle_ * c, body_from_vehicle_ * point, *body_box_)) return std::nullopt;
  }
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

Eigen::Isometry3d BodyAttitude::GroundFromBody() const {
  Eigen::Isometry3d out = Eigen::Isometry3d::Identity();
  out.linear() = (Eigen::AngleAxisd(pitch_rad, Eigen::Vector3d::UnitY()) * Eigen::AngleAxisd(roll_rad, Eigen::Vector3d::UnitX()))
                     .toRotationMatrix();
  out.translation() = Eigen::Vector3d(0, 0, height_m);
  return out;
}

std::shared_ptr<const GroundProjector> RigGroundProjector::BodyCorrected(const BodyAttitude& a) const {
  if (!std::isfinite(a.roll_rad) || !std::isfinite(a.pitch_rad) || !std::isfinite(a.height_m)) {
    throw std::invalid_argument("attitude correction: roll " + std::to_string(a.roll_rad) + " rad, pitch " +
                                std::to_string(a.pitch_rad) + " rad, height " + std::to_string(a.height_m) + " m");
  }
  auto out = std::make_shared<RigGroundProjector>(*this);
  const Eigen::Isometry3d ground_from_body = a.GroundFromBody();
  out->camera_.vehicle_from_camera = ground_from_body * camera_.vehicle_from_camera;
  out->camera_from_vehicle_ = out->camera_.vehicle_from_camera.inverse();
  out->body_from_vehicle_ = body_from_vehicle_ * ground_from_body.inverse();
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

GroundHomographyPose PoseFromGroundHomography(const Eigen::Matrix3d& ray_from_ground, double max_skew) {
  GroundHomographyPose out;
  const Eigen::Vector3d h1 = ray_from_ground.col(0), h2 = ray_from_ground.col(1), h3 = ray_from_ground.col(2);
  const double n1 = h1.norm(), n2 = h2.norm();
  if (!ray_from_ground.allFinite() || !(n1 > 0 && n2 > 0)) {
    out.problem = "is degenerate";
    return out;
  }
  out.column_ratio = n1 / n2;
  out.column_cos = h1.dot(h2) / (n1 * n2);
  if (!(std::abs(out.column_ratio - 1) <= max_skew && std::abs(out.column_cos) <= max_skew)) {
    out.problem = "is not a camera's over a plane: its ground axes map to rays of length ratio " +
                  std::to_string(out.column_ratio) + " and cosine " + std::to_string(out.column_cos) +
                  " (a camera gives 1 and 0; at most " + std::to_string(max_skew) + " off)";
    return out;
  }
  for (const double sign : {1.0, -1.0}) {
    const double lambda = sign * 2.0 / (n1 + n2);
    Eigen::Matrix3d r0;
    r0.col(0) = lambda * h1;
    r0.col(1) = lambda * h2;
    r0.col(2) = r0.col(0).cross(r0.col(1));
    const Eigen::JacobiSVD<Eigen::Matrix3d> svd(r0, Eigen::ComputeFullU | Eigen::ComputeFullV);
    // ([a b a x b] is never a reflection; the other sign mirrors the centre
    // through the ground.)
    const Eigen::Matrix3d r = svd.matrixU() * svd.matrixV().transpose();
    const Eigen::Vector3d centre = -(r.transpose() * (lambda * h3));
    if (!(centre.z() > 0)) continue;
    if (!(centre.z() >= 0.05 && centre.z() <= 10)) {
      out.problem = "puts its camera " + std::to_string(centre.z()) + " m above the ground (0.05 to 10 m expected)";
      return out;
    }
    if (!(centre.head<2>().norm() <= 20)) {
      out.problem = "puts its camera " + std::to_string(centre.head<2>().norm()) + " m from the vehicle's origin (20 m at most)";
      return out;
    }
    out.centre = centre;
    out.camera_from_vehicle = r;
    out.front = sign > 0 ? 1 : -1;
    return out;
  }
  out.problem = "is one no camera above the ground gives";
  return out;
}

std::vector<std::optional<Eigen::Vector2d>> GroundHomographyProjector::PixelsOfGround(
    const std::vector<Eigen::Vector2d>& ground) const {
  // The rays of the ground points seen, normalised, then through the lens at once
  // (OpenCV fisheye: rays below 90 degrees).
  std::vector<cv::Point2d> rays;
  std::vector<size_t> index;
  for (size_t i = 0; i < ground.size(); ++i) {
    if (!Sees(ground[i])) continue;
    const Eigen::Vector3d n = ray_from_ground_ * ground[i].homogeneous();
    if (!(std::abs(n.z()) > 1e-12)) continue;
    if (front_ != 0 && !(front_ * n.z() > 0)) continue;  // behind the camera
    rays.emplace_back(n.x() / n.z(), n.y() / n.z());
    index.push_back(i);
  }
  std::vector<cv::Point2d> pixels;
  if (!rays.empty()) cv::fisheye::distortPoints(rays, pixels, k_, d_);
  std::vector<std::optional<Eigen::Vector2d>> out(ground.size());
  for (size_t j = 0; j < index.size(); ++j) {
    if (std::isfinite(pixels[j].x) && std::isfinite(pixels[j].y)) out[index[j]] = Eigen::Vector2d(pixels[j].x, pixels[j].y);
  }
  return out;
}

std::optional<double> GroundHomographyProjector::OffAxis(const Eigen::Vector2d& pixel) const {
  return std::hypot((pixel.x() - k_(0, 2)) / k_(0, 0), (pixel.y() - k_(1, 2)) / k_(1, 1));
}

std::shared_ptr<GroundHomographyProjector> GroundHomographyProjector::WithRayFromGround(const Eigen::Matrix3d& h,
                                                                                        int front) const {
  std::shared_ptr<GroundHomographyProjector> out = Copy();
  out->ray_from_ground_ = h;
  out->front_ = front;
  return out;
}

CentredGroundProjector::CentredGroundProjector(std::shared_ptr<const GroundProjector> inner, const Eigen::Vector3d& centre,
                                               double yaw_rad)
    : base_(std::move(inner)), centre_(centre), yaw_rad_(yaw_rad) {
  if (!base_) throw std::invalid_argument("centred ground projector: no calibration");
  if (!centre.allFinite() || !(centre.z() > 0)) {
    throw std::invalid_argument("centred ground projector: the camera's centre (" + std::to_string(centre.x()) + ", " +
                                std::to_string(centre.y()) + ", " + std::to_string(centre.z()) +
                                ") m must be finite and above the ground");
  }
  if (!std::isfinite(yaw_rad)) throw std::invalid_argument("yaw correction: error " + std::to_string(yaw_rad) + " rad");
  turn_ = Eigen::Rotation2Dd(yaw_rad).toRotationMatrix();
  inner_ = base_;
  if (yaw_rad == 0) return;
  if (const auto h = std::dynamic_pointer_cast<const GroundHomographyProjector>(base_)) {
    // g -> c + turn (g - c), as a homography of (x, y, 1).
    Eigen::Matrix3d t = Eigen::Matrix3d::Identity();
    t.topLeftCorner<2, 2>() = turn_;
    t.topRightCorner<2, 1>() = centre_.head<2>() - turn_ * centre_.head<2>();
    inner_ = h->WithRayFromGround(h->ray_from_ground() * t, h->front());
  } else {
    turn_points_ = true;
  }
}

// The calibration's camera is the real one turned by the yaw error about the
// vertical through the centre: it sees at g what the real one sees at the
// ground point turned by the error about that vertical.
Eigen::Vector2d CentredGroundProjector::Turned(const Eigen::Vector2d& g) const {
  if (!turn_points_) return g;
  const Eigen::Vector2d c = centre_.head<2>();
  return c + turn_ * (g - c);
}

std::optional<Eigen::Vector2d> CentredGroundProjector::PixelOfGround(const Eigen::Vector2d& g) const {
  return inner_->PixelOfGround(Turned(g));
}

std::vector<std::optional<Eigen::Vector2d>> CentredGroundProjector::PixelsOfGround(
    const std::vector<Eigen::Vector2d>& ground) const {
  if (!turn_points_) return inner_->PixelsOfGround(ground);
  std::vector<Eigen::Vector2d> turned;
  turned.reserve(ground.size());
  for (const Eigen::Vector2d& g : ground) turned.push_back(Turned(g));
  return inner_->PixelsOfGround(turned);
}

std::optional<Eigen::Vector2d> CentredGroundProjector::PixelOfPoint(const Eigen::Vector3d& p) const {
  const Eigen::Vector3d& c = centre_;
  if (!p.allFinite() || !(p.z() < c.z())) return std::nullopt;  // at or above the camera: the ray never meets the ground
  return PixelOfGround(c.head<2>() + (p.head<2>() - c.head<2>()) * (c.z() / (c.z() - p.z())));
}

std::shared_ptr<const GroundProjector> CentredGroundProjector::YawCorrected(double error_rad) const {
  if (!std::isfinite(error_rad)) throw std::invalid_argument("yaw correction: error " + std::to_string(error_rad) + " rad");
  return std::make_shared<CentredGroundProjector>(base_, centre_, yaw_rad_ + error_rad);
}

BevRig FromGroundHomographies(const Rig& rig) {
  BevRig out = MakeBevRig(rig);
  for (CameraId id : kAllCameras) {
    const RigCamera& camera = rig.camera(id);
    const std::shared_ptr<const GroundProjector> exact = out.cameras[Index(id)];
    // The ground points this camera sees within 80 degrees of its axis (the
    // undistorted image's reach), every 10 cm over +-8 m: their pixels
    // undistorted by the lens, as a ground target's corners would be.
    const KannalaBrandtCamera& lens = camera.lens;
    const cv::Matx33d k(lens.fx, 0, lens.cx, 0, lens.fy, lens.cy, 0, 0, 1);
    const cv::Vec4d d(lens.k1, lens.k2, lens.k3, lens.k4);
    std::vector<cv::Point2d> ground, pixels;
    for (double x = -8; x <= 8; x += 0.1) {
      for (double y = -8; y <= 8; y += 0.1) {
        const auto p = exact->PixelOfGround({x, y});
        if (!p || !lens.InImage(*p)) continue;
        const auto ray = lens.Unproject(*p);
        if (!ray || !(ray->z() > std::cos(80.0 * M_PI / 180.0))) continue;
        ground.emplace_back(x, y);
        pixels.emplace_back(p->x(), p->y());
      }
    }
    std::vector<cv::Point2d> rays;
    if (!pixels.empty()) cv::fisheye::undistortPoints(pixels, rays, k, d);
    std::vector<cv::Point2d> g_kept, n_kept;
    for (size_t i = 0; i < rays.size(); ++i) {
      if (std::isfinite(rays[i].x) && std::isfinite(rays[i].y)) {
        g_kept.push_back(ground[i]);
        n_kept.push_back(rays[i]);
      }
    }
    const std::string name = CameraName(id);
    if (g_kept.size() < 4) throw std::runtime_error(name + " camera: too few ground points to fit its homography");
    // Fitted about the points' centroid: findHomography scales its result to
    // h33 = 1, and h33 is the ray's z at the origin of the points given, which
    // is near 0 where that origin lies in the camera's principal plane.
    cv::Point2d mean(0, 0);
    for (const cv::Point2d& g : g_kept) mean += g;
    mean *= 1.0 / static_cast<double>(g_kept.size());
    for (cv::Point2d& g : g_kept) g -= mean;
    const cv::Mat h = cv::findHomography(g_kept, n_kept, 0);
    if (h.empty()) throw std::runtime_error(name + " camera: its ground homography cannot be fitted");
    Eigen::Matrix3d hc, to_centroid;
    cv::cv2eigen(h, hc);
    to_centroid << 1, 0, -mean.x, 0, 1, -mean.y, 0, 0, 1;
    const Eigen::Matrix3d m = hc * to_centroid;
    const GroundHomographyPose pose = PoseFromGroundHomography(m);
    if (!pose.centre) throw std::runtime_error(name + " camera: its ground homography " + pose.problem);
    out.cameras[Index(id)] =
        std::make_shared<CentredGroundProjector>(std::make_shared<FittedHomographyProjector>(exact, k, d, m, pose.front), *pose.centre);
  }
  return out;
}

BevRig LoadSurroundViewRig(const std::string& folder, std::vector<std::string>* notes) {
  namespace fs = std::filesystem;
  BevRig out;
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
  const std::pair<CameraId, const char*> files[] = {
      {CameraId::kFront, "front.yaml"}, {CameraId::kRear, "back.yaml"}, {CameraId::kLeft, "left.yaml"}, {CameraId::kRight, "right.yaml"}};
  for (const auto& [id, name] : files) {
    const std::string file = (fs::path(folder) / name).string();
    if (!fs::exists(file)) Fail(file, "(file)", std::string("missing: a surround-view rig needs front, back, left and right yaml"));
    const auto ground = std::make_shared<HomographyGroundProjector>(id, file);
    const GroundHomographyPose pose = PoseFromGroundHomography(ground->ray_from_ground());
    // Ground points behind the camera, which the homography would show
    // mirrored, are not seen. Which side is in front: the decomposition's;
    // without one, that of a ground point the camera must see, 1 m out from
    // the car rectangle straight ahead of its side.
    int front = pose.front;
    if (!pose.centre) {
      const Eigen::Vector2d ahead = id == CameraId::kFront  ? Eigen::Vector2d(out.body_x_max_m + 1, 0)
                                    : id == CameraId::kRear ? Eigen::Vector2d(out.body_x_min_m - 1, 0)
                                    : id == CameraId::kLeft ? Eigen::Vector2d(0, out.body_y_max_m + 1)
                                                            : Eigen::Vector2d(0, out.body_y_min_m - 1);
      const double z = (ground->ray_from_ground() * ahead.homogeneous()).z();
      front = z > 0 ? 1 : z < 0 ? -1 : 0;
      if (notes) {
        notes->push_back(file + ": camera_matrix, scale_xy, shift_xy and project_matrix together: the ground homography " +
                         pose.problem + "; this camera is calibrated on the ground only");
      }
    }
    const std::shared_ptr<const GroundProjector> seen = ground->WithRayFromGround(ground->ray_from_ground(), front);
    out.cameras[Index(id)] = pose.centre ? std::make_shared<CentredGroundProjector>(seen, *pose.centre) : seen;
  }
  return out;
}

}  // namespace avm
