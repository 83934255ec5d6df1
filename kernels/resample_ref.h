#pragma once
// CPU reference (double) for nearest and bilinear (align_corners=False) resizing over NC planes.
#include <vector>

namespace vkdba::ref {

std::vector<double> resample_forward(bool bilinear, int NC, int H, int W, int OH, int OW, const std::vector<double>& x);
std::vector<double> resample_backward(bool bilinear, int NC, int H, int W, int OH, int OW, const std::vector<double>& dy);

}  // namespace vkdba::ref
