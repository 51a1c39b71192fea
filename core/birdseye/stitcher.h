#pragma once
// The bird's-eye view: four camera images stitched onto the ground plane.
// Everything geometric is computed once from the rig (a lookup table per camera);
// per frame stitching is one pass of fixed-point bilinear sampling with the
// photometric gains and blending (BilinearTaps).

#include <array>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "core/birdseye/bev_geometry.h"
#include "core/birdseye/bilinear_taps.h"
#include "core/birdseye/ground_projector.h"
#include "core/birdseye/vignetting.h"

namespace avm {

enum class SeamBlend {
  kWeighted,  // weights fall off towards each camera's border (downward-view paper)
  kNarrow,    // a narrow band around the seam line (less ghosting of tall objects)
};

struct StitchOptions {
  SeamBlend blend = SeamBlend::kWeighted;
  // Each camera only covers its own side of the car (front: ahead of the front
  // bumper, left: left of the body, ...), so the cameras overlap only in the four
  // corners, as production AVMs and the surround-view project do; off, every
  // camera covers everything it sees (a 190-degree lens sees most of the BEV).
  bool sectors = true;
  double narrow_band_px = 24;   // kNarrow: width of the blend band across the seam [px]
  double border_margin_px = 2;  // a camera pixel must lie this far inside its image [px]
  bool equalize = true;         // per-camera, per-channel gains solved from the overlaps
  double gain_sigma_n = 10.0;   // equalisation: intensity noise sigma [grey levels] (OpenCV's)
  double gain_sigma_g = 1.0;    // equalisation: prior sigma of a gain around 1 (OpenCV: 0.1, too stiff for +-20 % exposure)
  int gain_stride = 12;         // use every k-th overlap pixel for the gain solve
  double gain_agreement_levels = 24;  // after the first solve, keep overlap pixels whose
                                      // corrected views differ less than this [grey levels]
  cv::Vec3b unknown_bgr = {255, 0, 255};  // colour of pixels no camera sees
  // Anti-aliasing: each camera image is kept at mip_levels resolutions (each a
  // 2x2 area average of the one before, cv::resize INTER_AREA), and a BEV pixel
  // samples the coarsest level at which neither axis of its footprint in the
  // image (the lookup table's Jacobian) is shorter than a pixel, as a GPU's
  // mipmapping picks a level. Near the car a BEV pixel of 1 cm spans 2-4
  // camera pixels, and one bilinear sample of the full image aliases the
  // ground's fine texture. 1: always the full image. Fewer for images too
  // small to halve that often.
  int mip_levels = 3;
  // SetVignetting is taken (the pipeline hands it the near-obstacle
  // detector's estimate); off, the BEV keeps the lenses' falloff and
  // SetVignetting changes nothing.
  bool undo_vignetting = true;
  void Check() const;
};

// One stitched frame.
struct BevFrame {
  cv::Mat bgr;      // CV_8UC3 at the BEV geometry
  cv::Mat unknown;  // CV_8U, 255 where no camera sees the ground (under the car, out of view)
  std::array<cv::Vec3d, 4> gains;  // per camera, per channel (B, G, R); 1 without equalisation
                                   // (applied to 1/256, at most 8: QuantizeGain)
};

class BevStitcher {
 public:
  // Throws std::invalid_argument on bad options or geometry.
  BevStitcher(const BevRig& rig, const BevGeometry& bev, const StitchOptions& options = {});

  // Stitches four images (indexed by CameraId, CV_8UC3 of each camera's size);
  // throws std::invalid_argument naming the camera for a wrong size or type.
  // A camera marked unavailable (its image may be empty) contributes nothing:
  // its own pixels become unknown, its overlaps come from the other camera alone,
  // and it takes no part in the gain solve.
  // `prior_gains` (the previous frame's, say) seeds the robust gain solve: overlap
  // pixels are judged against them from the start, so an obstacle filling a
  // corner cannot pull the first solve off.
  void StitchInto(const std::array<cv::Mat, 4>& images, BevFrame* out,
                  const std::array<bool, 4>& available = {true, true, true, true},
                  const std::array<cv::Vec3d, 4>* prior_gains = nullptr) const;
  BevFrame Stitch(const std::array<cv::Mat, 4>& images) const;

  // Undoes the lenses' vignetting (core/birdseye/vignetting.h) in every sample
  // from now on, towards each camera's axis, the gain solve's included: in the
  // corners both cameras see the ground near their rims, each at its own
  // angle, and one gain per camera cannot make the two agree. `widest_rad`:
  // the falloff is held past this off-axis angle (the widest the estimate
  // saw). A model that changes no sample by 1 % or more (kVignettingDeadBand)
  // switches it off, so the stitch is then the plain one, byte for byte and in
  // cost. Needs the cameras' intrinsics (GroundProjector::OffAxis) and
  // StitchOptions::undo_vignetting; without them it is off whatever the
  // model. Returns whether it is on. The first call computes each sample's
  // off-axis angle (a pass over the taps), later ones only its factor.
  bool SetVignetting(const Vignetting& v, double widest_rad);
  // What the samples undo now (zero when off).
  const Vignetting& vignetting() const { return vignetting_; }
  static constexpr double kVignettingDeadBand = 0.01;

