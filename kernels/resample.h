#pragma once
// Resizing NCHW tensors to an explicit output size (PyTorch semantics), forward and backward:
// nearest (source floor(o*I/O); 2x gives out = 2H, 2W even for odd sizes), bilinear with
// align_corners=False, and area (adaptive average) downsampling.
#include "host/runtime/runtime.h"

namespace vkdba::ops {

enum class Resample { Nearest, Bilinear, Area };

// x [N,C,H,W] -> y [N,C,OH,OW]; the output size is y's shape. Area needs OH <= H, OW <= W.
void resample_forward(Recorder& rec, Resample mode, const Tensor& x, const Tensor& y);
// dx += the backward of resample_forward(x -> y) for y's gradient dy.
void resample_backward(Recorder& rec, Resample mode, const Tensor& dy, const Tensor& dx);

}  // namespace vkdba::ops
