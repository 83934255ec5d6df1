#pragma once
// Double-precision CPU reference of the feature-metric BA layer: every piece (residuals and
// Jacobians, normal equations, Schur complement, Cholesky solve, step bound, SE(3) update,
// damping MLP, level resampling) and the unrolled iterations, forward and hand-written backward.
// It is organised like the Vulkan kernels (kernels/ba.cpp), formula for formula, so a mismatch
// points at one piece. Layouts: NCHW, batch-major, flat std::vector<double>.
#include <cstdint>
#include <vector>

#include "kernels/ba_options.h"

namespace vkdba::ref {

using Vec = std::vector<double>;

// K [9] at input size W x H -> K at level size Wl x Hl (pixel-centre convention).
void ba_level_intrinsics(const double* K, int W, int H, int Wl, int Hl, double* Kl);

// Damping MLP on one C-vector m: lambda = relu(FC3(relu(FC2(relu(FC1 m))))) + lambda_min.
double ba_mlp_forward(const Vec& params, int C, const double* m, double lambda_min);
// Accumulates dL/dparams and writes dL/dm (C) given dL/dlambda.
void ba_mlp_backward(const Vec& params, int C, const double* m, double g_lambda, Vec& g_params, double* g_m);

// One pyramid level of one problem.
struct BALevel {
  int B = 0, S = 0, C = 0, H = 0, W = 0;
  Vec ft;  // [B, C, H, W]
  Vec fs;  // [B, S, C, H, W]
  Vec K;   // [B, 9] intrinsics at this level
};

// What the forward keeps per step (the state the backward recomputes from) plus diagnostics.
struct BAStep {
  Vec d;       // [B, H*W] depth at the start of the step
  Vec T;       // [B, S, 16] poses at the start of the step
  Vec lambda;  // [B]
  Vec dxi;     // [B, 6S]
  Vec cost;    // [B] sum over valid pairs of |r|^2 at the start of the step
  Vec count;   // [B] valid (s, p) pairs
};
struct BALevelTrace {
  Vec d0;  // [B, H*W] the level's start depth (the prior's anchor)
  std::vector<BAStep> steps;
  Vec d_final, T_final, cost_final;
};

// Runs opts.iterations steps from (d_init, T_init). Outputs d_out [B,H*W], T_out [B,S,16].
void ba_level_forward(const BALevel& lv, const Vec& mlp, const Vec& d_init, const Vec& T_init, const BAOptions& opts,
                      Vec& d_out, Vec& T_out, BALevelTrace* trace = nullptr);

// Gradients, accumulated (+=) into vectors of the inputs' sizes (resized from empty).
struct BALevelGrads {
  Vec ft, fs, d, T, mlp;
};
void ba_level_backward(const BALevel& lv, const Vec& mlp, const BALevelTrace& trace, const BAOptions& opts,
                       const Vec& gd_out, const Vec& gT_out, BALevelGrads& g);

// The multi-level layer. levels[0] is the finest (level 1); levels run coarse to fine.
struct BAProblem {
  int B = 0, S = 0, H = 0, W = 0;  // input size
  Vec K;                            // [B, 9] at input size
  Vec D;                            // [B, H*W]
  Vec T0;                           // [B, S, 16]
  std::vector<Vec> ft, fs;          // per level, [B,C,Hl,Wl] / [B,S,C,Hl,Wl]
  std::vector<int> C, Hl, Wl;       // per level
  std::vector<Vec> mlp;             // per level
};
struct BATrace {
  std::vector<BALevel> lv;
  std::vector<BALevelTrace> tr;
  std::vector<Vec> down;  // down_l(D) per level
};
void ba_forward(const BAProblem& p, const BAOptions& opts, Vec& D_hat, Vec& T_hat, BATrace* trace = nullptr);
struct BAGrads {
  std::vector<Vec> ft, fs, mlp;
  Vec D, T0;
};
void ba_backward(const BAProblem& p, const BATrace& trace, const BAOptions& opts, const Vec& gD_hat, const Vec& gT_hat,
                 BAGrads& g);

}  // namespace vkdba::ref
