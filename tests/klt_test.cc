// The ego-motion tracker's Lucas-Kanade kernel against the library's
// cv::calcOpticalFlowPyrLK (the same algorithm and arithmetic: the tracks must
// agree to a thousandth of a pixel, with the same statuses) and against the
// true motion of a warped texture.
#include <cmath>
#include <cstdio>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

#include "core/motion/klt.h"

namespace avm {
namespace {

// Ground-like texture: noise blurred to a few pixels' grain, full contrast.
cv::Mat Texture(cv::Size size, int seed) {
  cv::Mat noise(size, CV_32F);
  cv::RNG rng(seed);
  rng.fill(noise, cv::RNG::NORMAL, 0, 1);
  cv::GaussianBlur(noise, noise, cv::Size(0, 0), 1.6);
  cv::Mat out;
  cv::normalize(noise, noise, 0, 255, cv::NORM_MINMAX);
  noise.convertTo(out, CV_8U);
  return out;
}

struct Case {
  cv::Mat from, to;
  cv::Matx23d to_from;  // the true motion of the texture: a point p of `from` is at to_from * p in `to`
  std::vector<cv::Point2f> points;
};

Case MakeCase(double angle_deg, double dx, double dy) {
  Case c;
  const cv::Mat big = Texture(cv::Size(420, 340), 7);
  const cv::Point2f centre(210, 170);
  cv::Mat m = cv::getRotationMatrix2D(centre, angle_deg, 1.0);
  m.at<double>(0, 2) += dx;
  m.at<double>(1, 2) += dy;
  c.to_from = cv::Matx23d(m);
  c.from = big;
  cv::warpAffine(big, c.to, m, big.size(), cv::INTER_CUBIC, cv::BORDER_REFLECT_101);
  cv::goodFeaturesToTrack(c.from, c.points, 400, 0.01, 6);
  // And some at and past the edges, which both must lose or keep alike.
  for (float x : {-20.f, -3.f, 0.f, 2.5f, 410.f, 419.f, 425.f, 460.f}) {
    c.points.emplace_back(x, 100.f);
    c.points.emplace_back(200.f, x * 340.f / 420.f);
  }
  return c;
}

std::vector<cv::Mat> Pyramid(const cv::Mat& image, int window, int levels) {
  std::vector<cv::Mat> p;
  const int pad = KltPyramidPadding(window);
  cv::buildOpticalFlowPyramid(image, p, cv::Size(pad, pad), levels, true, cv::BORDER_REFLECT_101, cv::BORDER_CONSTANT,
                              false);
  return p;
}

TEST(Klt, TracksAsTheLibraryDoes) {
  if (!KltUsesVectorPath(15)) GTEST_LOG_(INFO) << "no AVX2 here: both sides are the library";
  const cv::TermCriteria term(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 30, 0.01);
  int compared = 0, tracked = 0, tracked_15 = 0, close_to_truth = 0;
  for (const auto& motion : {cv::Vec3d(0, 3.3, -1.7), cv::Vec3d(2.5, -6.2, 4.1), cv::Vec3d(-1.0, 0.4, 11.6)}) {
    const Case c = MakeCase(motion[0], motion[1], motion[2]);
    for (int window : {15, 9, 5, 21}) {
      const std::vector<cv::Mat> from = Pyramid(c.from, window, 3), to = Pyramid(c.to, window, 3);
      for (int levels : {0, 1, 3}) {
        // Start a pixel and a half off the truth, as a prediction would.
        std::vector<cv::Point2f> ours, library;
        for (const cv::Point2f& p : c.points) {
          ours.emplace_back(static_cast<float>(c.to_from(0, 0) * p.x + c.to_from(0, 1) * p.y + c.to_from(0, 2)) + 1.2f,
                            static_cast<float>(c.to_from(1, 0) * p.x + c.to_from(1, 1) * p.y + c.to_from(1, 2)) - 0.9f);
        }
        library = ours;
        std::vector<uint8_t> ours_ok, library_ok;
        TrackKlt(from, to, c.points, ours, ours_ok, window, levels, term);
        cv::calcOpticalFlowPyrLK(from, to, c.points, library, library_ok, cv::noArray(), cv::Size(window, window), levels,
                                 term, cv::OPTFLOW_USE_INITIAL_FLOW);
        ASSERT_EQ(ours_ok.size(), c.points.size());
        for (size_t i = 0; i < c.points.size(); ++i) {
          SCOPED_TRACE(testing::Message() << "window " << window << ", levels " << levels << ", point " << c.points[i]);
          ASSERT_EQ(ours_ok[i], library_ok[i]);
          ++compared;
          if (!ours_ok[i]) continue;
          ++tracked;
          EXPECT_NEAR(ours[i].x, library[i].x, 1e-3);
          EXPECT_NEAR(ours[i].y, library[i].y, 1e-3);
          const cv::Point2f& p = c.points[i];
          const double tx = c.to_from(0, 0) * p.x + c.to_from(0, 1) * p.y + c.to_from(0, 2);
          const double ty = c.to_from(1, 0) * p.x + c.to_from(1, 1) * p.y + c.to_from(1, 2);
          if (window == 15 && std::hypot(ours[i].x - tx, ours[i].y - ty) < 0.1) ++close_to_truth;
          if (window == 15) ++tracked_15;
        }
      }
    }
  }
  // And the case is a real test: most tracks find the true motion (88 % of the
  // 15 px window's within 0.1 px; corners near the edges, weak texture and the
  // window's shear under the 2.5 degree turn take the rest, for the library
  // alike).
  EXPECT_GT(tracked, compared * 8 / 10);
  std::printf("tracked %d of %d, with the 15 px window %d, %d of them within 0.1 px of the truth\n", tracked, compared,
              tracked_15, close_to_truth);
  EXPECT_GT(close_to_truth, tracked_15 * 8 / 10);
}

TEST(Klt, WithoutPaddingOrDerivativesItIsTheLibrary) {
  // A pyramid without derivatives, and one padded for the library's 15 px
  // window only: both go to the library, with the same answers.
  const Case c = MakeCase(1.0, 2.0, -3.0);
  const cv::TermCriteria term(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 30, 0.01);
  for (bool derivatives : {false, true}) {
    std::vector<cv::Mat> from, to;
    cv::buildOpticalFlowPyramid(c.from, from, cv::Size(15, 15), 2, derivatives);
    cv::buildOpticalFlowPyramid(c.to, to, cv::Size(15, 15), 2, derivatives);
    std::vector<cv::Point2f> ours(c.points.size(), cv::Point2f(0, 0));
    for (size_t i = 0; i < c.points.size(); ++i) ours[i] = c.points[i];
    std::vector<cv::Point2f> library = ours;
    std::vector<uint8_t> ours_ok, library_ok;
    TrackKlt(from, to, c.points, ours, ours_ok, 15, 2, term);
    cv::calcOpticalFlowPyrLK(from, to, c.points, library, library_ok, cv::noArray(), cv::Size(15, 15), 2, term,
                             cv::OPTFLOW_USE_INITIAL_FLOW);
    ASSERT_EQ(ours_ok, library_ok);
    for (size_t i = 0; i < ours.size(); ++i) {
      if (!ours_ok[i]) continue;
      EXPECT_NEAR(ours[i].x, library[i].x, 1e-3);
      EXPECT_NEAR(ours[i].y, library[i].y, 1e-3);
    }
  }
}

}  // namespace
}  // namespace avm
