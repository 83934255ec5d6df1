#pragma once
// Batched SE(3) on the device. Poses are [..., 4, 4] row-major float tensors (e.g. [B,S,4,4]);
// the bottom row is written as (0,0,0,1) and never read, so its gradient stays zero and only
// the R and t entries carry gradient. 6-vectors are [..., 6]. Backward ops ACCUMULATE.
#include "host/runtime/runtime.h"

namespace vkdba::ops {

// T = exp(xi^), xi = (v, w): translation part first, then rotation (exact for small angles).
void se3_exp_forward(Recorder& rec, const Tensor& xi, const Tensor& T);
void se3_exp_backward(Recorder& rec, const Tensor& xi, const Tensor& gT, const Tensor& gxi);

// The pose network's parameterisation: p = (tx,ty,tz,rx,ry,rz); t = 0.01 (tx,ty,tz),
// R = Rx(0.01 rx) Ry(0.01 ry) Rz(0.01 rz).
void pose_vec_forward(Recorder& rec, const Tensor& p, const Tensor& T);
void pose_vec_backward(Recorder& rec, const Tensor& p, const Tensor& gT, const Tensor& gp);

// C = A B (apply B first).
void se3_compose_forward(Recorder& rec, const Tensor& A, const Tensor& B, const Tensor& C);
void se3_compose_backward(Recorder& rec, const Tensor& A, const Tensor& B, const Tensor& gC, const Tensor& gA,
                          const Tensor& gB);

// Ainv = A^-1 = (R^T, -R^T t).
void se3_inverse_forward(Recorder& rec, const Tensor& A, const Tensor& Ainv);
void se3_inverse_backward(Recorder& rec, const Tensor& A, const Tensor& gAinv, const Tensor& gA);

}  // namespace vkdba::ops
