#version 450
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
// Transposes a weight [K, C, KH, KW] into the GEMM layout [R, KH, KW, Mp] (Mp = M rounded up to
// 4, zero-filled) so the register-tiled GEMMs fetch 4 output rows per vec4 texel fetch.
// FLIP=0 (forward): M = K, R = C, out[c][ky][kx][k] = w[k][c][ky][kx].
// FLIP=1 (input gradient as a convolution of dy): M = C, R = K, the kernel rotated by 180
// degrees: out[k][ky][kx][c] = w[k][c][KH-1-ky][KW-1-kx].
// FLIP=2 (one phase (ry, rx) of a stride-S input gradient, a stride-1 convolution of dy): the
// sub-kernel of taps ky = ry + S*i, kx = rx + S*j (Ty x Tx of them), rotated by 180 degrees:
// out[k][ty][tx][c] = w[k][c][ry + S*(Ty-1-ty)][rx + S*(Tx-1-tx)]; KHW = Ty*Tx.
// One invocation writes the 4 rows m..m+3 of one r for all taps as vec4s: one index division per
// invocation instead of four per element (scalarised on lavapipe), and each source row of KH*KW
// taps is read once. Lanes run along the source's contiguous axis (r for FLIP=0, m for FLIP=1).
#include "common.glsl"
layout(local_size_x = 64) in;
layout(constant_id = 0) const uint FLIP = 0;
layout(constant_id = 1) const int KHW = 9;
// VEC=1 (FLIP=0, C a multiple of 4, w vec4-aligned): one invocation transposes 4 rows x 4
// consecutive r, reading each row's 4*KHW contiguous floats as KHW vec4s (a quarter of the fetches).
layout(constant_id = 2) const uint VEC = 0;
layout(binding = 0) uniform samplerBuffer Wt;
layout(binding = 2) uniform samplerBuffer Wt4;  // the same weight as RGBA32F (VEC=1)
layout(std430, binding = 1) writeonly buffer O { vec4 o[]; };
layout(push_constant) uniform P { int K, C, Mp4, KH, KW, ry, rx, Tx, S; } p;

void main() {
  const int id = int(linear_id());
  if (VEC != 0) {
    const int R4 = p.C / 4;
    if (id >= R4 * p.Mp4) return;
    const int m4 = id / R4, r4 = id - m4 * R4;
    vec4 src[4][KHW];
    [[unroll]] for (int c = 0; c < 4; ++c) {
      const int base = (min(m4 * 4 + c, p.K - 1) * R4 + r4) * KHW;
      [[unroll]] for (int f = 0; f < KHW; ++f) src[c][f] = texelFetch(Wt4, base + f);
    }
    const int valid = p.K - m4 * 4;
    [[unroll]] for (int rr = 0; rr < 4; ++rr)
      [[unroll]] for (int kk = 0; kk < KHW; ++kk) {
        const int e = rr * KHW + kk;
        vec4 v;
        [[unroll]] for (int c = 0; c < 4; ++c) v[c] = c < valid ? src[c][e / 4][e % 4] : 0.0;
        o[((r4 * 4 + rr) * KHW + kk) * p.Mp4 + m4] = v;
      }
    return;
  }
  const int R = FLIP != 0 ? p.K : p.C, M = FLIP != 0 ? p.C : p.K;
  if (id >= R * p.Mp4) return;
  int r, m4;
  if (FLIP != 0) { r = id / p.Mp4; m4 = id - r * p.Mp4; }
  else { m4 = id / R; r = id - m4 * R; }
  int src[4];
  for (int c = 0; c < 4; ++c) {
    const int m = min(m4 * 4 + c, M - 1);
    src[c] = (FLIP != 0 ? r * p.C + m : m * p.C + r) * (FLIP == 2 ? p.KH * p.KW : KHW);
  }
  const int valid = M - m4 * 4;
  for (int kk = 0; kk < KHW; ++kk) {
    int sk = FLIP != 0 ? KHW - 1 - kk : kk;
    if (FLIP == 2) {
      const int ty = sk / p.Tx, tx = sk - ty * p.Tx;  // already rotated: the source tap index
      sk = (p.ry + p.S * ty) * p.KW + p.rx + p.S * tx;
    }
    vec4 v;
    for (int c = 0; c < 4; ++c) v[c] = c < valid ? texelFetch(Wt, src[c] + sk).x : 0.0;
    o[(r * KHW + kk) * p.Mp4 + m4] = v;
  }
}
