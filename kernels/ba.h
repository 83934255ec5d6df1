#pragma once
// The differentiable feature-metric bundle-adjustment layer on the device (docs/ba-layer.md;
// the contract is the project's BA-layer spec). kernels/ba_ref.h is the double reference.
//
// BALevelOp runs the fixed Levenberg-Marquardt steps of one pyramid level and differentiates
// them; BALayer composes the levels coarse to fine with the depth correction carried between
// them. Both keep per step only d, T, lambda, the Cholesky factor of M, the step dxi and the
// per-pixel h, e, w (2 + 6S floats); the backward recomputes J from that state. Inputs given to forward must stay
// unchanged until backward has been recorded and run.
#include <memory>
#include <vector>

#include "host/runtime/runtime.h"
#include "kernels/ba_options.h"

namespace vkdba::ops {

// The damping MLP's initial parameters [BAMlpLayout(C).total] for a level of C feature
// channels: non-negative last weights and a positive bias, so the output ReLU starts alive. In
// double, so the reference starts from the same values unrounded (the graph stores floats).
std::vector<double> ba_mlp_init(int C, uint64_t seed);

class BALevelOp {
 public:
  BALevelOp(Device& dev, int B, int S, int C, int H, int W, const BAOptions& opts);

  // ft [B,C,H,W], fs [B,S,C,H,W], d_init [B,1,H,W], T_init [B,S,4,4], K [B,3,3] at the input
  // size, (sx, sy) = this level's size / the input size (1, 1 when K is at this level),
  // mlp [BAMlpLayout(C).total]. Outputs d_out [B,1,H,W], T_out [B,S,4,4].
  void forward(Recorder& rec, const Tensor& ft, const Tensor& fs, const Tensor& d_init, const Tensor& T_init,
               const Tensor& K, float sx, float sy, const Tensor& mlp, const Tensor& d_out, const Tensor& T_out);
  // Accumulates (+=) the gradients of the forward's inputs given those of its outputs. Its
  // temporaries come from `scratch` when given (the graph executor's per-step arena), else
  // from buffers of their own.
  void backward(Recorder& rec, const Tensor& gd_out, const Tensor& gT_out, const Tensor& g_ft, const Tensor& g_fs,
                const Tensor& g_d_init, const Tensor& g_T_init, const Tensor& g_mlp, Arena* scratch = nullptr);

  const Tensor& lambda() const { return lambda_; }  // [B, iterations]
  // Feature-metric cost sum |r|^2 over valid pairs and the valid-pair count at the start of
  // step k (k = iterations: the final state, computed by forward too). [B] each, via download.
  std::vector<float> cost(int k) const;
  std::vector<float> count(int k) const;
  // Device bytes held between forward and backward (state) and as scratch.
  uint64_t state_bytes() const;

  int B, S, C, H, W;
  BAOptions opts;

 private:
  struct Push;
  Push push(int k) const;
  void accumulate(Recorder& rec, const Tensor& d, const Tensor& T, const Tensor& pix, const Tensor& tot, int k,
                  bool final_cost);
  Device& dev_;
  uint32_t G_ = 0, K1_ = 0, K2_ = 0, n_ = 0;
  std::vector<uint32_t> spec_;
  Tensor fg_, part_, part2_, lambda_;
  // pix_[k]: step k's per-pixel h, e, w, kept for the backward (steps it does not differentiate
  // share one scratch).
  std::vector<Tensor> d_, T_, L_, dxi_, tot_, pix_;
  // Set by forward for backward.
  Tensor ft_, fs_, K_, mlp_;
  float sx_ = 1, sy_ = 1;
};

// The multi-level layer. Level l (0 = finest) has feature maps feats_t[l] [B,C_l,H_l,W_l] and
// feats_s[l] [B,S,C_l,H_l,W_l], levels given finest first; they run coarsest first.
class BALayer {
 public:
  BALayer(Device& dev, const BAOptions& opts) : dev_(dev), opts_(opts) {}
  // D [B,1,H,W], T0 [B,S,4,4], K [B,3,3] at input size H x W, mlp[l] flat. Outputs D_hat
  // [B,1,H,W] = D + up(delta after the finest level), T_hat [B,S,4,4]. The per-call
  // temporaries of both passes come from `scratch` when given (the executor's per-step arena).
  void forward(Recorder& rec, const std::vector<Tensor>& feats_t, const std::vector<Tensor>& feats_s,
               const Tensor& D, const Tensor& T0, const Tensor& K, const std::vector<Tensor>& mlp,
               const Tensor& D_hat, const Tensor& T_hat, Arena* scratch = nullptr);
  // Accumulates (+=) into g_ft[l], g_fs[l], g_D, g_T0 and g_mlp[l], all of them required.
  void backward(Recorder& rec, const Tensor& gD_hat, const Tensor& gT_hat, const std::vector<Tensor>& g_ft,
                const std::vector<Tensor>& g_fs, const Tensor& g_D, const Tensor& g_T0,
                const std::vector<Tensor>& g_mlp, Arena* scratch = nullptr);
  BALevelOp& level(int l) { return *levels_.at(l); }
  uint64_t state_bytes() const;

 private:
  Device& dev_;
  BAOptions opts_;
  std::vector<std::unique_ptr<BALevelOp>> levels_;
  std::vector<Tensor> down_, start_, out_, Tmid_;
  Tensor D_;
  int B_ = 0, S_ = 0, H_ = 0, W_ = 0;
};

}  // namespace vkdba::ops
