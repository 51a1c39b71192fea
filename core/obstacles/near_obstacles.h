#pragma once
// Near-obstacle detection in the four overlap corners (NOD-AVM): each of the two
// cameras that see a corner projected onto the ground separately, normalised,
// differenced; what is not on the ground disagrees between the two views.

#include <algorithm>
#include <array>
#include <cstring>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "core/birdseye/bev_geometry.h"
#include "core/birdseye/bilinear_taps.h"
#include "core/birdseye/ground_projector.h"
#include "core/birdseye/vignetting.h"
#include "core/geometry/pose.h"
#include "core/pipeline/stage_status.h"

namespace avm {

enum class Corner { kFrontLeft = 0, kFrontRight = 1, kRearLeft = 2, kRearRight = 3 };
inline constexpr std::array<Corner, 4> kAllCorners = {Corner::kFrontLeft, Corner::kFrontRight, Corner::kRearLeft,
                                                      Corner::kRearRight};
const char* CornerName(Corner c);  // "front_left", ...
// The two cameras that see a corner.
std::array<CameraId, 2> CornerCameras(Corner c);
inline bool IsFront(Corner c) { return c == Corner::kFrontLeft || c == Corner::kFrontRight; }
inline bool IsLeft(Corner c) { return c == Corner::kFrontLeft || c == Corner::kRearLeft; }
// How far a vehicle-frame ground point lies out from the body's side on the
// corner's side (lateral) and out from its bumper (longitudinal) [m]: what
// CornerResult::lateral_m and longitudinal_m measure.
double LateralOffset(const BevRig& rig, Corner c, const Eigen::Vector2d& g);
double LongitudinalOffset(const BevRig& rig, Corner c, const Eigen::Vector2d& g);

// Per cell of a row of n BGR cells (the views a and b at a point, qa and qb
// each view's ground past it): the mean absolute difference of the three
// channels between a and b, a and qa, b and qb (interleaved in `diffs`, three
// bytes per cell), and the channels' mean of a and of b (`greys`, two per
// cell), each rounded to the nearest grey level (a sum of three over 3 is never
// half way). Interleaved, so that one box filter and one erosion and dilation
// take them all. SIMD (AVX2 where the CPU has it, else OpenCV's), the same
// integers as the scalar tail. The outputs may not overlap the inputs.
void CellDifferences(const uint8_t* a, const uint8_t* b, const uint8_t* qa, const uint8_t* qb, int n, uint8_t* diffs,
                     uint8_t* greys);

// The log of the brightness ratio of grey view a over b (CV_8UC1, the same
// size) on the ground they share (mask, CV_8UC1, non-zero: shared), from
// every other cell of every other row that both see from 20 to 250 grey
// levels: the mode of the cells' log ratios (in 1/100 bins over +-0.4,
// smoothed), refined by their mean within 0.02 of it. Obstacles, which the two
// views see differently, scatter; the ground piles up at one ratio. 0 when
// fewer than 100 cells make the mode (or none is bright enough to tell). The
// same value on both paths (AVX2 where the CPU has it).
double GroundRatio(const cv::Mat& a, const cv::Mat& b, const cv::Mat& mask);

// Per cell of a row of n, after the 3 x 3 box filter of CellDifferences'
// `diffs` and the 3 x 3 erosion (`lo`) and dilation (`hi`) of its `greys`:
// `mark` is or-ed into `out` where the cell is valid (non-zero), not on a known
// flat object (`on_flat` zero; may be null), the views agree (d_ab <= agree),
// each differs from its ground past the point by `contrast` more (min(d_a,
// d_b) - d_ab >= contrast) and both show `structure` of grey range; other
// cells keep their value. (The detector marks 1 for its presence layers, so
// that 255 says some locating layer marked the cell.) With `best_agree` (may
// be null) such a cell's value there becomes the smaller of it and d_ab: over
// the layers, how well the views agree where the cell stands (the caller
// compares it with the reference plane's). With `occluding` (may be null)
// `mark` is also or-ed in there at every cell that passes all but the
// structure test: something at the point hides the ground from both cameras,
// a plain surface too. Returns whether some cell passes all but the
// structure test. Neither out, best_agree nor occluding may overlap the
// inputs (out and occluding may be one buffer).
bool MarkStanding(const uint8_t* diffs, const uint8_t* lo, const uint8_t* hi, const uint8_t* valid, const uint8_t* on_flat,
                  int n, int agree, int contrast, int structure, uint8_t* out, uint8_t* best_agree = nullptr,
                  uint8_t* occluding = nullptr, uint8_t mark = 255);

// The detector's 3 x 3 filters, without the library's cost per call (on a
// corner's few thousand cells it outweighed the arithmetic), the same bytes as
// the library's on a whole image: `dst` = cv::blur(src, {3, 3}) (CV_8UC1..4,
// the default BORDER_REFLECT_101: round(sum / 9)); `lo` and `hi` = cv::erode
// and cv::dilate of `src` with a 3 x 3 square and the default border (cells
// outside the image take no part; BORDER_REPLICATE gives the same). On a
// region of a larger image the library reads the cells around the region;
// these do not. Either of lo and hi may be null. dst, lo and hi are
// (re)allocated; none may be src.
void BoxFilter3x3(const cv::Mat& src, cv::Mat& dst);
// cv::GaussianBlur(src, dst, {3, 3}, 0) of a CV_8UC1 image, the same bytes:
// the [1 2 1] x [1 2 1] / 16 kernel, rounded half up, BORDER_REFLECT_101.
void Gauss3x3(const cv::Mat& src, cv::Mat& dst);
void MinMax3x3(const cv::Mat& src, cv::Mat* lo, cv::Mat* hi);
// The opening of a CV_8UC1 image over 2 x 2 cells anchored at opposite
// corners, the same bytes as cv::erode with a 2 x 2 square anchored at (0, 0)
// followed by cv::dilate anchored at (1, 1), default borders (cells outside
// the image take no part), without the library's cost per call (session 37:
// the two calls took 3 % of a frame on the detector's 60 x 60 cells). dst is
// (re)allocated and may not be src.
void Open2x2(const cv::Mat& src, cv::Mat& dst);
// The ground views' difference that forgives a shift of one cell: per cell of
// two CV_8UC1 views z0 and z1 and each one's 3 x 3 erosion (lo) and dilation
// (hi), how far each view lies outside the other's range, the smaller of the
// two, and-ed with `mask`: min(max(z0 - hi1, lo1 - z0), max(z1 - hi0, lo0 -
// z1)) & mask, each subtraction saturated at 0 (the bytes of cv::subtract,
// cv::max, cv::min and cv::bitwise_and in one pass). dst is (re)allocated.
void ShiftTolerantDifference(const cv::Mat& z0, const cv::Mat& lo0, const cv::Mat& hi0, const cv::Mat& z1,
                             const cv::Mat& lo1, const cv::Mat& hi1, const cv::Mat& mask, cv::Mat& dst);

// Gained grey of n BGR pixels (AVX2 and FMA where BilinearTaps::UsesVectorPath()
// and the CPU has FMA, a scalar loop of the same arithmetic elsewhere):
// grey[k] = the nearest byte to m[2] r + (m[0] b + m[1] g), each step one
// fused float multiply-add, which is how cv::transform with the 1 x 3 matrix
// (m[0], m[1], m[2]) computes it on CPUs with AVX2 and FMA (bit for bit over
// every colour; its other code paths may round a grey the other way). Also
// the sum and the sum of squares of the greys where mask[k] is non-zero (mask
// may be null: none counted).
void GainedGrey(const uint8_t* bgr, int n, const float m[3], uint8_t* grey, const uint8_t* mask, int64_t& sum,
                int64_t& sum_sq);

// bytes[i] = min(255, (bytes[i] * factor[i] + 128) >> 8), i < n, factor[i] at
// most 1023 (a gain of 4 in 1/256): how the detector undoes vignetting in a
// sampled row (AVX2 where BilinearTaps::UsesVectorPath(), the same bytes).
void ScaleBytes(uint8_t* bytes, const uint16_t* factor, int n);

struct NearObstacleOptions {
  // The detector's own grid: the BEV's extent at this pitch or the BEV's own,
  // whichever is coarser (obstacles are tens of centimetres; the BEV's 1 cm
  // would cost four times as much for nothing) [m/px].
  double grid_m_per_px = 0.02;
  double max_distance_m = 1.5;   // the region reaches this far from the body [m]
  double min_distance_m = 0.05;  // and starts this far out (the body's own edge) [m]
  // The difference is computed over the region grown by this much (along the
  // flanks and outwards), so that a blob can be followed to its foot: only a
  // blob whose point nearest the body lies in the region counts. An object
  // beside the car smears into a corner in one camera's projection; its foot
  // does not [m].
  double search_margin_m = 0.8;
  // A blob whose foot lies this close to where one of the two cameras stops
  // seeing may go on into ground only the other sees: its foot is unknown and
  // it does not count (a smear of something beside the car) [m].
  double cut_margin_m = 0.12;
  int threshold_floor = 24;      // Otsu's threshold on the grey difference, never below this [grey levels]
  double on_area_m2 = 0.02;      // present from this much off-ground area (blobs with their foot in the region) ...
  double off_area_m2 = 0.01;     // ... until less than this (hysteresis)
  int agreement_every = 5;       // measure the views' agreement every this many frames (0: never)
  // Calibrations that know the cameras in 3-D decide by where things stand: the
  // two views are compared again on planes at these heights above the ground.
  // A point of an object at height h looks the same from both cameras on the
  // plane at h, and unlike the ground that each camera's ray would meet past it;
  // the region holds an obstacle when enough of its cells have such a point, and
  // the nearest of them is the closest point. (A ground-only calibration, like
  // the open surround-view project's homographies, decides by the blobs above.)
  // The lowest layer is 6 cm, just over the 5 cm an obstacle must stand: the
  // issue's 6 cm speed bump stands on it. A layer also answers for edges a few
  // centimetres below it, so the 4.5 cm charging pad's top edges stand there
  // too; pads are kept out as known flat objects (below). With 9 cm as the
  // lowest layer (sessions 6-14), full size: the bump wrong in 15 of its
  // corner-frames, 5 now; pooled accuracy 0.9590 -> 0.9656, false positives
  // the same 2 frames; 3 % more time [m].
  std::vector<double> layer_heights_m = {0.06, 0.09, 0.13, 0.18, 0.24, 0.31, 0.40, 0.50};
  // Layers higher up that count towards presence but locate nothing (the
  // corner is located by the cells of layer_heights_m); as every layer, each
  // only where it is under 0.9 of both cameras' heights (on our rig the front
  // camera's 0.65 m leaves the front corners 0.58 m, the rear's 0.95 m the
  // rear corners all four). On a car's plain flank the ground past each point
  // lies under the car itself, so the lower layers see the views agree there
  // and hide nothing; higher up these see its lights, trim and mirrors. They
  // run only where the lower layers found some cell hiding the ground and the
  // corner is still absent (so most frames skip them). They also stand in
  // front of such a flank where its horizontal lines run along the two
  // cameras' baseline, 0.2 m nearer than the car: as locating layers,
  // `nod_parked_cars` at CI size is located at 80 mm against 20. Session 30,
  // CI size, the 11 scenarios: 39 -> 25 wrong corner-frames (parked
  // cars 16 -> 4), the same false positives and localisation medians; run
  // wherever the corner is absent, 22 wrong but 0.15 ms more a frame; on the
  // ground views' 4 cm grid, 26 and a false positive more [m].
  std::vector<double> presence_layer_heights_m = {0.58, 0.66, 0.75, 0.84};
  int layer_agree = 16;      // the two views agree at a point: mean colour difference over 3 x 3 at most this ...
  int layer_contrast = 16;   // ... by this much less than each view differs from the ground past the point ...
  int layer_structure = 8;   // ... and both views show this much grey range there (not a plain surface) [grey levels]
  // Each camera's view past the point shows the ground where the other
  // camera's ray lands, which that camera may see far coarser (on the upper
  // layers its ray lands metres out): a line sharp in one view and smeared in
  // the other differs although nothing stands there. Where the camera would
  // need this much blur or more to see that ground as softly [px of its
  // image, standard deviation along the other's widest footprint], a cell
  // that hides the ground is tested again with that view softened (a line
  // blur of 5 taps, its standard deviation at most 4 px, the taps within
  // 5.7 px). See "Session 34: matched resolution past the point" in
  // docs/obstacles.md. Infinity: never.
  double soften_past_min_px = 0.5;
  double layer_reach_m = 0.6;      // the layers look this far around what the ground view finds off the ground (by threshold_floor) [m]
  // With layers the ground views only say where to look (and normalise the
  // two views, and check the calibration), so they are compared on a coarser
  // grid: every ground_step-th cell of the grid each way (1 to 4). Where
  // they say where to look their cells are not opened (a 3 x 3 opening at 4
  // cm would take a pedestrian's leg); elsewhere (off_fraction, Otsu's cells,
  // the overlay's blobs) over as many cells as span the grid's 3 x 3. The
  // layers stay on the grid. A ground-only calibration, which decides by the
  // ground views' blobs, compares them on the grid itself. 1: the grid.
  int ground_step = 2;
  // A layer also answers for edges a few centimetres below it (the lowest, 6
  // cm, for a cone's 3 cm base plate or a bump's flank), so the views are
  // also compared on a plane this high, under the 5 cm an obstacle must stand.
  // A standing cell whose views agree at least as well there may be such a
  // low part: it counts towards presence, but the closest point and the near
  // edge are taken from the other standing cells when there are any. CI size:
  // cones located 63 -> 45 mm (median), the bump 160 -> 60 mm, the same
  // detections. Deciding presence by the other cells alone loses detections
  // (pooled accuracy 0.9705 -> 0.9563). 0: no such plane [m].
  double reference_height_m = 0.03;
  // Inside the footprint of a known flat object (a charging pad the pad aligner
  // found, 4.5 cm high) layers up to this height do not count: they answer for
  // its top's edges (at CI size the 13 cm layer too: 32 -> 14 wrong frames of
  // the pad scene with the 9 cm layer alone left out, -> 12 up to 18 cm). Taller
  // layers still do (a cone standing on the pad); something under 14 cm lying
  // on a pad goes unseen [m]. On every layer, a cell through which both
  // cameras' rays go on to land on the footprint does not count either: both
  // see the pad there (session 32: the pad's top, its border and light field,
  // seen from the two cameras shifted towards each of them on the upper
  // layers, stood 15-25 cm outside the footprint). So a thing standing just
  // before a pad loses those of its cells: a cone at the footprint's edge 2 of
  // its 40 (CI size, front-right corner).
  double flat_layer_max_m = 0.14;
  double standing_on_m2 = 0.0048;  // present from this much standing area in the region (12 cells of 2 cm) ...
  double standing_off_m2 = 0.0024; // ... until less than this (hysteresis)
  // The structure test keeps a plain surface out of the standing cells, since
  // the free space in front of a plain wall agrees as well as the wall. But
  // wide agreement that hides the ground past it is something standing there
  // all the same: the plain side of a parked car beside ours, where 0-10
  // cells stand. The corner is also present from this much occluding area
  // (cells passing every test of the standing ones but the structure; 100
  // cells of 2 cm) until less than half of it, and located by those cells
  // when fewer stand than would decide alone (the few are often stray). The
  // issue's 11 scenarios: 63 -> 40 wrong corner-frames at CI size, 70 -> 36
  // at full size, the same false positives (7 and 3). At CI size a negative
  // had 113 occluding cells at most (beside the passing car, where 27 cells
  // stood: false already), the next 75; the plain sides mostly 280-1300 [m^2].
  double occluding_on_m2 = 0.04;
  double occluding_off_m2 = 0.02;
  // A corner present in the last frame stays present while some cell still
  // hides the ground (occludes, on any layer) and at least this many of the
  // last frame's located standing cells, carried into this frame by the
  // ego-motion as if they stood still, lie in the region: an object leaving
  // the region past the bumper, or one whose standing cells a frame loses, is
  // let go by where it was, not by one frame's count. For one frame at a
  // time: a carried frame's cells are not carried on. A corner present by
  // its occluding cells alone (a plain side) has no standing cells to carry.
  // Needs the motion (Process); 0: off.
  int carry_min_cells = 1;
  // A long object beside the car (a curb, a fence, a parked car's side along
  // the flank) or across its front or rear has no single closest point: every
  // point of its near edge is about as close. When the standing cells nearest
  // to the body, row by row of the grid (or column by column), span at least
  // long_min_m along the side (or the bumper) and fill half of that, the corner
  // also reports the edge's distance out from the body's side (or bumper): the
  // nearest that holds over long_run_m of consecutive rows, so that a stray
  // cell nearer than the object does not decide [m].
  double long_min_m = 0.5;
  double long_run_m = 0.06;
  // And only an edge that reaches along the body: one out from the side when
  // some of its rows lie beside the body or at most long_reach_m ahead of
  // the bumper's line (behind the rear one), one out from the bumper when
  // some of its columns lie within the body's width or at most long_reach_m
  // out from its side. (The regions reach about to those lines, not the
  // 0.3 m past them that their boxes allow: the front and rear cameras do not
  // see beside the car.) Cells wholly in the diagonal beyond the body's
  // corner, such as the rear face of a car parked beside or a row of cones,
  // are located by their closest point alone. Without this a fence along the
  // flank, whose cells fill each column of a front corner from the region's
  // near border, also made an edge across the bumper that is not there (CI
  // size: in all 74 of its detected corner-frames) [m].
  double long_reach_m = 0.1;
  // Vignetting (core/birdseye/vignetting.h): in a corner both cameras see the
  // ground far off their axes, each at its own angle, so the same ground looks
  // darker in one view than in the other by a ratio that varies over the
  // corner and that the BEV's one gain per camera does not take out. It is
  // estimated from the four corners' ground views every this many frames
  // (the first frame included; 0: never, and nothing is undone) and undone in
  // every view the detector samples. Needs the cameras' intrinsics
  // (GroundProjector::OffAxis).
  int vignetting_every = 5;
  // The two views' intensities normalised per corner and frame (the paper's
  // step), on top of the BEV's gains: the ratio their ground shows
  // (CornerResult::view_ratio) split between them.
  bool normalise_views = true;
  VignettingEstimator::Options vignetting;
  void Check() const;
};

struct CornerResult {
  StageStatus status = StageStatus::kUnavailable;  // unavailable: a camera missing or dead
  std::string reason;
  bool present = false;
  // The cells behind the decision: with a 3-D calibration those of the region
  // where something stands above the ground (the decision counts
  // occluding_pixels too), otherwise the off-ground pixels of the blobs whose
  // foot is in the region.
  int pixels = 0;
  // With a 3-D calibration, the cells where the two views agree and hide the
  // ground past the point, plain surfaces included (a superset of `pixels`).
  int occluding_pixels = 0;
  // Present although too few cells stand or occlude to keep it so: the last
  // frame's located cells, carried by the ego-motion, still lie in the region
  // (NearObstacleOptions::carry_min_cells).
  bool carried = false;
  int threshold = 0;                               // the threshold used (8 bit)
  Eigen::Vector2d closest_m = Eigen::Vector2d::Zero();  // nearest standing, occluding (or off-ground) point to the body, vehicle frame
  double distance_m = 0;                           // its distance from the body [m]
  // For a long object along the flank (NearObstacleOptions::long_min_m): how
  // far its near edge lies out from the body's side (negative: inside the
  // car's width) [m]; NaN when what stands is not such an edge, or without a
  // 3-D calibration.
  double lateral_m = std::numeric_limits<double>::quiet_NaN();
  // The same for a long object across the front (or rear): how far ahead of
  // the front bumper (behind the rear one) its near edge lies [m]; NaN if none.
  double longitudinal_m = std::numeric_limits<double>::quiet_NaN();
  // How the two views' ground lines up (phase correlation of the two grey
  // views over the search area at half the grid's resolution, every
  // `agreement_every` frames; a calibration check): the shift of the second
  // camera's view against the first [m] and the correlation peak (OpenCV's
  // response: about 0..1, a little over 1 at times; low on featureless
  // ground). NaN-free: zero and 0 when not measured this frame.
  Eigen::Vector2d agreement_shift_m = Eigen::Vector2d::Zero();
  double agreement_peak = 0;
  double agreement_texture = 0;  // the less textured view's grey standard deviation there
  double off_fraction = 0;       // all off-ground pixels (counting or not) over the search area
  // The brightness ratio of the first camera's view over the second's on the
  // corner's ground after the BEV's gains and the vignetting, which the views
  // are normalised by (NearObstacleOptions::normalise_views; 1: none).
  double view_ratio = 1;
  bool agreement_measured = false;
};

struct NearObstacleResult {
  std::array<CornerResult, 4> corners;  // indexed by Corner
  // The vignetting undone in this frame's views: the brightness left at 90
  // degrees off the axis (1: none undone).
  double vignetting_at_90 = 1;
  double ms = 0;
};

class NearObstacleDetector {
 public:
  NearObstacleDetector(const BevRig& rig, const BevGeometry& bev, const NearObstacleOptions& options = {});
  // The four camera images (empty = missing) and the BEV's photometric gains
  // per camera (B, G, R; the stitcher's, solved from all four overlaps), which
  // normalise the two views' intensities.
  // `flat`: footprints (vehicle frame [m], convex) of objects known to lie low
  // on the ground, such as a charging pad found by the pad aligner; see
  // NearObstacleOptions::flat_layer_max_m. A ground-only calibration, which
  // has no layers, leaves the ground views' cells inside them out of its
  // blobs whatever stands there (something tall on a pad still smears past
  // the footprint).
  // `motion`: the ego-motion since the last frame (the current vehicle's pose
  // in the last frame's; nullopt: not known), which carries the last frame's
  // standing cells (NearObstacleOptions::carry_min_cells).
  NearObstacleResult Process(const std::array<cv::Mat, 4>& images, const std::array<cv::Vec3d, 4>& gains,
                             const std::vector<std::vector<Eigen::Vector2d>>& flat = {},
                             const std::optional<Motion2>& motion = std::nullopt);

