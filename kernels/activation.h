#pragma once
// Pointwise activations: ReLU, ELU (alpha 1), sigmoid. The backward uses the forward's output.
#include "host/runtime/runtime.h"

namespace vkdba::ops {

enum class Activation : uint32_t { ReLU = 0, ELU = 1, Sigmoid = 2 };

// y = f(x); y may be x (in place).
void activation_forward(Recorder& rec, Activation a, const Tensor& x, const Tensor& y);
// dx += dy * f'(x), computed from y = f(x).
void activation_backward(Recorder& rec, Activation a, const Tensor& y, const Tensor& dy, const Tensor& dx);

}  // namespace vkdba::ops
