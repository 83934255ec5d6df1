#version 450
#extension GL_GOOGLE_include_directive : require
// 2-D convolution forward as an implicit GEMM: y[n,co,oy,ox] = sum_{ci,ky,kx} w[co,ci,ky,kx] *
// x[n,ci,oy*S-PAD+ky,ox*S-PAD+kx] (+ b[co]). Each invocation holds a TM (output channels) x TN
// (output pixels) register tile; operands come through texel buffers, which lavapipe reads
// without scalarising. The TN pixels of an invocation are WG apart, so neighbouring invocations
// read neighbouring pixels. Padding is zero (masked loads) or reflection (mirrored indices).
#include "common.glsl"
layout(local_size_x_id = 0) in;
layout(constant_id = 1) const uint TM = 8;
layout(constant_id = 2) const uint TN = 8;
layout(constant_id = 3) const int KH = 3;
layout(constant_id = 4) const int KW = 3;
layout(constant_id = 5) const int S = 1;
layout(constant_id = 6) const int PAD = 1;
layout(constant_id = 7) const uint REFLECT = 0;
layout(constant_id = 8) const uint BIAS = 0;
layout(binding = 0) uniform samplerBuffer X;
layout(binding = 1) uniform samplerBuffer Wt;
layout(binding = 2) uniform samplerBuffer Bias;
layout(std430, binding = 3) writeonly buffer Y { float y[]; };
layout(push_constant) uniform P { int N, C, H, W, K, OH, OW; } p;

int mirror(int i, int n) { return i < 0 ? -i : (i >= n ? 2 * n - 2 - i : i); }

void main() {
  const int OHW = p.OH * p.OW, HW = p.H * p.W, KHW = KH * KW;
  const int P = p.N * OHW;
  const int pix0 = int(gl_WorkGroupID.x * gl_WorkGroupSize.x * TN + gl_LocalInvocationID.x);
  const int co0 = int(gl_WorkGroupID.y * TM);
  int n_[TN], oy_[TN], ox_[TN];
  for (uint j = 0; j < TN; ++j) {
    int q = min(pix0 + int(j * gl_WorkGroupSize.x), P - 1);
    n_[j] = q / OHW;
    int r = q - n_[j] * OHW;
    oy_[j] = r / p.OW;
    ox_[j] = r - oy_[j] * p.OW;
  }
  int wrow[TM];
  for (uint i = 0; i < TM; ++i) wrow[i] = min(co0 + int(i), p.K - 1) * p.C * KHW;
  float acc[TM][TN];
  for (uint i = 0; i < TM; ++i)
    for (uint j = 0; j < TN; ++j) acc[i][j] = 0.0;

  for (int ky = 0; ky < KH; ++ky) {
    for (int kx = 0; kx < KW; ++kx) {
      int off[TN];
      float m[TN];
      for (uint j = 0; j < TN; ++j) {
        int iy = oy_[j] * S - PAD + ky, ix = ox_[j] * S - PAD + kx;
        if (REFLECT != 0) {
          iy = mirror(iy, p.H);
          ix = mirror(ix, p.W);
          m[j] = 1.0;
        } else {
          bool ok = iy >= 0 && iy < p.H && ix >= 0 && ix < p.W;
          m[j] = ok ? 1.0 : 0.0;
          iy = clamp(iy, 0, p.H - 1);
          ix = clamp(ix, 0, p.W - 1);
        }
        off[j] = n_[j] * p.C * HW + iy * p.W + ix;
      }
      const int kk = ky * KW + kx;
      for (int c = 0; c < p.C; ++c) {
        float a[TM], b[TN];
        for (uint i = 0; i < TM; ++i) a[i] = texelFetch(Wt, wrow[i] + c * KHW + kk).x;
        for (uint j = 0; j < TN; ++j) b[j] = texelFetch(X, off[j] + c * HW).x * m[j];
        for (uint i = 0; i < TM; ++i)
          for (uint j = 0; j < TN; ++j) acc[i][j] = fma(a[i], b[j], acc[i][j]);
      }
    }
  }
  for (uint i = 0; i < TM; ++i) {
    int co = co0 + int(i);
    if (co >= p.K) break;
    float bv = BIAS != 0 ? texelFetch(Bias, co).x : 0.0;
    for (uint j = 0; j < TN; ++j) {
      int q = pix0 + int(j * gl_WorkGroupSize.x);
      if (q < P) y[(n_[j] * p.K + co) * OHW + oy_[j] * p.OW + ox_[j]] = acc[i][j] + bv;
    }
  }
}
