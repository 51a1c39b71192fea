#include "sim/experiments/motion_experiments.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <complex>
#include <deque>
#include <limits>
#include <memory>
#include <stdexcept>

#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

namespace avm::sim {
namespace {

using Clock = std::chrono::steady_clock;

Eigen::Vector2d ToEigen(const cv::Point2f& p) { return {p.x, p.y}; }
cv::Point2f ToCv(const Eigen::Vector2d& p) { return {static_cast<float>(p.x()), static_cast<float>(p.y())}; }

// Where truth puts, in frame f, the ground under pixel p of frame f - 1.
cv::Point2f TruthNext(const BevClip& clip, int f, const cv::Point2f& p) {
  const Motion2& s = clip.truth_step[static_cast<size_t>(f)];
  const Eigen::Vector2d v = clip.bev.VehicleFromPixel(ToEigen(p)) - Eigen::Vector2d(s.dx_m, s.dy_m);
  const double c = std::cos(s.dyaw_rad), n = std::sin(s.dyaw_rad);
  return ToCv(clip.bev.PixelFromVehicle({c * v.x() + n * v.y(), -n * v.x() + c * v.y()}));
}

void CheckClip(const BevClip& clip) {
  if (clip.grey.size() < 2 || clip.unknown.size() != clip.grey.size() || clip.truth_step.size() != clip.grey.size()) {
    throw std::invalid_argument("experiment clip " + clip.name + ": needs at least 2 frames with masks and truth");
  }
}

bool Inside(const cv::Rect& r, const cv::Point2f& p) {
  return p.x >= r.x && p.y >= r.y && p.x <= r.x + r.width - 1 && p.y <= r.y + r.height - 1;
}

bool Seen(const cv::Mat& unknown, const cv::Point2f& p) {
  const cv::Point q(cvRound(p.x), cvRound(p.y));
  return q.x >= 0 && q.y >= 0 && q.x < unknown.cols && q.y < unknown.rows && unknown.at<uint8_t>(q) == 0;
}

std::vector<cv::Point2f> DetectCorners(const std::string& detector, const cv::Mat& grey, const cv::Mat& mask, int n,
                                       const EgoMotionOptions& options) {
  std::vector<cv::Point2f> out;
  if (n <= 0) return out;
  if (detector == "Shi-Tomasi" || detector == "Harris") {
    cv::goodFeaturesToTrack(grey, out, n, options.corner_quality, options.corner_min_distance_px, mask, 5,
                            detector == "Harris", 0.04);
    return out;
  }
  std::vector<cv::KeyPoint> keys;
  if (detector == "SIFT") {
    cv::SIFT::create(n)->detect(grey, keys, mask);
  } else if (detector == "ORB") {
    cv::ORB::create(n)->detect(grey, keys, mask);
  } else {
    throw std::invalid_argument("unknown detector " + detector);
  }
  std::sort(keys.begin(), keys.end(), [](const cv::KeyPoint& a, const cv::KeyPoint& b) { return a.response > b.response; });
  for (const cv::KeyPoint& k : keys) {
    if (static_cast<int>(out.size()) >= n) break;
    out.push_back(k.pt);
  }
  return out;
}

cv::Mat DetectionMask(const cv::Rect& roi, const cv::Mat& unknown, const std::vector<cv::Point2f>& keep, double radius) {
  cv::Mat mask(unknown.size(), CV_8U, cv::Scalar(0));
  mask(roi).setTo(255);
  mask.setTo(0, unknown);
  for (const cv::Point2f& p : keep) cv::circle(mask, p, static_cast<int>(radius), 0, -1);
  return mask;
}

// Plain forward KLT tracks with their position history (newest last), topped up
// per ROI when `redetect_at` or fewer remain; pyramids kept for backward passes.
class HistoryTracker {
 public:
  struct Track {
    std::deque<cv::Point2f> history;
    int roi = 0;
  };
  HistoryTracker(const BevClip& clip, const EgoMotionOptions& options, int keep_frames)
      : clip_(clip), options_(options), keep_(keep_frames), rois_(MotionRois(clip.bev, options)) {}

