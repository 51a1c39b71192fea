#pragma once
// Vignetting: a lens passes less light away from its axis, so the same ground
// looks darker to a camera that sees it near its rim. Two cameras seeing a
// point of an overlap at different angles then disagree by a ratio that one
// gain per camera cannot take out; a real fisheye loses a third or more at 90
// degrees. The model is the usual even polynomial of the radius, here of the
// off-axis angle (GroundProjector::OffAxis) and in the log:
//   brightness = brightness on the axis * exp(a2 r^2 + a4 r^4),  r = angle / 90 deg,
// one for all the rig's lenses (a rig's four cameras are one model of lens).
// It is estimated from the images alone: in an overlap both cameras see the
// same ground, and the log of their ratio is a constant (their gains) plus
// a2 (r_a^2 - r_b^2) + a4 (r_a^4 - r_b^4).

#include <array>
#include <cstdint>
#include <vector>

#include <Eigen/Core>

namespace avm {

struct Vignetting {
  double a2 = 0, a4 = 0;
  // The log of the brightness at this off-axis angle [rad] relative to the axis.
  double LogFalloff(double off_axis_rad) const;
  // The brightness left at 90 degrees off the axis by the lens model's
  // distorted angle (GroundProjector::OffAxis), not by the angle of the ray
  // in the scene (1: none lost).
  double At90() const;
};

// Off-axis angles as the samplers keep them per pixel (the stitcher's taps,
// the detector's cells): uint16 codes in units of kOffAxisUnitRad, 0 .. 4 rad.
constexpr double kOffAxisUnitRad = 1.0 / 16384;
uint16_t OffAxisCode(double off_axis_rad);
// A table of UndoFactors covers each 2^kUndoShift codes with one entry.
constexpr int kUndoShift = 4;
constexpr size_t kUndoEntries = 65536 >> kUndoShift;

// The factors (1/256) that undo `v` towards the axis, by off-axis code: entry
// code >> kUndoShift (kUndoEntries of them, each taken at its codes' middle
// angle). Held past widest_rad (no extrapolation of the polynomial beyond the
// angles a fit saw) and kept within what 1/256 .. 4 can undo (1 .. 1023).
std::vector<uint16_t> UndoFactors(const Vignetting& v, double widest_rad);

// One pair of views of a ground point: the log of their brightness ratio
// (view a over view b) and each view's off-axis angle [rad].
struct VignettingPair {
  float log_ratio = 0;
  float off_axis_a = 0, off_axis_b = 0;
};

// Robust least squares over frames. Each frame brings groups of pairs (one
// group per overlap: within a group the two cameras' gains are one unknown
// constant, which the fit takes out); pairs that disagree with the fit by more
// than the cut-off (obstacles, which the two views see differently, and
// misregistered edges) are left out, in rounds that narrow it. What each frame
// teaches about a2 and a4 (its normal equations, with the group constants
// eliminated) is kept over frames with a forgetting factor, so one frame full
// of obstacles cannot move the estimate far.
class VignettingEstimator {
 public:
  struct Options {
    double forget = 0.8;       // weight of the past frames' equations at each new frame
    double ridge = 1.0;        // pulls a2, a4 towards 0 (in units of one pair's weight)
    std::array<double, 3> cut_offs = {0.4, 0.2, 0.1};  // the rounds' cut-offs on the log ratio
    int min_pairs = 200;       // a group with fewer kept pairs teaches nothing
    void Check() const;        // throws std::invalid_argument naming the option
  };
  VignettingEstimator() = default;
  explicit VignettingEstimator(const Options& options);

  // One frame's groups. Returns whether it changed the estimate (some group was
  // usable).
  bool Update(const std::vector<std::vector<VignettingPair>>& groups);
  const Vignetting& estimate() const { return estimate_; }
  // Per group of the last Update, the constant log ratio left after the fit
  // (the gains' residual; 0 for a group that taught nothing) and its kept pairs.
  const std::vector<double>& group_offsets() const { return offsets_; }
  const std::vector<int>& group_kept() const { return kept_; }
  int frames() const { return frames_; }

 private:
  Options options_;
  Eigen::Matrix2d normal_ = Eigen::Matrix2d::Zero();
  Eigen::Vector2d rhs_ = Eigen::Vector2d::Zero();
  Vignetting estimate_;
  std::vector<double> offsets_;
  std::vector<int> kept_;
  int frames_ = 0;
};

}  // namespace avm
