#pragma once
// CPU reference (double) for adaptive average pooling over NC planes.
#include <vector>

namespace vkdba::ref {

std::vector<double> avgpool_forward(int NC, int H, int W, int OH, int OW, const std::vector<double>& x);
std::vector<double> avgpool_backward(int NC, int H, int W, int OH, int OW, const std::vector<double>& dy);

}  // namespace vkdba::ref