  void Step(int f) {
    std::vector<cv::Mat> pyramid;
    cv::buildOpticalFlowPyramid(clip_.grey[static_cast<size_t>(f)], pyramid, Window(), options_.klt_levels);
    if (!pyramids_.empty() && !tracks_.empty()) {
      std::vector<cv::Point2f> from, to;
      for (const Track& t : tracks_) from.push_back(t.history.back());
      std::vector<uint8_t> status;
      std::vector<float> err;
      cv::calcOpticalFlowPyrLK(pyramids_.back(), pyramid, from, to, status, err, Window(), options_.klt_levels);
      std::vector<Track> kept;
      for (size_t i = 0; i < tracks_.size(); ++i) {
        if (!status[i] || !Inside(rois_[tracks_[i].roi], to[i]) || !Seen(clip_.unknown[static_cast<size_t>(f)], to[i])) continue;
        Track t = std::move(tracks_[i]);
        t.history.push_back(to[i]);
        if (static_cast<int>(t.history.size()) > keep_ + 1) t.history.pop_front();
        kept.push_back(std::move(t));
      }
      tracks_ = std::move(kept);
    }
    pyramids_.push_back(std::move(pyramid));
    if (static_cast<int>(pyramids_.size()) > keep_ + 1) pyramids_.pop_front();
    for (int side = 0; side < 2; ++side) {
      std::vector<cv::Point2f> mine;
      for (const Track& t : tracks_) {
        if (t.roi == side) mine.push_back(t.history.back());
      }
      if (static_cast<int>(mine.size()) > options_.redetect_at) continue;
      const cv::Mat mask = DetectionMask(rois_[side], clip_.unknown[static_cast<size_t>(f)], mine, options_.corner_min_distance_px);
      for (const cv::Point2f& p : DetectCorners("Shi-Tomasi", clip_.grey[static_cast<size_t>(f)], mask,
                                                options_.max_corners - static_cast<int>(mine.size()), options_)) {
        tracks_.push_back({{p}, side});
      }
    }
  }

  // For the tracks with k frames of history: the backward chain from the
  // newest frame; errors[i][j - 1] = distance after j backward steps from the
  // position j frames ago (infinity once KLT loses it), and the time of each step.
  void Backward(int k, std::vector<size_t>* which, std::vector<std::vector<double>>* errors, std::vector<double>* step_ms) const {
    which->clear();
    errors->clear();
    step_ms->assign(static_cast<size_t>(k), 0.0);
    std::vector<cv::Point2f> pts;
    for (size_t i = 0; i < tracks_.size(); ++i) {
      if (static_cast<int>(tracks_[i].history.size()) >= k + 1) {
        which->push_back(i);
        pts.push_back(tracks_[i].history.back());
      }
    }
    errors->assign(which->size(), std::vector<double>(static_cast<size_t>(k), std::numeric_limits<double>::infinity()));
    std::vector<bool> alive(which->size(), true);
    const int newest = static_cast<int>(pyramids_.size()) - 1;
    for (int j = 1; j <= k && !pts.empty(); ++j) {
      std::vector<cv::Point2f> back;
      std::vector<uint8_t> status;
      std::vector<float> err;
      const auto start = Clock::now();
      cv::calcOpticalFlowPyrLK(pyramids_[static_cast<size_t>(newest - j + 1)], pyramids_[static_cast<size_t>(newest - j)], pts,
                               back, status, err, Window(), options_.klt_levels);
      (*step_ms)[static_cast<size_t>(j - 1)] = std::chrono::duration<double, std::milli>(Clock::now() - start).count();
      for (size_t i = 0; i < pts.size(); ++i) {
        alive[i] = alive[i] && status[i];
        if (!alive[i]) continue;
        const std::deque<cv::Point2f>& h = tracks_[(*which)[i]].history;
        (*errors)[i][static_cast<size_t>(j - 1)] = cv::norm(back[i] - h[h.size() - 1 - static_cast<size_t>(j)]);
      }
      pts = back;
    }
  }

  const std::vector<Track>& tracks() const { return tracks_; }

