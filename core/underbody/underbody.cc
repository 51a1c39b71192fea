#include "core/underbody/underbody.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <stdexcept>

#include <opencv2/imgproc.hpp>

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#endif

#include "core/birdseye/bilinear_taps.h"
#include "core/pipeline/same_bytes.h"

namespace avm {
namespace {

// floor() without a library call (baseline x86-64 has no rounding instruction).
inline int FloorInt(double x) {
  const int i = static_cast<int>(x);
  return i - (i > x);
}

// out[k] = the CV_32S `image` at the nearest pixel to ((x + k dx) / 2^16,
// (y + k dy) / 2^16), ties up; `outside` where that pixel is off the image;
// k < n. `out` has room for 7 more entries (junk). Coordinates within 2^14 px.
void NearestAlongLineScalar(const cv::Mat& image, int64_t x, int64_t y, int64_t dx, int64_t dy, int n, int32_t outside,
                            int32_t* out) {
  for (int k = 0; k < n; ++k, x += dx, y += dy) {
    const int64_t u = (x + 32768) >> 16, v = (y + 32768) >> 16;
    out[k] = u >= 0 && v >= 0 && u < image.cols && v < image.rows ? image.ptr<int32_t>(static_cast<int>(v))[u] : outside;
  }
}

#if defined(__x86_64__) || defined(__i386__)
__attribute__((target("avx2"))) void NearestAlongLineAvx2(const cv::Mat& image, int32_t x, int32_t y, int32_t dx,
                                                          int32_t dy, int n, int32_t outside, int32_t* out) {
  const __m256i lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
  __m256i vx = _mm256_add_epi32(_mm256_set1_epi32(x), _mm256_mullo_epi32(lane, _mm256_set1_epi32(dx)));
  __m256i vy = _mm256_add_epi32(_mm256_set1_epi32(y), _mm256_mullo_epi32(lane, _mm256_set1_epi32(dy)));
  const __m256i dx8 = _mm256_set1_epi32(8 * dx), dy8 = _mm256_set1_epi32(8 * dy), half = _mm256_set1_epi32(32768);
  const __m256i cols = _mm256_set1_epi32(image.cols), rows = _mm256_set1_epi32(image.rows);
  const __m256i stride = _mm256_set1_epi32(static_cast<int32_t>(image.step1())), none = _mm256_set1_epi32(-1);
  const __m256i fallback = _mm256_set1_epi32(outside);
  const auto* base = reinterpret_cast<const int*>(image.data);
  for (int k = 0; k < n; k += 8) {
    const __m256i u = _mm256_srai_epi32(_mm256_add_epi32(vx, half), 16);
    const __m256i v = _mm256_srai_epi32(_mm256_add_epi32(vy, half), 16);
    const __m256i inside = _mm256_and_si256(_mm256_and_si256(_mm256_cmpgt_epi32(u, none), _mm256_cmpgt_epi32(cols, u)),
                                            _mm256_and_si256(_mm256_cmpgt_epi32(v, none), _mm256_cmpgt_epi32(rows, v)));
    const __m256i index = _mm256_add_epi32(_mm256_mullo_epi32(v, stride), u);
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(out + k), _mm256_mask_i32gather_epi32(fallback, base, index, inside, 4));
    vx = _mm256_add_epi32(vx, dx8);
    vy = _mm256_add_epi32(vy, dy8);
  }
}
#endif

void NearestAlongLine(const cv::Mat& image, int64_t x, int64_t y, int64_t dx, int64_t dy, int n, int32_t outside,
                      int32_t* out) {
#if defined(__x86_64__) || defined(__i386__)
  if (BilinearTaps::UsesVectorPath()) {
    return NearestAlongLineAvx2(image, static_cast<int32_t>(x), static_cast<int32_t>(y), static_cast<int32_t>(dx),
                                static_cast<int32_t>(dy), n, outside, out);
  }
#endif
  NearestAlongLineScalar(image, x, y, dx, dy, n, outside, out);
}

// Of the four neighbours of a point whose top-left neighbour's unknown flag is
// at k0 (row step `step`), at fractions (ax, ay) from it, the closest that was
// seen (k = dx + 2 dy; ties to the first); -1 when none was.
int ClosestSeenNeighbour(const uint8_t* k0, size_t step, double ax, double ay) {
  int best = -1;
  double best_d = 1e9;
  for (int k = 0; k < 4; ++k) {
    const int dx = k & 1, dy = k >> 1;
    if (k0[dy * step + dx]) continue;
    const double d = (ax - dx) * (ax - dx) + (ay - dy) * (ay - dy);
    if (d < best_d) best_d = d, best = k;
  }
  return best;
}

// Sum of the unknown mask over columns x0..x1, rows y0..y1 (inclusive), from
// its integral image.
inline int64_t UnknownIn(const cv::Mat& sum, int x0, int y0, int x1, int y1) {
  const int32_t* top = sum.ptr<int32_t>(y0);
  const int32_t* bottom = sum.ptr<int32_t>(y1 + 1);
  return int64_t{bottom[x1 + 1]} - bottom[x0] - top[x1 + 1] + top[x0];
}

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
  body_region_ = body_(region_).clone();
  outside_body_region_ = body_region_ == 0;
  body_fills_region_ = cv::countNonZero(outside_body_region_) == 0;
  tap_offset_.assign(static_cast<size_t>(region_.width) + BilinearTaps::kPad, 0);
  tap_weight_.assign(tap_offset_.size(), BilinearTaps::Weight(0, 0));
}

