#include "core/pad/pad_aligner.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <vector>

#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

namespace avm {
namespace {

constexpr double kMinCorrelation = 0.6;

// The design as a grey template at `m_per_px`: light field 1, border and marks 0,
// pad +x along template columns; origin-centred at `centre` px. Drawn at 8x
// and area-averaged, so each pixel holds its exact coverage (OpenCV's
// anti-aliased fill is up to half a pixel off on some edges, which biased the
// fitted centre by 0.3 px along the pad).
cv::Mat Template(const PadDesign& d, double m_per_px, cv::Point2d* centre) {
  const double w_m = d.light_length_m + 2 * d.border_m, h_m = d.light_width_m + 2 * d.border_m;
  const int w = static_cast<int>(std::ceil(w_m / m_per_px)) + 1, h = static_cast<int>(std::ceil(h_m / m_per_px)) + 1;
  *centre = cv::Point2d((w - 1) / 2.0, (h - 1) / 2.0);
  constexpr int kUp = 8, kShift = 4;
  cv::Mat fine(h * kUp, w * kUp, CV_8U, cv::Scalar(0));
  // Template px (pixel centres at integers) -> fine px: pixel i covers fine [8i, 8i + 8).
  auto px = [&](double x_m, double y_m) {
    return cv::Point(static_cast<int>(std::lround(((centre->x + x_m / m_per_px + 0.5) * kUp - 0.5) * (1 << kShift))),
                     static_cast<int>(std::lround(((centre->y + y_m / m_per_px + 0.5) * kUp - 0.5) * (1 << kShift))));
  };
  const double hx = d.light_length_m / 2, hy = d.light_width_m / 2;
  const std::vector<cv::Point> field = {px(-hx, -hy), px(hx, -hy), px(hx, hy), px(-hx, hy)};
  cv::fillConvexPoly(fine, field, cv::Scalar(255), cv::LINE_8, kShift);
  const int ring_r = static_cast<int>(std::lround(0.135 / m_per_px * kUp * (1 << kShift)));
  cv::circle(fine, px(0, 0), ring_r, cv::Scalar(0), std::max(1, static_cast<int>(std::lround(0.03 / m_per_px * kUp))), cv::LINE_8,
             kShift);
  const std::vector<cv::Point> arrow = {px(d.arrow_from_centre_m - 0.035, -0.06), px(d.arrow_from_centre_m + 0.035, 0.0),
                                        px(d.arrow_from_centre_m - 0.035, 0.06)};
  cv::fillConvexPoly(fine, arrow, cv::Scalar(0), cv::LINE_8, kShift);
  cv::Mat t;
  cv::resize(fine, t, cv::Size(w, h), 0, 0, cv::INTER_AREA);
  t.convertTo(t, CV_32F, 1.0 / 255);
  return t;
}

}  // namespace

void PadOptions::Check() const {
  if (!(design.light_length_m > 0 && design.light_width_m > 0 && design.border_m > 0)) {
    throw std::invalid_argument("pad.design: sizes must be > 0");
  }
  if (!(search_half_m > 0)) throw std::invalid_argument("pad.search_half_m must be > 0");
  if (!(size_tolerance > 0 && size_tolerance < 1)) throw std::invalid_argument("pad.size_tolerance must be in (0, 1)");
  if (!(candidate_fill > 0 && candidate_fill <= 1)) throw std::invalid_argument("pad.candidate_fill must be in (0, 1]");
  if (!(bridge_m >= 0 && bridge_m < 1)) throw std::invalid_argument("pad.bridge_m must be in [0, 1) m");
  if (idle_search_every < 1) throw std::invalid_argument("pad.idle_search_every must be >= 1");
  if (ecc_iterations < 1) throw std::invalid_argument("pad.ecc_iterations must be >= 1");
  if (!(track_half_m > 0)) throw std::invalid_argument("pad.track_half_m must be > 0");
  if (!(design.top_height_m >= 0 && design.top_height_m < 0.5)) {
    throw std::invalid_argument("pad.design.top_height_m must be in [0, 0.5) m");
  }
  if (!(design.arrow_from_centre_m > 0 && design.arrow_from_centre_m < design.light_length_m / 2)) {
    throw std::invalid_argument("pad.design.arrow_from_centre_m must be inside the light field");
  }
  if (!(tolerance_longitudinal_m > 0 && tolerance_lateral_m > 0 && tolerance_yaw_deg > 0)) {
    throw std::invalid_argument("pad tolerances must be > 0");
  }
}

PadAligner::PadAligner(const BevGeometry& bev, const Eigen::Vector2d& coil, const Eigen::Vector2d& car_centre,
                       const PadOptions& options)
    : bev_(bev), coil_(coil), car_centre_(car_centre), options_(options) {
  options_.Check();
  bev_.Check();
  const Eigen::Vector2d a = bev_.PixelFromVehicle(car_centre_ + Eigen::Vector2d(options_.search_half_m, options_.search_half_m));
  const Eigen::Vector2d b = bev_.PixelFromVehicle(car_centre_ - Eigen::Vector2d(options_.search_half_m, options_.search_half_m));
  const cv::Point lo(static_cast<int>(std::floor(std::min(a.x(), b.x()))), static_cast<int>(std::floor(std::min(a.y(), b.y()))));
  const cv::Point hi(static_cast<int>(std::ceil(std::max(a.x(), b.x()))), static_cast<int>(std::ceil(std::max(a.y(), b.y()))));
  search_ = cv::Rect(lo, hi) & cv::Rect(cv::Point(0, 0), bev_.size());
  template_ = Template(options_.design, bev_.m_per_px, &template_centre_);
}

std::string PadAligner::Guidance(double longitudinal_m, double lateral_m, bool aligned) {
  if (aligned) return "aligned";
  char text[96];
  std::snprintf(text, sizeof(text), "%.2f m %s, %.2f m %s", std::abs(longitudinal_m), longitudinal_m >= 0 ? "forward" : "back",
                std::abs(lateral_m), lateral_m >= 0 ? "left" : "right");
  return text;
}

void PadAligner::Offsets(PadResult& r) const {
  r.longitudinal_m = r.centre_m.x() - coil_.x();
  r.lateral_m = r.centre_m.y() - coil_.y();
  // The pad's axis against the car's, modulo a half turn (a coil is symmetric).
  double yaw = std::remainder(r.yaw_rad, M_PI);
  r.yaw_offset_rad = yaw;
  r.aligned = std::abs(r.longitudinal_m) <= options_.tolerance_longitudinal_m &&
              std::abs(r.lateral_m) <= options_.tolerance_lateral_m &&
              std::abs(yaw) <= options_.tolerance_yaw_deg * M_PI / 180.0;
  r.guidance = Guidance(r.longitudinal_m, r.lateral_m, r.aligned);
}

void PadAligner::UndoParallax(PadResult& r, const ObserverLookup& observer) const {
  // The top's ground projection lies on the observing camera's ray through
  // it: move it back along that ray to the top's height. Under the car the
  // pad is a collage of strips, each seen from a different place (up to a
  // frame's travel ahead of the camera), so the shift is averaged over the
  // light field rather than taken at the centre.
  const double h = options_.design.top_height_m;
  if (!(h > 0) || !observer || r.status == StageStatus::kUnavailable) return;
  const PadDesign& d = options_.design;
  const Eigen::Rotation2Dd rot(r.yaw_rad);
  Eigen::Vector2d sum = Eigen::Vector2d::Zero();
  int n = 0;
  for (int i = -2; i <= 2; ++i) {
    for (int j = -2; j <= 2; ++j) {
      const Eigen::Vector2d q = r.centre_m + rot * Eigen::Vector2d(0.2 * i * d.light_length_m, 0.2 * j * d.light_width_m);
      const auto c = observer(q);
      if (!c || !(c->z() > 2 * h)) continue;
      sum -= (q - c->head<2>()) * (h / c->z());
      ++n;
    }
  }
  if (n < 13) return;  // most of the field: the camera is known there
  r.parallax_m = sum / n;
  r.centre_m += r.parallax_m;
  Offsets(r);
}

PadResult PadAligner::Find(const cv::Mat& composite, const cv::Mat& unknown, const ObserverLookup& observer) {
  const auto start = std::chrono::steady_clock::now();
  if (composite.size() != bev_.size() || composite.type() != CV_8UC3) {
    throw std::invalid_argument("PadAligner::Find: composite of the wrong size or type");
  }
  if (!unknown.empty() && (unknown.size() != bev_.size() || unknown.type() != CV_8U)) {
    throw std::invalid_argument("PadAligner::Find: unknown mask of the wrong size or type");
  }
  PadResult r;
  if (last_px_) {
    const int half = static_cast<int>(std::lround(options_.track_half_m / bev_.m_per_px));
    const cv::Rect around = cv::Rect(cvRound(last_px_->x) - half, cvRound(last_px_->y) - half, 2 * half + 1, 2 * half + 1) & search_;
    r = Search(composite, unknown, around);
  }
  if (r.status == StageStatus::kUnavailable) {
    // No pad nearby: the whole window, but only every few frames (the car
    // cannot drive onto a pad unseen between two searches).
    if (last_px_ || idle_frames_ % options_.idle_search_every == 0) r = Search(composite, unknown, search_);
    else r.reason = "no pad in view";
    ++idle_frames_;
  }
  if (r.status == StageStatus::kUnavailable) {
    last_px_.reset();
  } else {
    idle_frames_ = 0;
    const Eigen::Vector2d p = bev_.PixelFromVehicle(r.centre_m);
    last_px_ = cv::Point2d(p.x(), p.y());
    UndoParallax(r, observer);
  }
  r.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  return r;
}

std::vector<std::pair<double, PadResult>> PadAligner::SearchAll(const cv::Mat& composite, const cv::Mat& unknown, const cv::Rect& window) const {
  cv::Mat grey;
  if (window.width < 8 || window.height < 8) return {};
  cv::cvtColor(composite(window), grey, cv::COLOR_BGR2GRAY);
  const double m = bev_.m_per_px;
  // Light patches brighter than their surroundings, about the pad's size.
  const int block = std::max(3, static_cast<int>(std::lround(0.9 / m)) | 1);
  cv::Mat light;
  cv::adaptiveThreshold(grey, light, 255, cv::ADAPTIVE_THRESH_MEAN_C, cv::THRESH_BINARY, block, -20);
  if (!unknown.empty()) light.setTo(0, unknown(window));
  const PadDesign& d = options_.design;
  const double want_l = d.light_length_m / m, want_w = d.light_width_m / m, tol = options_.size_tolerance;
  // Candidates: the patches of about the light field's size that fill most of
  // their rectangle, in the mask as it is and with narrow gaps closed
  // (PadOptions::bridge_m). A patch whole in both comes once: the same centre
  // and sides within a pixel (the areas within l + w px^2); it would only cost
  // a second fit.
  std::vector<cv::RotatedRect> candidates;
  auto take = [&](const cv::Mat& mask) {
    std::vector<std::vector<cv::Point>> contours;
    cv::findContours(mask, contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_SIMPLE);
    for (const auto& c : contours) {
      const cv::RotatedRect rect = cv::minAreaRect(c);
      const double l = std::max(rect.size.width, rect.size.height), w = std::min(rect.size.width, rect.size.height);
      if (std::abs(l - want_l) > tol * want_l || std::abs(w - want_w) > tol * want_w) continue;
      if (cv::contourArea(c) < options_.candidate_fill * l * w) continue;
      const bool known = std::any_of(candidates.begin(), candidates.end(), [&](const cv::RotatedRect& r) {
        return cv::norm(r.center - rect.center) < 1 && std::abs(r.size.area() - rect.size.area()) < l + w;
      });
      if (!known) candidates.push_back(rect);
    }
  };
  take(light);
  if (options_.bridge_m > 0) {
    const int bridge = std::max(3, static_cast<int>(std::lround(options_.bridge_m / m)) | 1);
    cv::morphologyEx(light, light, cv::MORPH_CLOSE, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(bridge, bridge)));
    if (!unknown.empty()) light.setTo(0, unknown(window));  // (not bridged into)
    take(light);
  }
  const cv::Mat& templ = template_;
  const cv::Point2d& tc = template_centre_;
  cv::Mat grey_f;
  grey.convertTo(grey_f, CV_32F, 1.0 / 255);
  // Per verified candidate: its best correlation and the template -> window px warp.
  std::vector<std::pair<double, cv::Matx23f>> found;
  for (const cv::RotatedRect& rect : candidates) {
    // The long axis from the rectangle; ECC refines the pose.
    cv::Point2f pts[4];
    rect.points(pts);
    cv::Point2f e0 = pts[1] - pts[0], e1 = pts[2] - pts[1];
    const cv::Point2f axis = cv::norm(e0) > cv::norm(e1) ? e0 : e1;
    const double base = std::atan2(axis.y, axis.x);
    // ECC on a patch around the candidate only.
    const int half = static_cast<int>(std::ceil(0.5 * std::hypot(templ.cols, templ.rows))) + 8;
    const cv::Rect patch = cv::Rect(cvRound(rect.center.x) - half, cvRound(rect.center.y) - half, 2 * half + 1, 2 * half + 1) &
                           cv::Rect(0, 0, grey_f.cols, grey_f.rows);
    const cv::Mat image = grey_f(patch);
    // One orientation, the other only when the first does not fit (the arrow
    // and the ring then disagree); the best fit over all candidates wins, and
    // the arrow test below picks the end.
    double candidate_cc = -1;
    cv::Matx23f candidate_warp;
    for (double theta : {base, base + M_PI}) {
      if (candidate_cc >= kMinCorrelation) break;
      const double ct = std::cos(theta), st = std::sin(theta);
      // Template px -> patch px.
      cv::Matx23f warp(static_cast<float>(ct), static_cast<float>(-st), 0, static_cast<float>(st), static_cast<float>(ct), 0);
      warp(0, 2) = static_cast<float>(rect.center.x - patch.x - (ct * tc.x - st * tc.y));
      warp(1, 2) = static_cast<float>(rect.center.y - patch.y - (st * tc.x + ct * tc.y));
      cv::Mat wm(warp);
      double cc = -1;
      try {
        cc = cv::findTransformECC(templ, image, wm, cv::MOTION_EUCLIDEAN,
                                  cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, options_.ecc_iterations, 1e-4), cv::noArray(), 3);
      } catch (const cv::Exception&) {
        continue;  // did not converge
      }
      if (cc > candidate_cc) {
        candidate_cc = cc;
        candidate_warp = cv::Matx23f(wm);
        candidate_warp(0, 2) += static_cast<float>(patch.x);
        candidate_warp(1, 2) += static_cast<float>(patch.y);
      }
    }
    if (candidate_cc >= kMinCorrelation) found.emplace_back(candidate_cc, candidate_warp);
  }
  // Fits within half the light field's width of a better one are that pad
  // again (from another of its patches: a piece and the closed whole); two
  // pads cannot lie that close.
  std::stable_sort(found.begin(), found.end(), [](const auto& a, const auto& b) { return a.first > b.first; });
  std::vector<std::pair<double, PadResult>> pads;
  std::vector<cv::Vec2f> kept;  // the kept fits' template centres [px of the window]
  for (const auto& [cc, warp] : found) {
    const cv::Vec2f c = warp * cv::Vec3f(static_cast<float>(tc.x), static_cast<float>(tc.y), 1.f);
    if (std::any_of(kept.begin(), kept.end(), [&](const cv::Vec2f& k) { return cv::norm(k - c) < 0.5 * want_w; })) continue;
    kept.push_back(c);
    pads.emplace_back(cc, Pose(grey_f, window, warp));
  }
  return pads;
}

