#pragma once
// Where a camera sees a point of the ground: the one question the bird's-eye view
// asks of a calibration. Two calibrations answer it: our rig (Kannala-Brandt lens
// + vehicle_from_camera) and the open surround-view project's (OpenCV fisheye
// intrinsics + a homography from the undistorted image to a BEV canvas).

#include <array>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "core/birdseye/bev_geometry.h"
#include "core/camera/rig.h"

namespace avm {

// How the body sits against the ground it was calibrated on (a loaded car: the
// boot full, the nose up): turned by pitch (about the vehicle y axis; ISO 8855,
// positive puts the nose down) and roll (about x; positive lifts the left side)
// about the vehicle origin, then raised by height. In the body's own frame the
// ground is then, to first order, the plane z = pitch x - roll y - height.
struct BodyAttitude {
  double roll_rad = 0, pitch_rad = 0, height_m = 0;
  bool Zero() const { return roll_rad == 0 && pitch_rad == 0 && height_m == 0; }
  // The ground-aligned frame from the body's (the calibration's vehicle frame).
  Eigen::Isometry3d GroundFromBody() const;
};

class GroundProjector {
 public:
  virtual ~GroundProjector() = default;
  // Image pixel showing the ground point (x, y, 0) of the vehicle frame; nullopt
  // when this camera cannot see it (behind the lens, outside its calibrated tile).
  virtual std::optional<Eigen::Vector2d> PixelOfGround(const Eigen::Vector2d& ground_in_vehicle) const = 0;
  // The same for many points (implementations may batch the work).
  virtual std::vector<std::optional<Eigen::Vector2d>> PixelsOfGround(const std::vector<Eigen::Vector2d>& ground) const {
    std::vector<std::optional<Eigen::Vector2d>> out;
    out.reserve(ground.size());
    for (const Eigen::Vector2d& g : ground) out.push_back(PixelOfGround(g));
    return out;
  }
  virtual cv::Size image_size() const = 0;
  // Calibrations that know the camera in 3-D (our rig; a ground homography told
  // its camera's centre, CentredGroundProjector; not a ground-only one)
  // also answer for points above the ground, and say where the camera is.
  // Image pixel showing the point of the vehicle frame; nullopt when not seen
  // or when the calibration cannot tell.
  virtual std::optional<Eigen::Vector2d> PixelOfPoint(const Eigen::Vector3d& /*point_in_vehicle*/) const {
    return std::nullopt;
  }
  // The camera's centre in the vehicle frame [m].
  virtual std::optional<Eigen::Vector3d> Centre() const { return std::nullopt; }
  // How far off the lens's axis an image pixel looks: its distance from the
  // principal point in focal lengths, the fisheye models' distorted angle
  // theta_d [rad]. A lens passes less light away from its axis (vignetting),
  // by a function of this. nullopt when the calibration has no intrinsics.
  virtual std::optional<double> OffAxis(const Eigen::Vector2d& /*pixel*/) const { return std::nullopt; }
  // The same calibration with a yaw error undone: taken to be turned by
  // `error_rad` about the vertical through the camera's centre against the
  // real camera (a knocked mirror, a refitted bumper), as ExtrinsicRefiner
  // estimates it. nullptr where the calibration cannot be corrected so (it
  // does not know its camera in 3-D).
  virtual std::shared_ptr<const GroundProjector> YawCorrected(double /*error_rad*/) const { return nullptr; }
  // The same calibration for a body that sits at `attitude` against the
  // ground (AttitudeEstimator measures it): the camera carried with the body,
  // so that the vehicle frame is the ground's again. nullptr where the
  // calibration cannot be corrected so.
  virtual std::shared_ptr<const GroundProjector> BodyCorrected(const BodyAttitude& /*attitude*/) const { return nullptr; }
};

// Our rig: the ray from the camera centre to the ground point, through the lens.
// Given the vehicle body, ground points whose ray passes through the body's box
// (length x width x height above the footprint) are not seen: the camera sees
// its own car there.
class RigGroundProjector final : public GroundProjector {
 public:
  explicit RigGroundProjector(const RigCamera& camera, std::optional<VehicleBody> body = std::nullopt);
  std::optional<Eigen::Vector2d> PixelOfGround(const Eigen::Vector2d& ground_in_vehicle) const override;
  cv::Size image_size() const override { return {camera_.lens.width, camera_.lens.height}; }
  std::optional<Eigen::Vector2d> PixelOfPoint(const Eigen::Vector3d& point_in_vehicle) const override;
  std::optional<Eigen::Vector3d> Centre() const override { return camera_.vehicle_from_camera.translation(); }
  std::optional<double> OffAxis(const Eigen::Vector2d& pixel) const override;
  // Exact: the camera's rotation turned back by the error, the body's
  // occlusion tested against the real rays. Throws std::invalid_argument for
  // an error that is not finite.
  std::shared_ptr<const GroundProjector> YawCorrected(double error_rad) const override;
  // Exact: the camera's pose carried by the body's, and the body's box, which
  // hides the ground, with it.
  // Throws std::invalid_argument for an attitude that is not finite.
  std::shared_ptr<const GroundProjector> BodyCorrected(const BodyAttitude& attitude) const override;

