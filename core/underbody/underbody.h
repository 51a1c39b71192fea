#pragma once
// The under-vehicle (downward) view: the ground the car hides, filled from
// history through the ego-motion (downward-view paper, equation 4).
//
// Past the paper, the picture does not rot: instead of resampling last frame's
// composite every frame (which blurs and accumulates error), every hidden pixel
// remembers the frame in which its ground was last seen directly, and is
// sampled once from that frame through the composed transform. Pixels never
// observed stay unknown; each pixel's age is kept.

#include <deque>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/birdseye/bev_geometry.h"
#include "core/birdseye/stitcher.h"
#include "core/motion/ego_motion.h"
#include "core/pipeline/stage_status.h"

namespace avm {

struct UnderbodyOptions {
  double margin_m = 0.6;  // each frame keeps its pixels this close to the footprint as history (> a frame's travel)
  int max_sources = 64;   // frames kept at most; beyond, the composite is baked (one extra resample)
  double ok_fill = 0.99;  // filled fraction for status ok
  void Check() const;
};

struct UnderbodyResult {
  StageStatus status = StageStatus::kUnavailable;
  std::string reason;
  cv::Mat composite;  // CV_8UC3 BEV with the region under the car filled (the frame's own image); unknown black
  cv::Rect region;    // the under-car rectangle in BEV pixels
  cv::Mat observed;   // CV_8U over `region`: 255 where it shows history
  cv::Mat age_s;      // CV_32F over `region`: age of what each pixel shows [s]; -1 never observed
  double filled_fraction = 0;  // of the under-car region
  int sources = 0;    // frames referenced
  double ms = 0;
};

class UnderbodyView {
 public:
  // `body_mask`: CV_8U at the BEV size, 255 on the car's footprint (the stitcher's).
  UnderbodyView(const BevGeometry& bev, const cv::Mat& body_mask, const UnderbodyOptions& options = {});

  // One frame: its BEV and the ego-motion that moved the car since the previous
  // frame. Fills the region under the car in `frame.bgr` itself (no copy of the
  // BEV); the result's composite shares that image. Motion "unavailable" drops
  // the history (it cannot be placed) and says so.
  UnderbodyResult Update(double t_s, BevFrame& frame, const EgoMotionResult& motion);

  // Where the ground the last composite shows at BEV pixel `px` was seen
  // directly: that frame's BEV px -> the current frame's BEV px (identity off
  // the footprint, where the current frame sees it). nullopt where the pixel
  // shows nothing, or shows a baked composite (the observing frame is lost).
  std::optional<cv::Matx33d> CurrentFromObservation(const cv::Point& px) const;

  // Across an ignition cycle (save on stop, reuse at start only if the car has
  // not moved). `Save` writes what the last result showed under the car and
  // the ground around the car that its frame saw. `Restore`, before the first
  // frame, arms such a state: the first frame reuses it only where its own view
  // of that ground matches the saved one at no shift (the car has not moved);
  // the first result's reason says which. Both throw std::runtime_error
  // naming the file and key on I/O errors or a state from another geometry.
  void Save(const std::string& path, const UnderbodyResult& last, const BevFrame& last_frame) const;
  void Restore(const std::string& path);

 private:
  struct Source {
    int serial = 0;
    double t_s = 0;
    cv::Matx33d odometry_from_frame;  // BEV px of that frame -> BEV px of the first frame
    cv::Mat bgr, unknown;             // the kept crop (unknown may be shared with other sources: read only)
    cv::Mat unknown_sum;              // CV_32S integral image of unknown
    cv::Mat t_obs;                    // CV_32F observation time per crop pixel; empty: all at t_s
    cv::Point offset;                 // crop origin in BEV px
  };
  void KeepCrop(double t_s, const cv::Mat& bgr, const cv::Mat& unknown, const cv::Matx33d& odometry_from_frame);
  void Reset();
  // Makes a kept source show `region_bgr` (over region_) where `observed`, seen
  // at t_s - age_s, and points the record there: the long-creep bake and the
  // restored state.
  void BakeInto(Source& src, double t_s, const cv::Mat& region_bgr, const cv::Mat& observed, const cv::Mat& age_s);
  // The first frame with a restored state: reuses it when the ground around
  // the car matches; fills `out` and returns true, else says why not.
  bool ReuseRestored(double t_s, const BevFrame& frame, UnderbodyResult& out, std::string* why_not);

  struct SavedState {
    cv::Mat composite, observed, age_s;  // over region_
    cv::Mat ring_bgr, ring_unknown;      // the last frame's BEV over crop_
  };
  std::optional<SavedState> restored_;

  BevGeometry bev_;
  UnderbodyOptions options_;
  cv::Mat body_;      // footprint mask
  cv::Mat body_region_;  // the footprint mask over region_
  cv::Mat outside_body_region_;  // its complement
  bool body_fills_region_ = false;  // the footprint is its bounding box (outside_body_region_ empty)
  cv::Rect region_;   // bounding box of the footprint
  cv::Rect crop_;     // region_ grown by the margin, clipped
  std::deque<Source> sources_;
  cv::Mat record_;    // CV_32S over region_: serial of the source frame, -1 never observed
  cv::Mat next_record_;  // the record being written this frame (swapped with record_)
  std::vector<int32_t> first_row_;  // a row's first-choice sources this frame (and room for 8 more)
  cv::Mat never_;  // per-frame scratch (see Update)
  std::vector<int32_t> tap_offset_;  // a run's taps (region width + BilinearTaps::kPad)
  std::vector<uint32_t> tap_weight_;
  cv::Matx33d odometry_from_current_ = cv::Matx33d::eye();
  int serial_ = 0;
  bool have_previous_ = false;
};

}  // namespace avm
