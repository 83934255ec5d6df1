#version 450
#extension GL_GOOGLE_include_directive : require
// Combines per-source photometric maps into masked sums (forward) or per-source map gradients
// (backward, variant bwd). Each source's map, identity map and mask is its own binding (n
// pixels of [B,H,W] each), so that a range of pixels too large for one binding can be
// combined in parts: `base` is the part's first pixel in the whole map.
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
// Sources beyond S are bound to source 0's tensors and never read.
layout(binding = 0) uniform samplerBuffer reproj0;
layout(binding = 1) uniform samplerBuffer reproj1;
layout(binding = 2) uniform samplerBuffer reproj2;
layout(binding = 3) uniform samplerBuffer reproj3;
layout(binding = 4) uniform samplerBuffer ident0;
layout(binding = 5) uniform samplerBuffer ident1;
layout(binding = 6) uniform samplerBuffer ident2;
layout(binding = 7) uniform samplerBuffer ident3;
layout(binding = 8) uniform samplerBuffer valid0;
layout(binding = 9) uniform samplerBuffer valid1;
layout(binding = 10) uniform samplerBuffer valid2;
layout(binding = 11) uniform samplerBuffer valid3;
#ifndef BACKWARD
layout(std430, binding = 12) writeonly buffer Part { float part[]; };
shared float red[8 * 64];
#else
layout(std430, binding = 12) readonly buffer Sums { float sums[]; };
layout(std430, binding = 13) writeonly buffer GM0 { float gmap0[]; };
layout(std430, binding = 14) writeonly buffer GM1 { float gmap1[]; };
layout(std430, binding = 15) writeonly buffer GM2 { float gmap2[]; };
layout(std430, binding = 16) writeonly buffer GM3 { float gmap3[]; };
#endif
layout(push_constant) uniform P { uint n, base; float noise; uint seed; float weight; } p;

float reproj(uint s, int i) {
  if (s == 0) return texelFetch(reproj0, i).r;
  if (s == 1) return texelFetch(reproj1, i).r;
  if (s == 2) return texelFetch(reproj2, i).r;
  return texelFetch(reproj3, i).r;
}
float ident(uint s, int i) {
  if (s == 0) return texelFetch(ident0, i).r;
  if (s == 1) return texelFetch(ident1, i).r;
  if (s == 2) return texelFetch(ident2, i).r;
  return texelFetch(ident3, i).r;
}
float valid(uint s, int i) {
  if (s == 0) return texelFetch(valid0, i).r;
  if (s == 1) return texelFetch(valid1, i).r;
  if (s == 2) return texelFetch(valid2, i).r;
  return texelFetch(valid3, i).r;
}

// A 32-bit integer hash (PCG output permutation) to [0, 1): the same value in both passes.
float hash01(uint v) {
  uint state = v * 747796405u + 2891336453u;
  uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
  return float((word >> 22u) ^ word) * (1.0 / 4294967296.0);
}

void main() {
  const uint id = gl_WorkGroupID.x * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
  const uint gid = p.base + id;  // the noise follows the pixel, not the part
  const bool in_range = id < p.n;
  const uint slots = MODE == 0 ? S : 1;
  float num[4] = float[4](0, 0, 0, 0), den[4] = float[4](0, 0, 0, 0);
  int winner = -1;  // MODE 1: the reproj source that won, or -1
  if (in_range) {
    if (MODE == 0) {
      for (uint s = 0; s < S; ++s) {
        float r = reproj(s, int(id));
        float m = USE_MASK != 0 ? valid(s, int(id)) : 1.0;
        if (AUTOMASK != 0) {
          float idl = ident(s, int(id)) + p.noise * hash01((gid * S + s) ^ p.seed);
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
          float idl = ident(s, int(id)) + p.noise * hash01((gid * S + s) ^ p.seed);
          if (idl < best) best = idl;
          any = true;
        }
      for (uint s = 0; s < S; ++s) {
        if (USE_MASK != 0 && valid(s, int(id)) < 0.5) continue;
        float r = reproj(s, int(id));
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
    if (s == 0) gmap0[id] = g;
    else if (s == 1) gmap1[id] = g;
    else if (s == 2) gmap2[id] = g;
    else gmap3[id] = g;
  }
#endif
}
