#pragma once
// Image files: any size and aspect, .png (8 or 16 bit) and .jpg. Images in memory are RGB.
#include <opencv2/core.hpp>
#include <string>

namespace vkdba::data {

// CV_32FC3, RGB, values in [0, 1]. Throws Error naming the file when it is missing, empty,
// truncated (a PNG without its IEND chunk, a JPEG without its end marker) or undecodable.
cv::Mat load_image(const std::string& path);
// The same checks, CV_8UC3 RGB (16-bit PNGs are scaled down).
cv::Mat load_image_u8(const std::string& path);
// Grey CV_8UC1 (for optical flow).
cv::Mat load_image_gray(const std::string& path);
// Width and height from the file header (no full decode for PNG; JPEG is decoded).
cv::Size image_size(const std::string& path);

// Writes an RGB image (CV_8UC3, or CV_32FC3 in [0,1]) as .png or .jpg by the extension.
void save_image(const std::string& path, const cv::Mat& rgb);

// Depth maps as 16-bit PNG: value = round(depth * 256), 0 = no depth (the KITTI depth
// benchmark convention; 1/256 m steps, up to 255.996 m).
constexpr double kDepthPngScale = 256.0;
void save_depth_png(const std::string& path, const cv::Mat& depth32f);
cv::Mat load_depth_png(const std::string& path);  // CV_32F metres, 0 = none

bool has_image_extension(const std::string& path);  // .png .jpg .jpeg (any case)

}  // namespace vkdba::data
