#pragma once
// Adam over flat arenas: every parameter of a network lives in one tensor, its gradients and
// both moments in parallel tensors of the same size, so one dispatch updates all of them.
#include "host/runtime/runtime.h"

namespace vkdba::ops {

struct AdamParams {
  // Double, as PyTorch holds them: 1 - beta is rounded to float only once.
  double lr = 1e-4, beta1 = 0.9, beta2 = 0.999, eps = 1e-8;
  double weight_decay = 0.0;
  bool decoupled = false;  // false: L2 added to the gradient (torch.optim.Adam); true: AdamW
};

// One step; `step` counts from 1 (for the bias corrections). `grad_scale`, if defined, is a
// device tensor whose element 0 multiplies every gradient (the clipping factor from
// grad_norm), so clipping needs no host readback.
void adam_step(Recorder& rec, const Tensor& params, const Tensor& grads, const Tensor& m, const Tensor& v,
               int64_t step, const AdamParams& p, const Tensor& grad_scale = {});

// Zeroes a gradient arena (one fill).
void zero_grad(Recorder& rec, const Tensor& grads);

}  // namespace vkdba::ops
