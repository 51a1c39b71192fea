#include "core/motion/ego_motion.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <stdexcept>

#include <Eigen/Eigenvalues>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

#include "core/motion/klt.h"

namespace avm {

void EgoMotionOptions::Check() const {
  if (!(roi_x_max_m > roi_x_min_m) || !(roi_y_outer_m > roi_y_inner_m)) throw std::invalid_argument("motion roi is empty");
  if (end_max_corners < 0 || end_rois_below < 0) {
    throw std::invalid_argument("motion end_max_corners and end_rois_below must be >= 0");
  }
  if (end_max_corners > 0 && (!(roi_ahead_x_max_m > roi_ahead_x_min_m) || !(roi_behind_x_max_m > roi_behind_x_min_m) ||
                              !(roi_end_half_width_m > 0))) {
    throw std::invalid_argument("motion ahead / behind roi is empty");
  }
  if (max_corners < 1 || redetect_at < 0) throw std::invalid_argument("motion max_corners must be >= 1, redetect_at >= 0");
  if (fb_frames < 1) throw std::invalid_argument("motion fb_frames must be >= 1");
  if (!(fb_max_error_px > 0) || !(ransac_threshold_px > 0)) throw std::invalid_argument("motion thresholds must be > 0");
  if (ransac_iterations < 1) throw std::invalid_argument("motion ransac_iterations must be >= 1");
  if (klt_window_px < 5 || klt_levels < 0 || klt_levels_predicted < 0 || fb_levels < 0) {
    throw std::invalid_argument("motion klt window must be >= 5, levels >= 0");
  }
  if (klt_iterations < 1 || !(klt_epsilon_px > 0)) throw std::invalid_argument("motion klt iterations must be >= 1, epsilon > 0");
  if (work_margin_px < 0) throw std::invalid_argument("motion work_margin_px must be >= 0");
  if (min_inliers < 3) throw std::invalid_argument("motion min_inliers must be >= 3");
  if (!(track_residual_px >= 0)) throw std::invalid_argument("motion track_residual_px must be >= 0");
  if (!(max_predicted_error_mm >= 0)) throw std::invalid_argument("motion max_predicted_error_mm must be >= 0");
  if (!(slip_sigma_mm >= 0)) throw std::invalid_argument("motion slip_sigma_mm must be >= 0");
  if (!std::isfinite(slip_axle_x_m)) throw std::invalid_argument("motion slip_axle_x_m must be finite");
  if (!(attitude_sigma_rad > 0) || !(attitude_height_sigma_m > 0)) {
    throw std::invalid_argument("motion attitude_sigma_rad and attitude_height_sigma_m must be > 0");
  }
  if (rocking_window < 2 || !(rocking_chi2 >= 0) || !(rocking_min_change_rad >= 0)) {
    throw std::invalid_argument("motion rocking_window must be >= 2, rocking_chi2 and rocking_min_change_rad >= 0");
  }
  if (!roi_camera_centres.empty() && roi_camera_centres.size() != 4) {
    throw std::invalid_argument("motion roi_camera_centres must hold 4 centres (left, right, ahead, behind) or none");
  }
  for (const Eigen::Vector3d& c : roi_camera_centres) {
    if (!c.allFinite() || !(c.z() > 0)) throw std::invalid_argument("motion roi_camera_centres: a camera must be above the ground");
  }
}

namespace {

// The box x_min..x_max, y_a..y_b in the vehicle frame as BEV pixels, clipped to
// the BEV; throws std::invalid_argument naming `what` when nothing is left.
cv::Rect BoxInPixels(const BevGeometry& bev, double x_min, double x_max, double y_a, double y_b, const char* what) {
  const Eigen::Vector2d a = bev.PixelFromVehicle({x_max, y_a});
  const Eigen::Vector2d b = bev.PixelFromVehicle({x_min, y_b});
  const cv::Rect r =
      cv::Rect(cv::Point(static_cast<int>(std::floor(std::min(a.x(), b.x()))), static_cast<int>(std::floor(std::min(a.y(), b.y())))),
               cv::Point(static_cast<int>(std::ceil(std::max(a.x(), b.x()))), static_cast<int>(std::ceil(std::max(a.y(), b.y()))))) &
      cv::Rect(0, 0, bev.width_px(), bev.height_px());
  if (r.area() <= 0) throw std::invalid_argument(std::string(what) + " lies outside the BEV");
  return r;
}

}  // namespace

std::array<cv::Rect, 2> MotionRois(const BevGeometry& bev, const EgoMotionOptions& options) {
  std::array<cv::Rect, 2> out;
  for (int side = 0; side < 2; ++side) {
    const double sign = side == 0 ? 1.0 : -1.0;
    out[side] = BoxInPixels(bev, options.roi_x_min_m, options.roi_x_max_m, sign * options.roi_y_outer_m,
                            sign * options.roi_y_inner_m, "motion roi");
  }
  return out;
}

EgoMotionEstimator::EgoMotionEstimator(const BevGeometry& bev, const EgoMotionOptions& options)
    : bev_(bev), options_(options) {
  bev_.Check();
  options_.Check();
  // ROI boxes in pixels (left: +y, right: -y; then ahead, behind).
  std::vector<cv::Rect> rois;
  for (const cv::Rect& r : MotionRois(bev_, options_)) rois.push_back(r);
  if (options_.end_max_corners > 0) {
    const double w = options_.roi_end_half_width_m;
    rois.push_back(BoxInPixels(bev_, options_.roi_ahead_x_min_m, options_.roi_ahead_x_max_m, w, -w, "motion ahead roi"));
    rois.push_back(BoxInPixels(bev_, options_.roi_behind_x_min_m, options_.roi_behind_x_max_m, w, -w, "motion behind roi"));
  }
  for (size_t i = 0; i < rois.size(); ++i) {
    cv::Mat mask(bev_.size(), CV_8U, cv::Scalar(0));
    mask(rois[i]).setTo(255);
    roi_masks_.push_back(mask);
    work_ = i == 0 ? rois[i] : (work_ | rois[i]);
  }
  // Track inside the ROIs' bounding box plus a margin: no need to build
  // pyramids of the whole BEV.
  const int margin = options_.work_margin_px;
  work_ = cv::Rect(work_.x - margin, work_.y - margin, work_.width + 2 * margin, work_.height + 2 * margin) &
          cv::Rect(0, 0, bev_.width_px(), bev_.height_px());
  for (auto& m : roi_masks_) m = m(work_).clone();
  for (const cv::Rect& r : rois) roi_rects_.push_back(r - work_.tl());
  // Each ROI's tracking area: the ROI and the margin (at least the 3 px its
  // corner strengths need), inside the crop.
  const int area_margin = std::max(margin, 3);
  for (const cv::Rect& r : roi_rects_) {
    areas_.push_back(cv::Rect(r.x - area_margin, r.y - area_margin, r.width + 2 * area_margin, r.height + 2 * area_margin) &
                     cv::Rect(0, 0, work_.width, work_.height));
  }
}

void EgoMotionEstimator::Detect(const cv::Mat& grey, const cv::Mat& unknown) {
  std::vector<int> count(roi_rects_.size(), 0);
  for (const Track& t : tracks_) ++count[static_cast<size_t>(t.roi)];
  for (int side = 0; side < static_cast<int>(roi_rects_.size()); ++side) {
    if (side >= 2 && !want_end_rois_) continue;
    const int most = side < 2 ? options_.max_corners : options_.end_max_corners;
    if (count[side] > most * options_.redetect_at / options_.max_corners) continue;
    // Keep the survivors, top the ROI up to max_corners away from them. Only
    // around the ROI (corner strengths need 3 px beyond it): the same corners as
    // over the whole image, at a fraction of the cost.
    const cv::Rect area = (roi_rects_[side] + cv::Size(6, 6) - cv::Point(3, 3)) & cv::Rect(0, 0, grey.cols, grey.rows);
    cv::Mat mask = roi_masks_[side](area) & (unknown(area) == 0);
    const cv::Point2f origin(area.tl());
    for (const Track& t : tracks_) {
      if (t.roi == side) cv::circle(mask, t.history.back() - origin, static_cast<int>(options_.corner_min_distance_px), 0, -1);
    }
    std::vector<cv::Point2f> corners;
    cv::goodFeaturesToTrack(grey(area), corners, most - count[side], options_.corner_quality,
                            options_.corner_min_distance_px, mask, 5);
    for (const cv::Point2f& c : corners) tracks_.push_back({{c + origin}, side});
  }
}

// Both directions conjugate by the BEV geometry's pixel -> metre map: a BEV
// pixel of the current frame -> its vehicle frame -> the previous vehicle
// frame -> a BEV pixel of the previous frame.
Motion2 EgoMotionEstimator::MotionFromPixels(const cv::Matx23d& a) const {
  Eigen::Matrix3d previous_from_current_px;
  previous_from_current_px << a(0, 0), a(0, 1), a(0, 2), a(1, 0), a(1, 1), a(1, 2), 0, 0, 1;
  const Eigen::Matrix3d metres_from_px = bev_.VehicleFromPixelMatrix();
  const Eigen::Matrix3d m = metres_from_px * previous_from_current_px * metres_from_px.inverse();
  Motion2 motion;
  motion.dx_m = m(0, 2);
  motion.dy_m = m(1, 2);
  motion.dyaw_rad = std::atan2(m(1, 0), m(0, 0));
  return motion;
}

cv::Matx23d EgoMotionEstimator::PixelsFromMotion(const Motion2& m) const {
  const double c = std::cos(m.dyaw_rad), s = std::sin(m.dyaw_rad);
  Eigen::Matrix3d previous_from_current;
  previous_from_current << c, -s, m.dx_m, s, c, m.dy_m, 0, 0, 1;
  const Eigen::Matrix3d metres_from_px = bev_.VehicleFromPixelMatrix();
  const Eigen::Matrix3d a = metres_from_px.inverse() * previous_from_current * metres_from_px;
  return cv::Matx23d(a(0, 0), a(0, 1), a(0, 2), a(1, 0), a(1, 1), a(1, 2));
}

Motion2 EgoMotionEstimator::RefineWithoutSlip(const std::vector<cv::Point2f>& cur, const std::vector<cv::Point2f>& prev,
                                              const std::vector<uint8_t>& inlier, const std::vector<int>& rois,
                                              const Motion2& start, double sigma_px, bool with_attitude,
                                              Eigen::Vector3d* attitude, double* attitude_chi2) const {
  // In vehicle metres: prev = R(yaw) cur + (dx, dy). The rear axle (a, 0)
  // moves by (a cos(yaw) - a + dx, a sin(yaw) + dy), and the prior's residual
  // is its sideways part: that move's y minus its x times tan(yaw / 2).
  std::vector<Eigen::Vector2d> c, p;
  std::vector<Eigen::Vector3d> centre;
  with_attitude = with_attitude && !options_.roi_camera_centres.empty();
  for (size_t k = 0; k < inlier.size(); ++k) {
    if (!inlier[k]) continue;
    c.push_back(bev_.VehicleFromPixel(Eigen::Vector2d(cur[k].x, cur[k].y)));
    p.push_back(bev_.VehicleFromPixel(Eigen::Vector2d(prev[k].x, prev[k].y)));
    if (with_attitude) centre.push_back(options_.roi_camera_centres[static_cast<size_t>(rois[k])]);
  }
  const double w_point = 1.0 / std::pow(sigma_px * bev_.m_per_px, 2);
  const double w_prior = options_.slip_sigma_mm > 0 ? 1.0 / std::pow(options_.slip_sigma_mm * 1e-3, 2) : 0.0;
  // Gauss-Newton on (yaw, dx, dy) from the RANSAC answer and, with the
  // attitude terms, the change of (roll, pitch, height) from zero.
  using Vector6d = Eigen::Matrix<double, 6, 1>;
  using Matrix6d = Eigen::Matrix<double, 6, 6>;
  Vector6d x = Vector6d::Zero();
  x.head<3>() << start.dyaw_rad, start.dx_m, start.dy_m;
  Matrix6d data_h = Matrix6d::Zero();  // the last iteration's information, without the attitude's prior
  for (int iteration = 0; iteration < 5; ++iteration) {
    const double cs = std::cos(x[0]), sn = std::sin(x[0]);
    Matrix6d h = Matrix6d::Zero();
    Vector6d g = Vector6d::Zero();
    for (size_t i = 0; i < c.size(); ++i) {
      Eigen::Vector2d e(cs * c[i].x() - sn * c[i].y() + x[1] - p[i].x(), sn * c[i].x() + cs * c[i].y() + x[2] - p[i].y());
      Eigen::Matrix<double, 2, 6> j = Eigen::Matrix<double, 2, 6>::Zero();
      j(0, 0) = -sn * c[i].x() - cs * c[i].y();
      j(0, 1) = 1;
      j(1, 0) = cs * c[i].x() - sn * c[i].y();
      j(1, 2) = 1;
      if (with_attitude) {
        // (EgoMotionOptions::attitude_sigma_rad: the ray lands further along
        // g - C by the lift over the camera's height.)
        const Eigen::Vector2d ray = (c[i] - centre[i].head<2>()) / centre[i].z();
        j.col(3) = c[i].y() * ray;   // roll
        j.col(4) = -c[i].x() * ray;  // pitch
        j.col(5) = ray;              // height
        e += j.col(3) * x[3] + j.col(4) * x[4] + j.col(5) * x[5];
      }
      h += w_point * j.transpose() * j;
      g += w_point * j.transpose() * e;
    }
    if (w_prior > 0) {
      const double half = 0.5 * x[0], t = std::tan(half), a = options_.slip_axle_x_m;
      const double move_x = a * cs - a + x[1], move_y = a * sn + x[2];
      const double prior = move_y - move_x * t;
      Vector6d jp = Vector6d::Zero();
      jp.head<3>() << a * cs + a * sn * t - move_x * 0.5 / (std::cos(half) * std::cos(half)), -t, 1;
      h += w_prior * jp * jp.transpose();
      g += w_prior * jp * prior;
    }
    data_h = h;
    if (with_attitude) {
      const double wa = 1 / (options_.attitude_sigma_rad * options_.attitude_sigma_rad);
      const double wz = 1 / (options_.attitude_height_sigma_m * options_.attitude_height_sigma_m);
      h(3, 3) += wa, h(4, 4) += wa, h(5, 5) += wz;
      g(3) += wa * x[3], g(4) += wa * x[4], g(5) += wz * x[5];
    }
    Vector6d step = Vector6d::Zero();
    // (The planar refit as a 3 x 3 solve: the same arithmetic as before the
    // attitude terms, bit for bit.)
    if (with_attitude) {
      step = h.ldlt().solve(-g);
    } else {
      step.head<3>() = Eigen::Matrix3d(h.topLeftCorner<3, 3>()).ldlt().solve(Eigen::Vector3d(-g.head<3>()));
    }
    if (!step.allFinite()) break;
    x += step;
    if (step.norm() < 1e-12) break;
  }
  *attitude = x.tail<3>();
  *attitude_chi2 = 0;
  if (with_attitude) {
    // The change against what the data alone know of it, the motion
    // marginalised: x_a' (H_aa - H_am H_mm^-1 H_ma) x_a.
    const Eigen::Matrix3d s = data_h.bottomRightCorner<3, 3>() -
                              data_h.bottomLeftCorner<3, 3>() * data_h.topLeftCorner<3, 3>().ldlt().solve(data_h.topRightCorner<3, 3>());
    // The weights took the inliers' scatter under the planar RANSAC model,
    // which a rocking body inflates: the scatter under this fit's model
    // instead (the nested models' F test, at the refit's own noise).
    const double cs = std::cos(x[0]), sn = std::sin(x[0]);
    double sum = 0;
    for (size_t i = 0; i < c.size(); ++i) {
      const Eigen::Vector2d ray = (c[i] - centre[i].head<2>()) / centre[i].z();
      const Eigen::Vector2d e =
          Eigen::Vector2d(cs * c[i].x() - sn * c[i].y() + x[1] - p[i].x(), sn * c[i].x() + cs * c[i].y() + x[2] - p[i].y()) +
          ray * (c[i].y() * x[3] - c[i].x() * x[4] + x[5]);
      sum += e.squaredNorm();
    }
    const double fit_sigma_px = std::max(0.05, std::sqrt(sum / std::max<size_t>(1, 2 * c.size())) / bev_.m_per_px);
    const double chi2 = x.tail<3>().dot(s * x.tail<3>()) * (sigma_px / fit_sigma_px) * (sigma_px / fit_sigma_px);
    *attitude_chi2 = std::isfinite(chi2) ? std::max(0.0, chi2) : 0.0;
  }
  Motion2 m;
  m.dyaw_rad = x[0];
  m.dx_m = x[1];
  m.dy_m = x[2];
  return m;
}

namespace {

// The inliers' residual scatter per axis under the motion `m` (BEV px), at
// least 0.05 px.
double InlierSigmaPx(const cv::Matx23d& m, const std::vector<cv::Point2f>& cur, const std::vector<cv::Point2f>& prev,
                     const std::vector<uint8_t>& inlier) {
  double sum = 0;
  int n = 0;
  for (size_t k = 0; k < inlier.size(); ++k) {
    if (!inlier[k]) continue;
    const double ex = m(0, 0) * cur[k].x + m(0, 1) * cur[k].y + m(0, 2) - prev[k].x;
    const double ey = m(1, 0) * cur[k].x + m(1, 1) * cur[k].y + m(1, 2) - prev[k].y;
    sum += ex * ex + ey * ey;
    ++n;
  }
  return std::max(0.05, std::sqrt(sum / std::max(1, 2 * n)));
}

// The structure tensor of the window (window_px square) around p: the sums of
// Ix^2, Ix Iy and Iy^2 over it, from `deriv`, the Scharr derivatives that
// cv::buildOpticalFlowPyramid puts beside a level (CV_16SC2), the window
// clipped to it.
Eigen::Matrix2d StructureTensor(const cv::Mat& deriv, cv::Point2f p, int window_px) {
  const int half = window_px / 2, cx = cvRound(p.x), cy = cvRound(p.y);
  const cv::Rect w =
      cv::Rect(cx - half, cy - half, window_px, window_px) & cv::Rect(0, 0, deriv.cols, deriv.rows);
  // (|Scharr| <= 16 * 255 on 8-bit grey, so 64 products sum within 32 bits.)
  int64_t xx = 0, xy = 0, yy = 0;
  for (int y = w.y; y < w.y + w.height; ++y) {
    const int16_t* d = deriv.ptr<int16_t>(y) + 2 * w.x;
    for (int x0 = 0; x0 < w.width; x0 += 64) {
      int32_t run_xx = 0, run_xy = 0, run_yy = 0;
      for (int x = x0; x < std::min(w.width, x0 + 64); ++x) {
        const int32_t ix = d[2 * x], iy = d[2 * x + 1];
        run_xx += ix * ix;
        run_xy += ix * iy;
        run_yy += iy * iy;
      }
      xx += run_xx;
      xy += run_xy;
      yy += run_yy;
    }
  }
  Eigen::Matrix2d g;
  g << static_cast<double>(xx), static_cast<double>(xy), static_cast<double>(xy),
      static_cast<double>(yy);
  return g;
}

// The standard error of the translation at `origin` (per axis, the larger of
// the two principal ones) of a rigid motion fitted by least squares to
// features at `at` (BEV px) whose positions scatter by `sigma_px` per axis:
// the translation block of the inverse of sum J' W J over the features, J the
// derivative of a feature's position in (yaw about the origin, dx, dy).
// Each feature's weight W = 2 G / (trace G sigma^2) follows its window's
// structure tensor G (Lucas-Kanade's position error goes as G^-1): a corner
// pins both axes, an edge only the one across it, and the two weights sum to
// the isotropic I / sigma^2 of a feature whose window is alike every way. So
// features spread around the car pin everything, those bunched far off leave
// the translation at the car to the rotation, and edges that all run one way
// (a parked car's straight flank on a featureless floor) leave the motion
// along them open. With isotropic windows this is sigma sqrt((1 + d^2 / s^2)
// / n), d the features' centroid's distance from the origin and s^2 their
// mean squared spread about it. Infinity where some direction is not pinned
// at all.
double PredictedErrorPx(const std::vector<Eigen::Vector2d>& at,
                        const std::vector<Eigen::Matrix2d>& tensors, const Eigen::Vector2d& origin,
                        double sigma_px) {
  Eigen::Matrix3d h = Eigen::Matrix3d::Zero();
  for (size_t i = 0; i < at.size(); ++i) {
    const double trace = tensors[i].trace();
    if (!(trace > 0)) continue;  // a flat window: no information
    const Eigen::Matrix2d w = 2 * tensors[i] / (trace * sigma_px * sigma_px);
    const Eigen::Vector2d p = at[i] - origin;
    Eigen::Matrix<double, 2, 3> j;
    j << -p.y(), 1, 0, p.x(), 0, 1;
    h += j.transpose() * w * j;
  }
  // (yaw in radians against translations in px: scale the yaw by the layout's
  // size so that the conditioning test compares like with like.)
  const double size = std::max(1.0, std::sqrt(h(0, 0) / std::max(h(1, 1) + h(2, 2), 1e-300)));
  const Eigen::Matrix3d scale = Eigen::Vector3d(1 / size, 1, 1).asDiagonal();
  const Eigen::Matrix3d hs = scale * h * scale;
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eigen(hs);
  const Eigen::Vector3d lambda = eigen.eigenvalues();
  if (!(lambda[0] > 1e-9 * lambda[2])) return std::numeric_limits<double>::infinity();
  const Eigen::Matrix3d covariance = scale * eigen.eigenvectors() *
                                     lambda.cwiseInverse().asDiagonal() *
                                     eigen.eigenvectors().transpose() * scale;
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> t(covariance.block<2, 2>(1, 1));
  return std::sqrt(std::max(0.0, t.eigenvalues()[1]));
}

// The rigid motion `a` (BEV px) carried on for `r` times its interval: the same
// rotation centre, r times the angle (r times the translation without rotation).
cv::Matx23d ScaleMotion(const cv::Matx23d& a, double r) {
  if (r == 1.0) return a;
  const double angle = std::atan2(a(1, 0), a(0, 0));
  const cv::Vec2d t(a(0, 2), a(1, 2));
  const double c = std::cos(r * angle), s = std::sin(r * angle);
  cv::Vec2d tr = r * t;
  if (std::abs(angle) > 1e-9) {
    // The centre p: (I - R) p = t.
    const double det = (1 - a(0, 0)) * (1 - a(1, 1)) - a(0, 1) * a(1, 0);
    const cv::Vec2d p(((1 - a(1, 1)) * t[0] + a(0, 1) * t[1]) / det, (a(1, 0) * t[0] + (1 - a(0, 0)) * t[1]) / det);
    tr = cv::Vec2d(p[0] - (c * p[0] - s * p[1]), p[1] - (s * p[0] + c * p[1]));
  }
  return cv::Matx23d(c, -s, tr[0], s, c, tr[1]);
}

}  // namespace

EgoMotionResult EgoMotionEstimator::Process(const cv::Mat& bgr_full, const cv::Mat& unknown_full, double t_s) {
  const auto start = std::chrono::steady_clock::now();
  EgoMotionResult r;
  if (bgr_full.size() != bev_.size() || unknown_full.size() != bev_.size()) {
    throw std::invalid_argument("motion: BEV image is not the size of the BEV geometry");
  }
  // Everything below works in the crop; features are stored in crop pixels and
  // reported in BEV pixels.
  const cv::Mat bgr = bgr_full(work_), unknown = unknown_full(work_);
  const cv::Point2f offset(static_cast<float>(work_.x), static_cast<float>(work_.y));
  const cv::TermCriteria term(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, options_.klt_iterations,
                              options_.klt_epsilon_px);
  // Grey and a pyramid per ROI's tracking area only (the crop's middle is the
  // car); the rest of the grey crop stays black.
  cv::Mat grey(bgr.size(), CV_8U, cv::Scalar(0));
  Pyramids pyramid(areas_.size());
  for (size_t a = 0; a < areas_.size(); ++a) {
    cv::Mat area_grey = grey(areas_[a]);
    cv::cvtColor(bgr(areas_[a]), area_grey, cv::COLOR_BGR2GRAY);
    // Padded for TrackKlt's vector path (the window argument only sets the padding).
    const int pad = KltPyramidPadding(options_.klt_window_px);
    cv::buildOpticalFlowPyramid(area_grey, pyramid[a], cv::Size(pad, pad), options_.klt_levels, true, cv::BORDER_REFLECT_101,
                                cv::BORDER_CONSTANT, false);  // not the grey crop's rows: its other pixels are black
  }
  // Tracks by ROI: their positions are crop pixels, LK works in the ROI's area.
  auto track_in_areas = [&](const Pyramids& from_pyr, const Pyramids& to_pyr, const std::vector<int>& roi,
                            const std::vector<cv::Point2f>& from, std::vector<cv::Point2f>& to, int levels,
                            std::vector<uint8_t>& ok) {
    ok.assign(from.size(), 0);
    for (size_t a = 0; a < areas_.size(); ++a) {
      const cv::Point2f tl(static_cast<float>(areas_[a].x), static_cast<float>(areas_[a].y));
      std::vector<size_t> mine;
      std::vector<cv::Point2f> f, t;
      for (size_t i = 0; i < from.size(); ++i) {
        if (roi[i] != static_cast<int>(a)) continue;
        mine.push_back(i);
        f.push_back(from[i] - tl);
        t.push_back(to[i] - tl);
      }
      if (mine.empty()) continue;
      std::vector<uint8_t> status;
      TrackKlt(from_pyr[a], to_pyr[a], f, t, status, options_.klt_window_px, levels, term);
      for (size_t k = 0; k < mine.size(); ++k) {
        to[mine[k]] = t[k] + tl;
        // Lost once it leaves its area.
        ok[mine[k]] = status[k] && t[k].x >= 0 && t[k].y >= 0 && t[k].x < areas_[a].width - 1 && t[k].y < areas_[a].height - 1;
      }
    }
  };
  bool side_covered = true;  // unless an answer shows both side boxes hold
  // Frames since the last, in units of the interval the last motion spans.
  const double dt_s = t_s - last_t_s_;
  // Exactly one within rounding of the times (a steady frame rate: the
  // prediction is the last motion itself).
  double frames_since = std::isfinite(dt_s) && dt_s > 0 && last_dt_s_ > 0 ? std::min(dt_s / last_dt_s_, 20.0) : 1.0;
  if (std::abs(frames_since - 1.0) < 1e-6) frames_since = 1.0;
  auto finish = [&](EgoMotionResult& out) {
    if (out.status == StageStatus::kUnavailable) have_prediction_ = false;
    last_t_s_ = t_s;
    want_end_rois_ = side_covered && !pyramids_.empty();
    pyramids_.push_back(pyramid);
    while (static_cast<int>(pyramids_.size()) > options_.fb_frames + 1) pyramids_.pop_front();
    Detect(grey, unknown);
    out.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  };
  if (pyramids_.empty()) {
    r.reason = "first frame";
    finish(r);
    return r;
  }
  // Forward: previous -> current.
  std::vector<cv::Point2f> prev_pts, cur_pts;
  std::vector<int> rois;
  for (const Track& t : tracks_) prev_pts.push_back(t.history.back()), rois.push_back(t.roi);
  std::vector<uint8_t> ok;
  // Start every feature where the last motion puts it (constant velocity): fewer
  // iterations, and fast motion stays inside the search range.
  const cv::Matx23d predicted = ScaleMotion(last_current_from_previous_, frames_since);
  for (const cv::Point2f& p : prev_pts) {
    const cv::Point2f full = p + offset;
    cur_pts.emplace_back(static_cast<float>(predicted(0, 0) * full.x + predicted(0, 1) * full.y + predicted(0, 2)) - offset.x,
                         static_cast<float>(predicted(1, 0) * full.x + predicted(1, 1) * full.y + predicted(1, 2)) - offset.y);
  }
  if (!prev_pts.empty()) {
    const int levels = have_prediction_ ? std::min(options_.klt_levels_predicted, options_.klt_levels) : options_.klt_levels;
    track_in_areas(pyramids_.back(), pyramid, rois, prev_pts, cur_pts, levels, ok);
  }
  std::vector<Track> alive;
  for (size_t i = 0; i < prev_pts.size(); ++i) {
    if (!ok[i]) continue;
    const cv::Point2f& p = cur_pts[i];
    if (unknown.at<uint8_t>(cvRound(p.y), cvRound(p.x))) continue;
    Track t = tracks_[i];
    t.history.push_back(p);
    alive.push_back(t);
  }
  r.tracked = static_cast<int>(alive.size());
  // Forward-backward check over up to k frames: each feature tracked from the
  // current frame straight back to where its history says it was k frames ago
  // (or as far back as the track goes), starting there: a correct track
  // converges at once, a wrong or drifted one moves off and fails the check.
  // One backward pass instead of the paper's k chained ones (the experiments
  // keep the paper's chain): wrong tracks still fail, fewer good ones are lost
  // to the chain's own errors (docs/motion.md), at a third of the cost.
  std::vector<bool> fb_ok(alive.size(), true);
  const int frames_back = std::min<int>(options_.fb_frames, static_cast<int>(pyramids_.size()));
  for (int depth = frames_back; depth >= 1; --depth) {
    std::vector<size_t> group;
    std::vector<cv::Point2f> from, to;
    std::vector<int> group_rois;
    for (size_t i = 0; i < alive.size(); ++i) {
      const auto& h = alive[i].history;
      if (std::min<int>(static_cast<int>(h.size()) - 1, frames_back) != depth) continue;
      group.push_back(i);
      group_rois.push_back(alive[i].roi);
      from.push_back(h.back());
      to.push_back(h[h.size() - 1 - static_cast<size_t>(depth)]);
    }
    if (group.empty()) continue;
    track_in_areas(pyramid, pyramids_[pyramids_.size() - static_cast<size_t>(depth)], group_rois, from, to,
                   std::min(options_.fb_levels, options_.klt_levels), ok);
    for (size_t g = 0; g < group.size(); ++g) {
      const auto& h = alive[group[g]].history;
      const cv::Point2f& was = h[h.size() - 1 - static_cast<size_t>(depth)];
      if (!ok[g] || std::hypot(to[g].x - was.x, to[g].y - was.y) >= options_.fb_max_error_px) fb_ok[group[g]] = false;
    }
  }
  std::vector<Track> kept;
  for (size_t i = 0; i < alive.size(); ++i) {
    if (!fb_ok[i]) continue;
    kept.push_back(alive[i]);
    while (static_cast<int>(kept.back().history.size()) > options_.fb_frames + 1) kept.back().history.pop_front();
  }
  r.after_fb = static_cast<int>(kept.size());
  // Obstacle filter.
  std::vector<bool> keep(kept.size(), true);
  if (options_.filter == ObstacleFilter::kHistogram && !kept.empty()) {
    std::map<int, int> histogram;  // 1 px bins of tracking distance
    std::vector<double> distance(kept.size());
    for (size_t i = 0; i < kept.size(); ++i) {
      const auto& h = kept[i].history;
      distance[i] = std::hypot(h.back().x - h[h.size() - 2].x, h.back().y - h[h.size() - 2].y);
      ++histogram[static_cast<int>(std::floor(distance[i]))];
    }
    const auto mode = std::max_element(histogram.begin(), histogram.end(),
                                       [](const auto& a, const auto& b) { return a.second < b.second; });
    const double centre = mode->first + 0.5;
    for (size_t i = 0; i < kept.size(); ++i) keep[i] = std::abs(distance[i] - centre) <= options_.histogram_band_px + 0.5;
  } else if (options_.filter == ObstacleFilter::kMotionField && options_.track_residual_px > 0) {
    for (size_t i = 0; i < kept.size(); ++i) {
      keep[i] = kept[i].residual_frames < 2 || kept[i].residual_px <= options_.track_residual_px;
    }
  }
  std::vector<cv::Point2f> cur, prev;
  std::vector<size_t> index;
  std::vector<int> cur_rois;  // each pair's box
  for (size_t i = 0; i < kept.size(); ++i) {
    if (!keep[i]) continue;
    const auto& h = kept[i].history;
    cur.push_back(h.back() + offset);  // the transform is in BEV pixels
    prev.push_back(h[h.size() - 2] + offset);
    index.push_back(i);
    cur_rois.push_back(kept[i].roi);
  }
  r.after_filter = static_cast<int>(cur.size());
  for (size_t i = 0; i < kept.size(); ++i) {
    const auto& h = kept[i].history;
    r.features.push_back({h.back() + offset, h[h.size() - 2] + offset, !keep[i], false});
  }
  tracks_ = kept;
  if (static_cast<int>(cur.size()) < options_.min_inliers) {
    r.reason = "too few ground features (" + std::to_string(cur.size()) + ")";
    finish(r);
    return r;
  }
  // Backward similarity current -> previous (the paper's eq. 2), RANSAC. The
  // library's estimateAffinePartial2D is exactly the 4-DoF model with RANSAC and
  // a least-squares refit on the inliers.
  std::vector<uint8_t> inlier;
  const cv::Mat a = cv::estimateAffinePartial2D(cur, prev, inlier, cv::RANSAC, options_.ransac_threshold_px,
                                                static_cast<size_t>(options_.ransac_iterations), 0.99, 10);
  if (a.empty()) {
    r.reason = "RANSAC found no model";
    finish(r);
    return r;
  }
  int side_inliers[2] = {0, 0};
  for (size_t k = 0; k < inlier.size(); ++k) {
    if (inlier[k]) {
      ++r.inliers;
      r.features[index[k]].inlier = true;
      const int roi = kept[index[k]].roi;
      if (roi < 2) ++side_inliers[roi];
    }
  }
  side_covered = std::min(side_inliers[0], side_inliers[1]) < options_.end_rois_below;
  const double scale = std::hypot(a.at<double>(0, 0), a.at<double>(1, 0));
  if (r.inliers < options_.min_inliers) {
    r.reason = "too few inliers (" + std::to_string(r.inliers) + ")";
  } else if (std::abs(scale - 1.0) > options_.max_scale_error) {
    r.reason = "scale " + std::to_string(scale) + " far from 1";
  } else {
    // Keep the rigid part: the BEV is metric, so the scale is 1 by construction.
    const double angle = std::atan2(a.at<double>(1, 0), a.at<double>(0, 0));
    r.previous_from_current = cv::Matx23d(std::cos(angle), -std::sin(angle), a.at<double>(0, 2), std::sin(angle),
                                          std::cos(angle), a.at<double>(1, 2));
    r.motion = MotionFromPixels(r.previous_from_current);
    const bool attitude_refit = options_.attitude_terms != AttitudeTerms::kOff && !options_.roi_camera_centres.empty();
    if (options_.slip_sigma_mm > 0 || attitude_refit) {
      // The inliers' scatter under the RANSAC model sets their weight against the prior.
      const double sigma_px = InlierSigmaPx(r.previous_from_current, cur, prev, inlier);
      const Motion2 ransac = r.motion;
      if (options_.attitude_terms != AttitudeTerms::kOn) {
        Eigen::Vector3d none;
        double none_chi2;
        r.motion = RefineWithoutSlip(cur, prev, inlier, cur_rois, ransac, sigma_px, false, &none, &none_chi2);
      }
      if (attitude_refit) {
        const Motion2 with_terms = RefineWithoutSlip(cur, prev, inlier, cur_rois, ransac, sigma_px, true,
                                                     &r.attitude_change, &r.attitude_chi2);
        attitude_chi2_.push_back(r.attitude_chi2);
        attitude_tilt_.push_back(std::hypot(r.attitude_change[0], r.attitude_change[1]));
        while (static_cast<int>(attitude_chi2_.size()) > options_.rocking_window) {
          attitude_chi2_.pop_front();
          attitude_tilt_.pop_front();
        }
        auto lower_median = [](const std::deque<double>& d) {
          std::vector<double> v(d.begin(), d.end());
          const auto median = v.begin() + (v.size() - 1) / 2;
          std::nth_element(v.begin(), median, v.end());
          return *median;
        };
        const int n = static_cast<int>(attitude_chi2_.size());
        r.rocking = n >= 2 &&
                    lower_median(attitude_chi2_) > options_.rocking_chi2 * std::max(1.0, static_cast<double>(options_.rocking_window) / n) &&
                    lower_median(attitude_tilt_) > options_.rocking_min_change_rad;
        r.attitude_terms = options_.attitude_terms == AttitudeTerms::kOn || r.rocking;
        if (r.attitude_terms) r.motion = with_terms;
      }
      r.previous_from_current = PixelsFromMotion(r.motion);
    }
    // Each track's residual under the accepted motion, for the next frames.
    const cv::Matx23d& m = r.previous_from_current;
    for (Track& t : tracks_) {
      const auto& h = t.history;
      if (h.size() < 2) continue;
      const cv::Point2f c = h.back() + offset, p = h[h.size() - 2] + offset;
      const double e = std::hypot(m(0, 0) * c.x + m(0, 1) * c.y + m(0, 2) - p.x, m(1, 0) * c.x + m(1, 1) * c.y + m(1, 2) - p.y);
      t.residual_px = (t.residual_px * t.residual_frames + e) / (t.residual_frames + 1);
      ++t.residual_frames;
    }
    cv::Mat inverse;
    cv::invertAffineTransform(cv::Mat(r.previous_from_current), inverse);
    last_current_from_previous_ = cv::Matx23d(inverse);
    have_prediction_ = true;
    last_dt_s_ = std::isfinite(dt_s) && dt_s > 0 ? dt_s : std::numeric_limits<double>::quiet_NaN();
    const double inlier_ratio = static_cast<double>(r.inliers) / static_cast<double>(cur.size());
    r.status = inlier_ratio >= 0.5 ? StageStatus::kOk : StageStatus::kDegraded;
    if (r.status == StageStatus::kDegraded) r.reason = "inlier ratio " + std::to_string(inlier_ratio);
    // How well the inliers pin the translation at the car: the least-squares
    // covariance of (yaw, dx, dy) from their layout, their residuals and each
    // one's window (PredictedErrorPx).
    {
      std::vector<Eigen::Vector2d> at;
      std::vector<Eigen::Matrix2d> tensors;
      for (size_t k = 0; k < inlier.size(); ++k) {
        if (!inlier[k]) continue;
        at.emplace_back(cur[k].x, cur[k].y);
        const size_t roi = static_cast<size_t>(cur_rois[k]);
        tensors.push_back(StructureTensor(pyramid[roi][1],
                                          kept[index[k]].history.back() - cv::Point2f(areas_[roi].tl()),
                                          options_.klt_window_px));
      }
      const double sigma = InlierSigmaPx(m, cur, prev, inlier);  // per axis [px]
      r.predicted_error_mm = 1000 * bev_.m_per_px *
                             PredictedErrorPx(at, tensors, bev_.PixelFromVehicle({0, 0}), sigma);
      if (options_.max_predicted_error_mm > 0 && r.predicted_error_mm > options_.max_predicted_error_mm) {
        r.status = StageStatus::kDegraded;
        char text[96];
        if (std::isfinite(r.predicted_error_mm)) {
          std::snprintf(text, sizeof text,
                        "motion poorly constrained (inliers bunched or edges one way: +-%.1f mm)",
                        r.predicted_error_mm);
        } else {
          std::snprintf(text, sizeof text,
                        "motion poorly constrained (some direction not pinned by the inliers)");
        }
        r.reason += std::string(r.reason.empty() ? "" : ", ") + text;
      }
    }
    // A side whose ROI is mostly unseen (its camera dead, frozen or missing)
    // leaves the motion to one side: yaw rests on a short baseline.
    for (int side = 0; side < 2; ++side) {
      const int unseen = cv::countNonZero(unknown(roi_rects_[side]));
      if (roi_rects_[side].area() - unseen >= roi_rects_[side].area() / 2) continue;
      r.status = StageStatus::kDegraded;
      r.reason += std::string(r.reason.empty() ? "" : ", ") + (side == 0 ? "left" : "right") +
                  " ROI not seen: motion from one side only";
    }
  }
  finish(r);
  return r;
}

}  // namespace avm