void UnderbodyView::Reset() {
  sources_.clear();
  record_.setTo(-1);
  odometry_from_current_ = cv::Matx33d::eye();
}

std::optional<cv::Matx33d> UnderbodyView::CurrentFromObservation(const cv::Point& px) const {
  if (!cv::Rect(cv::Point(0, 0), body_.size()).contains(px)) return std::nullopt;
  if (!body_.at<uint8_t>(px)) return cv::Matx33d::eye();
  const int serial = record_.at<int32_t>(px - region_.tl());
  const auto src = std::find_if(sources_.begin(), sources_.end(), [&](const Source& s) { return s.serial == serial; });
  if (serial < 0 || src == sources_.end()) return std::nullopt;
  const cv::Matx33d current_from_source = odometry_from_current_.inv() * src->odometry_from_frame;
  // A pixel baked into that frame lies under its footprint: not seen there.
  const cv::Vec3d q = current_from_source.inv() * cv::Vec3d(px.x, px.y, 1);
  const cv::Point qi(cvRound(q[0]), cvRound(q[1]));
  if (!cv::Rect(cv::Point(0, 0), body_.size()).contains(qi) || body_.at<uint8_t>(qi)) return std::nullopt;
  return current_from_source;
}

namespace {

constexpr const char* kStateFormat = "avmbench-underbody-1";

cv::Mat ReadMat(const cv::FileStorage& fs, const std::string& path, const char* key, cv::Size size, int type) {
  cv::Mat m;
  fs[key] >> m;
  if (m.size() != size || m.type() != type) {
    throw std::runtime_error(path + ": key " + key + ": missing, or not " + std::to_string(size.width) + "x" +
                             std::to_string(size.height) + " of the expected type (a state of another BEV?)");
  }
  return m;
}

}  // namespace

void UnderbodyView::Save(const std::string& path, const UnderbodyResult& last, const BevFrame& last_frame) const {
  if (last.composite.size() != bev_.size() || last.observed.size() != region_.size() || last.age_s.size() != region_.size() ||
      last_frame.bgr.size() != bev_.size() || last_frame.unknown.size() != bev_.size()) {
    throw std::invalid_argument("UnderbodyView::Save: result or frame of the wrong size");
  }
  cv::FileStorage fs(path, cv::FileStorage::WRITE | cv::FileStorage::BASE64);
  if (!fs.isOpened()) throw std::runtime_error(path + ": cannot write the under-vehicle state");
  fs << "format" << kStateFormat;
  fs << "m_per_px" << bev_.m_per_px << "x_min_m" << bev_.x_min_m << "x_max_m" << bev_.x_max_m << "y_min_m" << bev_.y_min_m
     << "y_max_m" << bev_.y_max_m;
  fs << "region" << region_ << "crop" << crop_;
  fs << "composite" << last.composite(region_) << "observed" << last.observed << "age_s" << last.age_s;
  fs << "ring_bgr" << last_frame.bgr(crop_) << "ring_unknown" << last_frame.unknown(crop_);
}

