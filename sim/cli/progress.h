#pragma once
// A one-line progress bar on stderr, drawn only when stderr is a terminal.

#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <string>

namespace avm::sim {

class ProgressBar {
 public:
  ProgressBar(std::string label, int total)
      : label_(std::move(label)), total_(total), enabled_(isatty(STDERR_FILENO) != 0),
        start_(std::chrono::steady_clock::now()) {}
  ~ProgressBar() {
    if (enabled_ && drawn_) std::fputc('\n', stderr);
  }
  void Update(int done) {
    if (!enabled_ || total_ <= 0) return;
    const double f = static_cast<double>(done) / total_;
    const int width = 30;
    const int filled = static_cast<int>(f * width);
    const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
    std::fprintf(stderr, "\r%s [%s%s] %d/%d %.1fs", label_.c_str(), std::string(filled, '#').c_str(),
                 std::string(width - filled, '.').c_str(), done, total_, elapsed);
    std::fflush(stderr);
    drawn_ = true;
  }

 private:
  std::string label_;
  int total_;
  bool enabled_;
  bool drawn_ = false;
  std::chrono::steady_clock::time_point start_;
};

}  // namespace avm::sim
