#version 450
#extension GL_GOOGLE_include_directive : require
// Per pixel: back-substitution dd = -(e' + w . dxi) / h~, the step bound
// dd <- tau d tanh(dd / (tau d)) (flags & 1; 0 where d = 0) and the update d <- d + dd.
#include "common.glsl"
layout(local_size_x = 64) in;
layout(constant_id = 0) const uint S = 2;
#include "ba_push.glsl"
layout(std430, binding = 0) readonly buffer PX { float pix[]; };
layout(std430, binding = 1) readonly buffer DB { float dep[]; };
layout(std430, binding = 2) readonly buffer D0 { float dep0[]; };
layout(std430, binding = 3) readonly buffer TT { float tot[]; };
layout(std430, binding = 4) readonly buffer LA { float lam[]; };
layout(std430, binding = 5) readonly buffer XI { float xi[]; };
layout(std430, binding = 6) writeonly buffer DO { float dout[]; };

void main() {
  const uint b = gl_WorkGroupID.y, pp = gl_WorkGroupID.x * 64u + gl_LocalInvocationID.x;
  const uint N = p.H * p.W, n = 6 * S;
  if (pp >= N) return;
  const uint o = (b * N + pp) * BA_NP;
  const float hbar = tot[b * BA_K1 + BA_SUMH] / float(N), l = lam[b * p.iters + p.k];
  const float d = dep[b * N + pp];
  const float hp = pix[o] + p.mu * hbar, ep = pix[o + 1] + p.mu * hbar * (d - dep0[b * N + pp]);
  float v = ep;
  for (uint k = 0; k < n; ++k) v += pix[o + 2 + k] * xi[b * n + k];
  float dd = -v / ((1.0 + l) * hp + p.eps);
  if ((p.flags & 1u) != 0u) {
    const float sc = p.tau * d;
    dd = d == 0.0 ? 0.0 : sc * tanh(clamp(dd / sc, -15.0, 15.0));  // clamped: tanh of a huge argument may be NaN
  }
  dout[b * N + pp] = d + dd;
}