 private:
  RigCamera camera_;
  Eigen::Isometry3d camera_from_vehicle_;
  std::optional<Eigen::AlignedBox3d> body_box_;  // the body's frame (the vehicle frame until BodyCorrected)
  Eigen::Isometry3d body_from_vehicle_ = Eigen::Isometry3d::Identity();  // turned by BodyCorrected
};

// A calibration seen as the ground alone: `inner`'s ground points, without its
// 3-D (PixelOfPoint and Centre say nothing), which is all a ground homography
// calibration such as the open surround-view project's knew until its cameras'
// centres were taken from the homographies (CentredGroundProjector). For
// measuring what such a calibration gives on scenes with truth (`avmbench run
// --pipeline-ground-only`).
class GroundOnlyProjector final : public GroundProjector {
 public:
  explicit GroundOnlyProjector(std::shared_ptr<const GroundProjector> inner) : inner_(std::move(inner)) {}
  std::optional<Eigen::Vector2d> PixelOfGround(const Eigen::Vector2d& g) const override { return inner_->PixelOfGround(g); }
  std::vector<std::optional<Eigen::Vector2d>> PixelsOfGround(const std::vector<Eigen::Vector2d>& ground) const override {
    return inner_->PixelsOfGround(ground);
  }
  cv::Size image_size() const override { return inner_->image_size(); }
  // (The intrinsics are part of such a calibration.)
  std::optional<double> OffAxis(const Eigen::Vector2d& pixel) const override { return inner_->OffAxis(pixel); }

 private:
  std::shared_ptr<const GroundProjector> inner_;
};

// A camera's pose from its ground homography: the 3 x 3 matrix that takes a
// ground point (x, y, 1) of the vehicle frame [m] to the camera's normalised
// undistorted ray, which for a camera over the plane z = 0 is [r1 r2 t] up to
// scale (Zhang's decomposition). The rotation is the one nearest [r1 r2 r1 x r2],
// the sign the one that puts the camera above the ground.
struct GroundHomographyPose {
  // The camera's centre in the vehicle frame [m]; nullopt when the homography
  // is not one a camera over a plane gives (then `problem` says why).
  std::optional<Eigen::Vector3d> centre;
  Eigen::Matrix3d camera_from_vehicle = Eigen::Matrix3d::Identity();
  // The sign of a seen ray's z under the homography: +1 or -1 (a ground point
  // whose ray has the other sign lies behind the camera); 0 without a centre.
  int front = 0;
  double column_ratio = 0;  // |h1| / |h2|: 1 for a camera over a plane
  double column_cos = 0;    // the cosine between h1 and h2: 0 for one
  std::string problem;
};
// `max_skew`: how far the column ratio may be from 1, and the cosine from 0
// (the real sample's are 0.04 and 0.03 off: its calibration is a few percent
// off a camera's). A centre under 5 cm or over 10 m above the ground, or more
// than 20 m from the vehicle's origin, is taken for a degenerate homography
// (its third column nearly in the span of the first two).
GroundHomographyPose PoseFromGroundHomography(const Eigen::Matrix3d& ray_from_ground, double max_skew = 0.1);

// A calibration of the ground by a homography (the surround-view project's
// files; FromGroundHomographies): a ground point is seen along the normalised
// undistorted ray H (x, y, 1), through the lens, where a separate test (a
// canvas tile, the body) says the camera sees the ground at all.
class GroundHomographyProjector : public GroundProjector {
 public:
  std::optional<Eigen::Vector2d> PixelOfGround(const Eigen::Vector2d& g) const override { return PixelsOfGround({g})[0]; }
  std::vector<std::optional<Eigen::Vector2d>> PixelsOfGround(const std::vector<Eigen::Vector2d>& ground) const override;
  cv::Size image_size() const override { return size_; }
  std::optional<double> OffAxis(const Eigen::Vector2d& pixel) const override;
  const Eigen::Matrix3d& ray_from_ground() const { return ray_from_ground_; }
  int front() const { return front_; }
  // A copy that sees along H' with the same test of where it sees the ground;
  // `front` as GroundHomographyPose::front (0: every ray is taken).
  std::shared_ptr<GroundHomographyProjector> WithRayFromGround(const Eigen::Matrix3d& h, int front) const;

