#pragma once
// The depth maps' pointwise ops (shaders/disp_to_depth.comp, shaders/mean_norm.comp): Monodepth2's
// sigmoid disparity to depth, the reciprocal (depth <-> disparity), and the per-image mean
// normalisation the BA layer applies to the CNN's depth before BA and view synthesis
// (docs/ba-layer.md). kernels/depth_map_ref.h is the double reference. Backward ops ACCUMULATE.
#include "host/runtime/runtime.h"

namespace vkdba::ops {

// depth = 1 / (1/max_depth + (1/min_depth - 1/max_depth) * disp); any shape.
void disp_to_depth_forward(Recorder& rec, const Tensor& disp, const Tensor& depth, float min_depth, float max_depth);
// gdisp += gdepth * d depth / d disp, from the forward's depth.
void disp_to_depth_backward(Recorder& rec, const Tensor& depth, const Tensor& gdepth, const Tensor& gdisp,
                            float min_depth, float max_depth);

// y = 1 / x (depth <-> disparity); gx += -gy y^2.
void reciprocal_forward(Recorder& rec, const Tensor& x, const Tensor& y);
void reciprocal_backward(Recorder& rec, const Tensor& y, const Tensor& gy, const Tensor& gx);

// x [B,...] -> y = x / mean(x[b]) per leading index b; mean [B] is saved for the backward.
void mean_norm_forward(Recorder& rec, const Tensor& x, const Tensor& y, const Tensor& mean);
// gx += (gy - mean(gy * y)) / mean, per image.
void mean_norm_backward(Recorder& rec, const Tensor& y, const Tensor& mean, const Tensor& gy, const Tensor& gx);

}  // namespace vkdba::ops