  // The vignetting estimate (NearObstacleOptions::vignetting_every) on the
  // frames its schedule asks for, from the corners' ground views: Process
  // makes it itself unless this was called first for the same frame, so that
  // a caller can hand the estimate on before the frame's other stages (the
  // pipeline's stitcher) with the gains it has then (the previous frame's).
  // Returns whether an estimate was made. Throws std::invalid_argument for an
  // image of the wrong size or type, as Process does. (Once a frame: a frame
  // whose Process never ran, because a stage before it threw, keeps the mark,
  // and the retried frame makes no estimate.)
  bool EstimateVignetting(const std::array<cv::Mat, 4>& images, const std::array<cv::Vec3d, 4>& gains);
  // After a recalibration (the same cameras, new tables: the pipeline's
  // online yaw refinement): takes over `old`'s state, so the new tables go on
  // where the old ones stopped: the frame count (and with it the vignetting's
  // and the calibration check's schedules), the vignetting estimate and what
  // it undoes, and each corner's presence (its hysteresis).
  void TakeStateFrom(const NearObstacleDetector& old);
  // What the detector's views undo now (zero: nothing), and the widest
  // off-axis angle the estimate saw, past which it is held [rad].
  const Vignetting& vignetting() const { return applied_; }
  double vignetting_widest_rad() const { return applied_widest_rad_; }