  // One camera alone on the BEV (no gains, no blending; black where it does not
  // see the ground): for seam checks and reports.
  // Any image type; INTER_NEAREST for label images (instance ids).
  cv::Mat ProjectCamera(CameraId camera, const cv::Mat& image, int interpolation = cv::INTER_LINEAR) const;

  const BevGeometry& geometry() const { return bev_; }
  // Per pixel, the camera with the larger blend weight (CameraId), 255 where none.
  const cv::Mat& dominant_camera() const { return dominant_; }
  // Per camera, 255 where it sees the ground (before blending).
  const std::array<cv::Mat, 4>& coverage() const { return coverage_; }
  // 255 on the car's footprint.
  const cv::Mat& body_mask() const { return body_; }
  // The cells of a grid laid over a camera's image (grid.width x grid.height
  // equal cells) that hold a pixel the BEV takes from that camera: where dirt on
  // its lens shows in the BEV. CV_8U, 255 for such cells.
  cv::Mat ImageCellsUsed(CameraId camera, cv::Size grid) const;

 private:
  // Runs of consecutive BEV pixels whose samples (taps) are consecutive too.
  struct Run {
    int32_t bev, sample, length;
  };
  struct OverlapRun {
    int32_t bev, sample_a, sample_b, length;
    int32_t weight;  // first entry in overlap_weight_
    uint8_t src_a, src_b;  // sources (camera and level)
  };
  // The overlap samples the gain solve uses (every gain_stride-th), per camera pair.
  struct GainPair {
    uint8_t cam_a = 0, cam_b = 0;  // cam_a < cam_b
    BilinearTaps taps_a, taps_b;
    std::vector<int32_t> bev;  // the BEV pixel of each sample
    std::vector<uint16_t> factor_a, factor_b;  // SetVignetting's, empty when off
    mutable std::vector<uint8_t> bgr;  // this frame's samples of one side, 3 bytes each
    // This frame's samples, one plane per side and channel (B, G, R of a, then of b),
    // as floats: the passes compare gained values and sum the kept ones.
    mutable std::array<std::vector<float>, 6> planes;
  };

  // Fills prefetch_lines_, prefetch_begin_ and prefetch_at_ from the runs, and
  // gain_lines_ from the gain pairs.
  void BuildPrefetch();
  void SolveGains(const std::array<const uint8_t*, 4>& images, const std::array<bool, 4>& available,
                  const std::array<cv::Vec3d, 4>* prior, std::array<cv::Vec3d, 4>* gains) const;

  BevGeometry bev_;
  StitchOptions options_;
  std::array<std::shared_ptr<const GroundProjector>, 4> cameras_;
  // Vignetting: per source, each tap's off-axis angle (OffAxisCode; computed
  // on the first SetVignetting) and factor (empty when off).
  std::vector<std::vector<uint16_t>> off_axis_, factor_;
  std::vector<std::array<std::vector<uint16_t>, 2>> pair_off_axis_;  // per gain pair, side
  Vignetting vignetting_;
  // Samples come from sources: camera c at mip level l is source c * levels_ + l.
  int levels_ = 1;
  int Source(int camera, int level) const { return camera * levels_ + level; }
  int CameraOf(int source) const { return source / levels_; }
  std::vector<BilinearTaps> taps_;  // per source, its samples in BEV order
  std::vector<std::vector<Run>> exclusive_;  // per source, pixels one camera alone covers
  std::vector<OverlapRun> overlaps_;             // pixels two cameras blend
  std::vector<uint16_t> overlap_weight_;         // per overlap pixel, cam_a's weight of 256 (padded)
  std::vector<GainPair> gain_pairs_;
  std::vector<Run> unknown_runs_;                // pixels no camera covers (sample unused)
  cv::Mat unknown_;
  std::vector<uint8_t> unknown_row_;             // a BEV row of options_.unknown_bgr
  cv::Mat dominant_;
  cv::Mat body_;
  std::array<cv::Mat, 4> coverage_;
  std::array<cv::Mat, 4> full_map_x_, full_map_y_;  // per camera over the whole BEV, -1 where unseen
  std::array<cv::Size, 4> image_size_;
  std::vector<cv::Size> level_size_;  // per source, its image size
  // The full images' 64-byte blocks the sampling reads, block by block of its
  // work in the order StitchInto does it (exclusive runs source by source,
  // then the overlaps; the two must stay in step): block k's lines are
  // prefetch_lines_[prefetch_begin_[k] .. prefetch_begin_[k + 1]), each
  // camera << 30 | byte offset of the block, and it starts prefetch_at_[k]
  // BEV pixels into the work.
  std::vector<uint32_t> prefetch_lines_;
  std::vector<size_t> prefetch_begin_;
  std::vector<int64_t> prefetch_at_;
  std::vector<uint32_t> gain_lines_;  // the same for the gain solve's samples, all in one (none without equalize)
  mutable std::vector<cv::Mat> levels_scratch_;  // this frame's mip levels, per source (level 0 unused)
  std::vector<cv::Rect> level_rows_;  // per source at level > 0, the part of the level the taps read
};

}  // namespace avm
