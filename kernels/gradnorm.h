#pragma once
// Global gradient norm over a flat gradient arena, on the device: for logging and for clipping
// by a device-side scale (adam_step's grad_scale), with no host readback inside a step.
#include "host/runtime/runtime.h"

namespace vkdba::ops {

// result (>= 4 elements) = {clip scale, norm, sum of squares, 0}; the clip scale is
// min(1, max_norm / (norm + 1e-6)), or 1 when max_norm <= 0. Scratch: gradnorm_scratch_elems.
void grad_norm(Recorder& rec, const Tensor& grads, const Tensor& result, float max_norm = 0.0f, Tensor scratch = {});
int64_t gradnorm_scratch_elems(int64_t n);

}  // namespace vkdba::ops
