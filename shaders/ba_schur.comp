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
#include "ba_damped.glsl"
layout(std430, binding = 5) writeonly buffer PT { float part[]; };
const uint n = 6 * S, K2 = n * (n + 1) / 2 + n;
shared float sh[16 * K2];

void main() {
  const uint b = gl_WorkGroupID.y, g = gl_WorkGroupID.x, lid = gl_LocalInvocationID.x;
  const uint N = p.H * p.W, pxl = g * 64u + lid;
  const bool live = pxl < N;
  const uint pp = live ? pxl : 0u, o = (b * N + pp) * BA_NP;
  const BADamped t = ba_damped(b, N, b * N + pp);
  const float ep = t.ep;
  const float inv = live ? 1.0 / t.ht : 0.0;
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
