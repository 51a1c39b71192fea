#pragma once
// report.html: verdicts, BEV snapshots beside the truth, plots (gnuplot), offline.

#include <map>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "sim/eval/scenario_metrics.h"

namespace avm::sim {

struct ReportSnapshot {
  double t_s = 0;
  cv::Mat bev, truth;  // BGR
  std::string caption;  // what the BEV image shows, when more than the BEV
};

struct ReportInput {
  std::string scenario;
  std::string description;
  int frames = 0;
  std::map<std::string, double> values;
  std::map<std::string, Threshold> thresholds;
  std::vector<double> t_s;                         // per frame
  std::map<std::string, std::vector<double>> series;  // per-frame series to plot, by name
  std::vector<ReportSnapshot> snapshots;
};

// Writes `dir/report.html` (images embedded as base64, so it opens offline);
// plots are drawn by gnuplot (pngcairo). Throws std::runtime_error on failure.
void WriteReport(const ReportInput& input, const std::string& dir);

}  // namespace avm::sim
