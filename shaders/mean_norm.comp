#version 450
#extension GL_GOOGLE_include_directive : require
// Per-image mean normalisation of a depth map (the BA layer's "D divided by its per-image mean"):
// one workgroup per image b of n values: m_b = mean(x_b) + 1e-7, y = x / m_b, saved m_b.
// Backward (variant bwd): gx += (gy - mean(gy * y)) / m_b.
//! variant bwd -DBACKWARD=1
#extension GL_KHR_shader_subgroup_arithmetic : enable
#extension GL_KHR_shader_subgroup_basic : enable
#include "common.glsl"
layout(local_size_x = 256) in;
layout(binding = 0) uniform samplerBuffer X;  // forward: x; backward: y
#ifndef BACKWARD
layout(std430, binding = 1) writeonly buffer Y { float y[]; };
layout(std430, binding = 2) writeonly buffer M { float mean[]; };
#else
layout(binding = 1) uniform samplerBuffer GY;
layout(binding = 2) uniform samplerBuffer M;
layout(std430, binding = 3) buffer GX { float gx[]; };
#endif
layout(push_constant) uniform P { uint n; } p;
shared float part[256];
shared float total;

float block_sum(float v) {
  v = subgroupAdd(v);
  if (subgroupElect()) part[gl_SubgroupID] = v;
  barrier();
  if (gl_LocalInvocationID.x == 0) {
    float s = 0.0;
    for (uint k = 0; k < gl_NumSubgroups; ++k) s += part[k];
    total = s;
  }
  barrier();
  return total;
}

void main() {
  const uint b = gl_WorkGroupID.x, base = b * p.n, t = gl_LocalInvocationID.x;
  float acc = 0.0;
#ifndef BACKWARD
  for (uint i = t; i < p.n; i += 256) acc += texelFetch(X, int(base + i)).x;
  // + 1e-7 (Monodepth2's norm_disp): a saturated all-zero disparity gives 0, not NaN; the
  // saved mean includes it, so the backward's formula is unchanged.
  const float m = block_sum(acc) / float(p.n) + 1e-7;
  const float inv = 1.0 / m;
  for (uint i = t; i < p.n; i += 256) y[base + i] = texelFetch(X, int(base + i)).x * inv;
  if (t == 0) mean[b] = m;
#else
  for (uint i = t; i < p.n; i += 256) acc += texelFetch(GY, int(base + i)).x * texelFetch(X, int(base + i)).x;
  const float s = block_sum(acc) / float(p.n);
  const float inv = 1.0 / texelFetch(M, int(b)).x;
  for (uint i = t; i < p.n; i += 256) gx[base + i] += (texelFetch(GY, int(base + i)).x - s) * inv;
#endif
}
