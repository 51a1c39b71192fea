#include "sim/eval/scenario_metrics.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "sim/scenario/json_reader.h"

namespace avm::sim {

const std::vector<MetricInfo>& KnownMetrics() {
  static const std::vector<MetricInfo> metrics = {
      {"bev_psnr_db", "dB", "worst frame: BEV against the ground-only truth top view, over seen ground pixels"},
      {"bev_psnr_db_median", "dB", "median frame of the same"},
      {"bev_tile_shift_px", "px", "worst frame: worst 1 m tile's phase-correlation shift within 2 m of the body"},
      {"bev_seen_fraction", "", "worst frame: fraction of the BEV outside the footprint some camera sees"},
      {"bev_ok_fraction", "", "fraction of frames whose BEV status is ok"},
      {"bev_ms", "ms", "median wall time of the BEV stage per frame"},
      {"motion_trans_rms_mm", "mm", "RMS translation error of the per-frame motion (frames with an answer)"},
      {"motion_yaw_rms_deg", "deg", "RMS yaw error of the per-frame motion (frames with an answer)"},
      {"motion_ok_fraction", "", "fraction of frames after the first whose motion status is ok"},
      {"motion_wrong_ok_frames", "", "frames whose motion is clearly wrong (over 10 mm or 0.2 deg from truth) and still reported ok"},
      {"motion_attitude_frames", "", "frames whose motion solved for the body's change of attitude (found rocking, or --motion-attitude)"},
      {"motion_answer_fraction", "", "fraction of frames after the first with a motion (ok or degraded)"},
      {"motion_drift_percent", "%", "end-point error of the integrated motion, % of the distance travelled"},
      {"motion_ms", "ms", "median wall time of the motion stage per frame"},
      {"attitude_error_deg", "deg", "last frame: the body attitude the pipeline's tables carry the cameras by against truth, the larger of the pitch and roll errors"},
      {"attitude_error_mm", "mm", "last frame: the same for the body's height"},
      {"motion_filter_recall", "", "removed on-obstacle features / all on-obstacle features (the paper's Table II; on an obstacle: the surface it shows is over 5 cm high)"},
      {"motion_filter_precision", "", "removed on-obstacle features / all removed features"},
      {"motion_filter_recall_translating", "", "the same over frames turning less than 0.5 deg (the paper's translation case)"},
      {"motion_filter_precision_translating", "", "the same over frames turning less than 0.5 deg"},
      {"motion_filter_recall_rotating", "", "the same over frames turning 0.5 deg or more (the paper's rotation case)"},
      {"motion_filter_precision_rotating", "", "the same over frames turning 0.5 deg or more"},
      {"motion_obstacle_features", "", "tracked features that sat on an obstacle (truth), all frames"},
      {"motion_removed_features", "", "tracked features the filter removed, all frames"},
      {"motion_ground_features_ego_shadow_edge", "", "run --feature-truth: ground features within half the tracking window (7 px) of the edge of the ego car's own shadow, all frames"},
      {"motion_removed_ground_ego_shadow_edge", "", "run --feature-truth: of those, the ones the filter removed"},
      {"motion_ground_features_beside_obstacle", "", "run --feature-truth: other ground features within half the window of an obstacle's surface (over 5 cm) in the BEV"},
      {"motion_removed_ground_beside_obstacle", "", "run --feature-truth: of those, the ones the filter removed"},
      {"motion_ground_features_open", "", "run --feature-truth: the other ground features (open ground)"},
      {"motion_removed_ground_open", "", "run --feature-truth: of those, the ones the filter removed"},
      {"underbody_fill_fraction", "", "worst frame after one car length: fraction of the ground under the car observed"},
      {"underbody_seen_fraction", "", "worst frame after one car length: fraction of the ground under the car that some camera had seen (truth poses: the most the view can fill)"},
      {"underbody_missed_fraction", "", "worst frame after one car length: seen fraction minus filled fraction (ground seen but not shown; about 0, or a little under from the grid's rounding)"},
      {"underbody_psnr_db", "dB", "median frame after one car length: under-car view against the ground-only truth, filled ground pixels"},
      {"underbody_psnr_min_db", "dB", "worst frame after one car length of the same"},
      {"underbody_psnr_5m_db", "dB", "the same at the first frame after 5 m of driving"},
      {"underbody_psnr_20m_db", "dB", "the same at the first frame after 20 m of driving"},
      {"underbody_psnr_drop_db", "dB", "5 m figure minus 20 m figure (picture rot)"},
      {"underbody_shift_mm", "mm", "worst frame after one car length: shift of the under-car ground against truth (masked normalised correlation, searched to 10 cm)"},
      {"underbody_ms", "ms", "median wall time of the under-vehicle update per frame"},
      {"nod_accuracy", "", "corner-frames (both cameras available) whose present / absent matches truth"},
      {"nod_false_positive_rate", "", "corner-frames said present among those with nothing taller than 5 cm in the region"},
      {"nod_recall", "", "corner-frames said present among those with an obstacle in the region"},
      {"nod_loc_ratio", "", "worst true positive: localisation error / max(1 % of its distance, 3 cm); the closest point's error, for a long object (a curb, a fence, a car beside, a bump across) the error of its near edge's distance from the body's side or bumper"},
      {"nod_loc_error_mm", "mm", "median true positive localisation error (as nod_loc_ratio's)"},
      {"nod_point_error_mm", "mm", "median true positive closest-point error, long objects included"},
      {"nod_unavailable_fraction", "", "corner-frames the detector said unavailable"},
      {"nod_ms", "ms", "median wall time of the four corners per frame"},
      {"nod_corner_frames", "", "corner-frames evaluated (both cameras available); with the next three, pools scenarios"},
      {"nod_wrong_frames", "", "corner-frames whose present / absent is wrong"},
      {"nod_negative_frames", "", "corner-frames with nothing taller than 5 cm in the region"},
      {"nod_false_positive_frames", "", "of those, the ones said present"},
      {"nod_wrong_edge_frames", "", "true positives whose long edge is of the other kind than the object's: one across the bumper for an object along the side, or one out from the side for an object across"},
      {"pad_found_fraction", "", "frames with a truth pad within reach where the pad was found"},
      {"pad_centre_error_mm", "mm", "last frame with the pad within reach (the stopped pose): pad centre against truth"},
      {"pad_yaw_error_deg", "deg", "the same frame: pad yaw against truth"},
      {"pad_verdict_correct", "", "the same frame: 1 when aligned / not aligned matches truth"},
      {"pad_ms", "ms", "median wall time of the pad search per frame"},
  };
  return metrics;
}

std::string Threshold::Describe() const {
  std::ostringstream s;
  if (min) s << ">= " << *min;
  if (min && max) s << ", ";
  if (max) s << "<= " << *max;
  return s.str();
}

std::map<std::string, Threshold> ParseExpect(const nlohmann::json& expect, const std::string& file) {
  std::map<std::string, Threshold> out;
  const JsonReader root(&expect, file, "$.expect");
  root.RequireObject();
  for (const auto& item : expect.items()) {
    const auto& known = KnownMetrics();
    if (std::none_of(known.begin(), known.end(), [&](const MetricInfo& m) { return m.name == item.key(); })) {
      std::string names;
      for (const MetricInfo& m : known) names += (names.empty() ? "" : ", ") + m.name;
      root.FailKey(item.key(), "names no metric (known: " + names + ")");
    }
    const JsonReader bound = root.Child(item.key());
    bound.RequireObject();
    Threshold t;
    if (bound.Has("min")) t.min = bound.Number("min");
    if (bound.Has("max")) t.max = bound.Number("max");
    if (!t.min && !t.max) bound.Fail("give \"min\" and/or \"max\"");
    bound.RejectUnknownKeys();
    out[item.key()] = t;
  }
  return out;
}

double Median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

void ScenarioMetrics::AddFrame(const BevFrameMetrics& bev, bool bev_ok, double bev_ms) {
  psnr_.push_back(bev.psnr_db);
  shift_.push_back(bev.worst_tile_shift_px);
  seen_.push_back(bev.seen_fraction);
  ms_.push_back(bev_ms);
  ok_ += bev_ok;
}

void ScenarioMetrics::AddMotion(bool answered, bool ok, double trans_error_m, double yaw_error_rad, double ms,
                                bool attitude_terms) {
  ++motion_frames_;
  motion_ok_ += ok;
  motion_attitude_ += attitude_terms;
  if (ok && (trans_error_m > 0.010 || yaw_error_rad > 0.2 * M_PI / 180)) ++motion_wrong_ok_;
  motion_ms_.push_back(ms);
  if (!answered) return;
  trans_err_.push_back(trans_error_m);
  yaw_err_.push_back(yaw_error_rad);
}

void ScenarioMetrics::AddFilterOutcome(bool on_obstacle, bool removed, bool rotating) {
  FilterCounts& c = filter_[rotating ? 1 : 0];
  if (on_obstacle && removed) ++c.removed_on_obstacle;
  if (!on_obstacle && removed) ++c.removed_on_ground;
  if (on_obstacle && !removed) ++c.kept_on_obstacle;
}

void ScenarioMetrics::AddGroundFeature(GroundFeature where, bool removed) {
  ++ground_seen_[static_cast<size_t>(where)];
  ground_removed_[static_cast<size_t>(where)] += removed;
}

void ScenarioMetrics::SetDrift(double end_error_m, double distance_m) {
  drift_error_m_ = end_error_m;
  drift_distance_m_ = distance_m;
}

void ScenarioMetrics::AddUnderbody(const UnderbodyFrameMetrics& m, double travelled_m, double car_length_m, double m_per_px,
                                   double ms) {
  under_ms_.push_back(ms);
  under_m_per_px_ = m_per_px;
  if (travelled_m < car_length_m) return;
  under_fill_.push_back(m.filled_fraction);
  if (m.seen_fraction >= 0) {
    under_seen_.push_back(m.seen_fraction);
    under_missed_.push_back(m.seen_fraction - m.filled_fraction);
  }
  if (m.psnr_db >= 0) under_psnr_.push_back(m.psnr_db);
  if (m.shift_px >= 0) under_shift_.push_back(m.shift_px);
  if (m.psnr_db >= 0 && travelled_m >= 5.0 && !under_psnr_5m_) under_psnr_5m_ = m.psnr_db;
  if (m.psnr_db >= 0 && travelled_m >= 20.0 && !under_psnr_20m_) under_psnr_20m_ = m.psnr_db;
}

void ScenarioMetrics::AddPad(bool found, double centre_error_m, double yaw_error_rad, bool verdict_correct, double ms) {
  ++pad_frames_;
  pad_found_ += found;
  pad_ms_.push_back(ms);
  pad_final_correct_ = found && verdict_correct;
  pad_final_centre_m_ = found ? std::optional<double>(centre_error_m) : std::nullopt;
  pad_final_yaw_rad_ = found ? std::optional<double>(yaw_error_rad) : std::nullopt;
}

void ScenarioMetrics::AddCorner(bool available, bool present, bool truth_present, double loc_ratio, double loc_error_m,
                                double point_error_m, bool wrong_edge) {
  if (!available) {
    ++nod_unavailable_;
    return;
  }
  ++nod_evaluated_;
  nod_correct_ += present == truth_present;
  if (truth_present) {
    ++nod_positives_;
    nod_true_positives_ += present;
  } else {
    ++nod_negatives_;
    nod_false_positives_ += present;
  }
  nod_wrong_edges_ += present && truth_present && wrong_edge;
  if (present && truth_present && loc_ratio >= 0) {
    nod_ratio_.push_back(loc_ratio);
    nod_error_.push_back(loc_error_m);
    nod_point_error_.push_back(point_error_m);
  }
}

std::map<std::string, double> ScenarioMetrics::Values() const {
  std::map<std::string, double> v;
  if (psnr_.empty()) return v;
  v["bev_psnr_db"] = *std::min_element(psnr_.begin(), psnr_.end());
  v["bev_psnr_db_median"] = Median(psnr_);
  v["bev_tile_shift_px"] = *std::max_element(shift_.begin(), shift_.end());
  v["bev_seen_fraction"] = *std::min_element(seen_.begin(), seen_.end());
  v["bev_ok_fraction"] = static_cast<double>(ok_) / static_cast<double>(psnr_.size());
  v["bev_ms"] = Median(ms_);
  if (motion_frames_ > 0) {
    double st = 0, sy = 0;
    for (double e : trans_err_) st += e * e;
    for (double e : yaw_err_) sy += e * e;
    const double n = std::max<double>(1, static_cast<double>(trans_err_.size()));
    if (!trans_err_.empty()) {
      v["motion_trans_rms_mm"] = 1000.0 * std::sqrt(st / n);
      v["motion_yaw_rms_deg"] = std::sqrt(sy / n) * 180.0 / M_PI;
    }
    v["motion_ok_fraction"] = static_cast<double>(motion_ok_) / motion_frames_;
    v["motion_wrong_ok_frames"] = motion_wrong_ok_;
    v["motion_attitude_frames"] = motion_attitude_;
    v["motion_answer_fraction"] = static_cast<double>(trans_err_.size()) / motion_frames_;
    v["motion_ms"] = Median(motion_ms_);
  }
  auto filter_figures = [&](const FilterCounts& c, const std::string& suffix) {
    const long on_obstacle = c.removed_on_obstacle + c.kept_on_obstacle;
    const long removed = c.removed_on_obstacle + c.removed_on_ground;
    if (on_obstacle > 0) v["motion_filter_recall" + suffix] = static_cast<double>(c.removed_on_obstacle) / on_obstacle;
    if (removed > 0) v["motion_filter_precision" + suffix] = static_cast<double>(c.removed_on_obstacle) / removed;
  };
  const FilterCounts all{filter_[0].removed_on_obstacle + filter_[1].removed_on_obstacle,
                         filter_[0].removed_on_ground + filter_[1].removed_on_ground,
                         filter_[0].kept_on_obstacle + filter_[1].kept_on_obstacle};
  if (motion_frames_ > 0) {
    v["motion_obstacle_features"] = static_cast<double>(all.removed_on_obstacle + all.kept_on_obstacle);
    v["motion_removed_features"] = static_cast<double>(all.removed_on_obstacle + all.removed_on_ground);
  }
  if (ground_seen_[0] + ground_seen_[1] + ground_seen_[2] > 0) {
    static constexpr const char* kWhere[] = {"ego_shadow_edge", "beside_obstacle", "open"};
    for (size_t k = 0; k < 3; ++k) {
      v[std::string("motion_ground_features_") + kWhere[k]] = static_cast<double>(ground_seen_[k]);
      v[std::string("motion_removed_ground_") + kWhere[k]] = static_cast<double>(ground_removed_[k]);
    }
  }
  filter_figures(all, "");
  filter_figures(filter_[0], "_translating");
  filter_figures(filter_[1], "_rotating");
  if (!under_ms_.empty()) v["underbody_ms"] = Median(under_ms_);
  if (!under_fill_.empty()) v["underbody_fill_fraction"] = *std::min_element(under_fill_.begin(), under_fill_.end());
  if (!under_seen_.empty()) {
    v["underbody_seen_fraction"] = *std::min_element(under_seen_.begin(), under_seen_.end());
    v["underbody_missed_fraction"] = *std::max_element(under_missed_.begin(), under_missed_.end());
  }
  if (!under_psnr_.empty()) {
    v["underbody_psnr_db"] = Median(under_psnr_);
    v["underbody_psnr_min_db"] = *std::min_element(under_psnr_.begin(), under_psnr_.end());
  }
  if (!under_shift_.empty()) v["underbody_shift_mm"] = 1000.0 * under_m_per_px_ * *std::max_element(under_shift_.begin(), under_shift_.end());
  if (under_psnr_5m_) v["underbody_psnr_5m_db"] = *under_psnr_5m_;
  if (under_psnr_20m_) v["underbody_psnr_20m_db"] = *under_psnr_20m_;
  if (under_psnr_5m_ && under_psnr_20m_) v["underbody_psnr_drop_db"] = *under_psnr_5m_ - *under_psnr_20m_;
  if (nod_evaluated_ + nod_unavailable_ > 0) {
    v["nod_unavailable_fraction"] = static_cast<double>(nod_unavailable_) / (nod_evaluated_ + nod_unavailable_);
    if (!nod_ms_.empty()) v["nod_ms"] = Median(nod_ms_);
  }
  if (nod_evaluated_ > 0) {
    v["nod_accuracy"] = static_cast<double>(nod_correct_) / nod_evaluated_;
    v["nod_corner_frames"] = static_cast<double>(nod_evaluated_);
    v["nod_wrong_frames"] = static_cast<double>(nod_evaluated_ - nod_correct_);
    v["nod_negative_frames"] = static_cast<double>(nod_negatives_);
    v["nod_false_positive_frames"] = static_cast<double>(nod_false_positives_);
    v["nod_wrong_edge_frames"] = static_cast<double>(nod_wrong_edges_);
    if (nod_negatives_ > 0) v["nod_false_positive_rate"] = static_cast<double>(nod_false_positives_) / nod_negatives_;
    if (nod_positives_ > 0) v["nod_recall"] = static_cast<double>(nod_true_positives_) / nod_positives_;
    if (!nod_ratio_.empty()) {
      v["nod_loc_ratio"] = *std::max_element(nod_ratio_.begin(), nod_ratio_.end());
      v["nod_loc_error_mm"] = 1000.0 * Median(nod_error_);
      v["nod_point_error_mm"] = 1000.0 * Median(nod_point_error_);
    }
  }
  if (pad_frames_ > 0) {
    v["pad_found_fraction"] = static_cast<double>(pad_found_) / pad_frames_;
    v["pad_ms"] = Median(pad_ms_);
    v["pad_verdict_correct"] = pad_final_correct_ ? 1.0 : 0.0;
    if (pad_final_centre_m_) v["pad_centre_error_mm"] = 1000.0 * *pad_final_centre_m_;
    if (pad_final_yaw_rad_) v["pad_yaw_error_deg"] = *pad_final_yaw_rad_ * 180.0 / M_PI;
  }
  if (drift_error_m_ >= 0 && drift_distance_m_ > 0.5) v["motion_drift_percent"] = 100.0 * drift_error_m_ / drift_distance_m_;
  if (attitude_tilt_error_rad_) v["attitude_error_deg"] = *attitude_tilt_error_rad_ * 180.0 / M_PI;
  if (attitude_height_error_m_) v["attitude_error_mm"] = 1000.0 * *attitude_height_error_m_;
  return v;
}

}  // namespace avm::sim