PadResult PadAligner::Pose(const cv::Mat& grey_f, const cv::Rect& window, cv::Matx23f best_warp) const {
  const PadDesign& d = options_.design;
  const double m = bev_.m_per_px;
  const cv::Point2d& tc = template_centre_;
  PadResult r;
  // The arrow decides which end is +x: the darker of the arrow's patch and its
  // mirror image through the centre (more robust than the correlation when the
  // arrow is only a few pixels across).
  auto mean_at = [&](double sign) {
    double sum = 0;
    int n = 0;
    for (double ax = -0.025; ax <= 0.0251; ax += 0.0125) {
      for (double ay = -0.025; ay <= 0.0251; ay += 0.0125) {
        const double tx = tc.x + sign * (d.arrow_from_centre_m + ax) / m, ty = tc.y + ay / m;
        const double ix = best_warp(0, 0) * tx + best_warp(0, 1) * ty + best_warp(0, 2);
        const double iy = best_warp(1, 0) * tx + best_warp(1, 1) * ty + best_warp(1, 2);
        const int x = cvRound(ix), y = cvRound(iy);
        if (x < 0 || y < 0 || x >= grey_f.cols || y >= grey_f.rows) continue;
        sum += grey_f.at<float>(y, x);
        ++n;
      }
    }
    return n ? sum / n : 1.0;
  };
  if (mean_at(-1) < mean_at(+1)) {
    // Turn the fit half a turn about the template centre.
    const cv::Matx33f flip(-1, 0, static_cast<float>(2 * tc.x), 0, -1, static_cast<float>(2 * tc.y), 0, 0, 1);
    const cv::Matx33f w(best_warp(0, 0), best_warp(0, 1), best_warp(0, 2), best_warp(1, 0), best_warp(1, 1), best_warp(1, 2), 0, 0, 1);
    const cv::Matx33f f = w * flip;
    best_warp = cv::Matx23f(f(0, 0), f(0, 1), f(0, 2), f(1, 0), f(1, 1), f(1, 2));
  }
  // Template centre and +x direction -> BEV px -> vehicle frame.
  auto to_bev = [&](double x, double y) {
    return Eigen::Vector2d(best_warp(0, 0) * x + best_warp(0, 1) * y + best_warp(0, 2) + window.x,
                           best_warp(1, 0) * x + best_warp(1, 1) * y + best_warp(1, 2) + window.y);
  };
  const Eigen::Vector2d c_px = to_bev(tc.x, tc.y), x_px = to_bev(tc.x + 10.0, tc.y);
  r.centre_m = bev_.VehicleFromPixel(c_px);
  const Eigen::Vector2d ahead = bev_.VehicleFromPixel(x_px) - r.centre_m;
  r.yaw_rad = std::atan2(ahead.y(), ahead.x());
  Offsets(r);
  r.status = StageStatus::kOk;
  return r;
}

PadResult PadAligner::Search(const cv::Mat& composite, const cv::Mat& unknown, const cv::Rect& window) const {
  const auto pads = SearchAll(composite, unknown, window);
  if (pads.empty()) {
    PadResult r;
    r.reason = "no pad in view";
    return r;
  }
  return std::max_element(pads.begin(), pads.end(), [](const auto& a, const auto& b) { return a.first < b.first; })->second;
}

std::vector<PadResult> PadAligner::FindAll(const cv::Mat& bev_bgr, const cv::Mat& unknown, const cv::Rect& window) const {
  if (bev_bgr.size() != bev_.size() || bev_bgr.type() != CV_8UC3) throw std::invalid_argument("PadAligner::FindAll: BEV of the wrong size or type");
  std::vector<PadResult> out;
  for (auto& [cc, pad] : SearchAll(bev_bgr, unknown, window & cv::Rect(cv::Point(0, 0), bev_.size()))) out.push_back(std::move(pad));
  return out;
}

}  // namespace avm
