#pragma once
// Per-scenario metrics: aggregation over frames, thresholds from the scenario's
// `expect` block, verdicts.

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
  // Metric name -> value, for every known metric that has data.
  std::map<std::string, double> Values() const;
  int frames() const { return static_cast<int>(psnr_.size()); }
  const std::vector<double>& psnr() const { return psnr_; }
  const std::vector<double>& shift() const { return shift_; }

 private:
  std::vector<double> psnr_, shift_, seen_, ms_;
  int ok_ = 0;
};

double Median(std::vector<double> values);

}  // namespace avm::sim
