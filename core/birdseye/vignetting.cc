#include "core/birdseye/vignetting.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Dense>

namespace avm {
namespace {

constexpr double kQuarterTurn = 1.5707963267948966;

// The regressors of a pair: r_a^2 - r_b^2 and r_a^4 - r_b^4.
Eigen::Vector2d Regressors(const VignettingPair& p) {
  const double ra = p.off_axis_a / kQuarterTurn, rb = p.off_axis_b / kQuarterTurn;
  const double a2 = ra * ra, b2 = rb * rb;
  return {a2 - b2, a2 * a2 - b2 * b2};
}

}  // namespace

double Vignetting::LogFalloff(double off_axis_rad) const {
  const double r = off_axis_rad / kQuarterTurn, r2 = r * r;
  return a2 * r2 + a4 * r2 * r2;
}

double Vignetting::At90() const { return std::exp(a2 + a4); }

bool VignettingEstimator::Update(const std::vector<std::vector<VignettingPair>>& groups) {
  Eigen::Vector2d model(estimate_.a2, estimate_.a4);
  offsets_.assign(groups.size(), 0.0);
  kept_.assign(groups.size(), 0);
  std::vector<double> centre(groups.size(), 0.0), sum_y(groups.size(), 0.0);
  std::vector<Eigen::Vector2d> sum_x(groups.size(), Eigen::Vector2d::Zero());
  Eigen::Matrix2d frame_normal = Eigen::Matrix2d::Zero();
  Eigen::Vector2d frame_rhs = Eigen::Vector2d::Zero();
  bool taught = false;
  std::vector<double> residuals;
  for (size_t round = 0; round < options_.cut_offs.size(); ++round) {
    const double cut = options_.cut_offs[round];
    frame_normal.setZero();
    frame_rhs.setZero();
    taught = false;
    for (size_t g = 0; g < groups.size(); ++g) {
      const std::vector<VignettingPair>& pairs = groups[g];
      kept_[g] = 0;
      if (static_cast<int>(pairs.size()) < options_.min_pairs) continue;
      residuals.resize(pairs.size());
      for (size_t i = 0; i < pairs.size(); ++i) residuals[i] = pairs[i].log_ratio - Regressors(pairs[i]).dot(model);
      if (round == 0) {
        // The first round starts from the median: obstacles may cover much of an overlap.
        std::vector<double> sorted = residuals;
        auto mid = sorted.begin() + static_cast<std::ptrdiff_t>(sorted.size() / 2);
        std::nth_element(sorted.begin(), mid, sorted.end());
        centre[g] = *mid;
      }
      double sw = 0, sy = 0;
      Eigen::Vector2d sx = Eigen::Vector2d::Zero(), sxy = Eigen::Vector2d::Zero();
      Eigen::Matrix2d sxx = Eigen::Matrix2d::Zero();
      for (size_t i = 0; i < pairs.size(); ++i) {
        if (!(std::abs(residuals[i] - centre[g]) < cut)) continue;
        const Eigen::Vector2d x = Regressors(pairs[i]);
        const double y = pairs[i].log_ratio;
        sw += 1;
        sy += y;
        sx += x;
        sxy += x * y;
        sxx += x * x.transpose();
      }
      if (sw < options_.min_pairs) continue;
      kept_[g] = static_cast<int>(sw);
      sum_y[g] = sy;
      sum_x[g] = sx;
      // The group's constant eliminated: the centred equations.
      frame_normal += sxx - sx * sx.transpose() / sw;
      frame_rhs += sxy - sx * sy / sw;
      // Its constant under the current model, for the next round's cut.
      centre[g] = (sy - sx.dot(model)) / sw;
      taught = true;
    }
    if (!taught) break;
    const Eigen::Matrix2d a = options_.forget * normal_ + frame_normal + options_.ridge * Eigen::Matrix2d::Identity();
    const Eigen::Vector2d b = options_.forget * rhs_ + frame_rhs;
    model = a.ldlt().solve(b);
    if (!model.allFinite()) model = Eigen::Vector2d(estimate_.a2, estimate_.a4);
  }
  if (!taught) {
    offsets_.assign(groups.size(), 0.0);
    kept_.assign(groups.size(), 0);
    return false;
  }
  for (size_t g = 0; g < groups.size(); ++g) {
    offsets_[g] = kept_[g] > 0 ? (sum_y[g] - sum_x[g].dot(model)) / kept_[g] : 0.0;
  }
  normal_ = options_.forget * normal_ + frame_normal;
  rhs_ = options_.forget * rhs_ + frame_rhs;
  estimate_.a2 = model.x();
  estimate_.a4 = model.y();
  ++frames_;
  return true;
}

}  // namespace avm
