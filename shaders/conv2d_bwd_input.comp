#version 450
#extension GL_GOOGLE_include_directive : require
// Convolution backward to the input, as an implicit GEMM over (co, ky, kx) gathered per input
// position: dx[n,ci,py,px] = sum w[co,ci,ky,kx] * dy[n,co,(py-ky)/S,(px-kx)/S] in padded
// coordinates. The grid is split into S*S phases (workgroup z): within a phase every position
// has the same set of taps with (py-ky) divisible by S, so strided convolutions skip the taps
// that cannot contribute instead of masking them.
// Zero padding: the interior is computed and accumulated into dx directly. Reflection padding:
// the whole padded grid is written to a temporary that conv2d_bwd_fold folds into dx.
#include "common.glsl"
layout(local_size_x_id = 0) in;
layout(constant_id = 1) const uint TM = 8;
layout(constant_id = 2) const uint TN = 8;
layout(constant_id = 3) const int KH = 3;
layout(constant_id = 4) const int KW = 3;
layout(constant_id = 5) const int S = 1;
layout(constant_id = 6) const int PAD = 1;
layout(constant_id = 7) const uint REFLECT = 0;
layout(binding = 0) uniform samplerBuffer DY;
// The weight as conv2d_wtrans FLIP=1 writes it, [K, KH, KW, Mp] rotated by 180 degrees, as
// RGBA32F: the TM input channels of a tap come in TM/4 vec4 fetches.
layout(binding = 1) uniform samplerBuffer WT;
layout(std430, binding = 2) buffer DX { float dx[]; };
layout(push_constant) uniform P { int N, C, H, W, K, OH, OW, Mp4; } p;
const uint TM4 = TM / 4;

void main() {
  const int OHW = p.OH * p.OW, KHW = KH * KW;
  const int py0 = REFLECT != 0 ? 0 : PAD, px0 = py0;
  const int GH = REFLECT != 0 ? p.H + 2 * PAD : p.H, GW = REFLECT != 0 ? p.W + 2 * PAD : p.W;
  const int ry = int(gl_WorkGroupID.z) / S, rx = int(gl_WorkGroupID.z) % S;
  const int fy = py0 + ((ry - py0 % S) + S) % S, fx = px0 + ((rx - px0 % S) + S) % S;
  const int cy = fy < py0 + GH ? (py0 + GH - fy + S - 1) / S : 0;
  const int cx = fx < px0 + GW ? (px0 + GW - fx + S - 1) / S : 0;
  const int P = p.N * cy * cx;
  const int pix0 = int(gl_WorkGroupID.x * gl_WorkGroupSize.x * TN + gl_LocalInvocationID.x);
  if (gl_WorkGroupID.x * gl_WorkGroupSize.x * TN >= P) return;
  const int ci0 = int(gl_WorkGroupID.y * TM);
  int n_[TN], py_[TN], px_[TN];
  for (uint j = 0; j < TN; ++j) {
    int q = min(pix0 + int(j * gl_WorkGroupSize.x), P - 1);
    n_[j] = q / (cy * cx);
    int r = q - n_[j] * cy * cx;
    int a = r / cx;
    py_[j] = fy + a * S;
    px_[j] = fx + (r - a * cx) * S;
  }
  float acc[TM][TN];
  for (uint i = 0; i < TM; ++i)
    for (uint j = 0; j < TN; ++j) acc[i][j] = 0.0;

  for (int ky = 0; ky < KH; ++ky) {
    if (((ry - ky) % S + S) % S != 0) continue;
    for (int kx = 0; kx < KW; ++kx) {
      if (((rx - kx) % S + S) % S != 0) continue;
      int off[TN];
      float m[TN];
      for (uint j = 0; j < TN; ++j) {
        int oy = (py_[j] - ky) / S, ox = (px_[j] - kx) / S;
        bool ok = py_[j] >= ky && px_[j] >= kx && oy < p.OH && ox < p.OW;
        m[j] = ok ? 1.0 : 0.0;
        off[j] = n_[j] * p.K * OHW + clamp(oy, 0, p.OH - 1) * p.OW + clamp(ox, 0, p.OW - 1);
      }
      const int kflip = KHW - 1 - (ky * KW + kx);
      for (int co = 0; co < p.K; ++co) {
        vec4 a[TM4];
        float b[TN];
        for (uint i = 0; i < TM4; ++i) a[i] = texelFetch(WT, (co * KHW + kflip) * p.Mp4 + ci0 / 4 + int(i));
        for (uint j = 0; j < TN; ++j) b[j] = texelFetch(DY, off[j] + co * OHW).x * m[j];
        for (uint i = 0; i < TM; ++i)
          for (uint j = 0; j < TN; ++j) acc[i][j] = fma(a[i / 4][i % 4], b[j], acc[i][j]);
      }
    }
  }
  for (uint i = 0; i < TM; ++i) {
    int ci = ci0 + int(i);
    if (ci >= p.C) break;
    for (uint j = 0; j < TN; ++j) {
      if (pix0 + int(j * gl_WorkGroupSize.x) >= P) continue;
      if (REFLECT != 0) {
        dx[(n_[j] * p.C + ci) * GH * GW + py_[j] * GW + px_[j]] = acc[i][j];
      } else {
        int idx = (n_[j] * p.C + ci) * p.H * p.W + (py_[j] - PAD) * p.W + (px_[j] - PAD);
        dx[idx] += acc[i][j];
      }
    }
  }
}
