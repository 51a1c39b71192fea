#include "sim/eval/bev_metrics.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

#include <opencv2/imgproc.hpp>

#include "core/geometry/pose.h"

namespace avm::sim {

BevFrameMetrics EvaluateBev(const BevFrame& bev, const TopView& ground, const TopView& objects,
                            const std::array<cv::Mat, 4>& camera_ids, const BevStitcher& stitcher,
                            const BevRig& rig, const BevMetricsOptions& options) {
  BevFrameMetrics m;
  const BevGeometry& geometry = stitcher.geometry();
  const cv::Mat seen = bev.unknown == 0;
  cv::Mat mask = seen & (objects.instance_id == kGroundId);
  for (CameraId id : kAllCameras) {
    // Bilinear sampling reads a 2 x 2 neighbourhood: a ground pixel next to an
    // object pixel in the camera image is already mixed with it.
    cv::Mat object_px = camera_ids[Index(id)] != kGroundId;
    cv::dilate(object_px, object_px, cv::Mat::ones(3, 3, CV_8U));
    const cv::Mat projected = stitcher.ProjectCamera(id, object_px, cv::INTER_NEAREST);
    mask &= ~(stitcher.coverage()[Index(id)] & (projected != 0));
  }
  m.off_ground = seen & ~mask;
  // PSNR over the masked pixels, all three channels.
  cv::Mat diff;
  cv::absdiff(bev.bgr, ground.bgr, diff);
  diff.convertTo(diff, CV_32FC3);
  diff = diff.mul(diff);
  const cv::Scalar mse = cv::mean(diff, mask);
  const double mean_mse = (mse[0] + mse[1] + mse[2]) / 3.0;
  m.psnr_db = cv::countNonZero(mask) > 0 ? 10.0 * std::log10(255.0 * 255.0 / std::max(mean_mse, 1e-12)) : 0.0;
  // Seen fraction outside the footprint.
  const cv::Mat outside = stitcher.body_mask() == 0;
  const int outside_px = cv::countNonZero(outside);
  m.seen_fraction = outside_px > 0 ? static_cast<double>(cv::countNonZero(seen & outside)) / outside_px : 0.0;
  // Position: phase correlation per tile near the body, tiles fully seen ground.
  cv::Mat a, b;
  cv::cvtColor(bev.bgr, a, cv::COLOR_BGR2GRAY);
  cv::cvtColor(ground.bgr, b, cv::COLOR_BGR2GRAY);
  a.convertTo(a, CV_64F);
  b.convertTo(b, CV_64F);
  const int t = options.tile_px;
  cv::Mat window;
  cv::createHanningWindow(window, cv::Size(t, t), CV_64F);
  for (int y = 0; y + t <= a.rows; y += t) {
    for (int x = 0; x + t <= a.cols; x += t) {
      const cv::Rect tile(x, y, t, t);
      if (cv::countNonZero(mask(tile)) < t * t) continue;
      const Eigen::Vector2d c = geometry.VehicleFromPixel(Eigen::Vector2d(x + 0.5 * t - 0.5, y + 0.5 * t - 0.5));
      if (rig.DistanceToBody(c) > options.near_m) continue;
      const cv::Point2d shift = cv::phaseCorrelate(a(tile), b(tile), window);
      m.worst_tile_shift_px = std::max(m.worst_tile_shift_px, std::hypot(shift.x, shift.y));
      ++m.tiles;
    }
  }
  return m;
}

SurfaceHeightTruth::SurfaceHeightTruth(const Rig& rig, const BevStitcher& stitcher) : stitcher_(stitcher) {
  for (CameraId id : kAllCameras) {
    const RigCamera& cam = rig.camera(id);
    const int w = cam.lens.width, h = cam.lens.height;
    // The ray's z varies smoothly over the image: unproject every 4th pixel
    // and interpolate.
    const int step = 4;
    cv::Mat coarse(h / step + 2, w / step + 2, CV_32F, cv::Scalar(0));
    for (int v = 0; v < coarse.rows; ++v) {
      for (int u = 0; u < coarse.cols; ++u) {
        const auto ray = cam.lens.Unproject(Eigen::Vector2d(u * step, v * step));
        coarse.at<float>(v, u) = ray ? static_cast<float>((cam.vehicle_from_camera.linear() * ray->normalized()).z()) : 0.f;
      }
    }
    cv::Mat map_x(h, w, CV_32F), map_y(h, w, CV_32F);
    for (int v = 0; v < h; ++v) {
      for (int u = 0; u < w; ++u) {
        map_x.at<float>(v, u) = static_cast<float>(u) / step;
        map_y.at<float>(v, u) = static_cast<float>(v) / step;
      }
    }
    cv::remap(coarse, ray_z_[Index(id)], map_x, map_y, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
    camera_z_m_[Index(id)] = cam.vehicle_from_camera.translation().z();
  }
}

cv::Mat SurfaceHeightTruth::Heights(const std::array<cv::Mat, 4>& distance_m) const {
  const cv::Mat& dominant = stitcher_.dominant_camera();
  cv::Mat out(dominant.size(), CV_32F, cv::Scalar(std::numeric_limits<float>::quiet_NaN()));
  for (CameraId id : kAllCameras) {
    const cv::Mat& d = distance_m[Index(id)];
    if (d.empty() || d.size() != ray_z_[Index(id)].size()) continue;
    cv::Mat height = camera_z_m_[Index(id)] + d.mul(ray_z_[Index(id)]);
    height.setTo(std::numeric_limits<float>::quiet_NaN(), d <= 0);
    const cv::Mat on_bev = stitcher_.ProjectCamera(id, height, cv::INTER_NEAREST);
    on_bev.copyTo(out, (dominant == static_cast<int>(Index(id))) & stitcher_.coverage()[Index(id)]);
  }
  return out;
}

namespace {

Eigen::Matrix3d Planar3(const Eigen::Isometry3d& pose) {
  const Eigen::Isometry3d p = PlanarPart(pose);
  Eigen::Matrix3d m = Eigen::Matrix3d::Identity();
  m.block<2, 2>(0, 0) = p.linear().block<2, 2>(0, 0);
  m.block<2, 1>(0, 2) = p.translation().head<2>();
  return m;
}

cv::Matx23d ToAffine(const Eigen::Matrix3d& m) {
  return cv::Matx23d(m(0, 0), m(0, 1), m(0, 2), m(1, 0), m(1, 1), m(1, 2));
}

// `region` grown by margin_m, inside the BEV: what the under-vehicle view keeps of a frame.
cv::Rect GrownRegion(const BevGeometry& bev, const cv::Rect& region, double margin_m) {
  const int m = static_cast<int>(std::ceil(margin_m / bev.m_per_px));
  return cv::Rect(region.x - m, region.y - m, region.width + 2 * m, region.height + 2 * m) & cv::Rect(cv::Point(0, 0), bev.size());
}

std::array<cv::Point, 4> Corners(const cv::Rect& r) {
  return {r.tl(), r.br(), cv::Point(r.x, r.br().y), cv::Point(r.br().x, r.y)};
}

}  // namespace

SeenGround::SeenGround(const BevGeometry& bev, const cv::Rect& region, double margin_m,
                       const std::vector<Eigen::Isometry3d>& poses)
    : bev_(bev), region_(region), crop_(GrownRegion(bev, region, margin_m)) {
  if (poses.empty() || crop_.empty()) return;
  const Eigen::Matrix3d metres_from_px = bev_.VehicleFromPixelMatrix();
  Eigen::Vector2d lo(1e18, 1e18), hi(-1e18, -1e18);
  for (const Eigen::Isometry3d& pose : poses) {
    const Eigen::Matrix3d world_from_px = Planar3(pose) * metres_from_px;
    for (const cv::Point& c : Corners(crop_)) {
      const Eigen::Vector2d w = (world_from_px * Eigen::Vector3d(c.x, c.y, 1)).head<2>();
      lo = lo.cwiseMin(w);
      hi = hi.cwiseMax(w);
    }
  }
  const double cols = std::ceil((hi.x() - lo.x()) / bev.m_per_px) + 3, rows = std::ceil((hi.y() - lo.y()) / bev.m_per_px) + 3;
  if (cols * rows > 64e6) return;
  origin_m_ = lo - Eigen::Vector2d::Constant(bev.m_per_px);
  grid_ = cv::Mat(static_cast<int>(rows), static_cast<int>(cols), CV_8U, cv::Scalar(0));
}

Eigen::Matrix3d SeenGround::GridFromPixel(const Eigen::Isometry3d& world_from_vehicle) const {
  Eigen::Matrix3d grid_from_world = Eigen::Matrix3d::Identity() / bev_.m_per_px;
  grid_from_world(2, 2) = 1;
  grid_from_world(0, 2) = -origin_m_.x() / bev_.m_per_px;
  grid_from_world(1, 2) = -origin_m_.y() / bev_.m_per_px;
  return grid_from_world * Planar3(world_from_vehicle) * bev_.VehicleFromPixelMatrix();
}

double SeenGround::SeenFraction(const Eigen::Isometry3d& world_from_vehicle) const {
  if (grid_.empty()) return -1;
  Eigen::Matrix3d shift = Eigen::Matrix3d::Identity();
  shift(0, 2) = region_.x;
  shift(1, 2) = region_.y;
  cv::Mat seen;
  cv::warpAffine(grid_, seen, cv::Mat(ToAffine(GridFromPixel(world_from_vehicle) * shift)), region_.size(),
                 cv::INTER_NEAREST | cv::WARP_INVERSE_MAP, cv::BORDER_CONSTANT, cv::Scalar(0));
  return static_cast<double>(cv::countNonZero(seen)) / region_.area();
}

void SeenGround::Add(const Eigen::Isometry3d& world_from_vehicle, const cv::Mat& unknown) {
  if (grid_.empty()) return;
  const Eigen::Matrix3d grid_from_px = GridFromPixel(world_from_vehicle);
  // The crop's box in the grid.
  cv::Rect box;
  for (const cv::Point& c : Corners(crop_)) {
    const Eigen::Vector3d g = grid_from_px * Eigen::Vector3d(c.x, c.y, 1);
    const cv::Rect p(static_cast<int>(std::floor(g.x())), static_cast<int>(std::floor(g.y())), 2, 2);
    box = box.empty() ? p : (box | p);
  }
  box &= cv::Rect(cv::Point(0, 0), grid_.size());
  if (box.empty()) return;
  // Grid cell of the box -> crop pixel.
  Eigen::Matrix3d from_box = Eigen::Matrix3d::Identity(), to_crop = Eigen::Matrix3d::Identity();
  from_box(0, 2) = box.x;
  from_box(1, 2) = box.y;
  to_crop(0, 2) = -crop_.x;
  to_crop(1, 2) = -crop_.y;
  const cv::Mat seen = unknown(crop_) == 0;
  cv::Mat warped;
  cv::warpAffine(seen, warped, cv::Mat(ToAffine(to_crop * grid_from_px.inverse() * from_box)), box.size(),
                 cv::INTER_NEAREST | cv::WARP_INVERSE_MAP, cv::BORDER_CONSTANT, cv::Scalar(0));
  cv::Mat target = grid_(box);
  cv::max(target, warped, target);
}

UnderbodyFrameMetrics EvaluateUnderbody(const cv::Mat& composite, const cv::Rect& region, const cv::Mat& observed,
                                        const TopView& ground, const TopView& objects, int max_shift_px) {
  UnderbodyFrameMetrics m;
  m.filled_fraction = static_cast<double>(cv::countNonZero(observed)) / region.area();
  const cv::Mat clean = observed & (objects.instance_id(region) == kGroundId);
  const int n = cv::countNonZero(clean);
  if (n > 0) {
    cv::Mat a, b, diff;
    composite(region).convertTo(a, CV_32FC3);
    ground.bgr(region).convertTo(b, CV_32FC3);
    cv::absdiff(a, b, diff);
    diff = diff.mul(diff);
    const cv::Scalar sum = cv::sum(diff.setTo(cv::Scalar::all(0), ~clean));
    const double mse = (sum[0] + sum[1] + sum[2]) / (3.0 * n);
    m.psnr_db = mse > 0 ? 10.0 * std::log10(255.0 * 255.0 / mse) : 99.0;
  }
  // Position: the composite's ground pixels as a masked template over the
  // truth around the region (the truth is whole there; only the template is
  // masked, so the mask itself cannot pull the peak to zero).
  const cv::Rect around = cv::Rect(region.x - max_shift_px, region.y - max_shift_px, region.width + 2 * max_shift_px,
                                   region.height + 2 * max_shift_px);
  if (m.filled_fraction >= 0.999 && n > region.area() / 4 && (around & cv::Rect(cv::Point(0, 0), ground.bgr.size())) == around) {
    cv::Mat templ, image, score;
    cv::cvtColor(composite(region), templ, cv::COLOR_BGR2GRAY);
    cv::cvtColor(ground.bgr(around), image, cv::COLOR_BGR2GRAY);
    templ.convertTo(templ, CV_32F);
    image.convertTo(image, CV_32F);
    cv::matchTemplate(image, templ, score, cv::TM_CCOEFF_NORMED, clean);
    cv::patchNaNs(score, -1);
    cv::Point peak;
    cv::minMaxLoc(score, nullptr, nullptr, nullptr, &peak);
    // Sub-pixel: a parabola through the peak and its neighbours on each axis.
    auto refine = [&](int i, int n_cells, auto at) {
      if (i <= 0 || i >= n_cells - 1) return static_cast<double>(i);
      const double l = at(i - 1), c = at(i), r = at(i + 1), d = l - 2 * c + r;
      return d < 0 ? i + 0.5 * (l - r) / d : static_cast<double>(i);
    };
    const double px = refine(peak.x, score.cols, [&](int x) { return score.at<float>(peak.y, x); });
    const double py = refine(peak.y, score.rows, [&](int y) { return score.at<float>(y, peak.x); });
    // The template sits at `max_shift_px` in `image` when truth and composite agree.
    m.shift = cv::Point2d(max_shift_px - px, max_shift_px - py);
    m.shift_px = std::hypot(m.shift.x, m.shift.y);
  }
  return m;
}

ObservedLighting::ObservedLighting(const BevGeometry& bev, const cv::Rect& region, double margin_m)
    : bev_(bev), region_(region), crop_(GrownRegion(bev, region, margin_m)) {}

void ObservedLighting::Add(double t_s, const Eigen::Isometry3d& world_from_vehicle, const cv::Mat& shadowed,
                           const cv::Mat& unshadowed) {
  cv::Mat a, b, factor;
  shadowed(crop_).convertTo(a, CV_32FC3);
  unshadowed(crop_).convertTo(b, CV_32FC3);
  cv::max(b, 1.0, b);  // no division by zero on black
  cv::divide(a, b, factor, 255.0);
  factor.convertTo(factor, CV_8UC3);  // saturates above 1 (no brightening kept)
  frames_.push_back(Frame{t_s, PlanarPart(world_from_vehicle), factor});
}

cv::Mat ObservedLighting::LitTruth(double t_s, const Eigen::Isometry3d& world_from_vehicle, const cv::Mat& unshadowed,
                                   const cv::Mat& observed, const cv::Mat& age_s) {
  cv::Mat lit = unshadowed.clone();
  if (frames_.empty()) return lit;
  const Eigen::Matrix3d metres_from_px = bev_.VehicleFromPixelMatrix();
  const Eigen::Matrix3d world_from_px = Planar3(world_from_vehicle) * metres_from_px;
  std::vector<char> used(frames_.size(), 0);
  std::vector<Eigen::Matrix3d> crop_from_px(frames_.size());
  for (size_t k = 0; k < frames_.size(); ++k) {
    Eigen::Matrix3d shift = Eigen::Matrix3d::Identity();
    shift(0, 2) = -crop_.x;
    shift(1, 2) = -crop_.y;
    crop_from_px[k] = shift * metres_from_px.inverse() * Planar3(frames_[k].world_from_vehicle).inverse() * world_from_px;
  }
  size_t hint = 0;
  for (int r = 0; r < region_.height; ++r) {
    const uint8_t* seen = observed.ptr<uint8_t>(r);
    const float* age = age_s.ptr<float>(r);
    cv::Vec3b* out = lit.ptr<cv::Vec3b>(region_.y + r) + region_.x;
    for (int c = 0; c < region_.width; ++c) {
      if (!seen[c] || age[c] < 0) continue;
      const double t0 = t_s - age[c];
      if (std::abs(frames_[hint].t_s - t0) > 1e-3) {
        hint = frames_.size();
        for (size_t k = 0; k < frames_.size(); ++k) {
          if (std::abs(frames_[k].t_s - t0) <= 1e-3) hint = k;
        }
        if (hint == frames_.size()) {
          hint = 0;
          continue;
        }
      }
      used[hint] = 1;
      const Eigen::Vector3d q = crop_from_px[hint] * Eigen::Vector3d(region_.x + c, region_.y + r, 1);
      const cv::Mat& f = frames_[hint].factor;
      const int x0 = static_cast<int>(std::floor(q.x())), y0 = static_cast<int>(std::floor(q.y()));
      if (x0 < 0 || y0 < 0 || x0 + 1 >= f.cols || y0 + 1 >= f.rows) continue;
      const double ax = q.x() - x0, ay = q.y() - y0;
      const cv::Vec3b* f0 = f.ptr<cv::Vec3b>(y0) + x0;
      const cv::Vec3b* f1 = f.ptr<cv::Vec3b>(y0 + 1) + x0;
      for (int ch = 0; ch < 3; ++ch) {
        const double top = f0[0][ch] + ax * (f0[1][ch] - f0[0][ch]), bottom = f1[0][ch] + ax * (f1[1][ch] - f1[0][ch]);
        out[c][ch] = cv::saturate_cast<uint8_t>(out[c][ch] * (top + ay * (bottom - top)) / 255.0);
      }
    }
  }
  // Keep what a pixel refers to and the newest (the next frame's history).
  std::vector<Frame> kept;
  for (size_t k = 0; k < frames_.size(); ++k) {
    if (used[k] || k + 1 == frames_.size()) kept.push_back(std::move(frames_[k]));
  }
  frames_ = std::move(kept);
  return lit;
}

std::array<CornerTruth, 4> EvaluateCornerTruth(const World& world, double t, const Eigen::Isometry3d& world_from_vehicle,
                                               const BevGeometry& bev, const NearObstacleDetector& detector,
                                               const BevRig& body) {
  const Eigen::Isometry3d vehicle_from_world = PlanarPart(world_from_vehicle).inverse();
  // Each tall object's footprint, labelled by its index + 1, and its shape.
  cv::Mat tall(bev.size(), CV_16U, cv::Scalar(0));
  std::vector<TruthShape> shapes(world.objects.size(), TruthShape::kCompact);
  for (size_t i = 0; i < world.objects.size() && i < 65535; ++i) {
    double height = 0;
    const std::vector<Eigen::Vector2d> hull = world.FootprintAt(i, t, &height, kNearObstacleMinHeightM);
    if (height <= kNearObstacleMinHeightM || hull.size() < 3) continue;
    std::vector<cv::Point> poly;
    std::vector<cv::Point2f> metres;
    for (const Eigen::Vector2d& w : hull) {
      const Eigen::Vector3d g = vehicle_from_world * Eigen::Vector3d(w.x(), w.y(), 0.0);
      const Eigen::Vector2d p = bev.PixelFromVehicle(g.head<2>());
      poly.emplace_back(cvRound(p.x()), cvRound(p.y()));
      metres.emplace_back(static_cast<float>(g.x()), static_cast<float>(g.y()));
    }
    cv::fillConvexPoly(tall, poly, cv::Scalar(static_cast<double>(i + 1)));
    // The footprint's longer side and its angle to the vehicle's x axis.
    const cv::RotatedRect box = cv::minAreaRect(metres);
    cv::Point2f corners[4];
    box.points(corners);
    const cv::Point2f a = corners[1] - corners[0], b = corners[2] - corners[1];
    const cv::Point2f longer = std::hypot(a.x, a.y) >= std::hypot(b.x, b.y) ? a : b;
    if (std::hypot(longer.x, longer.y) < kLongObjectM) continue;
    const double off_x = std::atan2(std::abs(longer.y), std::abs(longer.x)) * 180 / M_PI;  // 0: along x
    if (off_x <= kLongObjectDeg) shapes[i] = TruthShape::kAlongSide;
    else if (off_x >= 90 - kLongObjectDeg) shapes[i] = TruthShape::kAcross;
  }
  // The footprints are drawn on the (finer) BEV grid; a footprint pixel belongs
  // to a corner when its point falls in the detector's region on its own grid.
  constexpr double kInf = std::numeric_limits<double>::infinity();
  std::array<CornerTruth, 4> out;
  std::array<int, 4> label_of = {0, 0, 0, 0};  // per corner, the object holding the closest point
  // Per label and corner, a long object's smallest offset out from the side
  // (along the side) or the bumper (across) inside the region.
  std::vector<std::array<double, 4>> edge_of(shapes.size() + 1, {kInf, kInf, kInf, kInf});
  const BevGeometry& grid = detector.geometry();
  for (int y = 0; y < tall.rows; ++y) {
    for (int x = 0; x < tall.cols; ++x) {
      const int label = tall.at<uint16_t>(y, x);
      if (!label) continue;
      const TruthShape shape = shapes[label - 1];
      const Eigen::Vector2d g = bev.VehicleFromPixel(Eigen::Vector2d(x, y));
      const Eigen::Vector2d p = grid.PixelFromVehicle(g);
      const cv::Point cell(cvRound(p.x()), cvRound(p.y()));
      for (Corner c : kAllCorners) {
        const cv::Rect& rect = detector.region(c);
        if (rect.empty() || !rect.contains(cell) || !detector.region_mask(c).at<uint8_t>(cell - rect.tl())) continue;
        CornerTruth& truth = out[static_cast<int>(c)];
        const double d = body.DistanceToBody(g);
        if (!truth.present || d < truth.distance_m) {
          truth.distance_m = d;
          truth.closest_m = g;
          truth.shape = shape;
          label_of[static_cast<int>(c)] = label;
        }
        truth.present = true;
        if (shape != TruthShape::kCompact) {
          const double e = shape == TruthShape::kAlongSide ? LateralOffset(body, c, g) : LongitudinalOffset(body, c, g);
          double& edge = edge_of[label][static_cast<int>(c)];
          edge = std::min(edge, e);
        }
      }
    }
  }
  for (Corner c : kAllCorners) {
    CornerTruth& truth = out[static_cast<int>(c)];
    if (truth.present && truth.shape != TruthShape::kCompact) {
      truth.edge_m = edge_of[label_of[static_cast<int>(c)]][static_cast<int>(c)];
    }
  }
  return out;
}

}  // namespace avm::sim
