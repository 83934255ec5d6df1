#pragma once
// CPU reference (double) for 2-D convolution, NCHW, zero or reflection padding.
#include <vector>

namespace vkdba::ref {

struct Conv2dShape {
  int N, C, H, W;  // input
  int K, KH, KW;   // output channels, kernel
  int stride = 1, pad = 0;
  bool reflect = false;
  int OH() const { return (H + 2 * pad - KH) / stride + 1; }
  int OW() const { return (W + 2 * pad - KW) / stride + 1; }
};

// bias may be empty.
std::vector<double> conv2d_forward(const Conv2dShape& s, const std::vector<double>& x, const std::vector<double>& w,
                                   const std::vector<double>& bias);
struct Conv2dGrads {
  std::vector<double> dx, dw, db;
};
Conv2dGrads conv2d_backward(const Conv2dShape& s, const std::vector<double>& x, const std::vector<double>& w,
                            const std::vector<double>& dy);

}  // namespace vkdba::ref
