#pragma once
// Inverse warping fused with the L1+SSIM photometric map (shaders/warp_photometric.comp): the
// warped image is never written. Equal to warp_forward followed by photometric_map_forward
// (and, backward, photometric_map_backward followed by warp_backward) up to float rounding.
// Backward ops ACCUMULATE into gradients.
#include <vector>

#include "kernels/photometric.h"
#include "kernels/warp.h"

namespace vkdba::ops {

struct WarpPhotometricParams {
  WarpParams warp;
  float alpha = 0.85f;
  // Target pixels per forward invocation along a row (the 3 x (run+2) neighbourhood is warped
  // in registers); 0 chooses by device.
  int run = 0;
};

// src [B,C,H,W] (C <= 4), depth [B,1,H,W], pose [B,S,4,4] or [B,4,4], K [B,3,3], target
// [B,C,H,W] -> map [B,1,H,W] (photometric_map_forward of the warped source), mask [B,1,H,W]
// (warp_forward's). coef: undefined (forward only) or [3, B*C*H*W]: what backward needs. Over
// the device's binding limit both directions work in parts of the batch, and coef then holds
// one [3, n*C*H*W] block per part of n images.
void warp_photometric_forward(Recorder& rec, const Tensor& src, const Tensor& depth, const Tensor& pose, int s,
                              const Tensor& K, const Tensor& target, const Tensor& map, const Tensor& mask,
                              const Tensor& coef, const WarpPhotometricParams& params = {});

// gmap = dL/dmap [B,1,H,W] and forward's coef -> accumulates into whichever of gsrc [B,C,H,W],
// gdepth [B,1,H,W], gpose (pose's shape) are defined.
void warp_photometric_backward(Recorder& rec, const Tensor& src, const Tensor& depth, const Tensor& pose, int s,
                               const Tensor& K, const Tensor& target, const Tensor& gmap, const Tensor& coef,
                               const Tensor& gsrc, const Tensor& gdepth, const Tensor& gpose,
                               const WarpPhotometricParams& params = {}, Arena* arena = nullptr);

// The photometric loss over S source views (photometric_loss_forward's options and result)
// with each source's warp fused into its map: source j is warped with pose entry j.
struct WarpPhotometricLossState {
  PhotometricLossState loss;
  Tensor masks;  // [S, stride] validity masks
  Tensor coef;   // [S, coef stride] forward's SSIM coefficients, for backward
};

void warp_photometric_loss_forward(Recorder& rec, const Tensor& target, const std::vector<Tensor>& sources,
                                   const Tensor& depth, const Tensor& pose, const Tensor& K,
                                   const WarpPhotometricParams& params, const PhotometricLossOptions& opts,
                                   const Tensor& out, WarpPhotometricLossState& state);
// Assumes dTotal/dout = 1. gsrc: empty (no source gradient) or S tensors.
void warp_photometric_loss_backward(Recorder& rec, const Tensor& target, const std::vector<Tensor>& sources,
                                    const Tensor& depth, const Tensor& pose, const Tensor& K,
                                    const WarpPhotometricParams& params, const PhotometricLossOptions& opts,
                                    const WarpPhotometricLossState& state, const std::vector<Tensor>& gsrc,
                                    const Tensor& gdepth, const Tensor& gpose, Arena* arena = nullptr);

}  // namespace vkdba::ops
