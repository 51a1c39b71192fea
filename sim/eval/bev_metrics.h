#pragma once
// The evaluator's view of a BEV frame: the only code that sees both the
// pipeline's output and the truth.

#include <vector>

#include "core/birdseye/stitcher.h"
#include "core/obstacles/near_obstacles.h"
#include "sim/render/renderer.h"
#include "sim/scene/world.h"

namespace avm::sim {

struct BevFrameMetrics {
  double psnr_db = 0;               // over ground pixels the BEV sees (objects excluded)
  double worst_tile_shift_px = 0;   // phase correlation per 1 m tile within near_m of the body
  int tiles = 0;                    // tiles that entered the shift figure
  double seen_fraction = 0;         // of the BEV outside the car's footprint
  cv::Mat off_ground;               // CV_8U, 255 where the BEV pixel does not show clean ground (truth)
};

struct BevMetricsOptions {
  double near_m = 2.0;      // tiles within this distance of the body count for the shift [m]
  int tile_px = 100;        // tile side [px]
};

// `ground` and `objects` are the truth top views at the BEV geometry (ground only,
// ground plus objects); `camera_ids` the cameras' instance-id truth buffers. A BEV
// pixel counts as ground only where the top view shows ground and no camera that
// covers it looks at an object there (an obstacle's projection smears over the
// ground behind it). `stitcher` supplies the lookup tables.
BevFrameMetrics EvaluateBev(const BevFrame& bev, const TopView& ground, const TopView& objects,
                            const std::array<cv::Mat, 4>& camera_ids, const BevStitcher& stitcher,
                            const BevRig& body, const BevMetricsOptions& options = {});

// Truth height of what each BEV pixel shows: the surface point that the pixel's
// dominant camera sees on its ray towards that ground point (from the camera's
// distance buffer), as a height above the ground [m]; NaN where no camera sees
// the pixel or the ray hits nothing. A feature on an obstacle's foot is at
// height 0 and moves with the ground; one 10 cm up does not.
class SurfaceHeightTruth {
 public:
  // `stitcher`: lookup tables from the scenario's (true) rig; kept by reference.
  SurfaceHeightTruth(const Rig& rig, const BevStitcher& stitcher);
  cv::Mat Heights(const std::array<cv::Mat, 4>& distance_m) const;  // CV_32F at the BEV geometry

 private:
  const BevStitcher& stitcher_;
  std::array<cv::Mat, 4> ray_z_;  // per camera pixel: z of the unit ray in the vehicle frame
  std::array<double, 4> camera_z_m_{};
};

struct UnderbodyFrameMetrics {
  double filled_fraction = 0;  // of the under-car region
  double psnr_db = -1;         // over filled ground pixels; -1 none
  // Where the under-car ground sits against truth: the shift of the best
  // normalised correlation of its ground pixels with the truth (sub-pixel), in
  // BEV px (+x right, +y down); -1 magnitude when not fully filled.
  double shift_px = -1;
  cv::Point2d shift = {0, 0};
  double seen_fraction = -1;  // of the region, ground some camera had seen (SeenGround); -1 not known
};

// The under-vehicle view against the ground-only truth top view `ground` (lit
// as the view saw it, see ObservedLighting). `objects` masks out pixels where
// the truth shows an object (the pad):
// from the PSNR and from the position, which correlates only the ground the
// composite shows with the truth's ground, searched up to `max_shift_px` away
// (a shift at that bound means "that far or more").
UnderbodyFrameMetrics EvaluateUnderbody(const cv::Mat& composite, const cv::Rect& region, const cv::Mat& observed,
                                        const TopView& ground, const TopView& objects, int max_shift_px);

// The ground under the car lit as the under-vehicle view last saw it. History
// shows ground that was seen inside the ego car's own shadow (reversing away
// from the sun, sweeping a side over it while turning) dark, and rightly so;
// against unshadowed truth that would read as a wrong picture. Per frame this
// keeps how much the ego car's shadow darkened the ground around the car
// (truth with it over truth without it); a pixel the view says it saw `age`
// ago is compared with the unshadowed truth darkened as its ground was then.
class ObservedLighting {
 public:
  // `region`: the under-car rectangle (BEV px); the kept crops reach `margin_m` past it.
  ObservedLighting(const BevGeometry& bev, const cv::Rect& region, double margin_m);
  // This frame's truth top views with and without the ego car's shadow (CV_8UC3, BEV size).
  void Add(double t_s, const Eigen::Isometry3d& world_from_vehicle, const cv::Mat& shadowed, const cv::Mat& unshadowed);
  // `unshadowed` (BEV size) with the region's observed pixels darkened as
  // their ground was at t_s - age_s (the view's ages over the region); pixels
  // whose frame is not kept stay unshadowed. Drops the frames no pixel refers to.
  cv::Mat LitTruth(double t_s, const Eigen::Isometry3d& world_from_vehicle, const cv::Mat& unshadowed,
                   const cv::Mat& observed, const cv::Mat& age_s);

