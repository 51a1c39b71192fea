#include "sim/scene/textures.h"

#include <algorithm>
#include <cmath>
#include <functional>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

namespace avm::sim {
namespace {

// White noise low-passed by a Gaussian of sigma_px, filtered in the frequency
// domain so that the result is exactly periodic (a seamless tile) whatever the
// blur radius; zero mean, unit standard deviation.
cv::Mat TileableNoise(cv::RNG& rng, int size, double sigma_px) {
  cv::Mat noise(size, size, CV_32F);
  rng.fill(noise, cv::RNG::NORMAL, 0.0, 1.0);
  if (sigma_px > 0) {
    cv::Mat spectrum;
    cv::dft(noise, spectrum, cv::DFT_COMPLEX_OUTPUT);
    std::vector<float> gain(size);
    for (int k = 0; k < size; ++k) {
      const double f = (k <= size / 2 ? k : k - size) / static_cast<double>(size);  // cycles per texel
      gain[k] = static_cast<float>(std::exp(-2.0 * M_PI * M_PI * sigma_px * sigma_px * f * f));
    }
    for (int y = 0; y < size; ++y) {
      auto* row = spectrum.ptr<cv::Vec2f>(y);
      for (int x = 0; x < size; ++x) row[x] *= gain[x] * gain[y];
    }
    cv::dft(spectrum, noise, cv::DFT_INVERSE | cv::DFT_REAL_OUTPUT | cv::DFT_SCALE);
  }
  cv::Scalar mean, stddev;
  cv::meanStdDev(noise, mean, stddev);
  noise = (noise - mean[0]) / std::max(stddev[0], 1e-9);
  return noise;
}

cv::Mat ToRgba(const cv::Mat& grey01, double r, double g, double b) {
  std::vector<cv::Mat> ch = {grey01 * r * 255.0, grey01 * g * 255.0, grey01 * b * 255.0};
  cv::Mat rgb;
  cv::merge(ch, rgb);
  cv::Mat out8;
  rgb.convertTo(out8, CV_8UC3);
  cv::Mat rgba;
  cv::cvtColor(out8, rgba, cv::COLOR_RGB2RGBA);
  return rgba;
}

// A tone image kept off pure black and white (0.02..0.98), tinted.
cv::Mat ClampedToRgba(const cv::Mat& tone, double r, double g, double b) {
  cv::Mat clamped;
  cv::min(cv::max(tone, 0.02), 0.98, clamped);
  return ToRgba(clamped, r, g, b);
}

}  // namespace

cv::Mat MakeAsphaltTexture(uint32_t seed, int size_px, double m_per_px) {
  cv::RNG rng(seed);
  const double stone_px = 0.004 / m_per_px;  // ~4 mm aggregate
  cv::Mat tone(size_px, size_px, CV_32F, cv::Scalar(0.33));
  tone += 0.045 * TileableNoise(rng, size_px, 0.6 / m_per_px);        // wear, ~0.6 m blotches
  tone += 0.030 * TileableNoise(rng, size_px, 0.05 / m_per_px);       // patches, ~5 cm
  tone += 0.060 * TileableNoise(rng, size_px, std::max(0.5, 0.4 * stone_px));  // grain
  // Scattered light and dark stones, drawn wrapped so the tile stays seamless.
  const int stones = static_cast<int>(size_px * size_px / (stone_px * stone_px * 6.0));
  for (int i = 0; i < stones; ++i) {
    const cv::Point2f c(rng.uniform(0.f, static_cast<float>(size_px)), rng.uniform(0.f, static_cast<float>(size_px)));
    const float radius = static_cast<float>(stone_px * rng.uniform(0.25, 0.7));
    const float value = static_cast<float>(rng.uniform(0.0, 1.0) < 0.5 ? rng.uniform(0.45, 0.62) : rng.uniform(0.16, 0.24));
    for (int dx : {-size_px, 0, size_px}) {
      for (int dy : {-size_px, 0, size_px}) {
        const cv::Point2f p = c + cv::Point2f(static_cast<float>(dx), static_cast<float>(dy));
        if (p.x < -radius - 1 || p.y < -radius - 1 || p.x > size_px + radius + 1 || p.y > size_px + radius + 1) continue;
        cv::circle(tone, cv::Point(cvRound(p.x * 16), cvRound(p.y * 16)), std::max(1, cvRound(radius * 16)),
                   cv::Scalar(value), cv::FILLED, cv::LINE_AA, 4);
      }
    }
  }
  return ClampedToRgba(tone, 1.0, 1.0, 0.97);
}

cv::Mat MakeBrickTexture(uint32_t seed, int size_px, double m_per_px) {
  cv::RNG rng(seed);
  const double brick_w = 0.2 / m_per_px, brick_h = 0.1 / m_per_px, joint = 0.008 / m_per_px;
  std::vector<cv::Mat> ch(3);
  for (auto& c : ch) c = cv::Mat(size_px, size_px, CV_32F, cv::Scalar(0.55));  // mortar
  const cv::Mat grain = TileableNoise(rng, size_px, 0.6);
  const int rows = static_cast<int>(std::lround(size_px / brick_h));
  const int cols = static_cast<int>(std::lround(size_px / brick_w));
  for (int r = 0; r < rows; ++r) {
    const double offset = (r % 2) * 0.5 * brick_w;
    for (int c = 0; c <= cols; ++c) {
      const double x0 = c * brick_w + offset, y0 = r * brick_h;
      const double tone = rng.uniform(0.75, 1.15);
      const double red = 0.55 * tone, green = 0.27 * tone * rng.uniform(0.9, 1.1), blue = 0.18 * tone;
      for (int y = static_cast<int>(y0 + joint / 2); y < static_cast<int>(y0 + brick_h - joint / 2); ++y) {
        for (int x = static_cast<int>(x0 + joint / 2); x < static_cast<int>(x0 + brick_w - joint / 2); ++x) {
          const int xx = ((x % size_px) + size_px) % size_px, yy = ((y % size_px) + size_px) % size_px;
          const float g = 1.0f + 0.06f * grain.at<float>(yy, xx);
          ch[2].at<float>(yy, xx) = static_cast<float>(red) * g;
          ch[1].at<float>(yy, xx) = static_cast<float>(green) * g;
          ch[0].at<float>(yy, xx) = static_cast<float>(blue) * g;
        }
      }
    }
  }
  cv::Mat bgr, out8, rgba;
  cv::merge(ch, bgr);
  bgr.convertTo(out8, CV_8UC3, 255.0);
  cv::cvtColor(out8, rgba, cv::COLOR_BGR2RGBA);
  return rgba;
}

cv::Mat MakeCementTexture(uint32_t seed, int size_px, double m_per_px) {
  cv::RNG rng(seed);
  cv::Mat tone(size_px, size_px, CV_32F, cv::Scalar(0.62));
  tone += 0.025 * TileableNoise(rng, size_px, 0.8 / m_per_px);
  tone += 0.02 * TileableNoise(rng, size_px, 0.02 / m_per_px);
  tone += 0.035 * TileableNoise(rng, size_px, 0.6);
  const int joint_every = static_cast<int>(std::lround(2.0 / m_per_px));
  const int joint_w = std::max(1, static_cast<int>(std::lround(0.01 / m_per_px)));
  for (int k = 0; k < size_px; k += joint_every) {
    tone(cv::Rect(k, 0, joint_w, size_px)) -= 0.2;
    tone(cv::Rect(0, k, size_px, joint_w)) -= 0.2;
  }
  return ClampedToRgba(tone, 1.0, 1.0, 0.98);
}

cv::Mat MakeConcreteTexture(uint32_t seed, int size_px, double m_per_px) {
  cv::RNG rng(seed);
  cv::Mat tone(size_px, size_px, CV_32F, cv::Scalar(0.55));
  tone += 0.04 * TileableNoise(rng, size_px, 1.0 / m_per_px);
  tone += 0.025 * TileableNoise(rng, size_px, 0.015 / m_per_px);
  tone += 0.04 * TileableNoise(rng, size_px, 0.6);
  // Cracks: random walks with branches, 1 to 4 mm wide, drawn at the nine
  // periodic offsets so the tile stays seamless.
  const double metres = size_px * m_per_px;
  const int cracks = std::max(2, static_cast<int>(std::lround(metres * metres / 3.0)));
  cv::Mat crack(size_px, size_px, CV_32F, cv::Scalar(0));
  std::function<void(cv::Point2d, double, double, int)> walk = [&](cv::Point2d p, double heading, double length_m, int depth) {
    const double step_m = 0.03;
    const int width = std::max(1, static_cast<int>(std::lround(rng.uniform(0.001, 0.004) / m_per_px)));
    for (double l = 0; l < length_m; l += step_m) {
      heading += rng.gaussian(0.25);
      const cv::Point2d q = p + cv::Point2d(std::cos(heading), std::sin(heading)) * (step_m / m_per_px);
      for (int ox = -1; ox <= 1; ++ox) {
        for (int oy = -1; oy <= 1; ++oy) {
          const cv::Point2d o(ox * size_px, oy * size_px);
          cv::line(crack, p + o, q + o, cv::Scalar(1.0), width, cv::LINE_AA);
        }
      }
      p = q;
      if (p.x < 0) p.x += size_px;
      if (p.y < 0) p.y += size_px;
      if (p.x >= size_px) p.x -= size_px;
      if (p.y >= size_px) p.y -= size_px;
      if (depth < 2 && rng.uniform(0.0, 1.0) < 0.04) walk(p, heading + rng.uniform(-1.2, 1.2), 0.4 * (length_m - l), depth + 1);
    }
  };
  for (int i = 0; i < cracks; ++i) {
    walk(cv::Point2d(rng.uniform(0.0, 1.0 * size_px), rng.uniform(0.0, 1.0 * size_px)), rng.uniform(0.0, 2 * M_PI),
         rng.uniform(0.8, 2.5), 0);
  }
  tone -= 0.3 * crack;
  return ClampedToRgba(tone, 1.0, 0.99, 0.96);
}

cv::Mat MakeParkingLotTexture(uint32_t seed, int size_px, double m_per_px) {
  cv::Mat rgba = MakeAsphaltTexture(seed, size_px, m_per_px);
  cv::RNG rng(seed + 1);
  const cv::Mat wear = TileableNoise(rng, size_px, 0.01 / m_per_px);
  const int line_w = std::max(1, static_cast<int>(std::lround(0.10 / m_per_px)));
  const int across = static_cast<int>(std::lround(2.5 / m_per_px)), along = static_cast<int>(std::lround(5.0 / m_per_px));
  cv::Mat paint(size_px, size_px, CV_8U, cv::Scalar(0));
  for (int k = 0; k < size_px; k += across) paint(cv::Rect(k, 0, line_w, size_px)).setTo(255);
  for (int k = 0; k < size_px; k += along) paint(cv::Rect(0, k, size_px, line_w)).setTo(255);
  for (int y = 0; y < size_px; ++y) {
    for (int x = 0; x < size_px; ++x) {
      if (!paint.at<uint8_t>(y, x)) continue;
      const uint8_t v = cv::saturate_cast<uint8_t>(225 + 12 * wear.at<float>(y, x));
      rgba.at<cv::Vec4b>(y, x) = cv::Vec4b(v, v, static_cast<uint8_t>(v - 6), 255);
    }
  }
  return rgba;
}

cv::Mat MakeEpoxyTexture(uint32_t seed, int size_px, double m_per_px) {
  cv::RNG rng(seed);
  cv::Mat tone(size_px, size_px, CV_32F, cv::Scalar(0.5));
  tone += 0.004 * TileableNoise(rng, size_px, 1.0 / m_per_px);
  return ToRgba(tone, 0.85, 0.95, 0.9);
}

cv::Mat MakeCheckerboardTexture(int cols, int rows, int square_px, int border_px) {
  const int w = cols * square_px + 2 * border_px;
  const int h = rows * square_px + 2 * border_px;
  cv::Mat grey(h, w, CV_32F, cv::Scalar(0.92));
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < cols; ++c) {
      if ((r + c) % 2 == 0) {
        grey(cv::Rect(border_px + c * square_px, border_px + r * square_px, square_px, square_px)) = 0.06;
      }
    }
  }
  return ToRgba(grey, 1.0, 1.0, 1.0);
}

cv::Mat MakeFlatTexture(double r, double g, double b) {
  return ToRgba(cv::Mat(4, 4, CV_32F, cv::Scalar(1.0)), r, g, b);
}

}  // namespace avm::sim
