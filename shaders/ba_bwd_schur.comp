#version 450
#extension GL_GOOGLE_include_directive : require
// Backward, per pixel, through M, b and the back-substitution to the pixel's terms:
//   dL/de' = (-g_dd + y.w) / h~,  dL/dw = (-g_dd dxi - 2 dL/dM w + y e') / h~,
//   dL/dh~ = -g_dd dd / h~ + (w^T dL/dM w - (y.w) e') / h~^2,
// then the damping (h~ = (1 + lambda) h' + eps) and the depth prior. Writes dL/dh', dL/de',
// dL/dw per pixel, adds the prior's share to dL/dd and dL/dd0, and partial sums of dL/dlambda
// and dL/dhbar.
#extension GL_KHR_shader_subgroup_arithmetic : enable
#extension GL_KHR_shader_subgroup_basic : enable
#include "common.glsl"
layout(local_size_x = 64) in;
layout(constant_id = 0) const uint S = 2;
#include "ba_push.glsl"
#include "ba_damped.glsl"
layout(std430, binding = 5) readonly buffer XI { float xi[]; };
layout(std430, binding = 6) readonly buffer YB { float yv[]; };
layout(std430, binding = 7) readonly buffer GM { float gM[]; };
layout(std430, binding = 8) readonly buffer GDD { float gdd[]; };
layout(std430, binding = 9) buffer GD { float gd[]; };
layout(std430, binding = 10) buffer GD0 { float gd0[]; };
layout(std430, binding = 11) writeonly buffer GP { float gpix[]; };
layout(std430, binding = 12) writeonly buffer PT { float part[]; };
const uint n = 6 * S, KP = 12 * S;
shared float sh[16 * 2];

void main() {
  const uint b = gl_WorkGroupID.y, g = gl_WorkGroupID.x, lid = gl_LocalInvocationID.x;
  const uint N = p.H * p.W, pxl = g * 64u + lid;
  const bool live = pxl < N;
  const uint pp = live ? pxl : 0u, o = (b * N + pp) * BA_NP, q = b * N + pp;
  const BADamped t = ba_damped(b, N, q);
  const float hbar = t.hbar, l = t.l, dd0 = t.dd0, hp = t.hp, ep = t.ep, ht = t.ht;
  float w[n];
  float dx = ep, yw = 0.0, wMw = 0.0;
  for (uint k = 0; k < n; ++k) {
    w[k] = pix[o + 2 + k];
    dx += w[k] * xi[b * n + k];
    yw += yv[b * n + k] * w[k];
  }
  const float dd = -dx / ht, g_dd = live ? gdd[q] : 0.0;
  for (uint x = 0; x < n; ++x) {
    float Mw = 0.0;
    for (uint c = 0; c < n; ++c) Mw += gM[b * n * n + x * n + c] * w[c];
    wMw += w[x] * Mw;
    if (live) gpix[o + 2 + x] = (-g_dd * xi[b * n + x] - 2.0 * Mw + yv[b * n + x] * ep) / ht;
  }
  const float gep = live ? (-g_dd + yw) / ht : 0.0;
  const float ght = live ? -g_dd * dd / ht + (wMw - yw * ep) / (ht * ht) : 0.0;
  const float ghp = (1.0 + l) * ght;
  if (live) {
    gpix[o] = ghp;
    gpix[o + 1] = gep;
    if (p.mu != 0.0) {
      gd[q] += gep * p.mu * hbar;
      gd0[q] -= gep * p.mu * hbar;
    }
  }
  const float a = subgroupAdd(ght * hp), c2 = subgroupAdd(p.mu * (ghp + gep * dd0));
  if (subgroupElect()) {
    sh[gl_SubgroupID * 2] = a;
    sh[gl_SubgroupID * 2 + 1] = c2;
  }
  barrier();
  if (lid < 2) {
    float acc = 0.0;
    for (uint r = 0; r < gl_NumSubgroups; ++r) acc += sh[r * 2 + lid];
    part[(b * p.G + g) * KP + lid] = acc;
  }
}
