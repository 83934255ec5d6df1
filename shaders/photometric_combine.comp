#version 450
#extension GL_GOOGLE_include_directive : require
// Combines per-source photometric maps into masked sums (forward) or per-source map gradients
// (backward, variant bwd). Maps are [S,B,H,W] flattened to [S, n]; n = B*H*W.
//   MODE 0 (sum over sources, the paper): slot s gets m_s * reproj_s and m_s, where
//     m_s = valid_s (if USE_MASK) * [reproj_s < identity_s + noise] (if AUTOMASK).
//     L = sum_s num_s / max(den_s, 1).
//   MODE 1 (per-pixel minimum, Monodepth2): candidates identity_s + noise (if AUTOMASK; first,
//     so ties keep the identity) and the valid reproj_s; slot 0 gets the minimum and 1 (0
//     when no candidate is valid). Only a winning reproj_s receives gradient.
// Forward writes per-workgroup partials [groups, 2*slots] (nums then dens), summed by
// loss_finalize; backward writes gmap_s = weight * sel_s / max(den_slot, 1) (=).
//! variant bwd -DBACKWARD=1
#extension GL_KHR_shader_subgroup_arithmetic : enable
#extension GL_KHR_shader_subgroup_basic : enable
#include "common.glsl"
layout(local_size_x = 256) in;
layout(constant_id = 0) const uint S = 2;
layout(constant_id = 1) const uint MODE = 0;
layout(constant_id = 2) const uint AUTOMASK = 0;
layout(constant_id = 3) const uint USE_MASK = 1;
layout(binding = 0) uniform samplerBuffer reproj;
layout(binding = 1) uniform samplerBuffer ident;
layout(binding = 2) uniform samplerBuffer valid;
#ifndef BACKWARD
layout(std430, binding = 3) writeonly buffer Part { float part[]; };
shared float red[8 * 64];
#else
layout(std430, binding = 3) readonly buffer Sums { float sums[]; };
layout(std430, binding = 4) writeonly buffer GM { float gmap[]; };
#endif
// Per-source planes start `stride` (maps) and `mstride` (masks) elements apart.
layout(push_constant) uniform P { uint n, stride, mstride; float noise; uint seed; float weight; } p;

// A 32-bit integer hash (PCG output permutation) to [0, 1): the same value in both passes.
float hash01(uint v) {
  uint state = v * 747796405u + 2891336453u;
  uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
  return float((word >> 22u) ^ word) * (1.0 / 4294967296.0);
}

void main() {
  const uint id = gl_WorkGroupID.x * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
  const bool in_range = id < p.n;
  const uint slots = MODE == 0 ? S : 1;
  float num[4] = float[4](0, 0, 0, 0), den[4] = float[4](0, 0, 0, 0);
  int winner = -1;  // MODE 1: the reproj source that won, or -1
  if (in_range) {
    if (MODE == 0) {
      for (uint s = 0; s < S; ++s) {
        float r = texelFetch(reproj, int(s * p.stride + id)).r;
        float m = USE_MASK != 0 ? texelFetch(valid, int(s * p.mstride + id)).r : 1.0;
        if (AUTOMASK != 0) {
          float idl = texelFetch(ident, int(s * p.stride + id)).r + p.noise * hash01((id * S + s) ^ p.seed);
          m *= r < idl ? 1.0 : 0.0;
        }
        num[s] = m * r;
        den[s] = m;
      }
    } else {
      float best = FLT_BIG;
      bool any = false;
      if (AUTOMASK != 0)
        for (uint s = 0; s < S; ++s) {
          float idl = texelFetch(ident, int(s * p.stride + id)).r + p.noise * hash01((id * S + s) ^ p.seed);
          if (idl < best) best = idl;
          any = true;
        }
      for (uint s = 0; s < S; ++s) {
        if (USE_MASK != 0 && texelFetch(valid, int(s * p.mstride + id)).r < 0.5) continue;
        float r = texelFetch(reproj, int(s * p.stride + id)).r;
        if (r < best || !any) { best = r; winner = int(s); }
        any = true;
      }
      num[0] = any ? best : 0.0;
      den[0] = any ? 1.0 : 0.0;
    }
  }
#ifndef BACKWARD
  for (uint k = 0; k < slots; ++k) {
    float a = subgroupAdd(num[k]), b = subgroupAdd(den[k]);
    if (subgroupElect()) {
      red[gl_SubgroupID * 8 + k] = a;
      red[gl_SubgroupID * 8 + 4 + k] = b;
    }
  }
  barrier();
  uint t = gl_LocalInvocationID.x;
  if (t < 2 * slots) {
    uint col = t < slots ? t : 4 + (t - slots);
    float acc = 0.0;
    for (uint sg = 0; sg < gl_NumSubgroups; ++sg) acc += red[sg * 8 + col];
    part[gl_WorkGroupID.x * 2 * slots + t] = acc;
  }
#else
  if (!in_range) return;
  for (uint s = 0; s < S; ++s) {
    float g = 0.0;
    if (MODE == 0) g = den[s] * p.weight / max(sums[S + s], 1.0);
    else if (winner == int(s)) g = p.weight / max(sums[1], 1.0);
    gmap[s * p.stride + id] = g;
  }
#endif
}
