#version 450
#extension GL_GOOGLE_include_directive : require
// One workgroup per batch element: adds the accumulation backward's per-workgroup pose partials
// (9 entries of dL/dR, 3 of dL/dt per source) into dL/dT_k [B,S,4,4].
#include "common.glsl"
layout(local_size_x = 64) in;
layout(constant_id = 0) const uint S = 2;
#include "ba_push.glsl"
layout(std430, binding = 0) readonly buffer PT { float part[]; };
layout(std430, binding = 1) buffer GT { float gT[]; };
const uint KP = 12 * S;

void main() {
  const uint b = gl_WorkGroupID.x, k = gl_LocalInvocationID.x;
  if (k >= KP) return;
  float acc = 0.0;
  for (uint g = 0; g < p.G; ++g) acc += part[(b * p.G + g) * KP + k];
  const uint s = k / 12, e = k % 12, idx = e < 9 ? 4 * (e / 3) + e % 3 : 4 * (e - 9) + 3;
  gT[(b * S + s) * 16 + idx] += acc;
}
