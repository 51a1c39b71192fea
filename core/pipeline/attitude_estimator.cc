#include "core/pipeline/attitude_estimator.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include <Eigen/Dense>
#include <opencv2/imgproc.hpp>

#include "core/obstacles/near_obstacles.h"

namespace avm {

namespace {

// A row of the plane fit z = pitch x - roll y - height in (pitch, roll, height).
Eigen::Vector3d PlaneRow(const Eigen::Vector2d& p) { return Eigen::Vector3d(p.x(), -p.y(), -1.0); }

}  // namespace

void AttitudeEstimatorOptions::Check() const {
  auto fail = [](const std::string& what) { throw std::invalid_argument("attitude estimator: " + what); };
  if (every < 0) fail("every must be >= 0");
  if (!(box_m > 0) || !(step_m > 0) || !(step_m <= box_m)) fail("box_m and step_m must be > 0, step_m at most box_m");
  if (!(sweep_step_m > 0) || !(sweep_m >= 2 * sweep_step_m)) fail("sweep_step_m must be > 0 and sweep_m at least twice it");
  if (!(blur_px >= 0)) fail("blur_px must be >= 0");
  if (!(min_texture >= 0) || !(min_correlation >= -1) || !(min_contrast >= 0)) {
    fail("min_texture, min_contrast must be >= 0, min_correlation >= -1");
  }
  if (highpass_cells < 3 || highpass_cells % 2 == 0 || !(clip > 0) || peak_steps < 1) {
    fail("highpass_cells must be odd and >= 3, clip > 0, peak_steps >= 1");
  }
  if (!(max_residual_m > 0) || !(max_spread_m > 0)) fail("max_residual_m and max_spread_m must be > 0");
  if (window < 1) fail("window must be >= 1");
  if (min_corners < 3 || min_corners > 4) fail("min_corners must be 3 or 4");
  if (!(min_significance >= 0) || !(min_sigma_m > 0)) fail("min_significance must be >= 0 and min_sigma_m > 0");
  if (!(max_ground_off_m > 0)) fail("max_ground_off_m must be > 0");
  if (!(min_travel_m >= 0)) fail("min_travel_m must be >= 0");
  if (!(min_tilt_rad >= 0) || !(min_height_m >= 0) || !(max_tilt_rad > min_tilt_rad) || !(max_height_m > min_height_m)) {
    fail("the gates must be >= 0 and each maximum over its minimum");
  }
}

AttitudeEstimator::AttitudeEstimator(const BevRig& rig, const std::array<Eigen::Vector2d, 4>& points, const Options& options)
    : options_(options), points_(points) {
  options_.Check();
  const int n_planes = 2 * static_cast<int>(std::lround(options_.sweep_m / options_.sweep_step_m)) + 1;
  for (int k = 0; k < n_planes; ++k) planes_m_.push_back((k - n_planes / 2) * options_.sweep_step_m);
  for (int cam = 0; cam < 4; ++cam) {
    const auto& camera = rig.cameras[cam];
    if (!camera || !camera->Centre() || !camera->BodyCorrected(BodyAttitude{})) return;  // stays disabled
    rig_sizes_[cam] = camera->image_size();
  }
  const int side = std::max(1, static_cast<int>(std::lround(options_.box_m / options_.step_m)));
  for (Corner corner : kAllCorners) {
    const auto cams = CornerCameras(corner);
    CornerTable& t = tables_[static_cast<int>(corner)];
    t.cam_a = Index(cams[0]);
    t.cam_b = Index(cams[1]);
    const GroundProjector& a = *rig.cameras[t.cam_a];
    const GroundProjector& b = *rig.cameras[t.cam_b];
    // The samples both cameras see on every plane.
    std::vector<std::vector<cv::Vec2f>> pa, pb;  // per sample, per plane
    for (int v = 0; v < side; ++v) {
      for (int u = 0; u < side; ++u) {
        const Eigen::Vector2d g = points[static_cast<int>(corner)] +
                                  Eigen::Vector2d(u - 0.5 * (side - 1), v - 0.5 * (side - 1)) * options_.step_m;
        if (rig.InBody(g)) continue;
        std::vector<cv::Vec2f> sa, sb;
        for (double h : planes_m_) {
          const auto ia = a.PixelOfPoint(Eigen::Vector3d(g.x(), g.y(), h));
          const auto ib = b.PixelOfPoint(Eigen::Vector3d(g.x(), g.y(), h));
          auto inside = [](const std::optional<Eigen::Vector2d>& p, const cv::Size& s) {
            return p && p->x() >= 1 && p->y() >= 1 && p->x() <= s.width - 2 && p->y() <= s.height - 2;
          };
          if (!inside(ia, a.image_size()) || !inside(ib, b.image_size())) break;
          sa.emplace_back(static_cast<float>(ia->x()), static_cast<float>(ia->y()));
          sb.emplace_back(static_cast<float>(ib->x()), static_cast<float>(ib->y()));
        }
        if (sa.size() != planes_m_.size()) continue;
        pa.push_back(std::move(sa));
        pb.push_back(std::move(sb));
      }
    }
    // The whole square (its texture is high-passed over the grid), or the corner is not measured.
    if (static_cast<int>(pa.size()) != side * side) continue;
    t.side = side;
    // Where a known flat object must not reach: the square and 5 cm around it.
    const double half = 0.5 * options_.box_m + 0.05;
    const Eigen::Vector2d& p = points[static_cast<int>(corner)];
    t.keep_clear = {cv::Point2f(static_cast<float>(p.x() - half), static_cast<float>(p.y() - half)),
                    cv::Point2f(static_cast<float>(p.x() + half), static_cast<float>(p.y() - half)),
                    cv::Point2f(static_cast<float>(p.x() + half), static_cast<float>(p.y() + half)),
                    cv::Point2f(static_cast<float>(p.x() - half), static_cast<float>(p.y() + half))};
    t.points = static_cast<int>(pa.size());
    for (int i = 0; i < t.points; ++i) {
      for (int k = 0; k < n_planes; ++k) {
        rois_[t.cam_a] |= cv::Rect(cv::Point(static_cast<int>(pa[i][k][0]), static_cast<int>(pa[i][k][1])), cv::Size(2, 2));
        rois_[t.cam_b] |= cv::Rect(cv::Point(static_cast<int>(pb[i][k][0]), static_cast<int>(pb[i][k][1])), cv::Size(2, 2));
      }
    }
    t.map_a.create(1, t.points * n_planes, CV_32FC2);
    t.map_b.create(1, t.points * n_planes, CV_32FC2);
    for (int k = 0; k < n_planes; ++k) {
      for (int i = 0; i < t.points; ++i) {
        t.map_a.at<cv::Vec2f>(0, k * t.points + i) = pa[i][k];
        t.map_b.at<cv::Vec2f>(0, k * t.points + i) = pb[i][k];
      }
    }
  }
  // The images are blurred over these boxes alone, grown for the blur's reach;
  // the maps then point into them.
  for (int cam = 0; cam < 4; ++cam) {
    if (rois_[cam].empty()) continue;
    const int grow = 3 * static_cast<int>(std::ceil(options_.blur_px)) + 2;
    rois_[cam] = cv::Rect(rois_[cam].tl() - cv::Point(grow, grow), rois_[cam].br() + cv::Point(grow, grow)) &
                 cv::Rect(cv::Point(0, 0), rig.cameras[cam]->image_size());
  }
  for (CornerTable& t : tables_) {
    if (t.points == 0) continue;
    t.map_a -= cv::Scalar(rois_[t.cam_a].x, rois_[t.cam_a].y);
    t.map_b -= cv::Scalar(rois_[t.cam_b].x, rois_[t.cam_b].y);
  }
  enabled_ = true;
}

std::optional<BodyAttitude> AttitudeEstimator::FitPlane(const std::array<Eigen::Vector2d, 4>& points,
                                                        const std::array<std::optional<double>, 4>& height_m,
                                                        double* residual_m) {
  // z = pitch x - roll y - height, in (pitch, roll, height).
  Eigen::Matrix<double, 4, 3> a = Eigen::Matrix<double, 4, 3>::Zero();
  Eigen::Vector4d z = Eigen::Vector4d::Zero();
  int n = 0;
  for (int c = 0; c < 4; ++c) {
    if (!height_m[c]) continue;
    a.row(n) = PlaneRow(points[c]).transpose();
    z(n) = *height_m[c];
    ++n;
  }
  if (n < 3) return std::nullopt;
  const Eigen::MatrixXd an = a.topRows(n);
  const Eigen::VectorXd zn = z.head(n);
  const Eigen::Vector3d p = an.colPivHouseholderQr().solve(zn);
  if (residual_m) *residual_m = std::sqrt((an * p - zn).squaredNorm() / n);
  BodyAttitude out;
  out.pitch_rad = p(0);
  out.roll_rad = p(1);
  out.height_m = p(2);
  if (!std::isfinite(out.pitch_rad) || !std::isfinite(out.roll_rad) || !std::isfinite(out.height_m)) return std::nullopt;
  return out;
}

AttitudeMeasurement AttitudeEstimator::Measure(const std::array<cv::Mat, 4>& images, const std::array<bool, 4>& available,
                                               const std::vector<Footprint>& flat) const {
  AttitudeMeasurement m;
  m.measured = true;
  const int n_planes = static_cast<int>(planes_m_.size());
  std::vector<std::vector<cv::Point2f>> pads;  // the flat objects' hulls
  for (const Footprint& f : flat) {
    if (f.size() < 3) continue;
    std::vector<cv::Point2f> poly;
    for (const Eigen::Vector2d& q : f) poly.emplace_back(static_cast<float>(q.x()), static_cast<float>(q.y()));
    pads.emplace_back();
    cv::convexHull(poly, pads.back());
  }
  std::array<cv::Mat, 4> grey;  // made when a corner needs it
  auto grey_of = [&](int cam) -> const cv::Mat& {
    if (grey[cam].empty()) {
      const cv::Mat im = images[cam](rois_[cam]);
      if (im.channels() == 3) cv::cvtColor(im, grey[cam], cv::COLOR_BGR2GRAY);
      else im.copyTo(grey[cam]);
      if (options_.blur_px > 0) cv::GaussianBlur(grey[cam], grey[cam], cv::Size(0, 0), options_.blur_px);
    }
    return grey[cam];
  };
  for (int c = 0; c < 4; ++c) {
    const CornerTable& t = tables_[c];
    if (t.points == 0 || !available[t.cam_a] || !available[t.cam_b]) continue;
    // A known flat object in the square (or within 5 cm of it) is not the ground.
    const bool covered = std::any_of(pads.begin(), pads.end(), [&](const std::vector<cv::Point2f>& hull) {
      std::vector<cv::Point2f> overlap;
      return cv::intersectConvexConvex(t.keep_clear, hull, overlap) > 0;
    });
    if (covered) continue;
    if (images[t.cam_a].empty() || images[t.cam_b].empty()) continue;
    if (images[t.cam_a].size() != rig_sizes_[t.cam_a] || images[t.cam_b].size() != rig_sizes_[t.cam_b]) continue;
    cv::Mat sa, sb;
    cv::remap(grey_of(t.cam_a), sa, t.map_a, cv::noArray(), cv::INTER_LINEAR, cv::BORDER_REPLICATE);
    cv::remap(grey_of(t.cam_b), sb, t.map_b, cv::noArray(), cv::INTER_LINEAR, cv::BORDER_REPLICATE);
    sa.convertTo(sa, CV_32F);
    sb.convertTo(sb, CV_32F);
    std::vector<double> ncc(n_planes, -1.0);
    double texture = 1e9;
    for (int k = 0; k < n_planes; ++k) {
      // The plane's square in each view, its texture high-passed over the grid
      // and clipped, so that one bright line (a bay marking, which agrees
      // along itself on every plane) does not outweigh the ground's grain.
      std::array<cv::Mat, 2> v;
      for (int j = 0; j < 2; ++j) {
        const cv::Mat& samples = j == 0 ? sa : sb;
        v[j] = samples.colRange(k * t.points, (k + 1) * t.points).reshape(1, t.side).clone();
        if (k == n_planes / 2) {
          cv::Scalar mean, sd;
          cv::meanStdDev(v[j], mean, sd);
          texture = std::min(texture, sd[0]);
        }
        cv::Mat local;
        cv::blur(v[j], local, cv::Size(options_.highpass_cells, options_.highpass_cells), cv::Point(-1, -1), cv::BORDER_REFLECT);
        v[j] -= local;
        const double scale = options_.clip * cv::mean(cv::abs(v[j]))[0];
        if (scale > 0) cv::max(cv::min(v[j], scale), -scale, v[j]);
      }
      double s_a = 0, s_b = 0, s_aa = 0, s_bb = 0, s_ab = 0;
      const float* a = v[0].ptr<float>(0);
      const float* b = v[1].ptr<float>(0);
      for (int i = 0; i < t.points; ++i) {
        s_a += a[i], s_b += b[i], s_aa += a[i] * a[i], s_bb += b[i] * b[i], s_ab += a[i] * b[i];
      }
      const double n = t.points;
      const double var_a = s_aa - s_a * s_a / n, var_b = s_bb - s_b * s_b / n;
      ncc[k] = var_a > 0 && var_b > 0 ? (s_ab - s_a * s_b / n) / std::sqrt(var_a * var_b) : -1.0;
    }
    const int best = static_cast<int>(std::max_element(ncc.begin(), ncc.end()) - ncc.begin());
    m.correlation[c] = ncc[best];
    // The peak must stand out from the planes a few steps to either side (a
    // texture that runs along the views' disparity agrees on all of them).
    const int d = options_.peak_steps;
    const double beside = std::max(best - d >= 0 ? ncc[best - d] : -1.0, best + d < n_planes ? ncc[best + d] : -1.0);
    // At the sweep's end the ground may lie past it: no answer.
    if (best == 0 || best == n_planes - 1 || texture < options_.min_texture || ncc[best] < options_.min_correlation ||
        ncc[best] - beside < options_.min_contrast) {
      continue;
    }
    const double l = ncc[best - 1], mid = ncc[best], r = ncc[best + 1];
    const double curvature = l - 2 * mid + r;
    const double offset = curvature < 0 ? std::clamp(0.5 * (l - r) / curvature, -0.5, 0.5) : 0.0;
    m.height_m[c] = planes_m_[best] + offset * options_.sweep_step_m;
  }
  m.attitude = FitPlane(points_, m.height_m, &m.residual_m);
  return m;
}

std::optional<BodyAttitude> AttitudeEstimator::Update(const std::array<cv::Mat, 4>& images,
                                                      const std::array<bool, 4>& available, double travelled_m,
                                                      const std::vector<Footprint>& flat, AttitudeMeasurement* measurement) {
  if (measurement) *measurement = AttitudeMeasurement{};
  if (!enabled_ || options_.every <= 0) return std::nullopt;
  if (std::isfinite(travelled_m) && travelled_m > 0) travelled_m_ += travelled_m;
  const bool due = frame_++ % options_.every == 0 || burst_ || rocking_;
  // What the last whole measurements said holds for two schedules' worth of frames.
  if (ground_off_m_ && ++ground_off_age_ > 2 * options_.every) ground_off_m_.reset();
  if (!due) return std::nullopt;
  const AttitudeMeasurement m = Measure(images, available, flat);
  if (measurement) *measurement = m;
  auto past_gates = [&](const BodyAttitude& a) {
    return std::max(std::abs(a.pitch_rad), std::abs(a.roll_rad)) >= options_.min_tilt_rad ||
           std::abs(a.height_m) >= options_.min_height_m;
  };
  // Only whole answers that one plane explains are kept.
  int corners = 0;
  for (const auto& h : m.height_m) corners += h.has_value();
  burst_ = false;
  const bool explained = m.attitude && (corners < 4 || m.residual_m <= options_.max_residual_m);
  if (rocking_) {
    // This frame's ground (none known where no plane explains the answers).
    std::array<double, 4> off = {0, 0, 0, 0};
    if (explained) {
      const Eigen::Vector3d plane(m.attitude->pitch_rad, m.attitude->roll_rad, m.attitude->height_m);
      for (int c = 0; c < 4; ++c) off[c] = m.height_m[c] ? *m.height_m[c] : PlaneRow(points_[c]).dot(plane);
    }
    ground_off_m_ = off;
    ground_off_age_ = 0;
    last_whole_.reset();
    return std::nullopt;
  }
  if (!explained) return std::nullopt;
  // Agrees with the last whole measurement: every corner within twice max_spread_m.
  bool agrees = true;
  if (corners == 4) {
    // Confirmed by the last such measurement: the nearer of the two to the
    // plane, none where they disagree in sign (one stray answer decides nothing).
    std::array<double, 4> off = {0, 0, 0, 0};
    for (int c = 0; c < 4; ++c) {
      const double now = *m.height_m[c];
      if (!last_whole_) continue;
      const double before = (*last_whole_)[c];
      if (now * before > 0) off[c] = std::abs(now) < std::abs(before) ? now : before;
      agrees = agrees && std::abs(now - before) <= 2 * options_.max_spread_m;
    }
    if (last_whole_) {
      ground_off_m_ = off;
      ground_off_age_ = 0;
    }
    std::array<double, 4> whole;
    for (int c = 0; c < 4; ++c) whole[c] = *m.height_m[c];
    last_whole_ = whole;
  }
  // The next frame too while there is something to correct that holds about
  // still: a load is found five times as fast, while a body rocking on its
  // springs (past the gates half the time, its rear corners moving 2-3 cm a
  // frame) is measured on the schedule.
  burst_ = past_gates(*m.attitude) && agrees;
  if (counted_ && travelled_m_ < options_.min_travel_m) return std::nullopt;
  counted_ = true;
  travelled_m_ = 0;
  for (int c = 0; c < 4; ++c) {
    auto& h = history_[c];
    if (!m.height_m[c]) continue;
    h.push_back(*m.height_m[c]);
    if (static_cast<int>(h.size()) > options_.window) h.erase(h.begin());
  }
  std::array<std::optional<double>, 4> still;
  std::array<double, 4> sigma = {0, 0, 0, 0};  // of each still corner's median [m]
  for (int c = 0; c < 4; ++c) {
    const auto& h = history_[c];
    if (static_cast<int>(h.size()) < options_.window) continue;
    std::vector<double> v = h;
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    const double median = v[v.size() / 2];
    // All but one within max_spread_m of their median (one bad answer does not decide, nor stop).
    const auto near = std::count_if(h.begin(), h.end(), [&](double x) { return std::abs(x - median) <= options_.max_spread_m; });
    if (near + 1 >= static_cast<long>(h.size())) {
      still[c] = median;
      // Its scatter by the median absolute deviation (never under the floor:
      // answers alike because the car stands are not independent), and the
      // median's standard error from it.
      std::vector<double> dev;
      for (double x : h) dev.push_back(std::abs(x - median));
      std::nth_element(dev.begin(), dev.begin() + dev.size() / 2, dev.end());
      const double spread = std::max(options_.min_sigma_m, 1.4826 * dev[dev.size() / 2]);
      sigma[c] = 1.2533 * spread / std::sqrt(static_cast<double>(h.size()));
    }
  }
  double residual = 0;
  const std::optional<BodyAttitude> a = FitPlane(points_, still, &residual);
  int still_corners = 0;
  for (const auto& h : still) still_corners += h.has_value();
  if (!a || still_corners < options_.min_corners || (still_corners == 4 && residual > options_.max_residual_m)) {
    return std::nullopt;
  }
  // Significant against the corners' scatter: its Mahalanobis distance under
  // the fit's covariance (a brick ground's rear corners scatter by about a
  // centimetre, and five of their answers put a 0.1 degree roll in a level
  // car's plane).
  Eigen::Matrix3d normal = Eigen::Matrix3d::Zero();
  for (int c = 0; c < 4; ++c) {
    if (!still[c]) continue;
    const Eigen::Vector3d row = PlaneRow(points_[c]);
    normal += row * row.transpose() / (sigma[c] * sigma[c]);
  }
  const Eigen::Vector3d x(a->pitch_rad, a->roll_rad, a->height_m);
  if (x.dot(normal * x) < options_.min_significance * options_.min_significance) return std::nullopt;
  const double tilt = std::max(std::abs(a->pitch_rad), std::abs(a->roll_rad));
  if (!past_gates(*a)) return std::nullopt;
  if (tilt > options_.max_tilt_rad || std::abs(a->height_m) > options_.max_height_m) return std::nullopt;
  for (auto& h : history_) h.clear();
  burst_ = false;
  return a;
}

}  // namespace avm
