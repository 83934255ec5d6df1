#pragma once
// The shared-memory tiled implicit-GEMM convolution (shaders/conv2d_tiled.comp): the variant
// conv2d_forward / conv2d_backward take on GPUs. Internal to kernels/conv2d*.cpp.
#include "kernels/conv2d.h"

namespace vkdba::ops::detail {

// Whether the tiled variant runs on this device: the device's choice (DeviceInfo::gpu_kernels,
// or conv2d_force_tiled) and its limits (shared memory, workgroup size).
bool conv2d_tiled_chosen(const Device& dev);

// As conv2d_forward / conv2d_backward, for shapes already checked; `forced_splits` > 0 splits
// every GEMM's reduction into that many parts (0: by the grid size).
void conv2d_tiled_forward(Recorder& rec, const Tensor& x, const Tensor& w, const Tensor& bias, const Tensor& y,
                          const Conv2dParams& p, int forced_splits);
void conv2d_tiled_backward(Recorder& rec, const Tensor& x, const Tensor& w, const Tensor& dy, const Tensor& dx,
                           const Tensor& dw, const Tensor& db, const Conv2dParams& p, Arena* arena, int forced_splits);

}  // namespace vkdba::ops::detail
