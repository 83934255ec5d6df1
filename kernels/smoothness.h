#pragma once
// Edge-aware smoothness of mean-normalised inverse depth (Monodepth2's get_smooth_loss):
//   n = disp / (mean(disp) + 1e-7) per image;
//   L = mean |dn/dx| exp(-mean_c |dI/dx|) + mean |dn/dy| exp(-mean_c |dI/dy|)
// (forward differences), scaled by a per-scale weight. Reduced on the device.
// order 2: second differences, |n(q-1) - 2n(q) + n(q+1)| exp(-mean_c |I(q+1) - I(q-1)| / 2) per
// direction, means over the interior (zero for a disparity linear in x or y, e.g. a ground plane).
#include "host/runtime/runtime.h"

namespace vkdba::ops {

// The weight at scale i (resolution 1/2^i): base / 2^i. The paper's base is 0.1; Monodepth2's 1e-3.
inline float smoothness_weight(int scale, float base = 0.1f) { return base / float(1 << scale); }

struct SmoothnessState {
  Tensor msum;     // [B, G1] partial sums of disp (the per-image mean)
  Tensor partials; // [B*G2, 2] partial sums of the x and y terms
  Tensor sums;     // [4]
};

// disp [B,1,h,w] with h, w >= order + 1; img [B,C,h,w] (the colour image at the same scale).
// out[0] = weight * L (or += with accumulate).
void smoothness_forward(Recorder& rec, const Tensor& disp, const Tensor& img, float weight, const Tensor& out,
                        bool accumulate, SmoothnessState& state, int order = 1);
// gdisp += dL/ddisp (dTotal/dout = 1; the weight is applied here too).
void smoothness_backward(Recorder& rec, const Tensor& disp, const Tensor& img, float weight,
                         const SmoothnessState& state, const Tensor& gdisp, Arena* arena = nullptr, int order = 1);

}  // namespace vkdba::ops