  // The grid the regions and masks below live on (the BEV's extent, see
  // NearObstacleOptions::grid_m_per_px).
  const BevGeometry& geometry() const { return bev_; }
  // The corner's detection region: a rectangle of geometry() and its mask there.
  const cv::Rect& region(Corner c) const { return corners_[static_cast<int>(c)].rect; }
  const cv::Mat& region_mask(Corner c) const { return corners_[static_cast<int>(c)].mask; }
  // Where the difference is computed: the region grown by search_margin_m.
  const cv::Rect& search_region(Corner c) const { return corners_[static_cast<int>(c)].search; }
  // The vehicle-frame point the corner's calibration check measures at (the
  // centroid of its window over the cells both cameras see) [m].
  const Eigen::Vector2d& agreement_point(Corner c) const { return corners_[static_cast<int>(c)].agreement_point; }
  // The last frame's off-ground pixels of a corner (CV_8U over search_region()):
  // 255 for blobs whose foot is in the region, 128 for the others; for overlays
  // (with a 3-D calibration the blobs are found on this call, not every frame,
  // and kept: not safe to call from two threads at once; and they come from
  // the coarser cells of NearObstacleOptions::ground_step, each over the
  // cells it stands for).
  const cv::Mat& off_ground(Corner c) const;
  // The last frame's points found standing above the ground in the region
  // (CV_8U over search_region(): 255, or 1 where only presence layers found
  // them, NearObstacleOptions::presence_layer_heights_m; zero where not
  // looked for).
  const cv::Mat& standing(Corner c) const { return corners_[static_cast<int>(c)].standing; }
  // Those where the two views agree and hide the ground past the point, plain
  // surfaces included (a superset of standing(); the same layout).
  const cv::Mat& occluding(Corner c) const { return corners_[static_cast<int>(c)].occluding; }