void UnderbodyView::Restore(const std::string& path) {
  if (have_previous_) throw std::logic_error("UnderbodyView::Restore: only before the first frame");
  if (!std::ifstream(path).good()) throw std::runtime_error(path + ": cannot read the under-vehicle state");
  cv::FileStorage fs;
  try {
    fs.open(path, cv::FileStorage::READ);
  } catch (const cv::Exception& e) {
    throw std::runtime_error(path + ": not a readable under-vehicle state: " + e.what());
  }
  if (!fs.isOpened()) throw std::runtime_error(path + ": cannot read the under-vehicle state");
  std::string format;
  fs["format"] >> format;
  if (format != kStateFormat) throw std::runtime_error(path + ": key format: '" + format + "', expected '" + kStateFormat + "'");
  for (const auto& [key, want] : {std::pair<const char*, double>{"m_per_px", bev_.m_per_px}, {"x_min_m", bev_.x_min_m},
                                  {"x_max_m", bev_.x_max_m}, {"y_min_m", bev_.y_min_m}, {"y_max_m", bev_.y_max_m}}) {
    double v = std::numeric_limits<double>::quiet_NaN();
    fs[key] >> v;
    if (!(std::abs(v - want) < 1e-9)) {
      throw std::runtime_error(path + ": key " + key + ": " + std::to_string(v) + ", this BEV has " + std::to_string(want));
    }
  }
  cv::Rect region, crop;
  fs["region"] >> region;
  fs["crop"] >> crop;
  if (region != region_ || crop != crop_) throw std::runtime_error(path + ": key region/crop: saved for another footprint or margin");
  SavedState st;
  st.composite = ReadMat(fs, path, "composite", region_.size(), CV_8UC3);
  st.observed = ReadMat(fs, path, "observed", region_.size(), CV_8U);
  st.age_s = ReadMat(fs, path, "age_s", region_.size(), CV_32F);
  st.ring_bgr = ReadMat(fs, path, "ring_bgr", crop_.size(), CV_8UC3);
  st.ring_unknown = ReadMat(fs, path, "ring_unknown", crop_.size(), CV_8U);
  if (!cv::checkRange(st.age_s, true, nullptr, -1.0, 1e9)) throw std::runtime_error(path + ": key age_s: not finite");
  restored_ = std::move(st);
}

