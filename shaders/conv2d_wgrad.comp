#version 450
#extension GL_GOOGLE_include_directive : require
// Convolution backward to the weight over staged operands: dw[co,ci,ky,kx] = sum over output
// pixels of dy[n,co,oy,ox] * Xp[n,ci,oy*S+ky,ox*S+kx], where Xp is the padded input
// (conv2d_stage) and dy is staged with its rows padded to a multiple of 4 (zeros), so both
// operands are read as vec4 texel fetches along the reduction (4 pixels of a row at a time) with
// no masks. Each invocation holds TM output channels x TN input channels x all KW taps of one
// kernel row ky: the KW taps share one fetched input row segment. Output rows are split into
// chunks (workgroup y) whose partial sums conv2d_bwd_reduce adds; with one chunk (ACCUM=1)
// the result is added to dw directly. No float atomics.
#include "common.glsl"
layout(local_size_x_id = 0) in;
layout(constant_id = 1) const uint TM = 8;
layout(constant_id = 2) const uint TN = 4;
layout(constant_id = 3) const int KH = 3;
layout(constant_id = 4) const int KW = 3;
layout(constant_id = 5) const int S = 1;
layout(constant_id = 6) const uint ACCUM = 0;
layout(binding = 0) uniform samplerBuffer Xp;   // RGBA32F view of [N, C, Hp, Wp]
layout(binding = 1) uniform samplerBuffer DYp;  // RGBA32F view of [N, K, OH, OWp]
layout(std430, binding = 2) buffer DW { float dw[]; };  // dw (ACCUM) or partials [splits][K*C*KH*KW]
// ACCUM: dw's old values, read as texels (buffer loads are scalarised on lavapipe; each element is
// read and then written by the same invocation only).
// OLDTEX=0 (dw not aligned for a texel view): plain read-modify-write.
layout(constant_id = 7) const uint OLDTEX = 1;
layout(binding = 3) uniform samplerBuffer DWold;
layout(push_constant) uniform P { int N, C, K, OH, Hp, Wp4, OW4, chunk; } p;

const int NF = (3 * S + KW + 3) / 4;

void main() {
  const int ctiles = (p.C + int(TN) - 1) / int(TN), ktiles = (p.K + int(TM) - 1) / int(TM);
  const int t = int(gl_GlobalInvocationID.x);
  if (t >= ktiles * KH * ctiles) return;
  const int ct = t % ctiles, ky = (t / ctiles) % KH, kt = t / (ctiles * KH);
  const int co0 = kt * int(TM), ci0 = ct * int(TN);
  int yo[TM], xo[TN];
  for (uint i = 0; i < TM; ++i) yo[i] = min(co0 + int(i), p.K - 1) * p.OH * p.OW4;
  for (uint j = 0; j < TN; ++j) xo[j] = min(ci0 + int(j), p.C - 1) * p.Hp * p.Wp4 + ky * p.Wp4;
  float acc[TM][TN][KW];
  for (uint i = 0; i < TM; ++i)
    for (uint j = 0; j < TN; ++j)
      for (int kx = 0; kx < KW; ++kx) acc[i][j][kx] = 0.0;

  const int rows = p.N * p.OH;
  const int r0 = int(gl_WorkGroupID.y) * p.chunk, r1 = min(rows, r0 + p.chunk);
  for (int rr = r0; rr < r1; ++rr) {
    const int n = rr / p.OH, oy = rr - n * p.OH;
    const int ybase = (n * p.K * p.OH + oy) * p.OW4, xbase = (n * p.C * p.Hp + oy * S) * p.Wp4;
    for (int x4 = 0; x4 < p.OW4; ++x4) {
      vec4 a[TM];
      for (uint i = 0; i < TM; ++i) a[i] = texelFetch(DYp, ybase + yo[i] + x4);
      for (uint j = 0; j < TN; ++j) {
        vec4 row4[NF];
        for (int f = 0; f < NF; ++f) row4[f] = texelFetch(Xp, xbase + xo[j] + x4 * S + f);
        for (int kx = 0; kx < KW; ++kx) {
          vec4 b = vec4(row4[kx / 4][kx % 4], row4[(S + kx) / 4][(S + kx) % 4],
                        row4[(2 * S + kx) / 4][(2 * S + kx) % 4], row4[(3 * S + kx) / 4][(3 * S + kx) % 4]);
          for (uint i = 0; i < TM; ++i) acc[i][j][kx] += dot(a[i], b);
        }
      }
    }
  }
  const int KHW = KH * KW, NW = p.K * p.C * KHW;
  for (uint i = 0; i < TM; ++i) {
    int co = co0 + int(i);
    if (co >= p.K) break;
    for (uint j = 0; j < TN; ++j) {
      int ci = ci0 + int(j);
      if (ci >= p.C) break;
      for (int kx = 0; kx < KW; ++kx) {
        int idx = (co * p.C + ci) * KHW + ky * KW + kx;
        if (ACCUM != 0) dw[idx] = (OLDTEX != 0 ? texelFetch(DWold, idx).x : dw[idx]) + acc[i][j][kx];
        else dw[int(gl_WorkGroupID.y) * NW + idx] = acc[i][j][kx];
      }
    }
  }
}
