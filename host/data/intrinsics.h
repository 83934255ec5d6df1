#pragma once
// Resizing with intrinsics, in the pixel-centre convention of docs/ba-layer (pixel i covers
// [i - 0.5, i + 0.5)): fx' = sx fx, cx' = sx (cx + 0.5) - 0.5 (likewise y), which is what area
// downsampling and align_corners=False resizing do to the image.
#include <Eigen/Core>
#include <opencv2/core.hpp>

namespace vkdba::data {

Eigen::Matrix3d scale_intrinsics(const Eigen::Matrix3d& K, double sx, double sy);
// After a horizontal flip of a W-wide image: cx' = W - 1 - cx (and the skew changes sign).
Eigen::Matrix3d flip_intrinsics(const Eigen::Matrix3d& K, int width);
// Area averaging when shrinking, bilinear when enlarging; the input itself (sharing its pixels)
// when the size already matches.
cv::Mat resize_image(const cv::Mat& image, int height, int width);

struct ResizedImage {
  cv::Mat image;
  Eigen::Matrix3d K;
};
ResizedImage resize_with_intrinsics(const cv::Mat& image, const Eigen::Matrix3d& K, int height, int width);

}  // namespace vkdba::data
