#include "host/data/static_filter.h"

#include <cmath>
#include <opencv2/video/tracking.hpp>

#include "host/common/error.h"
#include "host/data/parallel.h"

namespace vkdba::data {

double mean_flow_magnitude(const cv::Mat& a, const cv::Mat& b) {
  VKDBA_CHECK(a.size() == b.size() && a.type() == CV_8UC1 && b.type() == CV_8UC1,
              "optical flow needs two grey images of one size");
  cv::Mat flow;
  const int levels = std::max(1, std::min(4, static_cast<int>(std::log2(std::min(a.rows, a.cols) / 8.0))));
  cv::calcOpticalFlowFarneback(a, b, flow, 0.5, levels, 13, 3, 5, 1.1, 0);
  double sum = 0;
  for (int y = 0; y < flow.rows; ++y) {
    const cv::Point2f* f = flow.ptr<cv::Point2f>(y);
    for (int x = 0; x < flow.cols; ++x) sum += std::sqrt(double(f[x].x) * f[x].x + double(f[x].y) * f[x].y);
  }
  return sum / (static_cast<double>(flow.rows) * flow.cols);
}

std::vector<int> filter_static_frames(int n, const std::function<cv::Mat(int)>& frames, double threshold, int threads) {
  std::vector<int> kept;
  if (n <= 0) return kept;
  std::vector<cv::Mat> grey(static_cast<size_t>(n));
  parallel_for(n, threads, [&](int64_t i) { grey[static_cast<size_t>(i)] = frames(static_cast<int>(i)); });
  std::vector<double> step(static_cast<size_t>(n), 0.0);  // flow from frame i-1 to i
  parallel_for(n - 1, threads, [&](int64_t i) {
    step[static_cast<size_t>(i + 1)] = mean_flow_magnitude(grey[static_cast<size_t>(i)], grey[static_cast<size_t>(i + 1)]);
  });
  kept.push_back(0);
  for (int i = 1; i < n; ++i) {
    const int last = kept.back();
    const double m = last == i - 1 ? step[static_cast<size_t>(i)]
                                   : mean_flow_magnitude(grey[static_cast<size_t>(last)], grey[static_cast<size_t>(i)]);
    if (m >= threshold) kept.push_back(i);
  }
  return kept;
}

}  // namespace vkdba::data
