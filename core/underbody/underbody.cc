#include "core/underbody/underbody.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <stdexcept>

#include <opencv2/imgproc.hpp>

namespace avm {
namespace {

cv::Matx33d To33(const cv::Matx23d& m) {
  return cv::Matx33d(m(0, 0), m(0, 1), m(0, 2), m(1, 0), m(1, 1), m(1, 2), 0, 0, 1);
}

}  // namespace

void UnderbodyOptions::Check() const {
  if (!(margin_m > 0)) throw std::invalid_argument("underbody.margin_m must be > 0");
  if (max_sources < 2) throw std::invalid_argument("underbody.max_sources must be >= 2");
  if (!(ok_fill > 0 && ok_fill <= 1)) throw std::invalid_argument("underbody.ok_fill must be in (0, 1]");
}

UnderbodyView::UnderbodyView(const BevGeometry& bev, const cv::Mat& body_mask, const UnderbodyOptions& options)
    : bev_(bev), options_(options), body_(body_mask.clone()) {
  options_.Check();
  bev_.Check();
  if (body_.size() != bev_.size() || body_.type() != CV_8U) {
    throw std::invalid_argument("UnderbodyView: body mask must be CV_8U at the BEV size");
  }
  region_ = cv::boundingRect(body_);
  if (region_.empty()) throw std::invalid_argument("UnderbodyView: the body mask is empty");
  const int margin = static_cast<int>(std::ceil(options_.margin_m / bev_.m_per_px));
  crop_ = cv::Rect(region_.x - margin, region_.y - margin, region_.width + 2 * margin, region_.height + 2 * margin) &
          cv::Rect(0, 0, body_.cols, body_.rows);
  record_ = cv::Mat(region_.size(), CV_32S, cv::Scalar(-1));
}

void UnderbodyView::Reset() {
  sources_.clear();
  record_.setTo(-1);
  odometry_from_current_ = cv::Matx33d::eye();
}

int UnderbodyView::IndexOf(int serial) const {
  auto it = std::lower_bound(sources_.begin(), sources_.end(), serial,
                             [](const Source& s, int v) { return s.serial < v; });
  return it != sources_.end() && it->serial == serial ? static_cast<int>(it - sources_.begin()) : -1;
}

void UnderbodyView::KeepCrop(double t_s, const cv::Mat& bgr, const cv::Mat& unknown, const cv::Matx33d& odometry_from_frame) {
  Source s;
  s.serial = serial_++;
  s.t_s = t_s;
  s.odometry_from_frame = odometry_from_frame;
  s.bgr = bgr(crop_).clone();
  s.unknown = unknown(crop_).clone();
  s.offset = crop_.tl();
  sources_.push_back(std::move(s));
}

UnderbodyResult UnderbodyView::Update(double t_s, BevFrame& frame, const EgoMotionResult& motion) {
  const auto start = std::chrono::steady_clock::now();
  if (frame.bgr.size() != bev_.size() || frame.bgr.type() != CV_8UC3 || frame.unknown.size() != bev_.size() ||
      frame.unknown.type() != CV_8U) {
    throw std::invalid_argument("UnderbodyView::Update: BEV frame of the wrong size or type");
  }
  UnderbodyResult out;
  out.region = region_;
  out.composite = frame.bgr;
  out.composite(region_).setTo(cv::Scalar::all(0));
  out.observed = cv::Mat(region_.size(), CV_8U, cv::Scalar(0));
  out.age_s = cv::Mat(region_.size(), CV_32F, cv::Scalar(-1));
  auto finish = [&](StageStatus status, std::string reason) {
    out.status = status;
    out.reason = std::move(reason);
    out.sources = static_cast<int>(sources_.size());
    out.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    return out;
  };
  if (!have_previous_ || motion.status == StageStatus::kUnavailable) {
    const bool dropped = have_previous_ && !sources_.empty();
    Reset();
    KeepCrop(t_s, frame.bgr, frame.unknown, odometry_from_current_);
    have_previous_ = true;
    return finish(StageStatus::kUnavailable,
                  dropped ? "ego-motion unavailable: history dropped" : "first frame: no history yet");
  }
  const cv::Matx33d previous_from_current = To33(motion.previous_from_current);
  const int previous_serial = sources_.back().serial;
  odometry_from_current_ = sources_.back().odometry_from_frame * previous_from_current;

  // Per source: current BEV px -> that source's crop px.
  struct Link {
    const Source* source;
    cv::Matx33d crop_from_current;
  };
  // Every kept source (at most max_sources + 1), linked once per frame, found by
  // serial through a one-entry cache (neighbouring pixels share their source).
  std::vector<Link> links;
  links.reserve(sources_.size());
  for (const Source& src : sources_) {
    const cv::Matx33d shift(1, 0, -src.offset.x, 0, 1, -src.offset.y, 0, 0, 1);
    links.push_back(Link{&src, shift * src.odometry_from_frame.inv() * odometry_from_current_});
  }
  int cached_serial = -1;
  const Link* cached = nullptr;
  auto link = [&](int serial) -> const Link* {
    if (serial == cached_serial) return cached;
    const int i = IndexOf(serial);
    cached_serial = serial;
    cached = i >= 0 ? &links[static_cast<size_t>(i)] : nullptr;
    return cached;
  };

  // Samples ground point `p` (current BEV px) from source `serial`; false when
  // that frame did not see it.
  auto sample = [&](int serial, int u, int v, uint8_t* dst, double* seen_t) {
    const Link* l = link(serial);
    if (!l) return false;
    const Source& src = *l->source;
    const cv::Matx33d& m = l->crop_from_current;
    const double sx = m(0, 0) * u + m(0, 1) * v + m(0, 2), sy = m(1, 0) * u + m(1, 1) * v + m(1, 2);
    const int x0 = static_cast<int>(std::floor(sx)), y0 = static_cast<int>(std::floor(sy));
    if (x0 < 0 || y0 < 0 || x0 + 1 >= src.bgr.cols || y0 + 1 >= src.bgr.rows) return false;
    const uint8_t* k0 = src.unknown.ptr<uint8_t>(y0) + x0;
    const uint8_t* k1 = src.unknown.ptr<uint8_t>(y0 + 1) + x0;
    const double ax = sx - x0, ay = sy - y0;
    if (!(k0[0] | k0[1] | k1[0] | k1[1])) {
      const uint8_t* p0 = src.bgr.ptr<uint8_t>(y0) + 3 * x0;
      const uint8_t* p1 = src.bgr.ptr<uint8_t>(y0 + 1) + 3 * x0;
      for (int ch = 0; ch < 3; ++ch) {
        const double top = p0[ch] + ax * (p0[3 + ch] - p0[ch]);
        const double bottom = p1[ch] + ax * (p1[3 + ch] - p1[ch]);
        dst[ch] = static_cast<uint8_t>(top + ay * (bottom - top) + 0.5);
      }
    } else {
      // At the edge of what that frame saw (the footprint's border): the
      // closest of the four neighbours that was seen.
      int best = -1;
      double best_d = 1e9;
      for (int k = 0; k < 4; ++k) {
        const int dx = k & 1, dy = k >> 1;
        if ((dy ? k1 : k0)[dx]) continue;
        const double d = (ax - dx) * (ax - dx) + (ay - dy) * (ay - dy);
        if (d < best_d) best_d = d, best = k;
      }
      if (best < 0) return false;
      const uint8_t* p = src.bgr.ptr<uint8_t>(y0 + (best >> 1)) + 3 * (x0 + (best & 1));
      dst[0] = p[0];
      dst[1] = p[1];
      dst[2] = p[2];
    }
    *seen_t = src.t_obs.empty() ? src.t_s : src.t_obs.at<float>(y0, x0);
    return true;
  };

  next_record_.create(region_.size(), CV_32S);
  next_record_.setTo(-1);
  // Which kept sources this frame's pixels use, by position in sources_.
  std::vector<char> referenced(sources_.size(), 0);
  int in_play = 0;
  int filled = 0;
  const cv::Matx33d& pc = previous_from_current;
  for (int r = 0; r < region_.height; ++r) {
    const int v = region_.y + r;
    for (int c = 0; c < region_.width; ++c) {
      const int u = region_.x + c;
      // Where this ground point was in the previous frame.
      const double qx = pc(0, 0) * u + pc(0, 1) * v + pc(0, 2);
      const double qy = pc(1, 0) * u + pc(1, 1) * v + pc(1, 2);
      const int qx0 = static_cast<int>(std::floor(qx)), qy0 = static_cast<int>(std::floor(qy));
      if (qx0 < 0 || qy0 < 0 || qx0 + 1 >= body_.cols || qy0 + 1 >= body_.rows) continue;
      // Which frame saw it last: beside the car, the last frame; under the car,
      // the record of the nearest previous pixel (almost always right), else of
      // its other neighbours (near the body's edge, or turning, the nearest
      // pixel's ground may have been seen in a different frame than this
      // point's), else the last frame (a point under the edge by less than a
      // pixel, creeping).
      const int nu = static_cast<int>(std::lround(qx)), nv = static_cast<int>(std::lround(qy));
      auto source_of = [&](int cu, int cv_) {
        return body_.at<uint8_t>(cv_, cu) ? record_.at<int32_t>(cv_ - region_.y, cu - region_.x) : previous_serial;
      };
      uint8_t* dst = out.composite.ptr<uint8_t>(v) + 3 * u;
      double seen = 0;
      int chosen = source_of(nu, nv);
      if (chosen < 0 || !sample(chosen, u, v, dst, &seen)) {
        const int tried = chosen;
        chosen = -1;
        int others[5] = {source_of(qx0, qy0), source_of(qx0 + 1, qy0), source_of(qx0, qy0 + 1), source_of(qx0 + 1, qy0 + 1),
                         previous_serial};
        for (int i = 0; i < 5 && chosen < 0; ++i) {
          if (others[i] < 0 || others[i] == tried) continue;
          bool repeat = false;
          for (int j = 0; j < i; ++j) repeat = repeat || others[j] == others[i];
          if (!repeat && sample(others[i], u, v, dst, &seen)) chosen = others[i];
        }
      }
      if (chosen >= 0) {
        // The last successful sample() looked `chosen` up: `cached` is its link.
        char& mark = referenced[static_cast<size_t>(cached - links.data())];
        if (!mark) mark = 1, ++in_play;
        next_record_.at<int32_t>(r, c) = chosen;
        out.observed.at<uint8_t>(r, c) = 255;
        out.age_s.at<float>(r, c) = static_cast<float>(t_s - seen);
        ++filled;
      }
    }
  }
  // Pixels no frame has seen stay black (the region was cleared above), never
  // stale colour.
  cv::swap(record_, next_record_);
  KeepCrop(t_s, frame.bgr, frame.unknown, odometry_from_current_);

  // Keep the frames still referenced, and the newest (the next frame's previous).
  if (in_play + 1 > options_.max_sources) {
    // Too many frames in play (a long creep): bake the composite into the newest
    // source, one extra resample for the pixels it takes over, ages kept.
    Source& newest = sources_.back();
    const cv::Rect in_crop(region_.x - newest.offset.x, region_.y - newest.offset.y, region_.width, region_.height);
    out.composite(region_).copyTo(newest.bgr(in_crop), out.observed);
    newest.unknown(in_crop).setTo(0, out.observed);
    newest.t_obs = cv::Mat(newest.bgr.size(), CV_32F, cv::Scalar(static_cast<float>(t_s)));
    cv::Mat seen_at = t_s - out.age_s;
    seen_at.copyTo(newest.t_obs(in_crop), out.observed);
    record_.setTo(newest.serial, out.observed);
    std::fill(referenced.begin(), referenced.end(), 0);
  }
  std::deque<Source> kept;
  for (size_t i = 0; i < sources_.size(); ++i) {
    if ((i < referenced.size() && referenced[i]) || i + 1 == sources_.size()) kept.push_back(std::move(sources_[i]));
  }
  sources_ = std::move(kept);

  out.filled_fraction = static_cast<double>(filled) / region_.area();
  if (out.filled_fraction >= options_.ok_fill) return finish(StageStatus::kOk, "");
  if (filled == 0) return finish(StageStatus::kUnavailable, "nothing under the car observed yet");
  char why[96];
  std::snprintf(why, sizeof(why), "%.1f %% of the ground under the car observed", 100.0 * out.filled_fraction);
  return finish(StageStatus::kDegraded, why);
}

}  // namespace avm