 private:
  // Where each cell of a grid is seen in a camera image, as bilinear taps
  // (the stitcher's sampler: cv::remap's 1/32 px and rounding, bit for bit,
  // without its cost per sample); cells the camera does not see read black.
  struct CellTaps {
    BilinearTaps taps;      // row-major over the grid
    cv::Size grid;
    cv::Mat unseen;         // CV_8U over the grid: 255 where no camera pixel (the maps' -1)
    // Per grid row, the columns [first, last] of its seen cells (first > last:
    // none), the only ones sampled, and of the unseen cells between those,
    // blacked out after sampling.
    std::vector<cv::Vec2i> seen_span, unseen_span;
    // Per cell, its pixel's off-axis angle (GroundProjector::OffAxis) as an
    // OffAxisCode, 0 where unseen; empty without intrinsics.
    std::vector<uint16_t> off_axis;
    // Per cell, the factor (1/256) that undoes the vignetting there, once per
    // channel (ScaleBytes' form); empty: none applied.
    std::vector<uint16_t> falloff;
    // From per-cell image coordinates (CV_32F, -1: not seen) of `camera`.
    static CellTaps From(const cv::Mat& map_x, const cv::Mat& map_y, const GroundProjector& camera);
    // falloff from a table of UndoFactors.
    void SetFalloff(const std::vector<uint16_t>& table);
    // Of grid row y, its seen cells' columns within [first, last] (first > last: none).
    cv::Vec2i SeenWithin(int y, int first, int last) const {
      const cv::Vec2i& seen = seen_span[static_cast<size_t>(y)];
      return {std::max(seen[0], first), std::min(seen[1], last)};
    }
    // The cells of `zone` (a rectangle of the grid) from `image` (CV_8UC3, continuous, of the image size),
    // scaled by `gain`; with `within` (per grid row, the columns [first, last]
    // wanted), only those, the others black.
    void Sample(const cv::Mat& image, const cv::Rect& zone, cv::Mat& out, const GainQ& gain = {},
                const std::vector<cv::Vec2i>* within = nullptr) const;
  };
  // The 64-byte blocks of a camera's image (offsets from its start: its cache
  // lines, as cv::Mat aligns its buffers; an image that is not aligned loses
  // some of the prefetch, nothing else) that some taps read, by tiles of the
  // grid, each once per tile: asked for ahead of the sampling. The frames
  // arrive cold, and a tap's first read of a line waits on memory.
  struct CacheLines {
    int tile = 1;                 // grid cells each way of a tile
    int tiles_x = 0, tiles_y = 0;
    std::vector<int32_t> lines;
    std::vector<size_t> begin;    // per tile (row-major), its first line, then the end of the last
    // Of the seen cells of `taps` (over grids of the same size), in tiles of `tile` x `tile` cells.
    static CacheLines Of(const std::vector<const CellTaps*>& taps, int tile);
    // Asks for (prefetches) the lines of the tiles `zone` (of the grid)
    // touches; an image CellTaps::Sample would copy (not continuous) is left alone.
    void Ask(const cv::Mat& image, const cv::Rect& zone) const;
  };
  struct CornerTable {
    cv::Rect rect;                     // the detection region's bounding box
    cv::Mat mask;                      // CV_8U over rect
    cv::Rect search;                   // the grown region's bounding box (contains rect)
    cv::Mat search_mask;               // CV_8U over search: both cameras see
    cv::Mat in_region;                 // CV_8U over search: the detection region
    cv::Mat cut;                       // CV_8U over search: where the search ends because a camera stops seeing
    cv::Mat from_cut;                  // CV_32F over search: distance to the nearest cut pixel [m]
    // The vignetting's pairs: per camera, its view of the ground at every
    // third cell of search each way, and where both cameras see there (CV_8U).
    std::array<CellTaps, 2> sparse;
    cv::Mat sparse_mask;
    // The two ground views, where they are differenced: search's cells every
    // `step` each way from its first (NearObstacleOptions::ground_step with
    // layers, else 1); its cell (x, y) is search's (step x, step y) and stands
    // for the step x step cells from there.
    struct GroundViews {
      int step = 1;
      cv::Mat mask;                    // CV_8U over these cells: both cameras see
      int cells = 0;                   // its non-zero count
      std::array<CellTaps, 2> views;   // per camera, its view of the ground
      // Per camera and extra smoothing level (an index into kSmoothSigmas):
      // the bounding box of the cells where that level makes the camera's view
      // as soft as the other camera's, grown by the kernel, and the level's
      // mask there (empty box: the level is not used). A camera that sees the
      // ground at a grazing angle spreads one pixel over several cells.
      std::array<std::array<cv::Rect, 4>, 2> smooth_rect;
      std::array<std::array<cv::Mat, 4>, 2> smooth_mask;
      cv::Mat window;                  // Hann window for the agreement check (empty: too small to measure)
      // A rectangle of these cells as the rectangle of search's cells it stands for.
      cv::Rect InSearch(const cv::Rect& r) const { return {r.x * step, r.y * step, r.width * step, r.height * step}; }
    };
    GroundViews ground;
    // Per camera, the lines its ground view reads, and its locating layers
    // (at and past the points).
    std::array<CacheLines, 2> ground_lines, layer_lines;
    cv::Mat distance;                  // CV_32F distance from the body [m] over search
    cv::Mat raw_off;                   // last off-ground cells (CV_8U over ground's cells, 255), unmarked
    // The same over search, marked by blob (see off_ground()); filled from raw_off when asked.
    mutable cv::Mat off;
    mutable bool off_marked = false;
    cv::Mat standing;                  // last standing points (see standing())
    // The last frame's located standing cells (vehicle frame [m]; empty where
    // the corner was absent, carried or not decided), which the next frame may
    // carry (NearObstacleOptions::carry_min_cells).
    std::vector<Eigen::Vector2d> last_located;
    Eigen::Vector2d agreement_point = Eigen::Vector2d::Zero();  // see agreement_point()
    // Per height layer (options.layer_heights_m, then the presence layers of
    // options.presence_layer_heights_m; none without a 3-D calibration),
    // fixed-point lookups over search (filled inside the region's box): each
    // camera at the point (x, y, h), and each camera at the ground point where
    // the other camera's ray through that point lands; and the region's cells
    // where all four exist (CV_8U).
    struct Layer {
      double height_m = 0;
      bool locates = true;  // false: a presence layer (options.presence_layer_heights_m)
      std::array<CellTaps, 2> at, past;
      cv::Mat valid;
      // Per camera, how its view past the point is made as soft as the other
      // camera's there (see SoftenPast): over the region's box (rect in search), the
      // step between the taps of a line blur through the view's tap, along
      // the other camera's blur (CV_16SC2, 1/kSoftStepOne px; 0, 0 where the
      // camera sees that ground less than soften_past_min_px sharper or a
      // Jacobian is missing, and the view stays as it is), and how many
      // cells have one.
      struct SoftPast {
        cv::Mat step;
        int cells = 0;
      };
      std::array<SoftPast, 2> soft;
    };
    std::vector<Layer> layers;
    std::array<Eigen::Vector3d, 2> centres{Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()};  // the two cameras' (with layers)
    // Per search row, the columns [first, last] that some locating layer's
    // valid cell or its 3 x 3 neighbourhood reaches: the only cells the
    // layers' filters and decisions read, so the only ones sampled (first >
    // last: none); and the same for the presence layers.
    std::vector<cv::Vec2i> layer_span, presence_span;
    // The plane under the 5 cm (options.reference_height_m; `at` taps only);
    // valid empty: none. Where it can be compared: the 3 x 3 erosion of its
    // valid cells (CV_8U over search).
    Layer reference;
    cv::Mat reference_comparable;
    // The last frame's standing points that agree better on their layer than on
    // the reference plane (CV_8U over search, 255): where they are located.
    cv::Mat above_reference;
    // The last frame's occluding points (MarkStanding; CV_8U over search, 255
    // or 1 as standing).
    cv::Mat occluding;
    // Clears what the layers marked (standing, above_reference, occluding):
    // a memset each, as they are made whole over search (cv::Mat::setTo's
    // generic path took 3 % of a frame in bench_obstacles, session 37).
    void ClearLayerCells() {
      for (cv::Mat* m : {&standing, &above_reference, &occluding}) {
        if (m->empty()) continue;
        CV_Assert(m->isContinuous());
        std::memset(m->data, 0, m->total() * m->elemSize());
      }
    }
    bool present = false;
    // Buffers reused from frame to frame, so that a frame allocates little
    // (session 38: allocations took 4 % of a frame). What they hold is not
    // state: a copy of the table starts without them.
    struct Scratch {
      Scratch() = default;
      Scratch(const Scratch&) {}
      Scratch& operator=(const Scratch&) { return *this; }
      Scratch(Scratch&&) = default;
      Scratch& operator=(Scratch&&) = default;
      // FindStanding's per-zone buffers: storage (CV_8U rows) that grows to
      // the largest zone yet, under headers of the zone's size (see Over),
      // each named for the buffer it holds there.
      struct Zone {
        cv::Mat a, b, a_past, b_past, diffs, greys, box, lo, hi, hide_cells, box_rows, best_agree;
      } zone;
      std::vector<cv::Vec2i> softened;
      // Process's, over the ground views' cells (one size per table).
      std::array<cv::Mat, 2> colour, grey, z, lo, hi;
      cv::Mat diff8;
    };
    Scratch scratch;
  };
  // The blobs of t.raw_off whose foot is in the region: their pixel count (0:
  // none) and the nearest foot, its distance from the body; marks t.off.
  struct Blobs {
    int pixels = 0;
    float nearest_m = 0;
    cv::Point foot;
  };
  Blobs MarkBlobs(const CornerTable& t) const;
  // Whether a 3-D calibration's corner is present with this many standing and
  // occluding cells, given whether it was (t.present: the hysteresis).
  bool Present(const CornerTable& t, int standing, int occluding) const;
  // The height layers' lookups of a corner (none for a ground-only calibration).
  void BuildLayers(const std::array<CameraId, 2>& cams, CornerTable& t) const;
  // t.ground at `step` from the ground's per-cell image coordinates over
  // search (CV_32F, -1: not seen), per camera.
  void BuildGroundViews(const std::array<cv::Mat, 2>& map_x, const std::array<cv::Mat, 2>& map_y,
                       const std::array<CameraId, 2>& cams, int step, CornerTable& t) const;
  // Marks t.standing over the zone (a rectangle of search inside the region's
  // box) where some layer finds a point standing above the ground, in the region.
  // `flat`: the known flat objects' footprints (Process).
  void FindStanding(const std::array<cv::Mat, 4>& images, const std::array<cv::Vec3d, 4>& gains,
                    const std::array<CameraId, 2>& cams, const cv::Rect& zone,
                    const std::vector<std::vector<Eigen::Vector2d>>& flat, CornerTable& t) const;
  // Replaces, in each camera's view past the point (past[0] of camera a,
  // past[1] of camera b, over the zone; `box`: where the corner's region box,
  // over which Layer::soft lies, starts in search), the samples of the cells in `rows`
  // (of the zone) that have a cell of `hiding` (CV_8U over the zone) among
  // their 3 x 3 by their softened form (Layer::soft); a cell whose line
  // would leave the part of the image that taps can read (x from 0 to
  // width - 3, y from 0 to height - 2) keeps its view. Returns whether any
  // changed, and per row of `rows` the columns [first, last] it changed
  // (first > last: none).
  static bool SoftenPast(const CornerTable::Layer& layer, cv::Point box, const cv::Rect& zone, const cv::Range& rows,
                         const cv::Mat& hiding, const std::array<const cv::Mat*, 2>& images,
                         const std::array<GainQ, 2>& gains, const std::array<cv::Mat*, 2>& past,
                         std::vector<cv::Vec2i>* changed_columns);
  BevRig rig_;
  BevGeometry bev_;
  NearObstacleOptions options_;
  std::array<CornerTable, 4> corners_;
  long frame_ = 0;
  long estimated_frame_ = -1;  // the frame EstimateVignetting last ran for
  void CheckImages(const std::array<cv::Mat, 4>& images) const;
  // Estimates the vignetting from the corners' ground views (images checked
  // by CheckImages) and, where it moved, undoes the new estimate in every
  // table.
  void UpdateVignetting(const std::array<cv::Mat, 4>& images, const std::array<cv::Vec3d, 4>& gains);
  // Makes every table's factors undo `v`, held constant past `widest_rad`
  // (the widest off-axis angle the fit saw).
  void ApplyVignetting(const Vignetting& v, double widest_rad);
  VignettingEstimator vignetting_;
  Vignetting applied_;  // what the tables undo now
  double applied_widest_rad_ = 0;  // and the widest angle they hold it to
  std::vector<float> applied_log_;  // per factor-table entry, the log falloff its factor undoes (empty: none)
  bool has_intrinsics_ = false;
};

}  // namespace avm