bool UnderbodyView::ReuseRestored(double t_s, const BevFrame& frame, UnderbodyResult& out, std::string* why_not) {
  const SavedState st = std::move(*restored_);
  restored_.reset();
  if (cv::countNonZero(st.observed) == 0) {
    *why_not = "the saved state shows nothing under the car";
    return false;
  }
  // The ground around the car, known in both, off the footprint: at no shift
  // the saved view must match the new one closely, and better than at any
  // shift up to 2 px.
  cv::Mat saved_grey, grey, body_crop = body_(crop_), known;
  cv::cvtColor(st.ring_bgr, saved_grey, cv::COLOR_BGR2GRAY);
  cv::Mat padded;
  constexpr int kShift = 2;
  cv::copyMakeBorder(frame.bgr(crop_), padded, kShift, kShift, kShift, kShift, cv::BORDER_REPLICATE);
  cv::cvtColor(padded, grey, cv::COLOR_BGR2GRAY);
  known = (st.ring_unknown == 0) & (frame.unknown(crop_) == 0) & (body_crop == 0);
  if (cv::countNonZero(known) < crop_.area() / 4) {
    *why_not = "too little ground around the car seen to tell whether it moved";
    return false;
  }
  cv::Mat templ, image, score;
  saved_grey.convertTo(templ, CV_32F);
  grey.convertTo(image, CV_32F);
  cv::matchTemplate(image, templ, score, cv::TM_CCOEFF_NORMED, known);
  cv::patchNaNs(score, -1);
  double best = 0;
  cv::Point at;
  cv::minMaxLoc(score, nullptr, &best, nullptr, &at);
  const double still = score.at<float>(kShift, kShift);
  // Strict: the ego car's own shadow and body edges around the footprint move
  // with the car and correlate wherever it stands (0.92 after moving 0.3 m on
  // a brick test floor; 0.999 in place, with sensor noise). A changed light
  // refuses too, which is the safe side.
  if (at != cv::Point(kShift, kShift) || still < 0.97) {
    char text[128];
    std::snprintf(text, sizeof(text), "the car moved since it was saved (ground around it matches %.2f in place, %.2f %d,%d px away)",
                  still, best, at.x - kShift, at.y - kShift);
    *why_not = text;
    return false;
  }
  // The first frame's kept crop takes the saved view under the car, with its ages.
  BakeInto(sources_.back(), t_s, st.composite, st.observed, st.age_s);
  st.composite.copyTo(out.composite(region_), st.observed);
  st.observed.copyTo(out.observed);
  st.age_s.copyTo(out.age_s, st.observed);
  out.filled_fraction = static_cast<double>(cv::countNonZero(st.observed)) / region_.area();
  return true;
}

void UnderbodyView::BakeInto(Source& src, double t_s, const cv::Mat& region_bgr, const cv::Mat& observed, const cv::Mat& age_s) {
  const cv::Rect in_crop(region_.x - src.offset.x, region_.y - src.offset.y, region_.width, region_.height);
  region_bgr.copyTo(src.bgr(in_crop), observed);
  src.unknown = src.unknown.clone();  // it may be shared with other sources
  src.unknown(in_crop).setTo(0, observed);
  cv::integral(src.unknown, src.unknown_sum, CV_32S);
  src.t_obs = cv::Mat(src.bgr.size(), CV_32F, cv::Scalar(static_cast<float>(t_s)));
  const cv::Mat seen_at = t_s - age_s;
  seen_at.copyTo(src.t_obs(in_crop), observed);
  record_.setTo(src.serial, observed);
}

