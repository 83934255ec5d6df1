#version 450
#extension GL_GOOGLE_include_directive : require
// Sums warp's per-workgroup pose partials [B, groups, 12] into gpose[b, s] (the 3x4 top
// block of each 4x4; +=). One invocation per (b, entry), a fixed order: deterministic.
#include "common.glsl"
layout(local_size_x = 64) in;
layout(std430, binding = 0) readonly buffer Part { float part[]; };
layout(std430, binding = 1) buffer GP { float gpose[]; };
layout(push_constant) uniform P { uint B, groups, S, s; } p;
void main() {
  uint i = gl_GlobalInvocationID.x;
  if (i >= p.B * 12) return;
  uint b = i / 12, k = i % 12;
  float acc = 0.0;
  for (uint g = 0; g < p.groups; ++g) acc += part[(b * p.groups + g) * 12 + k];
  gpose[(b * p.S + p.s) * 16 + k] += acc;
}