 protected:
  // Whether the camera sees the ground point at all (its tile, the body).
  virtual bool Sees(const Eigen::Vector2d& g) const = 0;
  virtual std::shared_ptr<GroundHomographyProjector> Copy() const = 0;
  cv::Matx33d k_ = cv::Matx33d::eye();  // the lens (OpenCV fisheye)
  cv::Vec4d d_ = cv::Vec4d::all(0);
  cv::Size size_;
  Eigen::Matrix3d ray_from_ground_ = Eigen::Matrix3d::Identity();
  int front_ = 0;
};

// A calibration of the ground alone (`inner`: a ground homography) told where
// its camera is: a point above the ground is seen where the ray from the
// centre through it meets the ground, so the ground stays exactly as `inner`
// calibrates it. That gives a homography rig the height layers, the pad's
// parallax and the online yaw refinement: YawCorrected turns the camera about
// the vertical through the centre, as RigGroundProjector does, so that it sees
// at g what it saw at the ground point turned about that vertical. For a
// GroundHomographyProjector the turn goes into its homography, and where it
// sees the ground (its tile, the body) stays where it was; any other `inner`
// has its ground points turned, and its test of where it sees with them.
class CentredGroundProjector final : public GroundProjector {
 public:
  // Throws std::invalid_argument for a centre that is not finite or not above the ground.
  CentredGroundProjector(std::shared_ptr<const GroundProjector> inner, const Eigen::Vector3d& centre, double yaw_rad = 0);
  std::optional<Eigen::Vector2d> PixelOfGround(const Eigen::Vector2d& g) const override;
  std::vector<std::optional<Eigen::Vector2d>> PixelsOfGround(const std::vector<Eigen::Vector2d>& ground) const override;
  cv::Size image_size() const override { return inner_->image_size(); }
  std::optional<Eigen::Vector2d> PixelOfPoint(const Eigen::Vector3d& point_in_vehicle) const override;
  std::optional<Eigen::Vector3d> Centre() const override { return centre_; }
  std::optional<double> OffAxis(const Eigen::Vector2d& pixel) const override { return inner_->OffAxis(pixel); }
  std::shared_ptr<const GroundProjector> YawCorrected(double error_rad) const override;

 private:
  Eigen::Vector2d Turned(const Eigen::Vector2d& g) const;
  std::shared_ptr<const GroundProjector> base_;   // as given (yaw 0)
  std::shared_ptr<const GroundProjector> inner_;  // the turned homography, or base_
  bool turn_points_ = false;                      // base_ is no homography: turn the ground points
  Eigen::Vector3d centre_;
  double yaw_rad_ = 0;
  Eigen::Matrix2d turn_ = Eigen::Matrix2d::Identity();
};

// The four cameras' projectors and the ego footprint, for the stitcher.
struct BevRig {
  std::array<std::shared_ptr<const GroundProjector>, 4> cameras;  // indexed by CameraId
  // The car's footprint on the ground [m], vehicle frame: never observed directly.
  double body_x_min_m = 0, body_x_max_m = 0, body_y_min_m = 0, body_y_max_m = 0;
  // A BEV geometry this rig is calibrated for (the default BEV of `process`).
  BevGeometry default_bev;
  // The receiver coil's ground position [m], vehicle frame, when the rig names one.
  std::optional<Eigen::Vector2d> receiver_coil_m;
  // Where the rear-axle centre is on the vehicle x axis [m], when the rig
  // says (our rigs: 0, the origin; the surround-view project's files do not).
  std::optional<double> rear_axle_x_m;

  bool InBody(const Eigen::Vector2d& ground_in_vehicle) const;
  // Distance from the footprint rectangle [m], 0 inside it.
  double DistanceToBody(const Eigen::Vector2d& ground_in_vehicle) const;
};

// The default BEV of our rigs: 10 m x 10 m at 1 cm/px centred on the car body.
BevGeometry DefaultBev(const Rig& rig);

BevRig MakeBevRig(const Rig& rig);

// The same rig with every camera seen through GroundOnlyProjector: what a
// ground homography calibration of it would know.
BevRig GroundOnly(BevRig rig);

// The same rig calibrated as a homography rig is: each camera's lens and the
// homography from the ground to its undistorted rays, fitted (least squares)
// to the ground points it sees within 80 degrees of its axis every 10 cm, as
// calibrating on a ground target does. The ground is seen through that
// homography and lens (where the rig's camera sees it at all: the body, the
// lens's edge, which a homography rig's tiles stand for); the 3-D (centres,
// points above the ground) only from the homography's decomposition
// (CentredGroundProjector). For measuring what a homography rig gives on
// scenes with truth (`avmbench run --pipeline-ground-homography`). Throws
// std::runtime_error naming the camera when a homography cannot be fitted or
// does not decompose.
BevRig FromGroundHomographies(const Rig& rig);

// Reads a folder of the surround-view project's per-camera yaml files
// (front.yaml, back.yaml, left.yaml, right.yaml; its back is our rear): keys
// camera_matrix, dist_coeffs, resolution, project_matrix, scale_xy, shift_xy.
// Its canvas is 1200 x 1600 px at 1 cm/px, car facing up in x [500, 700),
// y [550, 1050); the vehicle frame is put at the car rectangle's centre.
// Each camera's centre comes from its homography's decomposition
// (CentredGroundProjector); a homography that does not decompose leaves its
// camera ground-only, and `notes` (when given) says which and why.
// Throws std::runtime_error naming the file, key and value.
BevRig LoadSurroundViewRig(const std::string& folder, std::vector<std::string>* notes = nullptr);

// True when `path` is a folder holding the surround-view project's yaml files.
bool IsSurroundViewRigFolder(const std::string& path);

}  // namespace avm
