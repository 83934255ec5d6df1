#pragma once
// Adaptive average pooling to a given output size (PyTorch semantics): output cell o averages
// inputs [floor(o*I/O), ceil((o+1)*I/O)). Integer factors give the exact area average (the
// "area" downsampling by 2^k); a 1x1 output is global average pooling.
#include "host/runtime/runtime.h"

namespace vkdba::ops {

// x [N,C,H,W] -> y [N,C,OH,OW] (the output size is y's shape).
void avgpool_forward(Recorder& rec, const Tensor& x, const Tensor& y);
// dx += the backward of avgpool_forward(x -> y) for y's gradient dy.
void avgpool_backward(Recorder& rec, const Tensor& dy, const Tensor& dx);

// Global average pooling: y [N,C,1,1] (or [N,C]).
void global_avgpool_forward(Recorder& rec, const Tensor& x, const Tensor& y);
void global_avgpool_backward(Recorder& rec, const Tensor& dy, const Tensor& dx);

}  // namespace vkdba::ops
