#version 450
#extension GL_GOOGLE_include_directive : require
// Transposes a weight [K, C, KH, KW] into the GEMM layout [R, KH, KW, Mp] (Mp = M rounded up to
// 4, zero-filled) so the register-tiled GEMMs fetch 4 output rows per vec4 texel fetch.
// FLIP=0 (forward): M = K, R = C, out[c][ky][kx][k] = w[k][c][ky][kx].
// FLIP=1 (input gradient as a convolution of dy): M = C, R = K, the kernel rotated by 180
// degrees: out[k][ky][kx][c] = w[k][c][KH-1-ky][KW-1-kx].
#include "common.glsl"
layout(local_size_x = 256) in;
layout(constant_id = 0) const uint FLIP = 0;
layout(binding = 0) uniform samplerBuffer Wt;
layout(std430, binding = 1) writeonly buffer O { float o[]; };
layout(push_constant) uniform P { int K, C, KH, KW, Mp; } p;

void main() {
  uint id = linear_id();
  const int KHW = p.KH * p.KW, R = FLIP != 0 ? p.K : p.C, M = FLIP != 0 ? p.C : p.K;
  if (id >= uint(R * KHW * p.Mp)) return;
  int m = int(id) % p.Mp, rk = int(id) / p.Mp, kk = rk % KHW, r = rk / KHW;
  float v = 0.0;
  if (m < M) {
    if (FLIP != 0) v = texelFetch(Wt, (r * p.C + m) * KHW + (KHW - 1 - kk)).x;
    else v = texelFetch(Wt, (m * p.C + r) * KHW + kk).x;
  }
  o[id] = v;
}
