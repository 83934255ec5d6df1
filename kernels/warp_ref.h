#pragma once
// Double references for kernels/warp (inverse warping and the bilinear upsample). Same
// layouts as the device ops: src [B,C,H,W], depth [B,1,H,W], pose [B,S,4,4] row-major,
// K [B,3,3]. Backward functions ACCUMULATE; empty gradient vectors are skipped.
#include <vector>

namespace vkdba::ref {

struct WarpDims {
  int B, C, H, W, S, s;
  bool zeros_padding = false;
  double z_min = 1e-3;
};

void warp_forward(const WarpDims& d, const std::vector<double>& src, const std::vector<double>& depth,
                  const std::vector<double>& pose, const std::vector<double>& K, std::vector<double>& warped,
                  std::vector<double>& mask);
void warp_backward(const WarpDims& d, const std::vector<double>& src, const std::vector<double>& depth,
                   const std::vector<double>& pose, const std::vector<double>& K, const std::vector<double>& gwarped,
                   std::vector<double>& gsrc, std::vector<double>& gdepth, std::vector<double>& gpose);

}  // namespace vkdba::ref
