#version 450
#extension GL_GOOGLE_include_directive : require
// Per (batch, source, pixel): puts the pixel into its sample cell's list at the slot
// ba_bwd_accum gave it: ent [B,S,N] = (ax, ay, pixel, 0), grouped by cell.
#include "common.glsl"
layout(local_size_x = 64) in;
layout(binding = 0) uniform samplerBuffer info;  // [B,S,N] (ax, ay, cell or -1, slot)
layout(binding = 1) uniform samplerBuffer off;   // [B,S,N+1] x 4, offsets in .x
layout(std430, binding = 2) writeonly buffer ENT { vec4 ent[]; };
layout(push_constant) uniform P { uint n, N; } p;

void main() {
  const uint id = linear_id();
  if (id >= p.n) return;
  const uint q = id / p.N, px = id % p.N;
  const vec4 f = texelFetch(info, int(id));
  if (f.z < 0.0) return;
  const uint e = uint(texelFetch(off, int(q * (p.N + 1u) + uint(f.z))).x) + uint(f.w);
  ent[q * p.N + e] = vec4(f.x, f.y, float(px), 0.0);
}
