#pragma once
// Pyramidal Lucas-Kanade tracking on pyramids built by
// cv::buildOpticalFlowPyramid (with derivatives). It is
// cv::calcOpticalFlowPyrLK's algorithm with its fixed-point arithmetic (14-bit
// bilinear weights, the window's grey in 1/32 levels, its Scharr derivatives,
// the same minimum-eigenvalue test and stopping rules), with one window row of
// up to 15 pixels in one AVX2 register and exact integer sums where the
// library sums in floats. The library's 128-bit kernel took about 60 % of the
// ego-motion stage; this one tracks the same points to within its stopping
// tolerance (klt_test) at a fraction of the cost (docs/motion.md).
// Windows wider than 15 px, CPUs without AVX2 and pyramids without the padding
// below call the library itself.

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

namespace avm {

// Padding (px, each side) that every level of the pyramids needs for the
// vector path: pass cv::Size(KltPyramidPadding(w), ...) as the window of
// cv::buildOpticalFlowPyramid (it only sets the padding there).
int KltPyramidPadding(int window_px);

// Tracks each `from` point (level-0 pixels of `from_pyramid`) into
// `to_pyramid`, starting at `to` (OPTFLOW_USE_INITIAL_FLOW), over `levels`
// pyramid levels above the image. `to` receives the tracks, `status` 1 where
// a track was found: cv::calcOpticalFlowPyrLK's contract with
// OPTFLOW_USE_INITIAL_FLOW, no error output and its default eigenvalue
// threshold (1e-4).
void TrackKlt(const std::vector<cv::Mat>& from_pyramid, const std::vector<cv::Mat>& to_pyramid,
              const std::vector<cv::Point2f>& from, std::vector<cv::Point2f>& to, std::vector<uint8_t>& status,
              int window_px, int levels, const cv::TermCriteria& term);

// Whether TrackKlt runs its own kernel for this window on this CPU (else the
// library's). It follows BilinearTaps::UsesVectorPath (AVX2, and ForceScalar
// off), as the project's other vector loops do.
bool KltUsesVectorPath(int window_px);

}  // namespace avm
