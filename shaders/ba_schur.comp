#version 450
#extension GL_GOOGLE_include_directive : require
// Per pixel: the depth prior and damping (h' = h + mu hbar, e' = e + mu hbar (d - d0),
// h~ = (1 + lambda) h' + eps), then this pixel's share of the Schur complement,
// sum_p w w^T / h~ (upper triangle of 6S x 6S) and sum_p w e' / h~, as workgroup partials.
#extension GL_KHR_shader_subgroup_arithmetic : enable
#extension GL_KHR_shader_subgroup_basic : enable
#include "common.glsl"
layout(local_size_x = 64) in;
layout(constant_id = 0) const uint S = 2;
#include "ba_push.glsl"
layout(std430, binding = 0) readonly buffer PX { float pix[]; };
layout(std430, binding = 1) readonly buffer DB { float dep[]; };
layout(std430, binding = 2) readonly buffer D0 { float dep0[]; };
layout(std430, binding = 3) readonly buffer TT { float tot[]; };
layout(std430, binding = 4) readonly buffer LA { float lam[]; };
layout(std430, binding = 5) writeonly buffer PT { float part[]; };
const uint n = 6 * S, K2 = n * (n + 1) / 2 + n;
shared float sh[16 * K2];

void main() {
  const uint b = gl_WorkGroupID.y, g = gl_WorkGroupID.x, lid = gl_LocalInvocationID.x;
  const uint N = p.H * p.W, pxl = g * 64u + lid;
  const bool live = pxl < N;
  const uint pp = live ? pxl : 0u, o = (b * N + pp) * BA_NP;
  const float hbar = tot[b * BA_K1 + BA_SUMH] / float(N), l = lam[b * p.iters + p.k];
  const float hp = pix[o] + p.mu * hbar;
  const float ep = pix[o + 1] + p.mu * hbar * (dep[b * N + pp] - dep0[b * N + pp]);
  const float inv = live ? 1.0 / ((1.0 + l) * hp + p.eps) : 0.0;
  float w[n];
  for (uint k = 0; k < n; ++k) w[k] = pix[o + 2 + k];
  const uint row = gl_SubgroupID * K2;
  uint kk = 0;
  for (uint x = 0; x < n; ++x) {
    for (uint y = x; y < n; ++y) {
      const float v = subgroupAdd(w[x] * w[y] * inv);
      if (subgroupElect()) sh[row + kk] = v;
      ++kk;
    }
  }
  for (uint x = 0; x < n; ++x) {
    const float v = subgroupAdd(w[x] * ep * inv);
    if (subgroupElect()) sh[row + kk + x] = v;
  }
  barrier();
  for (uint k = lid; k < K2; k += 64u) {
    float acc = 0.0;
    for (uint q = 0; q < gl_NumSubgroups; ++q) acc += sh[q * K2 + k];
    part[(b * p.G + g) * K2 + k] = acc;
  }
}
