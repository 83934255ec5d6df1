#pragma once
// CPU reference (double) for max pooling over NCHW planes (NC planes of H x W).
#include <vector>

namespace vkdba::ref {

struct MaxPoolResult {
  std::vector<double> y;
  std::vector<int> argmax;  // in-plane index of each output's winner
};
MaxPoolResult maxpool_forward(int NC, int H, int W, const std::vector<double>& x, int k = 3, int s = 2, int pad = 1);
std::vector<double> maxpool_backward(int NC, int H, int W, const MaxPoolResult& f, const std::vector<double>& dy);

}  // namespace vkdba::ref
