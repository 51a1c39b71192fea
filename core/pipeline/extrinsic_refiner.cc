#include "core/pipeline/extrinsic_refiner.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include <Eigen/Dense>

namespace avm {

void ExtrinsicRefinerOptions::Check() const {
  auto fail = [](const char* what) { throw std::invalid_argument(std::string("calibration refinement: ") + what); };
  if (!(min_texture >= 0) || !(min_peak >= 0) || !(max_off_fraction >= 0)) {
    fail("min_texture, min_peak and max_off_fraction must be >= 0");
  }
  if (window < 1) fail("window must be >= 1");
  if (!(max_spread_m > 0)) fail("max_spread_m must be > 0");
  if (min_corners < 1 || min_corners > 4) fail("min_corners must be in 1..4");
  if (!(max_residual_m > 0) || !(max_residual_ratio > 0)) fail("max_residual_m and max_residual_ratio must be > 0");
  if (!(min_error_rad >= 0) || !(min_follow_up_rad >= 0)) fail("min_error_rad and min_follow_up_rad must be >= 0");
  if (!(max_step_rad > 0) || !(max_total_rad > 0)) fail("max_step_rad and max_total_rad must be > 0");
  if (!(min_error_rad <= max_step_rad) || !(min_follow_up_rad <= max_step_rad)) {
    fail("min_error_rad and min_follow_up_rad must not exceed max_step_rad");
  }
}

ExtrinsicRefiner::ExtrinsicRefiner(const std::array<Eigen::Vector2d, 4>& points,
                                   const std::array<std::optional<Eigen::Vector2d>, 4>& nadirs, const Options& options)
    : options_(options), points_(points) {
  options_.Check();
  enabled_ = true;
  for (int c = 0; c < 4; ++c) {
    if (nadirs[c]) {
      nadirs_[c] = *nadirs[c];
    } else {
      enabled_ = false;
    }
  }
}

std::array<double, 4> ExtrinsicRefiner::Solve(const std::array<Eigen::Vector2d, 4>& points,
                                              const std::array<Eigen::Vector2d, 4>& nadirs,
                                              const std::array<std::optional<Eigen::Vector2d>, 4>& shifts,
                                              double* residual_m) {
  auto perp = [](const Eigen::Vector2d& v) { return Eigen::Vector2d(-v.y(), v.x()); };
  Eigen::Matrix4d normal = Eigen::Matrix4d::Zero();
  Eigen::Vector4d rhs = Eigen::Vector4d::Zero();
  std::vector<std::pair<Eigen::Matrix<double, 2, 4>, Eigen::Vector2d>> rows;
  std::array<int, 4> seen = {0, 0, 0, 0};  // per camera, its measured corners
  for (Corner corner : kAllCorners) {
    const int k = static_cast<int>(corner);
    if (!shifts[k]) continue;
    const auto cams = CornerCameras(corner);
    const int a = Index(cams[0]), b = Index(cams[1]);
    ++seen[a], ++seen[b];
    Eigen::Matrix<double, 2, 4> j = Eigen::Matrix<double, 2, 4>::Zero();
    j.col(b) += perp(points[k] - nadirs[b]);
    j.col(a) -= perp(points[k] - nadirs[a]);
    normal += j.transpose() * j;
    rhs += j.transpose() * *shifts[k];
    rows.emplace_back(j, *shifts[k]);
  }
  // A camera's error shows in both of its corners. One corner alone cannot
  // tell it from what else moves one corner's views (a raised pad, a car
  // passing; nod_passing_car: 9 mm in one corner fitted as 0.26 degrees of the
  // rear camera): a camera measured in fewer than two corners keeps its
  // calibration, held by a stiff prior. A little damping on every camera
  // (1 mm of shift per degree at a 3 m lever is far above it) settles the rest.
  for (int c = 0; c < 4; ++c) normal(c, c) += seen[c] >= 2 ? 1e-6 : 1e6;
  const Eigen::Vector4d e = normal.ldlt().solve(rhs);
  double sum_sq = 0;
  int n = 0;
  for (const auto& [j, s] : rows) {
    sum_sq += (j * e - s).squaredNorm();
    n += 2;
  }
  if (residual_m) *residual_m = n > 0 ? std::sqrt(sum_sq / n) : 0.0;
  return {e(0), e(1), e(2), e(3)};
}

std::optional<std::array<double, 4>> ExtrinsicRefiner::Update(const NearObstacleResult& result) {
  if (!enabled_) return std::nullopt;
  bool measured = false;
  for (Corner corner : kAllCorners) {
    const CornerResult& r = result.corners[static_cast<int>(corner)];
    if (!r.agreement_measured || r.status != StageStatus::kOk) continue;
    if (r.agreement_texture < options_.min_texture || r.agreement_peak < options_.min_peak ||
        r.off_fraction > options_.max_off_fraction || !r.agreement_shift_m.allFinite()) {
      continue;
    }
    auto& h = history_[static_cast<int>(corner)];
    h.push_back(r.agreement_shift_m);
    if (static_cast<int>(h.size()) > options_.window) h.erase(h.begin());
    measured = true;
  }
  if (!measured) return std::nullopt;
  std::array<std::optional<Eigen::Vector2d>, 4> shifts;
  int corners = 0;
  for (int k = 0; k < 4; ++k) {
    const auto& h = history_[k];
    if (static_cast<int>(h.size()) < options_.window) continue;
    std::vector<double> x, y;  // the median of each component: one bad measurement does not decide
    for (const Eigen::Vector2d& s : h) x.push_back(s.x()), y.push_back(s.y());
    auto median = [](std::vector<double> v) {
      std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
      return v[v.size() / 2];
    };
    const Eigen::Vector2d m(median(x), median(y));
    const bool still = std::all_of(h.begin(), h.end(), [&](const Eigen::Vector2d& s) {
      return (s - m).cwiseAbs().maxCoeff() <= options_.max_spread_m;
    });
    if (!still) continue;
    shifts[k] = m;
    ++corners;
  }
  if (corners < options_.min_corners) return std::nullopt;
  double residual = 0;
  const std::array<double, 4> e = Solve(points_, nadirs_, shifts, &residual);
  last_residual_m_ = residual;
  last_corners_ = corners;
  // Each camera's gate: the follow-up one once it has been corrected.
  auto off = [&](int c) { return std::abs(e[c]) >= (total_[c] != 0 ? options_.min_follow_up_rad : options_.min_error_rad); };
  double shift_sq = 0;
  for (const auto& s : shifts) shift_sq += s ? s->squaredNorm() : 0.0;
  const double shift_rms = std::sqrt(shift_sq / (2 * corners));
  if (residual > options_.max_residual_m || residual > options_.max_residual_ratio * shift_rms ||
      !(off(0) || off(1) || off(2) || off(3))) {
    return std::nullopt;
  }
  std::array<double, 4> out = e;
  for (int c = 0; c < 4; ++c) out[c] = off(c) ? e[c] : 0.0;  // the cameras that are off
  const double largest = std::max({std::abs(out[0]), std::abs(out[1]), std::abs(out[2]), std::abs(out[3])});
  if (largest > options_.max_step_rad) {  // far off: part of the way, measured again from there
    for (double& v : out) v *= options_.max_step_rad / largest;
  }
  bool any = false;
  for (int c = 0; c < 4; ++c) {
    if (std::abs(total_[c] + out[c]) > options_.max_total_rad) out[c] = 0;  // that camera is left as it is
    any = any || out[c] != 0;
  }
  if (!any) return std::nullopt;
  for (int c = 0; c < 4; ++c) total_[c] += out[c];
  for (auto& h : history_) h.clear();
  return out;
}

}  // namespace avm
