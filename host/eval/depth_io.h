#pragma once
// Writers (and readers, for checking) of depth maps:
//  - 16-bit PNG as the KITTI depth benchmark stores it: value = round(depth * 256), 0 = no
//    depth; a depth above 65535/256 = 255.996 m cannot be stored and is written as 0 (the
//    project's one convention, vkdba::data::save_depth_png).
//  - .npy (NumPy format 1.0, little-endian float32, C order, shape (h, w)): exact floats.
//  - colourised disparity PNG (magma-like map, see colormap.h).
#include <opencv2/core.hpp>

#include <string>

#include "host/data/image_io.h"

namespace vkdba::eval {

using data::kDepthPngScale;

// depth: single-channel float; values <= 0 or non-finite are written as 0 (no depth).
void write_depth_png16(const std::string& path, const cv::Mat& depth);
// CV_32F metres; 0 where the file holds 0.
cv::Mat read_depth_png16(const std::string& path);

// Single-channel image -> float32 .npy (CV_64F inputs are narrowed to float32).
void write_npy(const std::string& path, const cv::Mat& image);
// Reads a 2-D little-endian float32 or float64 C-order .npy into CV_32F.
cv::Mat read_npy(const std::string& path);

// The depth as a colourised disparity picture (colorize_depth), written as an 8-bit PNG.
void write_disparity_png(const std::string& path, const cv::Mat& depth);

// Any picture, encoded by the path's extension (cv::imencode) and written atomically with every
// write checked (io::AtomicFile): a full disk is an Error naming the file, not a cut picture.
void write_image(const std::string& path, const cv::Mat& img);

}  // namespace vkdba::eval
