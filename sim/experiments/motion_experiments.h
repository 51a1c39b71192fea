#pragma once
// The downward-view paper's design experiments (section VII, Table I, Fig. 10,
// Fig. 11), rerun on rendered BEV clips with exact relative-motion truth:
// which corner detector to track, how many frames the forward-backward check
// needs, and how many RANSAC iterations are enough. Each experiment also says
// what the paper could not: how many of the tracks were actually right.

#include <array>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/birdseye/bev_geometry.h"
#include "core/geometry/pose.h"
#include "core/motion/ego_motion.h"

namespace avm::sim {

// A BEV clip as the ego-motion stage sees it, with the truth beside it.
struct BevClip {
  std::string name;
  BevGeometry bev;
  std::vector<cv::Mat> grey;     // CV_8U per frame
  std::vector<cv::Mat> unknown;  // CV_8U per frame, 255 where no camera sees the ground
  // Per frame, the current vehicle pose in the previous vehicle frame (truth);
  // the first frame's is the identity.
  std::vector<Motion2> truth_step;
  // Where truth puts, in frame f - 1, the ground under BEV pixel p of frame f.
  cv::Point2f TruthPrevious(int f, const cv::Point2f& p) const;
};

// Table I: features detected per detection (up to 100 per ROI) and frames a
// feature is tracked by plain pyramidal KLT (lost when KLT loses it or it leaves
// the ROI; a new set is detected when 10 or fewer remain, as in the paper).
// Past the paper: frames tracked correctly (until the track is more than 1 px
// from where truth carries its first position).
struct DetectorRow {
  std::string detector;                // "Harris", "SIFT", "ORB", "Shi-Tomasi"
  double detected_per_detection = 0;   // mean over detections (both ROIs)
  double frames_tracked = 0;           // mean over features (those alive at the end counted to the end)
  double frames_tracked_correctly = 0; // mean over features
  int detections = 0, features = 0;
};
std::vector<DetectorRow> RunTable1(const BevClip& clip, const EgoMotionOptions& options);

// Fig. 10: forward-backward errors detected with k = 1..max_k frames, over
// tracks with max_k frames of history; as the paper, as a share of those
// detected at max_k. Past the paper: which tracks are truly wrong (more than
// 2 px from where truth carries their position of max_k frames ago), how many
// of them each k catches, how many right tracks it drops, and what it costs.
struct FbRow {
  int k = 0;
  int flagged = 0;             // tracks with a forward-backward error >= threshold over k frames
  double share_of_max_k = 0;   // flagged / flagged at max_k (the paper's y axis)
  int wrong_caught = 0;        // flagged and truly wrong
  int right_dropped = 0;       // flagged but right
  double ms_per_frame = 0;     // backward tracking for this k, per frame
};
struct FbExperiment {
  int tracks = 0, wrong = 0;   // tracks examined, of which truly wrong
  std::vector<FbRow> rows;
};
FbExperiment RunFig10(const BevClip& clip, const EgoMotionOptions& options, int max_k = 10);

// Fig. 11: RANSAC iterations against the best inlier count of a similarity
// (2-point samples, 1 px), as a share of the count at max_iterations, averaged
// over frames and `trials` random runs. OpenCV's estimateAffinePartial2D stops
// early once its confidence is reached, so a fixed count is not possible with
// it: the loop here draws exactly N samples. Input: the forward KLT pairs of
// each frame that pass the forward-backward check (k = fb_frames), before any
// obstacle filter. Past the paper: the share of the truth inliers (pairs within
// 1 px of where truth moves them) and the motion error of the best model.
struct RansacRow {
  int iterations = 0;
  double share_of_max = 0;        // mean best count / mean best count at max_iterations
  double share_of_truth = 0;      // mean best count / truth inliers
  double trans_rms_mm = 0;        // of the best model, refitted to its inliers, against truth
  double trans_median_mm = 0;     // the same, median over frames and trials
  int frames = 0;                 // frames that took part
};
std::vector<RansacRow> RunFig11(const BevClip& clip, const EgoMotionOptions& options, const std::vector<int>& iterations,
                                int trials = 50, uint64_t seed = 1);

}  // namespace avm::sim
