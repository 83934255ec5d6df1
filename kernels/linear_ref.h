#pragma once
// CPU reference (double) for the fully connected layer y = x W^T + b.
#include <vector>

namespace vkdba::ref {

std::vector<double> linear_forward(int B, int I, int O, const std::vector<double>& x, const std::vector<double>& w,
                                   const std::vector<double>& bias);
struct LinearGrads {
  std::vector<double> dx, dw, db;
};
LinearGrads linear_backward(int B, int I, int O, const std::vector<double>& x, const std::vector<double>& w,
                            const std::vector<double>& dy);

}  // namespace vkdba::ref