void UnderbodyView::KeepCrop(double t_s, const cv::Mat& bgr, const cv::Mat& unknown, const cv::Matx33d& odometry_from_frame) {
  Source s;
  s.serial = serial_++;
  s.t_s = t_s;
  s.odometry_from_frame = odometry_from_frame;
  // One spare row under the crop: the taps read 8 bytes of a pixel's row and
  // the next, up to 2 bytes past the crop's last (bytes the sum never uses;
  // zeroed so that nothing reads uninitialised memory).
  cv::Mat padded(crop_.height + 1, crop_.width, CV_8UC3);
  padded.row(crop_.height).setTo(cv::Scalar::all(0));
  s.bgr = padded.rowRange(0, crop_.height);
  bgr(crop_).copyTo(s.bgr);
  // The unknown mask is the same in nearly every frame (the footprint and the
  // lenses' reach): shared with the last source when it is.
  const cv::Mat crop_unknown = unknown(crop_);
  const cv::Mat& last = sources_.empty() ? cv::Mat() : sources_.back().unknown;
  if (SameBytes(last, crop_unknown)) {
    s.unknown = sources_.back().unknown;
    s.unknown_sum = sources_.back().unknown_sum;
  } else {
    s.unknown = crop_unknown.clone();
    cv::integral(s.unknown, s.unknown_sum, CV_32S);
  }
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
  // Written pixel by pixel below: nothing to clear first.
  out.observed.create(region_.size(), CV_8U);
  out.age_s.create(region_.size(), CV_32F);
  auto finish = [&](StageStatus status, std::string reason) {
    out.status = status;
    out.reason = std::move(reason);
    out.sources = static_cast<int>(sources_.size());
    out.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    return out;
  };
  if (!have_previous_ || motion.status == StageStatus::kUnavailable) {
    out.composite(region_).setTo(cv::Scalar::all(0));
    out.observed.setTo(0);
    out.age_s.setTo(-1);
    const bool dropped = have_previous_ && !sources_.empty();
    Reset();
    KeepCrop(t_s, frame.bgr, frame.unknown, odometry_from_current_);
    const bool first = !have_previous_;
    have_previous_ = true;
    if (first && restored_) {
      std::string why_not;
      if (ReuseRestored(t_s, frame, out, &why_not)) {
        return finish(out.filled_fraction >= options_.ok_fill ? StageStatus::kOk : StageStatus::kDegraded,
                      "history restored from the last drive");
      }
      return finish(StageStatus::kUnavailable, "first frame: no history yet (saved state not used: " + why_not + ")");
    }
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
  // Every kept source (at most max_sources + 1), linked once per frame.
  std::vector<Link> links;
  links.reserve(sources_.size());
  for (const Source& src : sources_) {
    const cv::Matx33d shift(1, 0, -src.offset.x, 0, 1, -src.offset.y, 0, 0, 1);
    links.push_back(Link{&src, shift * src.odometry_from_frame.inv() * odometry_from_current_});
  }
  // By serial from the oldest kept source (serials only grow).
  const int first_serial = sources_.front().serial;
  std::vector<const Link*> by_serial(static_cast<size_t>(sources_.back().serial - first_serial + 1), nullptr);
  for (const Link& l : links) by_serial[static_cast<size_t>(l.source->serial - first_serial)] = &l;
  auto link = [&](int serial) -> const Link* {
    return serial >= first_serial && serial - first_serial < static_cast<int>(by_serial.size())
               ? by_serial[static_cast<size_t>(serial - first_serial)]
               : nullptr;
  };

  // Samples ground point `p` (current BEV px) from source `serial`; false when
  // that frame did not see it.
  auto sample = [&](int serial, int u, int v, uint8_t* dst, double* seen_t) {
    const Link* l = link(serial);
    if (!l) return false;
    const Source& src = *l->source;
    const cv::Matx33d& m = l->crop_from_current;
    const double sx = m(0, 0) * u + m(0, 1) * v + m(0, 2), sy = m(1, 0) * u + m(1, 1) * v + m(1, 2);
    const int x0 = FloorInt(sx), y0 = FloorInt(sy);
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
      const int best = ClosestSeenNeighbour(k0, src.unknown.step[0], ax, ay);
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
  // Which kept sources this frame's pixels use, by position in sources_.
  std::vector<char> referenced(sources_.size(), 0);
  int in_play = 0;
  auto mark_referenced = [&](const Link* l) {
    char& mark = referenced[static_cast<size_t>(l - links.data())];
    if (!mark) mark = 1, ++in_play;
  };
  int filled = 0;
  const cv::Matx33d& pc = previous_from_current;
  // The general path for one pixel: the source of the nearest previous pixel,
  // else of its other neighbours, else the last frame. Which frame saw it
  // last: beside the car, the last frame; under the car, the record of the
  // nearest previous pixel (almost always right), else of its other neighbours
  // (near the body's edge, or turning, the nearest pixel's ground may have been
  // seen in a different frame than this point's), else the last frame (a point
  // under the edge by less than a pixel, creeping). Returns the source used, -1
  // for none.
  auto source_of = [&](int cu, int cv_) {
    return body_.at<uint8_t>(cv_, cu) ? record_.at<int32_t>(cv_ - region_.y, cu - region_.x) : previous_serial;
  };
  // (qx0, qy0): the top-left neighbour of the pixel's previous position.
  auto general_pixel = [&](int u, int v, int qx0, int qy0, int first_choice, uint8_t* dst, double* seen) {
    if (qx0 < 0 || qy0 < 0 || qx0 + 1 >= body_.cols || qy0 + 1 >= body_.rows) return -1;  // off the BEV
    if (first_choice >= 0 && sample(first_choice, u, v, dst, seen)) return first_choice;
    const int others[5] = {source_of(qx0, qy0), source_of(qx0 + 1, qy0), source_of(qx0, qy0 + 1),
                           source_of(qx0 + 1, qy0 + 1), previous_serial};
    for (int i = 0; i < 5; ++i) {
      if (others[i] < 0 || others[i] == first_choice) continue;
      bool repeat = false;
      for (int j = 0; j < i; ++j) repeat = repeat || others[j] == others[i];
      if (!repeat && sample(others[i], u, v, dst, seen)) return others[i];
    }
    return -1;
  };
  // Each pixel's first choice, the source of its nearest previous pixel: the
  // record warped through the motion (beside the car and off the record, the
  // last frame).
  if (!body_fills_region_) record_.setTo(previous_serial, outside_body_region_);
  const cv::Matx23d first_from_region(pc(0, 0), pc(0, 1), pc(0, 0) * region_.x + pc(0, 1) * region_.y + pc(0, 2) - region_.x,
                                      pc(1, 0), pc(1, 1), pc(1, 0) * region_.x + pc(1, 1) * region_.y + pc(1, 2) - region_.y);
  // Each pixel's previous position in region px, in 16.16 fixed point along
  // each row (row starts exact): its nearest pixel gives the first choice, its
  // top-left neighbour the general path's neighbours and the never-observed test.
  const int64_t first_dx = std::llround(first_from_region(0, 0) * 65536.0);
  const int64_t first_dy = std::llround(first_from_region(1, 0) * 65536.0);
  first_row_.resize(static_cast<size_t>(region_.width) + 8);
  // Pixels nothing can fill: their four previous neighbours are under the car
  // and never observed. (The last frame cannot have seen them either: every
  // frame's BEV is unknown on the footprint.) `never_` marks the pixels of the
  // record whose 2 x 2 block from there is all never observed (the rest of the
  // region holds the last frame); it is made when first needed (not while
  // driving on observed ground).
  bool have_never = false;
  auto make_never = [&]() {
    if (have_never) return;
    have_never = true;
    cv::compare(record_, -1, never_, cv::CMP_EQ);
    cv::erode(never_, never_, cv::Mat::ones(2, 2, CV_8U), cv::Point(0, 0), 1, cv::BORDER_CONSTANT, cv::Scalar(0));
  };
  // Row by row, runs of one first-choice source, sampled with incremental
  // fixed-point coordinates; a pixel whose four neighbours that source did not
  // all see takes the general path.
  std::vector<int> failed;  // columns of a run that take the general path
  failed.reserve(static_cast<size_t>(region_.width));
  for (int r = 0; r < region_.height; ++r) {
    const int v = region_.y + r;
    const int u_begin = region_.x;
    int32_t* const first = first_row_.data();
    const int64_t row_x = std::llround((first_from_region(0, 1) * r + first_from_region(0, 2)) * 65536.0);
    const int64_t row_y = std::llround((first_from_region(1, 1) * r + first_from_region(1, 2)) * 65536.0);
    NearestAlongLine(record_, row_x, row_y, first_dx, first_dy, region_.width, previous_serial, first);
    auto previous_floor = [&](int c) {  // in region px
      return cv::Point(static_cast<int>((row_x + c * first_dx) >> 16), static_cast<int>((row_y + c * first_dy) >> 16));
    };
    uint8_t* dst_row = out.composite.ptr<uint8_t>(v) + 3 * u_begin;
    int32_t* record_row = next_record_.ptr<int32_t>(r);
    uint8_t* observed_row = out.observed.ptr<uint8_t>(r);
    float* age_row = out.age_s.ptr<float>(r);
    for (int c0 = 0; c0 < region_.width;) {
      const int serial = first[c0];
      int c1 = c0 + 1;
      while (c1 < region_.width && first[c1] == serial) ++c1;
      // The run's pixels its source saw all four neighbours of, in fixed point
      // (16 fractional bits, stepped along the row, rounded to the sampler's
      // 1/32 px); the others take the general path after the run.
      failed.clear();
      if (const Link* l = serial >= 0 ? link(serial) : nullptr) {
        const Source& src = *l->source;
        const cv::Matx33d& m = l->crop_from_current;
        const uint8_t* const bgr = src.bgr.data;
        const uint8_t* const unknown = src.unknown.data;
        const size_t bgr_step = src.bgr.step[0], unknown_step = src.unknown.step[0];
        const int64_t cols = src.bgr.cols - 1, rows = src.bgr.rows - 1;
        const float* const t_obs = src.t_obs.empty() ? nullptr : src.t_obs.ptr<float>();
        const size_t t_obs_step = src.t_obs.empty() ? 0 : src.t_obs.step1();
        const float run_age = static_cast<float>(t_s - src.t_s);
        const double u0 = u_begin + c0;
        int64_t fx = std::llround((m(0, 0) * u0 + m(0, 1) * v + m(0, 2)) * 65536.0);
        int64_t fy = std::llround((m(1, 0) * u0 + m(1, 1) * v + m(1, 2)) * 65536.0);
        const int64_t dfx = std::llround(m(0, 0) * 65536.0), dfy = std::llround(m(1, 0) * 65536.0);
        // Taps (BilinearTaps' 1/32 px form) for the run, sampled in one call; a
        // failed pixel gets a harmless tap, and its garbage is overwritten below.
        int32_t* const tap_offset = tap_offset_.data();
        uint32_t* const tap_weight = tap_weight_.data();
        constexpr int kFrac = BilinearTaps::kFracBits;
        constexpr int64_t kHalf = int64_t{1} << (15 - kFrac);
        constexpr uint32_t kFracMask = (1u << kFrac) - 1;
        // Nearest 1/32 px of a 16.16 coordinate; its integer part is the top-left neighbour.
        auto to_tap = [](int64_t f) { return (f + kHalf) >> (16 - kFrac); };
        // A run whose neighbours all lie inside the crop and were all seen (the
        // top-left neighbours span the box between its ends: the coordinates are
        // linear along it) needs no per-pixel checks.
        const int64_t last = c1 - c0 - 1;
        const int64_t xa = to_tap(fx) >> kFrac, xb = to_tap(fx + last * dfx) >> kFrac;
        const int64_t ya = to_tap(fy) >> kFrac, yb = to_tap(fy + last * dfy) >> kFrac;
        const int64_t x_lo = std::min(xa, xb), x_hi = std::max(xa, xb), y_lo = std::min(ya, yb), y_hi = std::max(ya, yb);
        const bool clean = x_lo >= 0 && y_lo >= 0 && x_hi < cols && y_hi < rows &&
                           UnknownIn(src.unknown_sum, static_cast<int>(x_lo), static_cast<int>(y_lo),
                                     static_cast<int>(x_hi) + 1, static_cast<int>(y_hi) + 1) == 0;
        // Whether the source saw all four neighbours of top-left neighbour (x0, y0).
        auto seen_around = [&](int64_t x0, int64_t y0) {
          if (x0 < 0 || y0 < 0 || x0 >= cols || y0 >= rows) return false;
          const uint8_t* k0 = unknown + y0 * unknown_step + x0;
          return !(k0[0] | k0[1] | k0[unknown_step] | k0[unknown_step + 1]);
        };
        // Of the four neighbours of (x0, y0) inside the crop, the closest to the
        // point (fractions ax, ay in 1/32 px) that the source saw; -1 for none.
        auto nearest_seen = [&](int64_t x0, int64_t y0, uint32_t ax, uint32_t ay) {
          if (x0 < 0 || y0 < 0 || x0 >= cols || y0 >= rows) return -1;
          constexpr double kTap = 1 << kFrac;
          return ClosestSeenNeighbour(unknown + y0 * unknown_step + x0, unknown_step, ax / kTap, ay / kTap);
        };
        if (clean && !t_obs) {
          BilinearTaps::LineTaps(fx, fy, dfx, dfy, c1 - c0, bgr_step, tap_offset, tap_weight);
        } else {
          for (int k = 0; k < c1 - c0; ++k, fx += dfx, fy += dfy) {
            const int64_t x = to_tap(fx), y = to_tap(fy), x0 = x >> kFrac, y0 = y >> kFrac;  // tap k in 1/32 px
            const uint32_t ax = static_cast<uint32_t>(x) & kFracMask, ay = static_cast<uint32_t>(y) & kFracMask;
            tap_offset[k] = static_cast<int32_t>(y0 * static_cast<int64_t>(bgr_step) + 3 * x0);
            tap_weight[k] = BilinearTaps::Weight(ax, ay);
            if (!clean && !seen_around(x0, y0)) {
              // At the edge of what the source saw (the footprint's border):
              // the closest of the four neighbours that it saw, as it is (the
              // general path's choice, made here); none seen: the general path.
              const int near = nearest_seen(x0, y0, ax, ay);
              if (near < 0) {
                tap_offset[k] = 0;
                tap_weight[k] = BilinearTaps::Weight(0, 0);
                failed.push_back(c0 + k);
                continue;
              }
              // All weight on that neighbour (the tap's reads stay those of (x0, y0)).
              tap_weight[k] = BilinearTaps::Weight((near & 1) << kFrac, (near >> 1) << kFrac);
            }
            if (t_obs) age_row[c0 + k] = static_cast<float>(t_s - t_obs[y0 * t_obs_step + x0]);
          }
        }
        std::fill_n(tap_offset + (c1 - c0), 8, 0);  // the vector path reads up to a chunk past the run
        BilinearTaps::SampleArrays(bgr, bgr_step, tap_offset, tap_weight, c1 - c0, GainQ{}, dst_row + 3 * c0);
        // The run's records, marks and ages at once; the failed pixels are
        // unset again (the general path below fills them if it can).
        const int done = c1 - c0 - static_cast<int>(failed.size());
        if (done > 0) {
          std::fill(record_row + c0, record_row + c1, serial);
          std::fill(observed_row + c0, observed_row + c1, uint8_t{255});
          if (!t_obs) std::fill(age_row + c0, age_row + c1, run_age);
          mark_referenced(l);
          filled += done;
        }
      } else if (serial == -1) {
        // Never observed at the nearest previous pixel: most such pixels are
        // deep in ground no frame has seen yet. Leave a pixel unfilled here when
        // its four previous neighbours are all under the car and never observed
        // and the last frame saw none of them either; the rest take the general
        // path.
        std::fill(dst_row + 3 * c0, dst_row + 3 * c1, uint8_t{0});
        std::fill(record_row + c0, record_row + c1, -1);
        std::fill(observed_row + c0, observed_row + c1, uint8_t{0});
        std::fill(age_row + c0, age_row + c1, -1.0f);
        make_never();
        for (int c = c0; c < c1; ++c) {
          const cv::Point q = previous_floor(c);
          const bool hopeless = q.x >= 0 && q.y >= 0 && q.x < never_.cols && q.y < never_.rows && never_.at<uint8_t>(q) != 0;
          if (!hopeless) failed.push_back(c);
        }
      } else {
        for (int c = c0; c < c1; ++c) failed.push_back(c);
      }
      for (const int c : failed) {
        double seen = 0;
        const cv::Point q = previous_floor(c) + region_.tl();
        const int chosen = general_pixel(u_begin + c, v, q.x, q.y, serial, dst_row + 3 * c, &seen);
        if (chosen < 0) {
          std::fill_n(dst_row + 3 * c, 3, uint8_t{0});  // unknown (a run's sampling may have written there)
          record_row[c] = -1;
          observed_row[c] = 0;
          age_row[c] = -1.0f;
          continue;
        }
        mark_referenced(link(chosen));
        record_row[c] = chosen;
        observed_row[c] = 255;
        age_row[c] = static_cast<float>(t_s - seen);
        ++filled;
      }
      c0 = c1;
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
    BakeInto(sources_.back(), t_s, out.composite(region_), out.observed, out.age_s);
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
