#pragma once
// Max pooling over K x K windows with stride S and padding (3x3, stride 2, pad 1 in ResNet).
// The forward saves each output's winning in-plane input index for the backward.
#include "host/runtime/runtime.h"

namespace vkdba::ops {

struct MaxPoolParams {
  int kernel = 3, stride = 2, pad = 1;
};
// [N,C,H,W] -> [N,C,(H+2p-k)/s+1,(W+2p-k)/s+1]
Shape maxpool_output_shape(const Shape& x, const MaxPoolParams& p = {});
// y and argmax have the output shape.
void maxpool_forward(Recorder& rec, const Tensor& x, const Tensor& y, const Tensor& argmax, const MaxPoolParams& p = {});
// dx += the output gradient routed to the saved winners.
void maxpool_backward(Recorder& rec, const Tensor& dy, const Tensor& argmax, const Tensor& dx,
                      const MaxPoolParams& p = {});

}  // namespace vkdba::ops
