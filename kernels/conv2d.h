#pragma once
// 2-D convolution (NCHW, fp32) with zero or reflection padding, strides 1 and 2, any odd or even
// image size, kernels up to 7x7. Forward and backward are implicit GEMMs with register tiles;
// the backward accumulates into the gradient tensors.
#include "host/runtime/runtime.h"

namespace vkdba::ops {

struct Conv2dParams {
  int stride = 1;
  int pad = -1;          // -1: kernel/2 ("same" for odd kernels at stride 1)
  bool reflect = false;  // reflection padding (needs pad < H and pad < W)
};

// y shape for x [N,C,H,W] and w [K,C,KH,KW]: [N, K, (H+2p-KH)/s+1, (W+2p-KW)/s+1].
Shape conv2d_output_shape(const Shape& x, const Shape& w, const Conv2dParams& p);

// y = conv(x, w) + bias; bias may be an undefined Tensor (no bias).
void conv2d_forward(Recorder& rec, const Tensor& x, const Tensor& w, const Tensor& bias, const Tensor& y,
                    const Conv2dParams& p);

// dx += dL/dx, dw += dL/dw, db += dL/db for any of them that is defined. Temporaries (split-K
// partials, the reflection-padded input gradient) come from `arena` when given.
void conv2d_backward(Recorder& rec, const Tensor& x, const Tensor& w, const Tensor& dy, const Tensor& dx,
                     const Tensor& dw, const Tensor& db, const Conv2dParams& p, Arena* arena = nullptr);

// Tests: force every forward and zero-padded stride-1 input-gradient GEMM to split its
// reduction into `splits` parts (0: the per-device heuristic, which splits only on GPUs).
void conv2d_force_split_k(int splits);

// Tests: take the small-image paths wherever they apply, not only where the heuristics pick
// them: the forward reading the weight in place (input channels a multiple of 4) and the
// whole-plane weight gradient (output planes of up to 192 pixels, a multiple of 4).
void conv2d_force_small_paths(bool on);

// Tests and benchmarks: the shared-memory tiled implicit GEMM (the GPU variant,
// shaders/conv2d_tiled.comp) for every convolution (1), never (0), or as the device chooses
// (-1: DeviceInfo::gpu_kernels, which $VKDBA_KERNELS=gpu|cpu overrides); 2: always, with the
// largest tiles (128 x 128) whatever the shape. Forward and backward.
void conv2d_force_tiled(int on);

}  // namespace vkdba::ops
