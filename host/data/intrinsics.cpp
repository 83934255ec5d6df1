#include "host/data/intrinsics.h"

#include <opencv2/imgproc.hpp>

#include "host/common/error.h"

namespace vkdba::data {

Eigen::Matrix3d scale_intrinsics(const Eigen::Matrix3d& K, double sx, double sy) {
  Eigen::Matrix3d k = K;
  k(0, 0) = sx * K(0, 0);
  k(0, 1) = sx * K(0, 1);
  k(1, 1) = sy * K(1, 1);
  k(0, 2) = sx * (K(0, 2) + 0.5) - 0.5;
  k(1, 2) = sy * (K(1, 2) + 0.5) - 0.5;
  return k;
}

Eigen::Matrix3d flip_intrinsics(const Eigen::Matrix3d& K, int width) {
  Eigen::Matrix3d k = K;
  k(0, 2) = width - 1 - K(0, 2);
  k(0, 1) = -K(0, 1);
  return k;
}

cv::Mat resize_image(const cv::Mat& image, int height, int width) {
  VKDBA_CHECK(height > 0 && width > 0, "resize to ", width, "x", height, ": sizes must be positive");
  VKDBA_CHECK(!image.empty(), "resize of an empty image");
  if (image.rows == height && image.cols == width) return image;  // shares the pixels
  cv::Mat out;
  const bool shrink = width <= image.cols && height <= image.rows;
  cv::resize(image, out, cv::Size(width, height), 0, 0, shrink ? cv::INTER_AREA : cv::INTER_LINEAR);
  return out;
}

ResizedImage resize_with_intrinsics(const cv::Mat& image, const Eigen::Matrix3d& K, int height, int width) {
  return {resize_image(image, height, width),
          scale_intrinsics(K, static_cast<double>(width) / image.cols, static_cast<double>(height) / image.rows)};
}

}  // namespace vkdba::data
