#include "core/pipeline/camera_health.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>

#include <opencv2/imgproc.hpp>

#include "core/pipeline/same_bytes.h"

namespace avm {

namespace {

double Median(std::vector<float>* v) {
  if (v->empty()) return 0;
  auto mid = v->begin() + static_cast<std::ptrdiff_t>(v->size() / 2);
  std::nth_element(v->begin(), mid, v->end());
  return *mid;
}

}  // namespace

void LensMonitor::Options::Check() const {
  if (grid.width < 4 || grid.height < 4) throw std::invalid_argument("lens grid must be at least 4 x 4 cells");
  if (!(change_ratio > 0) || !(texture_ratio > 0) || !(min_median_ratio > 0)) {
    throw std::invalid_argument("lens change_ratio, texture_ratio and min_median_ratio must be > 0");
  }
  if (!(learn_rate > 0 && learn_rate <= 1)) throw std::invalid_argument("lens learn_rate must be in (0, 1]");
  if (learn_frames < 1 || min_cells < 1) throw std::invalid_argument("lens learn_frames and min_cells must be >= 1");
  if (!(still_distance_m > 0) || !(max_drift_cells >= 0) || !(min_usual_change >= 0)) {
    throw std::invalid_argument("lens still_distance_m must be > 0, max_drift_cells and min_usual_change >= 0");
  }
}

LensMonitor::LensMonitor(const std::array<cv::Mat, 4>& used, const Options& options) : options_(options) {
  options_.Check();
  for (int c = 0; c < 4; ++c) {
    if (used[c].empty()) continue;
    if (used[c].size() != options.grid || used[c].type() != CV_8U) {
      throw std::invalid_argument("LensMonitor: used cells must be CV_8U at the grid size");
    }
    states_[c].used = used[c].clone();
    states_[c].used_cells = cv::countNonZero(used[c]);
  }
}

std::array<double, 4> LensMonitor::Update(const std::array<cv::Mat, 4>& images, double sweep_m) {
  const bool moving = sweep_m > 0;
  std::array<double, 4> out{};
  const cv::Size grid = options_.grid;
  const cv::Size reduced(grid.width * 8, grid.height * 8);
  for (int c = 0; c < 4; ++c) {
    State& s = states_[c];
    if (s.used.empty() || images[c].empty()) continue;
    cv::Mat grey;
    if (images[c].size() == reduced) {
      cv::cvtColor(images[c], grey, cv::COLOR_BGR2GRAY);  // already sampled (CameraMonitor's)
    } else {
      cv::resize(images[c], s.sampled, reduced, 0, 0, cv::INTER_NEAREST);
      cv::cvtColor(s.sampled, grey, cv::COLOR_BGR2GRAY);
    }
    cv::Mat last = s.last;
    s.last = grey;
    if (!moving || last.empty()) continue;
    // Per cell: how much the view changed since the last frame, and its texture.
    cv::Mat diff, change, texture, dx, dy;
    cv::absdiff(grey, last, diff);
    diff.convertTo(diff, CV_32F);
    cv::resize(diff, change, grid, 0, 0, cv::INTER_AREA);
    const cv::Rect inner(0, 0, reduced.width - 1, reduced.height - 1);
    cv::absdiff(grey(inner), grey(inner + cv::Point(1, 0)), dx);
    cv::absdiff(grey(inner), grey(inner + cv::Point(0, 1)), dy);
    cv::Mat sum;
    cv::add(dx, dy, sum, cv::noArray(), CV_32F);
    cv::resize(sum, texture, grid, 0, 0, cv::INTER_AREA);
    if (s.learnt == 0) {
      s.usual_change = change.clone();
      s.usual_texture = texture.clone();
    }
    const double a = options_.learn_rate;
    if (s.learnt < options_.learn_frames) {
      if (s.learnt > 0) {
        s.usual_change = (1 - a) * s.usual_change + a * change;
        s.usual_texture = (1 - a) * s.usual_texture + a * texture;
      }
      ++s.learnt;
      continue;
    }
    // Ratios to each cell's usual, for the cells that take part.
    cv::Mat part = s.used & (s.usual_change >= options_.min_usual_change) & (s.usual_texture > 0);
    cv::Mat rc, rt;
    cv::divide(change, s.usual_change, rc);
    cv::divide(texture, s.usual_texture, rt);
    std::vector<float> vc, vt;
    for (int i = 0; i < grid.area(); ++i) {
      if (!part.data[i]) continue;
      vc.push_back(reinterpret_cast<const float*>(rc.data)[i]);
      vt.push_back(reinterpret_cast<const float*>(rt.data)[i]);
    }
    const double mc = Median(&vc), mt = Median(&vt);
    const int used = s.used_cells;
    auto report = [&] {
      int cells = 0;
      for (const Patch& p : s.patches) {
        if (p.still_m >= options_.still_distance_m) cells += p.area;
      }
      return used > 0 ? static_cast<double>(cells) / used : 0.0;
    };
    if (static_cast<int>(vc.size()) < 2 * options_.min_cells || mc < options_.min_median_ratio) {
      // Nothing to say: too little of the view takes part, or all of it changed
      // less than usual (slower, darker, smoother ground): no cell stands out.
      // What was found stays as it was.
      out[c] = report();
      continue;
    }
    cv::Mat still = part & (rc < options_.change_ratio * mc) & (rt < options_.texture_ratio * mt);
    // The usual is learnt where the view is not still (dirt must not become it).
    cv::Mat learn = still == 0;
    cv::Mat blended_change = (1 - a) * s.usual_change + a * change;
    cv::Mat blended_texture = (1 - a) * s.usual_texture + a * texture;
    blended_change.copyTo(s.usual_change, learn);
    blended_texture.copyTo(s.usual_texture, learn);
    // Patches of still cells (single cells at a patch's rim come and go: close
    // the mask first). A patch that overlaps one of the last frame and has not
    // moved from where that one started carries its travel on; anything else
    // starts again. Dirt stays where it is; the flat side of a parked car
    // slides through the view as the car drives past.
    cv::morphologyEx(still, still, cv::MORPH_CLOSE, cv::getStructuringElement(cv::MORPH_RECT, {3, 3}));
    still &= s.used;
    cv::Mat labels, stats, centroids;
    const int n = cv::connectedComponentsWithStats(still, labels, stats, centroids, 8, CV_32S);
    std::vector<Patch> patches;
    for (int k = 1; k < n; ++k) {
      Patch p;
      p.area = stats.at<int>(k, cv::CC_STAT_AREA);
      if (p.area < options_.min_cells) continue;
      p.cells = labels == k;
      const cv::Point2d centroid(centroids.at<double>(k, 0), centroids.at<double>(k, 1));
      p.anchor = centroid;
      p.still_m = sweep_m;
      int best_overlap = 0;
      for (const Patch& q : s.patches) {
        const int overlap = cv::countNonZero(p.cells & q.cells);
        if (overlap > best_overlap && cv::norm(centroid - q.anchor) <= options_.max_drift_cells) {
          best_overlap = overlap;
          p.still_m = q.still_m + sweep_m;
          p.anchor = q.anchor;
        }
      }
      patches.push_back(std::move(p));
    }
    s.patches = std::move(patches);
    out[c] = report();
  }
  return out;
}

std::array<CameraHealth, 4> CameraMonitor::Check(const std::array<cv::Mat, 4>& images, bool moving, double sweep_m) {
  std::array<CameraHealth, 4> out;
  for (CameraId id : kAllCameras) {
    const cv::Mat& image = images[Index(id)];
    CameraHealth& h = out[Index(id)];
    if (image.empty()) {
      h.reason = "missing";
      last_[Index(id)].release();
      continue;
    }
    // A thumbnail shows a dead sensor (ImageSpread; its reduced image is the
    // lens monitor's); every 8th row kept exactly shows a bit-identical repeat.
    const double spread = ImageSpread(image, &sampled_[Index(id)]);
    // Into a buffer kept from frame to frame (a fresh 384 kB each time costs
    // page faults).
    cv::Mat& rows = spare_[Index(id)];
    rows.create(image.rows / 8, image.cols, image.type());
    for (int r = 0; r < rows.rows; ++r) image.row(8 * r).copyTo(rows.row(r));
    const cv::Mat& last = last_[Index(id)];
    if (spread < kNoImageSpread) {
      h.reason = "shows no image";
    } else if (moving && SameBytes(rows, last)) {
      h.reason = "frozen";
    } else {
      h.usable = true;
    }
    std::swap(last_[Index(id)], rows);
  }
  {
    // The dirt check works on the same sample (a monitor without used cells
    // checks no camera and reports nothing).
    std::array<cv::Mat, 4> usable;
    for (CameraId id : kAllCameras) {
      if (out[Index(id)].usable) usable[Index(id)] = sampled_[Index(id)];
    }
    const std::array<double, 4> obstructed = lens_.Update(usable, moving ? sweep_m : 0.0);
    for (CameraId id : kAllCameras) {
      CameraHealth& h = out[Index(id)];
      h.obstructed_fraction = obstructed[Index(id)];
      if (h.obstructed_fraction > 0) {
        char text[96];
        std::snprintf(text, sizeof text, "view obstructed over %.0f %% of its ground (dirt on the lens?)",
                      100 * h.obstructed_fraction);
        h.warning = text;
      }
    }
  }
  return out;
}

std::array<std::string, 4> CalibrationMonitor::Update(const NearObstacleResult& result) {
  bool measured = false;
  for (Corner c : kAllCorners) {
    const CornerResult& r = result.corners[static_cast<int>(c)];
    if (!r.agreement_measured || r.status == StageStatus::kUnavailable || r.agreement_texture < options_.min_texture ||
        r.off_fraction > options_.max_off_fraction) {
      continue;
    }
    measured = true;
    const bool disagree = r.agreement_peak < options_.min_peak || r.agreement_shift_m.norm() > options_.max_shift_m;
    std::vector<int>& h = history_[static_cast<int>(c)];
    h.push_back(disagree ? 1 : 0);
    if (static_cast<int>(h.size()) > options_.window) h.erase(h.begin());
  }
  if (!measured) return verdict_;
  auto bad = [&](Corner c) {
    const std::vector<int>& h = history_[static_cast<int>(c)];
    int n = 0;
    for (int v : h) n += v;
    return static_cast<int>(h.size()) >= options_.needed && n >= options_.needed;
  };
  for (CameraId id : kAllCameras) {
    std::vector<Corner> mine, others;
    for (Corner c : kAllCorners) {
      const auto cams = CornerCameras(c);
      (cams[0] == id || cams[1] == id ? mine : others).push_back(c);
    }
    const bool all_mine = bad(mine[0]) && bad(mine[1]);
    const bool others_fine = !bad(others[0]) || !bad(others[1]);
    verdict_[Index(id)] = all_mine && others_fine ? "calibration suspect: its ground does not line up with its neighbours'" : "";
  }
  return verdict_;
}

}  // namespace avm