 private:
  cv::Size Window() const { return {options_.klt_window_px, options_.klt_window_px}; }
  const BevClip& clip_;
  EgoMotionOptions options_;
  int keep_;
  std::array<cv::Rect, 2> rois_;
  std::deque<std::vector<cv::Mat>> pyramids_;
  std::vector<Track> tracks_;
};

// Whether the similarity w = a z + b (current -> previous) carries z to within
// `threshold` px of w.
bool Fits(std::complex<double> a, std::complex<double> b, std::complex<double> z, std::complex<double> w, double threshold) {
  return std::abs(a * z + b - w) < threshold;
}

// The least-squares similarity on the pairs that (a, b) fits, in place; left
// as it is when fewer than two fit.
void RefitSimilarity(const std::vector<std::complex<double>>& cur, const std::vector<std::complex<double>>& prev,
                     double threshold, std::complex<double>* a, std::complex<double>* b) {
  std::complex<double> zm(0, 0), wm(0, 0);
  int n = 0;
  for (size_t m = 0; m < cur.size(); ++m) {
    if (!Fits(*a, *b, cur[m], prev[m], threshold)) continue;
    zm += cur[m];
    wm += prev[m];
    ++n;
  }
  if (n < 2) return;
  zm /= static_cast<double>(n);
  wm /= static_cast<double>(n);
  std::complex<double> num(0, 0);
  double den = 0;
  for (size_t m = 0; m < cur.size(); ++m) {
    if (!Fits(*a, *b, cur[m], prev[m], threshold)) continue;
    num += (prev[m] - wm) * std::conj(cur[m] - zm);
    den += std::norm(cur[m] - zm);
  }
  if (den <= 0) return;
  *a = num / den;
  *b = wm - *a * zm;
}

// The BEV-pixel similarity current -> previous as a vehicle motion.
Motion2 MotionOf(const BevGeometry& bev, std::complex<double> a, std::complex<double> b) {
  auto apply = [&](const Eigen::Vector2d& p) {
    const std::complex<double> z = a * std::complex<double>(p.x(), p.y()) + b;
    return Eigen::Vector2d(z.real(), z.imag());
  };
  const Eigen::Vector2d o = bev.VehicleFromPixel(apply(bev.PixelFromVehicle({0, 0})));
  const Eigen::Vector2d f = bev.VehicleFromPixel(apply(bev.PixelFromVehicle({1, 0})));
  return {o.x(), o.y(), std::atan2(f.y() - o.y(), f.x() - o.x())};
}

}  // namespace

cv::Point2f BevClip::TruthPrevious(int f, const cv::Point2f& p) const {
  const Motion2& s = truth_step[static_cast<size_t>(f)];
  const Eigen::Vector2d v = bev.VehicleFromPixel(ToEigen(p));
  const double c = std::cos(s.dyaw_rad), n = std::sin(s.dyaw_rad);
  return ToCv(bev.PixelFromVehicle({c * v.x() - n * v.y() + s.dx_m, n * v.x() + c * v.y() + s.dy_m}));
}

std::vector<DetectorRow> RunTable1(const BevClip& clip, const EgoMotionOptions& options) {
  CheckClip(clip);
  const std::array<cv::Rect, 2> rois = MotionRois(clip.bev, options);
  const cv::Size window(options.klt_window_px, options.klt_window_px);
  constexpr int kRedetectAt = 10;  // the paper's
  std::vector<DetectorRow> rows;
  for (const char* name : {"Harris", "SIFT", "ORB", "Shi-Tomasi"}) {
    DetectorRow row;
    row.detector = name;
    struct Feature {
      cv::Point2f p, truth;
      int roi = 0, steps = 0, correct_steps = 0;
      bool correct = true;
    };
    std::vector<Feature> alive;
    double detected = 0, tracked = 0, tracked_correctly = 0;
    auto retire = [&](const Feature& t) {
      tracked += t.steps;
      tracked_correctly += t.correct_steps;
      ++row.features;
    };
    for (size_t f = 0; f < clip.grey.size(); ++f) {
      if (f > 0 && !alive.empty()) {
        std::vector<cv::Point2f> from, to;
        for (const Feature& t : alive) from.push_back(t.p);
        std::vector<uint8_t> status;
        std::vector<float> err;
        cv::calcOpticalFlowPyrLK(clip.grey[f - 1], clip.grey[f], from, to, status, err, window, options.klt_levels);
        std::vector<Feature> kept;
        for (size_t i = 0; i < alive.size(); ++i) {
          Feature t = alive[i];
          if (!status[i] || !Inside(rois[t.roi], to[i]) || !Seen(clip.unknown[f], to[i])) {
            retire(t);
            continue;
          }
          t.p = to[i];
          t.truth = TruthNext(clip, static_cast<int>(f), t.truth);
          ++t.steps;
          t.correct = t.correct && cv::norm(t.p - t.truth) <= 1.0;
          if (t.correct) ++t.correct_steps;
          kept.push_back(t);
        }
        alive = std::move(kept);
      }
      for (int side = 0; side < 2; ++side) {
        std::vector<cv::Point2f> mine;
        for (const Feature& t : alive) {
          if (t.roi == side) mine.push_back(t.p);
        }
        if (static_cast<int>(mine.size()) > kRedetectAt) continue;
        const cv::Mat mask = DetectionMask(rois[side], clip.unknown[f], mine, options.corner_min_distance_px);
        const std::vector<cv::Point2f> found =
            DetectCorners(name, clip.grey[f], mask, options.max_corners - static_cast<int>(mine.size()), options);
        detected += static_cast<double>(found.size());
        ++row.detections;
        for (const cv::Point2f& p : found) alive.push_back({p, p, side, 0, 0, true});
      }
    }
    for (const Feature& t : alive) retire(t);
    row.detected_per_detection = row.detections > 0 ? detected / row.detections : 0;
    row.frames_tracked = row.features > 0 ? tracked / row.features : 0;
    row.frames_tracked_correctly = row.features > 0 ? tracked_correctly / row.features : 0;
    rows.push_back(row);
  }
  return rows;
}

FbExperiment RunFig10(const BevClip& clip, const EgoMotionOptions& options, int max_k) {
  CheckClip(clip);
  if (max_k < 1) throw std::invalid_argument("fig10: max_k must be >= 1");
  FbExperiment out;
  out.rows.resize(static_cast<size_t>(max_k));
  for (int k = 1; k <= max_k; ++k) out.rows[static_cast<size_t>(k - 1)].k = k;
  HistoryTracker tracker(clip, options, max_k);
  int frames = 0;
  for (int f = 0; f < static_cast<int>(clip.grey.size()); ++f) {
    tracker.Step(f);
    if (f < max_k) continue;
    std::vector<size_t> which;
    std::vector<std::vector<double>> errors;
    std::vector<double> step_ms;
    tracker.Backward(max_k, &which, &errors, &step_ms);
    if (which.empty()) continue;
    ++frames;
    double cumulative = 0;
    for (int k = 1; k <= max_k; ++k) {
      cumulative += step_ms[static_cast<size_t>(k - 1)];
      out.rows[static_cast<size_t>(k - 1)].ms_per_frame += cumulative;
    }
    for (size_t i = 0; i < which.size(); ++i) {
      const std::deque<cv::Point2f>& h = tracker.tracks()[which[i]].history;
      // Truth carries the position of max_k frames ago to now.
      cv::Point2f truth = h[h.size() - 1 - static_cast<size_t>(max_k)];
      for (int g = f - max_k + 1; g <= f; ++g) truth = TruthNext(clip, g, truth);
      const bool wrong = cv::norm(h.back() - truth) > 2.0;
      ++out.tracks;
      if (wrong) ++out.wrong;
      for (int k = 1; k <= max_k; ++k) {
        if (!(errors[i][static_cast<size_t>(k - 1)] < options.fb_max_error_px)) {
          FbRow& r = out.rows[static_cast<size_t>(k - 1)];
          ++r.flagged;
          if (wrong) ++r.wrong_caught;
          else ++r.right_dropped;
        }
      }
    }
  }
  const int at_max = out.rows.back().flagged;
  for (FbRow& r : out.rows) {
    r.share_of_max_k = at_max > 0 ? static_cast<double>(r.flagged) / at_max : 0;
    if (frames > 0) r.ms_per_frame /= frames;
  }
  return out;
}

std::vector<RansacRow> RunFig11(const BevClip& clip, const EgoMotionOptions& options, const std::vector<int>& iterations,
                                int trials, uint64_t seed) {
  CheckClip(clip);
  if (iterations.empty() || trials < 1) throw std::invalid_argument("fig11: needs iteration counts and trials >= 1");
  const int max_n = *std::max_element(iterations.begin(), iterations.end());
  if (*std::min_element(iterations.begin(), iterations.end()) < 1) throw std::invalid_argument("fig11: iterations must be >= 1");
  const int k = options.fb_frames;
  HistoryTracker tracker(clip, options, k);
  std::vector<double> share_max(iterations.size(), 0), share_truth(iterations.size(), 0), sq_error(iterations.size(), 0);
  std::vector<std::vector<double>> errors_mm(iterations.size());
  int runs = 0;
  for (int f = 0; f < static_cast<int>(clip.grey.size()); ++f) {
    tracker.Step(f);
    if (f < k) continue;
    std::vector<size_t> which;
    std::vector<std::vector<double>> errors;
    std::vector<double> step_ms;
    tracker.Backward(k, &which, &errors, &step_ms);
    std::vector<std::complex<double>> cur, prev;
    for (size_t i = 0; i < which.size(); ++i) {
      if (!(errors[i].back() < options.fb_max_error_px)) continue;
      const std::deque<cv::Point2f>& h = tracker.tracks()[which[i]].history;
      cur.emplace_back(h.back().x, h.back().y);
      prev.emplace_back(h[h.size() - 2].x, h[h.size() - 2].y);
    }
    if (cur.size() < 3) continue;
    int truth_inliers = 0;
    for (size_t i = 0; i < cur.size(); ++i) {
      const cv::Point2f t = clip.TruthPrevious(f, cv::Point2f(static_cast<float>(cur[i].real()), static_cast<float>(cur[i].imag())));
      if (std::abs(std::complex<double>(t.x, t.y) - prev[i]) < options.ransac_threshold_px) ++truth_inliers;
    }
    if (truth_inliers < 3) continue;
    const Motion2& truth = clip.truth_step[static_cast<size_t>(f)];
    for (int trial = 0; trial < trials; ++trial) {
      cv::RNG rng(seed * 1000003u + static_cast<uint64_t>(f) * 7919u + static_cast<uint64_t>(trial));
      std::vector<int> best_at(static_cast<size_t>(max_n) + 1, 0);
      std::vector<std::complex<double>> a_at(static_cast<size_t>(max_n) + 1), b_at(static_cast<size_t>(max_n) + 1);
      int best = -1;
      std::complex<double> best_a(1, 0), best_b(0, 0);
      const int n = static_cast<int>(cur.size());
      auto inliers_of = [&](std::complex<double> a, std::complex<double> b) {
        int count = 0;
        for (int m = 0; m < n; ++m) {
          if (Fits(a, b, cur[static_cast<size_t>(m)], prev[static_cast<size_t>(m)], options.ransac_threshold_px)) ++count;
        }
        return count;
      };
      for (int it = 1; it <= max_n; ++it) {
        const int i = rng.uniform(0, n);
        int j = rng.uniform(0, n - 1);
        if (j >= i) ++j;
        const std::complex<double> dz = cur[static_cast<size_t>(i)] - cur[static_cast<size_t>(j)];
        if (std::abs(dz) > 1e-6) {
          const std::complex<double> a = (prev[static_cast<size_t>(i)] - prev[static_cast<size_t>(j)]) / dz;
          const std::complex<double> b = prev[static_cast<size_t>(i)] - a * cur[static_cast<size_t>(i)];
          const int count = inliers_of(a, b);
          if (count > best) {
            best = count;
            best_a = a;
            best_b = b;
          }
        }
        best_at[static_cast<size_t>(it)] = std::max(best, 0);
        a_at[static_cast<size_t>(it)] = best_a;
        b_at[static_cast<size_t>(it)] = best_b;
      }
      const double at_max = best_at[static_cast<size_t>(max_n)];
      for (size_t r = 0; r < iterations.size(); ++r) {
        const size_t it = static_cast<size_t>(iterations[r]);
        share_max[r] += at_max > 0 ? best_at[it] / at_max : 0;
        share_truth[r] += static_cast<double>(best_at[it]) / truth_inliers;
        // The best sample's model refitted (least squares) to its inliers, as
        // the stage does after RANSAC.
        std::complex<double> fa = a_at[it], fb = b_at[it];
        RefitSimilarity(cur, prev, options.ransac_threshold_px, &fa, &fb);
        const Motion2 model = MotionOf(clip.bev, fa, fb);
        const double e = std::hypot(model.dx_m - truth.dx_m, model.dy_m - truth.dy_m);
        sq_error[r] += e * e;
        errors_mm[r].push_back(1000 * e);
      }
      ++runs;
    }
  }
  std::vector<RansacRow> rows;
  for (size_t r = 0; r < iterations.size(); ++r) {
    RansacRow row;
    row.iterations = iterations[r];
    if (runs > 0) {
      row.share_of_max = share_max[r] / runs;
      row.share_of_truth = share_truth[r] / runs;
      row.trans_rms_mm = 1000 * std::sqrt(sq_error[r] / runs);
      std::vector<double>& e = errors_mm[r];
      std::nth_element(e.begin(), e.begin() + static_cast<std::ptrdiff_t>(e.size() / 2), e.end());
      row.trans_median_mm = e[e.size() / 2];
      row.frames = runs / trials;
    }
    rows.push_back(row);
  }
  return rows;
}

}  // namespace avm::sim
