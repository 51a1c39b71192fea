#pragma once
// Per-scenario metrics: aggregation over frames, thresholds from the scenario's
// `expect` block, verdicts.

#include <array>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "sim/eval/bev_metrics.h"

namespace avm::sim {

// What a metric means and which way is good.
struct MetricInfo {
  std::string name;
  std::string unit;
  std::string description;
};
const std::vector<MetricInfo>& KnownMetrics();

struct Threshold {
  std::optional<double> min, max;
  bool Holds(double value) const { return (!min || value >= *min) && (!max || value <= *max); }
  std::string Describe() const;  // ">= 28", "<= 0.3"
};

// Parses an `expect` block ({"bev_psnr_db": {"min": 28}, ...}); throws
// ScenarioError naming the file and key for an unknown metric or a bad bound.
std::map<std::string, Threshold> ParseExpect(const nlohmann::json& expect, const std::string& file);

// Collects per-frame figures and reduces them to the metrics.
class ScenarioMetrics {
 public:
  void AddFrame(const BevFrameMetrics& bev, bool bev_ok, double bev_ms);
  // Relative-motion error of one frame (not called for the first frame).
  // `attitude_terms`: the motion solved for the body's change of attitude.
  void AddMotion(bool answered, bool ok, double trans_error_m, double yaw_error_rad, double ms,
                 bool attitude_terms = false);
  // End-point error of the integrated motion and the distance the truth travelled.
  void SetDrift(double end_error_m, double distance_m);
  // The attitude the pipeline's tables carry the cameras by against the body's
  // true attitude (the last call is the one kept: the clip's last frame).
  void SetAttitudeError(double tilt_error_rad, double height_error_m) {
    attitude_tilt_error_rad_ = tilt_error_rad;
    attitude_height_error_m_ = height_error_m;
  }
  // Obstacle filter against per-feature truth: a feature is on an obstacle when
  // the surface its BEV pixel shows is more than 5 cm above the ground (a
  // cone's foot moves with the ground); `rotating`: the frame turned 0.5 deg or
  // more (the paper's Table II keeps translation and rotation apart).
  void AddFilterOutcome(bool on_obstacle, bool removed, bool rotating);
  // Where a ground feature (not on an obstacle) lies, for `run --feature-truth`:
  // within half its tracking window of the edge of the ego car's own shadow,
  // else of an obstacle's surface in the BEV, else neither (open ground).
  enum class GroundFeature { kEgoShadowEdge, kBesideObstacle, kOpen };
  void AddGroundFeature(GroundFeature where, bool removed);
  // The under-vehicle view of one frame, with the distance the car has driven
  // so far and its length (fill and fidelity count once it moved one length).
  void AddUnderbody(const UnderbodyFrameMetrics& m, double travelled_m, double car_length_m, double m_per_px, double ms);
  // Pad alignment of one frame where a truth pad is within reach; the last call
  // (the stopped pose in the pad scenarios) gives the pad metrics. `found`
  // false: the errors are ignored.
  void AddPad(bool found, double centre_error_m, double yaw_error_rad, bool verdict_correct, double ms);
  // One corner of one frame: the detector's answer against truth (an object
  // part higher than 5 cm inside the region); `loc_ratio` = position error over
  // max(1 % of the distance, 3 cm), for true positives (else negative).
  // loc_error_m: the closest point's error, or a long object's near-edge
  // distance error (see CornerTruth); point_error_m: the closest point's error
  // whatever the shape. `wrong_edge`: a true positive whose long edge is of
  // the other kind than the truth's object (one across the bumper for an
  // object along the side, one out from the side for an object across).
  void AddCorner(bool available, bool present, bool truth_present, double loc_ratio, double loc_error_m,
                 double point_error_m, bool wrong_edge = false);
  void AddObstacleTime(double ms) { nod_ms_.push_back(ms); }
  // Metric name -> value, for every known metric that has data.
  std::map<std::string, double> Values() const;
  int frames() const { return static_cast<int>(psnr_.size()); }
  const std::vector<double>& psnr() const { return psnr_; }
  const std::vector<double>& shift() const { return shift_; }

 private:
  std::vector<double> psnr_, shift_, seen_, ms_;
  int ok_ = 0;
  std::vector<double> trans_err_, yaw_err_, motion_ms_;
  int motion_frames_ = 0, motion_ok_ = 0, motion_wrong_ok_ = 0, motion_attitude_ = 0;
  double drift_error_m_ = -1, drift_distance_m_ = 0;
  std::optional<double> attitude_tilt_error_rad_, attitude_height_error_m_;
  std::vector<double> under_fill_, under_seen_, under_missed_, under_psnr_, under_shift_, under_ms_;
  std::optional<double> under_psnr_5m_, under_psnr_20m_;
  double under_m_per_px_ = 0.01;
  long nod_evaluated_ = 0, nod_correct_ = 0, nod_negatives_ = 0, nod_false_positives_ = 0, nod_positives_ = 0,
       nod_true_positives_ = 0, nod_unavailable_ = 0, nod_wrong_edges_ = 0;
  std::vector<double> nod_ratio_, nod_error_, nod_point_error_, nod_ms_;
  int pad_frames_ = 0, pad_found_ = 0;
  std::vector<double> pad_ms_;
  std::optional<double> pad_final_centre_m_, pad_final_yaw_rad_;
  bool pad_final_correct_ = false;
  struct FilterCounts {
    long removed_on_obstacle = 0, removed_on_ground = 0, kept_on_obstacle = 0;
  };
  std::array<FilterCounts, 2> filter_;  // translating, rotating
  std::array<long, 3> ground_removed_{}, ground_seen_{};  // by GroundFeature
};

double Median(std::vector<double> values);

}  // namespace avm::sim
