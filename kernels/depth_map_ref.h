#pragma once
// CPU reference (double) for the depth maps' pointwise ops (kernels/depth_map.h). The backward
// functions return the input's gradient (the device ops add it into theirs).
#include <cstddef>
#include <vector>

namespace vkdba::ref {

// depth = 1 / (1/max_depth + (1/min_depth - 1/max_depth) * disp)
std::vector<double> disp_to_depth(const std::vector<double>& disp, double min_depth, double max_depth);
std::vector<double> disp_to_depth_backward(const std::vector<double>& disp, const std::vector<double>& gdepth,
                                           double min_depth, double max_depth);
std::vector<double> reciprocal(const std::vector<double>& x);
std::vector<double> reciprocal_backward(const std::vector<double>& x, const std::vector<double>& gy);
// B images of x.size() / B values each: y = x / (mean(x_b) + 1e-7).
std::vector<double> mean_norm(const std::vector<double>& x, int B);
std::vector<double> mean_norm_backward(const std::vector<double>& x, const std::vector<double>& gy, int B);

}  // namespace vkdba::ref
