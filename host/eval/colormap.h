#pragma once
// A perceptual "magma-like" colormap built analytically: a path through CIELAB whose lightness
// rises linearly from near black to pale yellow while the hue turns purple -> red -> orange ->
// yellow. Chroma is reduced where the path would leave the sRGB gamut, which keeps lightness
// exactly linear (so the map is monotone in lightness by construction).
#include <opencv2/core.hpp>

#include <array>

namespace vkdba::eval {

// sRGB (gamma-encoded, each in [0,1]) of the colormap at t in [0,1] (clamped).
cv::Vec3d magma_rgb(double t);
// The 256-entry table, BGR bytes for OpenCV.
const std::array<cv::Vec3b, 256>& magma_lut_bgr();

// CIE L* (D65) of a gamma-encoded sRGB colour in [0,1]; used to check the map.
double srgb_lightness(const cv::Vec3d& rgb);

// Maps a single-channel image to BGR bytes: vmin -> the dark end, vmax -> the light end;
// non-finite values become black.
cv::Mat apply_colormap(const cv::Mat& values, double vmin, double vmax);
// The field's disparity pictures: vmin = the minimum, vmax = the given percentile (95) of the
// finite values.
cv::Mat colorize_disparity(const cv::Mat& disparity, double vmax_percentile = 95.0);
// Depth shown as disparity (1/depth where depth > 0, else 0), so near is bright.
cv::Mat colorize_depth(const cv::Mat& depth, double vmax_percentile = 95.0);

}  // namespace vkdba::eval
