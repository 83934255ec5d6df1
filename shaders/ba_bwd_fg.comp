#version 450
#extension GL_GOOGLE_include_directive : require
// dL/dF_s += the adjoint of ba_prep: the scattered gradients of the sampled (F, Gx, Gy) maps
// [B,S,C,H,W,3] taken back through Gx(i, j) = (F(i, min(j+1, W-1)) - F(i, max(j-1, 0))) / 2
// (and Gy), as a gather: each pixel collects the map entries whose stencil reads it.
#include "common.glsl"
layout(local_size_x = 256) in;
layout(std430, binding = 0) readonly buffer GFG { float gfg[]; };
layout(std430, binding = 1) buffer GF { float gf[]; };
layout(push_constant) uniform P { uint n, H, W; } p;

float at(uint plane, int i, int j, uint c) { return gfg[(plane + uint(i) * p.W + uint(j)) * 3u + c]; }

void main() {
  uint id = linear_id();
  if (id >= p.n) return;
  const uint N = p.H * p.W, plane = id - id % N, q = id % N;
  const int i = int(q / p.W), j = int(q % p.W), W = int(p.W), H = int(p.H);
  float v = at(plane, i, j, 0u);
  // Gx(i, j') reads F(i, j) with + when min(j'+1, W-1) == j, with - when max(j'-1, 0) == j.
  if (j >= 1) v += 0.5 * at(plane, i, j - 1, 1u);
  if (j == W - 1) v += 0.5 * at(plane, i, j, 1u);
  if (j + 1 <= W - 1) v -= 0.5 * at(plane, i, j + 1, 1u);
  if (j == 0) v -= 0.5 * at(plane, i, j, 1u);
  if (i >= 1) v += 0.5 * at(plane, i - 1, j, 2u);
  if (i == H - 1) v += 0.5 * at(plane, i, j, 2u);
  if (i + 1 <= H - 1) v -= 0.5 * at(plane, i + 1, j, 2u);
  if (i == 0) v -= 0.5 * at(plane, i, j, 2u);
  gf[id] += v;
}
