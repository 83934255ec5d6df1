// The damped, prior-adjusted depth terms of one pixel, which the Schur complement, the
// back-substitution and their backward passes all use (ba_schur, ba_update, ba_bwd_step,
// ba_bwd_schur; kernels/ba_ref.cpp is the same in double). With hbar = mean h over the level:
//   h' = h + mu hbar,  e' = e + mu hbar (d - d0)   (the depth prior, weight mu, towards d0)
//   h~ = (1 + lambda) h' + eps                     (the LM damping)
// Declares the five inputs these passes share (bindings 0-4); include after ba_push.glsl.
#ifndef VKDBA_BA_DAMPED_GLSL
#define VKDBA_BA_DAMPED_GLSL
layout(std430, binding = 0) readonly buffer PX { float pix[]; };   // per pixel h, e, w[6S]
layout(std430, binding = 1) readonly buffer DB { float dep[]; };   // d, this step's depth
layout(std430, binding = 2) readonly buffer D0 { float dep0[]; };  // d0, the level's start
layout(std430, binding = 3) readonly buffer TT { float tot[]; };   // per-batch totals (BA_K1)
layout(std430, binding = 4) readonly buffer LA { float lam[]; };   // lambda [B, iters]

struct BADamped {
  float hbar, l;   // mean h over the level, this step's lambda
  float d, dd0;    // the depth and its deviation d - d0
  float hp, ep;    // h', e'
  float ht;        // h~
};

// Pixel q = b * N + pp (pixel-term offset o = q * BA_NP) of batch element b.
BADamped ba_damped(uint b, uint N, uint q) {
  BADamped t;
  const uint o = q * BA_NP;
  t.hbar = tot[b * BA_K1 + BA_SUMH] / float(N);
  t.l = lam[b * p.iters + p.k];
  t.d = dep[q];
  t.dd0 = t.d - dep0[q];
  t.hp = pix[o] + p.mu * t.hbar;
  t.ep = pix[o + 1] + p.mu * t.hbar * t.dd0;
  t.ht = (1.0 + t.l) * t.hp + p.eps;
  return t;
}
#endif
