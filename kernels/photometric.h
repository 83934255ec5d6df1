#pragma once
// The photometric (appearance) loss of self-supervised depth: per-pixel L1 + SSIM maps and the
// loss over source views (sum or per-pixel minimum, validity mask, auto-masking), reduced on
// the device to a scalar. Composable: warp -> photometric_map -> photometric_loss.
// Backward ops ACCUMULATE into gradients.
#include <vector>

#include "host/runtime/runtime.h"

namespace vkdba::ops {

// map [B,1,H,W] = alpha * mean_c clamp((1 - SSIM_c(pred, target))/2, 0, 1)
//               + (1 - alpha) * mean_c |pred_c - target_c|
// SSIM: 3x3 averages with reflection padding, C1 = 0.01^2, C2 = 0.03^2 (Monodepth2's).
void photometric_map_forward(Recorder& rec, const Tensor& pred, const Tensor& target, const Tensor& map,
                             float alpha = 0.85f);
// gpred += dL/dpred given gmap = dL/dmap. (The target gets no gradient: it is data.)
void photometric_map_backward(Recorder& rec, const Tensor& pred, const Tensor& target, const Tensor& gmap,
                              const Tensor& gpred, float alpha = 0.85f, Arena* arena = nullptr);

enum class SourceReduce {
  Sum,  // the paper: sum over sources of each source's masked mean
  Min,  // Monodepth2: the per-pixel minimum over sources, then the mean
};

struct PhotometricLossOptions {
  float alpha = 0.85f;
  SourceReduce reduce = SourceReduce::Sum;
  bool use_valid_mask = true;  // drop pixels whose warp left the image or the camera
  // Identity reprojection loss of the unwarped sources, compared per pixel: with Sum a source
  // counts only where it beats its own identity loss; with Min the identities join the minimum.
  bool automask = false;
  float identity_noise = 0.0f;  // uniform [0, noise) added to identity losses (Monodepth2: ~1e-5)
  uint32_t noise_seed = 0;
  float weight = 1.0f;       // the term's weight in the total loss (e.g. 1/scales)
  bool accumulate = false;   // out += weight*L instead of out = weight*L (summing scales)
};

// What forward keeps for backward (allocated by forward when undefined or of another shape).
struct PhotometricLossState {
  Tensor reproj;    // [S, stride] per-source photometric maps (planes of B*H*W, 256-byte aligned)
  Tensor identity;  // [S, stride] identity maps (automask only)
  std::vector<Tensor> masks;  // the caller's validity masks (use_valid_mask only; views, not copies)
  Tensor sums;      // [8]: per-slot numerators then denominators
  Tensor partials;  // per-workgroup partial sums
};

// target [B,3,H,W]; warped: S tensors [B,3,H,W] (S <= 4); masks: S tensors [B,1,H,W] (used
// with use_valid_mask; the state keeps views of them, so they must live unchanged until backward);
// sources: the S unwarped source images (used with automask). Over the device's binding limit
// every pass works in parts (of the batch, or of the pixels for the combine), with the same sums.
// out: a [>=1] device tensor; out[0] gets weight * L.
void photometric_loss_forward(Recorder& rec, const Tensor& target, const std::vector<Tensor>& warped,
                              const std::vector<Tensor>& masks, const std::vector<Tensor>& sources,
                              const PhotometricLossOptions& opts, const Tensor& out, PhotometricLossState& state);
// Assumes dTotal/dout = 1 (the weight is applied here too); gwarped[s] += dL/dwarped[s].
void photometric_loss_backward(Recorder& rec, const Tensor& target, const std::vector<Tensor>& warped,
                               const PhotometricLossOptions& opts, const PhotometricLossState& state,
                               const std::vector<Tensor>& gwarped, Arena* arena = nullptr);

// For producers that write the per-source maps themselves (kernels/warp_photometric, which
// fuses the warp into the map): the planes of state.reproj are photometric_plane_stride(n)
// elements apart (n = B*H*W). photometric_reproj_maps sizes state.reproj for S maps;
// photometric_loss_from_maps is photometric_loss_forward after its map passes (identity maps,
// masks, combine, finalize); photometric_loss_map_gradients is photometric_loss_backward
// before its map backward: gmap [S, stride] = dL/dreproj_s (overwritten).
int64_t photometric_plane_stride(int64_t n);
const Tensor& photometric_reproj_maps(Recorder& rec, PhotometricLossState& state, int64_t S, int64_t n);
void photometric_loss_from_maps(Recorder& rec, const Tensor& target, int64_t S, const std::vector<Tensor>& masks,
                                const std::vector<Tensor>& sources, const PhotometricLossOptions& opts,
                                const Tensor& out, PhotometricLossState& state);
void photometric_loss_map_gradients(Recorder& rec, const Tensor& target, int64_t S, const PhotometricLossOptions& opts,
                                    const PhotometricLossState& state, const Tensor& gmap);

// Internal, shared with kernels/smoothness: sums partials [groups, cols] and writes
// out[0] (=/+=) weight * sum_k num_k / max(den_k, 1) (dens from the data or fixed_den).
void loss_finalize(Recorder& rec, const Tensor& partials, int64_t groups, int cols, int slots,
                   const std::vector<float>& fixed_den, float weight, bool accumulate, const Tensor& sums,
                   const Tensor& out);

}  // namespace vkdba::ops
