#version 450
#extension GL_GOOGLE_include_directive : require
// One workgroup per (batch, source): the exclusive prefix sum of the pixels per sample cell
// (ba_bwd_accum's counts) gives each cell's first entry in the gather list. off [B,S,N+1] x 4
// holds (off[i], off[i+1], off[i+2], 0) as floats (exact below 2^24), so the gather gets a row
// of cells' ranges from one texel fetch. Re-zeroes the counts for the next step.
#include "common.glsl"
layout(local_size_x = 64) in;
layout(std430, binding = 0) buffer CNT { uint cnt[]; };
layout(std430, binding = 1) buffer OFF { vec4 off[]; };
layout(push_constant) uniform P { uint N; } p;
shared uint sh[64];

void main() {
  const uint q = gl_WorkGroupID.x, lid = gl_LocalInvocationID.x, N = p.N;
  const uint per = (N + 63u) / 64u, lo = min(lid * per, N), hi = min(lo + per, N);
  const uint cb = q * N, ob = q * (N + 1u);
  uint acc = 0u;
  for (uint i = lo; i < hi; ++i) acc += cnt[cb + i];
  sh[lid] = acc;
  barrier();
  if (lid == 0u) {
    uint run = 0u;
    for (uint k = 0u; k < 64u; ++k) {
      const uint v = sh[k];
      sh[k] = run;
      run += v;
    }
  }
  barrier();
  uint run = sh[lid];
  for (uint i = lo; i < hi; ++i) {
    off[ob + i].x = float(run);
    run += cnt[cb + i];
    cnt[cb + i] = 0u;
  }
  if (lid == 63u) off[ob + N].x = float(run);  // the last chunk ends at N
  memoryBarrierBuffer();
  barrier();
  for (uint i = lo; i < hi; ++i) off[ob + i].yz = vec2(off[ob + i + 1u].x, off[ob + min(i + 2u, N)].x);
  if (lid == 63u) off[ob + N].yz = vec2(off[ob + N].x);
}
