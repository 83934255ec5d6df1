#pragma once
// Batch normalisation over (N, H, W) per channel of an NCHW tensor, PyTorch semantics:
// training mode normalises with the batch statistics and updates the running mean and the
// (unbiased) running variance with `momentum`; evaluation mode uses the running statistics.
#include "host/runtime/runtime.h"

namespace vkdba::ops {

struct BatchNormParams {
  bool training = true;
  float eps = 1e-5f;
  float momentum = 0.1f;
};

// x, y [N,C,H,W]; gamma, beta, running_mean, running_var [C]; save [2,C] receives the mean
// and 1/sqrt(var+eps) used, which the backward needs.
void batchnorm_forward(Recorder& rec, const Tensor& x, const Tensor& gamma, const Tensor& beta,
                       const Tensor& running_mean, const Tensor& running_var, const Tensor& y, const Tensor& save,
                       const BatchNormParams& p);

// dx += dL/dx (skipped when dx is undefined), dgamma += dL/dgamma, dbeta += dL/dbeta.
// `training` must match the forward that filled `save`.
void batchnorm_backward(Recorder& rec, const Tensor& x, const Tensor& gamma, const Tensor& save, const Tensor& dy,
                        const Tensor& dx, const Tensor& dgamma, const Tensor& dbeta, bool training);

}  // namespace vkdba::ops
