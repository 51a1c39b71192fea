#include "sim/eval/report.h"

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace avm::sim {
namespace {

namespace fs = std::filesystem;

std::string Base64(const std::vector<uint8_t>& data) {
  static const char* k = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((data.size() + 2) / 3 * 4);
  for (size_t i = 0; i < data.size(); i += 3) {
    const uint32_t n = (data[i] << 16) | ((i + 1 < data.size() ? data[i + 1] : 0) << 8) | (i + 2 < data.size() ? data[i + 2] : 0);
    out += k[(n >> 18) & 63];
    out += k[(n >> 12) & 63];
    out += i + 1 < data.size() ? k[(n >> 6) & 63] : '=';
    out += i + 2 < data.size() ? k[n & 63] : '=';
  }
  return out;
}

std::string ImageTag(const cv::Mat& image, int width) {
  cv::Mat small;
  cv::resize(image, small, cv::Size(width, image.rows * width / std::max(image.cols, 1)), 0, 0, cv::INTER_AREA);
  std::vector<uint8_t> jpg;
  cv::imencode(".jpg", small, jpg, {cv::IMWRITE_JPEG_QUALITY, 85});
  return "<img src=\"data:image/jpeg;base64," + Base64(jpg) + "\">";
}

std::string FileTag(const fs::path& png) {
  std::ifstream in(png, std::ios::binary);
  const std::vector<uint8_t> data((std::istreambuf_iterator<char>(in)), {});
  if (data.empty()) throw std::runtime_error(png.string() + ": plot missing (is gnuplot installed?)");
  return "<img src=\"data:image/png;base64," + Base64(data) + "\">";
}

std::string Escape(const std::string& s) {
  std::string out;
  for (char c : s) {
    if (c == '<') out += "&lt;";
    else if (c == '>') out += "&gt;";
    else if (c == '&') out += "&amp;";
    else out += c;
  }
  return out;
}

}  // namespace

void WriteReport(const ReportInput& in, const std::string& dir) {
  const fs::path work = fs::path(dir) / ".plots";
  fs::create_directories(work);
  std::string plots;
  for (const auto& [name, values] : in.series) {
    const fs::path data = work / (name + ".dat"), png = work / (name + ".png"), script = work / (name + ".gp");
    {
      std::ofstream d(data);
      for (size_t i = 0; i < values.size() && i < in.t_s.size(); ++i) d << in.t_s[i] << " " << values[i] << "\n";
      std::ofstream g(script);
      g << "set terminal pngcairo noenhanced size 640,260 font 'sans,9'\n"
        << "set output '" << png.string() << "'\n"
        << "set xlabel 't [s]'\nset ylabel '" << name << "'\nset grid\nunset key\n";
      const auto t = in.thresholds.find(name);
      std::string extra;
      if (t != in.thresholds.end()) {
        if (t->second.min) extra += ", " + std::to_string(*t->second.min) + " with lines lc rgb '#c00000' dt 2";
        if (t->second.max) extra += ", " + std::to_string(*t->second.max) + " with lines lc rgb '#c00000' dt 2";
      }
      g << "plot '" << data.string() << "' using 1:2 with linespoints lc rgb '#1f5fa0' pt 7 ps 0.4" << extra << "\n";
    }
    const std::string cmd = "gnuplot '" + script.string() + "' 2>/dev/null";
    if (std::system(cmd.c_str()) != 0) throw std::runtime_error("gnuplot failed on " + script.string());
    plots += "<div class=plot>" + FileTag(png) + "</div>\n";
  }
  std::ostringstream html;
  html << "<!doctype html><html><head><meta charset=utf-8><title>avmbench: " << Escape(in.scenario) << "</title><style>"
       << "body{font-family:sans-serif;margin:20px;color:#222} table{border-collapse:collapse} td,th{padding:4px 10px;"
       << "border-bottom:1px solid #ddd;text-align:left} .pass{background:#d8f0d8} .fail{background:#f6d0d0;font-weight:bold}"
       << " .none{color:#888} img{margin:4px;border:1px solid #ccc} .snap{display:inline-block;text-align:center}"
       << "</style></head><body>\n<h1>" << Escape(in.scenario) << "</h1><p>" << Escape(in.description) << "</p><p>"
       << in.frames << " frames</p>\n<table><tr><th>metric</th><th>value</th><th>threshold</th><th>verdict</th></tr>\n";
  for (const auto& [name, value] : in.values) {
    const auto t = in.thresholds.find(name);
    const bool has = t != in.thresholds.end();
    const bool pass = has && t->second.Holds(value);
    html << "<tr class=" << (has ? (pass ? "pass" : "fail") : "none") << "><td>" << name << "</td><td>" << value
         << "</td><td>" << (has ? t->second.Describe() : "-") << "</td><td>" << (has ? (pass ? "pass" : "FAIL") : "-")
         << "</td></tr>\n";
  }
  html << "</table>\n<h2>Bird's-eye view against truth</h2>\n";
  for (const ReportSnapshot& s : in.snapshots) {
    html << "<div class=snap>" << ImageTag(s.bev, 300) << ImageTag(s.truth, 300) << "<br>t = " << s.t_s
         << " s: BEV with the under-vehicle view (left), truth top view (right)"
         << (s.caption.empty() ? "" : "<br>" + s.caption) << "</div>\n";
  }
  html << "<h2>Over time</h2>\n" << plots << "</body></html>\n";
  const fs::path tmp = fs::path(dir) / "report.html.tmp";
  {
    std::ofstream out(tmp);
    if (!out) throw std::runtime_error(tmp.string() + ": cannot write");
    out << html.str();
  }
  fs::rename(tmp, fs::path(dir) / "report.html");
  fs::remove_all(work);
}

}  // namespace avm::sim
