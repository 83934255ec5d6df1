#pragma once
// Fully connected layer, PyTorch layout: y = x W^T + b with x [B,I], W [O,I], b [O], y [B,O].
#include "host/runtime/runtime.h"

namespace vkdba::ops {

// bias may be undefined.
void linear_forward(Recorder& rec, const Tensor& x, const Tensor& w, const Tensor& bias, const Tensor& y);
// dx += dy W, dw += dy^T x, db += sum_b dy, for each gradient that is defined.
void linear_backward(Recorder& rec, const Tensor& x, const Tensor& w, const Tensor& dy, const Tensor& dx,
                     const Tensor& dw, const Tensor& db);

}  // namespace vkdba::ops