 private:
  struct Frame {
    double t_s;
    Eigen::Isometry3d world_from_vehicle;
    cv::Mat factor;  // CV_8UC3 over crop_: shadowed / unshadowed x 255
  };
  BevGeometry bev_;
  cv::Rect region_, crop_;
  std::vector<Frame> frames_;
};

// Which ground under the car some camera had seen before (truth poses): all
// the under-vehicle view can show. Each frame's seen pixels near the car (the
// region grown by `margin_m`) are kept in a world grid at the BEV's
// resolution, over the extent of the scenario's poses; the ground a turning
// car still covers when its origin has driven a car length was never seen, and
// this says how much that is.
class SeenGround {
 public:
  // `poses`: every frame's world_from_vehicle (the grid's extent). Grids over
  // 64 M cells are not kept (SeenFraction then says -1).
  SeenGround(const BevGeometry& bev, const cv::Rect& region, double margin_m, const std::vector<Eigen::Isometry3d>& poses);
  // Fraction of the region whose ground an earlier Add saw; -1 without a grid.
  double SeenFraction(const Eigen::Isometry3d& world_from_vehicle) const;
  // A delivered frame's BEV unknown mask (CV_8U, BEV size, 255 where no camera sees).
  void Add(const Eigen::Isometry3d& world_from_vehicle, const cv::Mat& unknown);

 private:
  Eigen::Matrix3d GridFromPixel(const Eigen::Isometry3d& world_from_vehicle) const;
  BevGeometry bev_;
  cv::Rect region_, crop_;
  Eigen::Vector2d origin_m_ = Eigen::Vector2d::Zero();  // world point of grid px (0, 0)
  cv::Mat grid_;  // CV_8U: 255 where seen
};

// Near-obstacle truth of one corner (issue 8: "is any object part higher than
// 5 cm inside the region? its closest footprint point to the car"): an object
// whose parts higher than kNearObstacleMinHeightM have a footprint that meets
// the detector's region, and that footprint's point nearest to the body. A
// cone's 3 cm base plate is not such a part, nor the low flanks of a speed
// bump (until session 15 the whole object's footprint counted).
// A long object (a footprint whose longer side is at least kLongObjectM and
// within kLongObjectDeg of the vehicle's x or y axis: a curb or a fence, a
// parked car beside the car, a speed bump across its path) has no single
// closest point; what locates it is its near edge's distance out from the
// body's side (along x) or from the bumper (along y).
inline constexpr double kNearObstacleMinHeightM = 0.05;
inline constexpr double kLongObjectM = 1.0;
inline constexpr double kLongObjectDeg = 20.0;
enum class TruthShape { kCompact, kAlongSide, kAcross };
struct CornerTruth {
  bool present = false;
  Eigen::Vector2d closest_m = Eigen::Vector2d::Zero();  // vehicle frame
  double distance_m = -1;                               // from the body
  // The shape of the object that holds the closest point, and for a long one
  // its near edge inside the region: the smallest offset out from the side
  // (kAlongSide: lateral) or out from the bumper (kAcross: longitudinal) over
  // its footprint there [m].
  TruthShape shape = TruthShape::kCompact;
  double edge_m = 0;
};
// Indexed by Corner; a corner without a region is absent.
std::array<CornerTruth, 4> EvaluateCornerTruth(const World& world, double t_s, const Eigen::Isometry3d& world_from_vehicle,
                                               const BevGeometry& bev, const NearObstacleDetector& detector,
                                               const BevRig& body);

}  // namespace avm::sim
