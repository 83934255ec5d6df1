#version 450
#extension GL_GOOGLE_include_directive : require
// Interleaves a source feature plane with its gradient maps: out = (F, Gx, Gy, 0) per texel,
// Gx(i, j) = (F(i, j+1) - F(i, j-1)) / 2 with the border pixel replicated (Gy likewise), so
// the BA kernels fetch all three with one RGBA texel read per bilinear corner.
#include "common.glsl"
layout(local_size_x = 256) in;
layout(binding = 0) uniform samplerBuffer f;
layout(std430, binding = 1) writeonly buffer O { vec4 o[]; };
layout(push_constant) uniform P { uint n, H, W; } p;

void main() {
  uint id = linear_id();
  if (id >= p.n) return;
  uint N = p.H * p.W, plane = id - id % N, q = id % N;
  int i = int(q / p.W), j = int(q % p.W), W = int(p.W), H = int(p.H), base = int(plane);
  float c = texelFetch(f, base + i * W + j).x;
  float gx = 0.5 * (texelFetch(f, base + i * W + min(j + 1, W - 1)).x - texelFetch(f, base + i * W + max(j - 1, 0)).x);
  float gy = 0.5 * (texelFetch(f, base + min(i + 1, H - 1) * W + j).x - texelFetch(f, base + max(i - 1, 0) * W + j).x);
  o[id] = vec4(c, gx, gy, 0.0);
}
