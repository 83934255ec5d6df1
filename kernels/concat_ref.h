#pragma once
// CPU reference for channel concatenation of NCHW tensors (same N and HW); its backward is
// the split of the gradient.
#include <vector>

namespace vkdba::ref {

std::vector<double> concat_forward(int N, int HW, const std::vector<std::vector<double>>& inputs,
                                   const std::vector<int>& channels);
std::vector<std::vector<double>> concat_backward(int N, int HW, const std::vector<double>& dy,
                                                 const std::vector<int>& channels);

}  // namespace vkdba::ref
