#pragma once
// Wireless-charging pad alignment: find the ground pad in the composite BEV
// (also under the car, from the under-vehicle view), give its centre and yaw in
// the vehicle frame, the receiver coil's offset from it and a guidance message.
//
// The pad is a known design, like a fiducial: a light rectangle inside a dark
// border with a coil ring at the centre and an arrow towards its +x end. The
// detector knows that design (PadDesign), never where a pad is.

#include <functional>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "core/birdseye/bev_geometry.h"
#include "core/pipeline/stage_status.h"

namespace avm {

struct PadDesign {
  double light_length_m = 0.54, light_width_m = 0.44;  // the light field inside the border [m]
  double border_m = 0.03;                              // dark band around it [m]
  double arrow_from_centre_m = 0.21;                   // arrow centre on +x [m]
  // Height of the top above the ground [m]. The BEV projects the top onto the
  // ground along the viewing camera's rays, so it appears pushed away from that
  // camera by top_height / (camera height - top_height) of its distance (7 % for
  // a 4.5 cm pad seen from 0.65 m); the finder undoes this where it knows the
  // camera. 0: a flat pad.
  double top_height_m = 0.045;
};

struct PadOptions {
  PadDesign design;
  double search_half_m = 3.5;       // search this far around the footprint centre [m]
  double track_half_m = 0.6;        // after a find, search this far around it [m]
  int idle_search_every = 5;        // with no pad in view, search the whole window every this many frames
  double size_tolerance = 0.25;     // candidates: accepted relative size error of the light field (ECC verifies)
  // ... and the least share of its rectangle the light field's outline must
  // fill. Where two cameras' views of the raised top blend (a corner of the
  // live BEV) the outline is ragged: 0.65-0.68 for nod_charging_pad's pad 0.4
  // m from the front-left corner at full size, 0.75-0.79 at CI size. Both the
  // coil alignment and the near-obstacle detector's pad search use it; 0.8
  // -> 0.6 left the pad scenes' final poses at full size unchanged.
  double candidate_fill = 0.6;
  // Far out in the BEV the pad is blurred, and where two views of its raised
  // top blend it is doubled: its dark ring then cuts the light field into
  // pieces that fill too little of their rectangle (generated scenario 115 of
  // seed 7, a pad 4.2-5 m ahead at CI size: pieces 23-28 x 17 px filling
  // 29-41 %, against a 27 x 22 px field). The candidates are therefore also
  // taken from the light patches with dark gaps this wide closed, by a square
  // (a disc took 0.89 ms against 0.23 over the alignment's 7 m window at 1
  // cm, for the same detections on seed 7's 38 pad scenarios); 0: not [m].
  double bridge_m = 0.1;
  // The ECC fit of the pad's template stops after this many iterations (or
  // when the correlation gains less than 1e-4). On the BEV's mip levels the
  // fit creeps on for 25-30 iterations where the pose has long settled: full
  // size, 30 -> 10 changed the final pose of pad_approach by 0.01 mm and
  // 0.005 degrees, pad_offset and pad_reverse not at all, and its median stage
  // time went 2.76 -> 1.13 ms.
  int ecc_iterations = 10;
  // Aligned when the coil is within this box of the pad centre.
  double tolerance_longitudinal_m = 0.05, tolerance_lateral_m = 0.05, tolerance_yaw_deg = 3.0;
  void Check() const;
};

struct PadResult {
  StageStatus status = StageStatus::kUnavailable;
  std::string reason;
  Eigen::Vector2d centre_m = Eigen::Vector2d::Zero();  // pad centre in the vehicle frame
  double yaw_rad = 0;                                  // pad +x against the vehicle's +x
  // The parallax correction applied to the centre (see PadDesign::top_height_m)
  // [m], zero when the viewing camera is not known.
  Eigen::Vector2d parallax_m = Eigen::Vector2d::Zero();
  // Coil -> pad: how far the car must still move (forward, left) and turn.
  double longitudinal_m = 0, lateral_m = 0, yaw_offset_rad = 0;
  bool aligned = false;
  std::string guidance;  // "0.42 m forward, 0.06 m left"
  double ms = 0;
};

// Where the camera that saw a ground point (vehicle frame [m]) was, in the
// current vehicle frame [m]; nullopt when not known.
using ObserverLookup = std::function<std::optional<Eigen::Vector3d>(const Eigen::Vector2d& ground_m)>;

class PadAligner {
 public:
  // `coil_in_vehicle`: the receiver coil's ground position; `car_centre_m` the
  // footprint centre the search is centred on.
  PadAligner(const BevGeometry& bev, const Eigen::Vector2d& coil_in_vehicle, const Eigen::Vector2d& car_centre_m,
             const PadOptions& options = {});
  // `composite`: CV_8UC3 BEV with the under-vehicle view; `unknown`: CV_8U, 255
  // where nothing is known (may be empty). Once a pad is found, the next frames
  // search only around where it was (the car moves little between frames) and
  // fall back to the whole search window when it is lost. `observer`, when
  // given, says which camera saw each point of the pad (UndoParallax).
  PadResult Find(const cv::Mat& composite, const cv::Mat& unknown, const ObserverLookup& observer = {});

  // Every pad in `window` (BEV px) of a BEV image, without tracking or the
  // parallax correction (poses as the BEV shows them): what the near-obstacle
  // detector is told lies flat on the ground.
  std::vector<PadResult> FindAll(const cv::Mat& bev_bgr, const cv::Mat& unknown, const cv::Rect& window) const;

  // Moves a found pad's centre back along the viewing rays to the height of
  // its top (PadDesign::top_height_m), where `observer` knows the camera;
  // sets parallax_m. Find applies it to its own result.
  void UndoParallax(PadResult& r, const ObserverLookup& observer) const;

  // "0.42 m forward, 0.06 m left" (or "back", "right"; "aligned" inside the box).
  static std::string Guidance(double longitudinal_m, double lateral_m, bool aligned);
  // The coil -> pad offsets and verdict for a pad pose (also what the evaluator
  // applies to the truth pose).
  void Offsets(PadResult& r) const;

 private:
  BevGeometry bev_;
  Eigen::Vector2d coil_, car_centre_;
  PadOptions options_;
  PadResult Search(const cv::Mat& composite, const cv::Mat& unknown, const cv::Rect& window) const;
  // Every pad ECC verifies in `window` (BEV px), with its correlation.
  std::vector<std::pair<double, PadResult>> SearchAll(const cv::Mat& composite, const cv::Mat& unknown, const cv::Rect& window) const;
  // A verified fit (template px -> window px) as a pose, the arrow picking the +x end.
  PadResult Pose(const cv::Mat& grey_f, const cv::Rect& window, cv::Matx23f warp) const;

  cv::Rect search_;  // BEV px
  cv::Mat template_;         // the design at the BEV's scale (CV_32F)
  cv::Point2d template_centre_;  // the pad centre in template px
  std::optional<cv::Point2d> last_px_;  // where the pad was last frame
  int idle_frames_ = 0;                 // frames since the last whole-window search without a pad
};

}  // namespace avm
