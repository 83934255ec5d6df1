#version 450
#extension GL_GOOGLE_include_directive : require
// Convolution backward to the weight: dw[co,ci,ky,kx] = sum_{n,oy,ox} dy[n,co,oy,ox] *
// x[n,ci,oy*S-PAD+ky,ox*S-PAD+kx], an implicit GEMM whose reduction runs over every output
// pixel. Each invocation holds TM output channels x TN input channels at one tap (so the input
// index is computed once per pixel); the pixels are split into chunks (workgroup y) whose
// partial sums conv2d_bwd_reduce adds up, so there are enough workgroups and no float atomics.
// With a single chunk (ACCUM=1) the result is added to dw directly.
#include "common.glsl"
layout(local_size_x_id = 0) in;
layout(constant_id = 1) const uint TM = 8;
layout(constant_id = 2) const uint TN = 8;
layout(constant_id = 3) const int KH = 3;
layout(constant_id = 4) const int KW = 3;
layout(constant_id = 5) const int S = 1;
layout(constant_id = 6) const int PAD = 1;
layout(constant_id = 7) const uint REFLECT = 0;
layout(constant_id = 8) const uint ACCUM = 0;
layout(binding = 0) uniform samplerBuffer X;
layout(binding = 1) uniform samplerBuffer DY;
layout(std430, binding = 2) buffer DW { float dw[]; };  // dw (ACCUM) or partials [splits][K*C*KH*KW]
layout(push_constant) uniform P { int N, C, H, W, K, OH, OW, chunk; } p;

int mirror(int i, int n) { return i < 0 ? -i : (i >= n ? 2 * n - 2 - i : i); }

void main() {
  const int OHW = p.OH * p.OW, HW = p.H * p.W, KHW = KH * KW;
  const int ctiles = (p.C + int(TN) - 1) / int(TN), ktiles = (p.K + int(TM) - 1) / int(TM);
  const int t = int(gl_GlobalInvocationID.x);
  if (t >= ktiles * KHW * ctiles) return;
  const int ct = t % ctiles, kk = (t / ctiles) % KHW, kt = t / (ctiles * KHW);
  const int ky = kk / KW, kx = kk - ky * KW;
  const int co0 = kt * int(TM), ci0 = ct * int(TN);
  int yo[TM], xo[TN];
  for (uint i = 0; i < TM; ++i) yo[i] = min(co0 + int(i), p.K - 1) * OHW;
  for (uint j = 0; j < TN; ++j) xo[j] = min(ci0 + int(j), p.C - 1) * HW;
  float acc[TM][TN];
  for (uint i = 0; i < TM; ++i)
    for (uint j = 0; j < TN; ++j) acc[i][j] = 0.0;

  const int P = p.N * OHW;
  const int k0 = int(gl_WorkGroupID.y) * p.chunk, k1 = min(P, k0 + p.chunk);
  int n = k0 / OHW, r = k0 - n * OHW, oy = r / p.OW, ox = r - oy * p.OW;
  for (int k = k0; k < k1; ++k) {
    int iy = oy * S - PAD + ky, ix = ox * S - PAD + kx;
    float m = 1.0;
    if (REFLECT != 0) {
      iy = mirror(iy, p.H);
      ix = mirror(ix, p.W);
    } else {
      m = (iy >= 0 && iy < p.H && ix >= 0 && ix < p.W) ? 1.0 : 0.0;
      iy = clamp(iy, 0, p.H - 1);
      ix = clamp(ix, 0, p.W - 1);
    }
    const int ybase = n * p.K * OHW + oy * p.OW + ox, xbase = n * p.C * HW + iy * p.W + ix;
    float a[TM], b[TN];
    for (uint i = 0; i < TM; ++i) a[i] = texelFetch(DY, ybase + yo[i]).x * m;
    for (uint j = 0; j < TN; ++j) b[j] = texelFetch(X, xbase + xo[j]).x;
    for (uint i = 0; i < TM; ++i)
      for (uint j = 0; j < TN; ++j) acc[i][j] = fma(a[i], b[j], acc[i][j]);
    if (++ox == p.OW) {
      ox = 0;
      if (++oy == p.OH) { oy = 0; ++n; }
    }
  }
  const int NW = p.K * p.C * KHW;
  for (uint i = 0; i < TM; ++i) {
    int co = co0 + int(i);
    if (co >= p.K) break;
    for (uint j = 0; j < TN; ++j) {
      int ci = ci0 + int(j);
      if (ci >= p.C) break;
      int idx = (co * p.C + ci) * KHW + kk;
      if (ACCUM != 0) dw[idx] += acc[i][j];
      else dw[int(gl_WorkGroupID.y) * NW + idx] = acc[i][j];
    }
  }
}
