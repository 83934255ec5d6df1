#pragma once
// Inverse warping for view synthesis, and the bilinear upsampling that brings a coarse depth
// to the input resolution first (as Monodepth2 does). Backward ops ACCUMULATE.
//
// Conventions (see the BA-layer spec): pixel (row i, column j) has its centre at (x=j, y=i);
// K = [[fx,0,cx],[0,fy,cy],[0,0,1]] at the warped resolution; the pose maps target-camera
// points to the source camera, X_s = R X_t + t; bilinear taps x0 = min(floor(x), W-2) inside
// the image. valid = Z > z_min and 0 <= u <= W-1, 0 <= v <= H-1.
#include "host/runtime/runtime.h"

namespace vkdba::ops {

enum class Padding { Border, Zeros };

struct WarpParams {
  Padding padding = Padding::Border;
  float z_min = 1e-3f;  // in the depth's (normalised) units
};

// src [B,C,H,W], depth [B,1,H,W], pose [B,S,4,4] (source index s) or [B,4,4] (s = 0),
// K [B,3,3] -> warped [B,C,H,W], mask [B,1,H,W] (1 valid, 0 not).
void warp_forward(Recorder& rec, const Tensor& src, const Tensor& depth, const Tensor& pose, int s, const Tensor& K,
                  const Tensor& warped, const Tensor& mask, const WarpParams& params = {});

// Given gwarped, accumulates into whichever of gsrc [B,C,H,W], gdepth [B,1,H,W] and gpose
// (pose's shape; only the R and t entries of entry s) are defined. The source-image gradient
// is a scatter (compare-and-swap float adds); the pose gradient a deterministic two-pass sum.
// `arena` (optional) supplies the temporaries.
void warp_backward(Recorder& rec, const Tensor& src, const Tensor& depth, const Tensor& pose, int s, const Tensor& K,
                   const Tensor& gwarped, const Tensor& gsrc, const Tensor& gdepth, const Tensor& gpose,
                   const WarpParams& params = {}, Arena* arena = nullptr);

// The sizes both warping ops read, after checking src [B,C,H,W] (at least 2x2), depth
// [B,1,H,W], pose [B,S,4,4] or [B,4,4] with 0 <= s < S, and K [B,3,3]; errors name `op`.
struct WarpGeometry {
  int64_t B, C, H, W, S;
};
WarpGeometry warp_geometry(const char* op, const Tensor& src, const Tensor& depth, const Tensor& pose, int s,
                           const Tensor& K);

}  // namespace vkdba::ops
