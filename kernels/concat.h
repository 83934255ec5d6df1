#pragma once
// Channel concatenation and split of NCHW tensors (same N, H, W) as strided copies on the
// device: no host copies.
#include <vector>

#include "host/runtime/runtime.h"

namespace vkdba::ops {

// dst[:, dst_c0 + c] (= or +=) src[:, src_c0 + c] for c < count.
void copy_channels(Recorder& rec, const Tensor& src, int src_c0, const Tensor& dst, int dst_c0, int count,
                   bool accumulate);

// y = cat(inputs, dim 1).
void concat_forward(Recorder& rec, const std::vector<Tensor>& inputs, const Tensor& y);
// grads[i] += the channel slice of dy that inputs[i] filled (each must be given:
// its channel count places the next).
void concat_backward(Recorder& rec, const Tensor& dy, const std::vector<Tensor>& grads);

// outputs[i] = the next outputs[i].dim(1) channels of x (the inverse of concat).
void split_forward(Recorder& rec, const Tensor& x, const std::vector<Tensor>& outputs);

}  // namespace vkdba::ops
