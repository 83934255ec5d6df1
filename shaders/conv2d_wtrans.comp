#version 450
#extension GL_GOOGLE_include_directive : require
// Transposes a weight [K, C, KH, KW] into the GEMM layout [R, KH, KW, Mp] (Mp = M rounded up to
// 4, zero-filled) so the register-tiled GEMMs fetch 4 output rows per vec4 texel fetch.
// FLIP=0 (forward): M = K, R = C, out[c][ky][kx][k] = w[k][c][ky][kx].
// FLIP=1 (input gradient as a convolution of dy): M = C, R = K, the kernel rotated by 180
// degrees: out[k][ky][kx][c] = w[k][c][KH-1-ky][KW-1-kx].
// One invocation writes the 4 rows m..m+3 of one r for all taps as vec4s: one index division per
// invocation instead of four per element (scalarised on lavapipe), and each source row of KH*KW
// taps is read once. Lanes run along the source's contiguous axis (r for FLIP=0, m for FLIP=1).
#include "common.glsl"
layout(local_size_x = 64) in;
layout(constant_id = 0) const uint FLIP = 0;
layout(constant_id = 1) const int KHW = 9;
layout(binding = 0) uniform samplerBuffer Wt;
layout(std430, binding = 1) writeonly buffer O { vec4 o[]; };
layout(push_constant) uniform P { int K, C, Mp4; } p;

void main() {
  const int id = int(linear_id());
  const int R = FLIP != 0 ? p.K : p.C, M = FLIP != 0 ? p.C : p.K;
  if (id >= R * p.Mp4) return;
  int r, m4;
  if (FLIP != 0) { r = id / p.Mp4; m4 = id - r * p.Mp4; }
  else { m4 = id / R; r = id - m4 * R; }
  int src[4];
  for (int c = 0; c < 4; ++c) {
    const int m = min(m4 * 4 + c, M - 1);
    src[c] = (FLIP != 0 ? r * p.C + m : m * p.C + r) * KHW;
  }
  const int valid = M - m4 * 4;
  for (int kk = 0; kk < KHW; ++kk) {
    const int sk = FLIP != 0 ? KHW - 1 - kk : kk;
    vec4 v;
    for (int c = 0; c < 4; ++c) v[c] = c < valid ? texelFetch(Wt, src[c] + sk).x : 0.0;
    o[(r * KHW + kk) * p.Mp4 + m4] = v;
  }
}
