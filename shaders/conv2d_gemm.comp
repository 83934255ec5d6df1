#version 450
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
// Convolution as a register-tiled implicit GEMM over a staged, padded input (conv2d_stage) and
// transposed weights (conv2d_wtrans): out[n,m,oy,ox] (+)= sum_{r,ky,kx} WT[r,ky,kx,m] *
// Xp[n,r,oy*S+ky,ox*S+kx] (+ bias[m]). Used for the forward and, with the flipped weights over
// the zero-padded dy, for the stride-1 input gradient. Each invocation holds TM channels x TN
// consecutive pixels of one output row; per (r, ky) it fetches the input row segment that all
// KW taps of its TN pixels need as NF aligned vec4s, and TM/4 vec4s of weights per tap, so a
// texel fetch (which costs about the same for vec4 as for a scalar on lavapipe) feeds 4 values.
#include "common.glsl"
layout(local_size_x_id = 0) in;
layout(constant_id = 1) const uint TM = 16;  // multiple of 4
layout(constant_id = 2) const uint TN = 8;   // a multiple of 4, or the whole row (one tile per row)
layout(constant_id = 3) const int KH = 3;
layout(constant_id = 4) const int KW = 3;
layout(constant_id = 5) const int S = 1;
layout(constant_id = 6) const uint BIAS = 0;
layout(constant_id = 7) const uint ACCUM = 0;  // 0: write, 1: add, 2: split (below)
layout(constant_id = 8) const int PADO = 0;    // ACCUM=2: the reflection padding of the output grid
// WDIRECT=1 (input gradient): WT is the weight itself, [R, M, FKH, FKW] (R = K output channels,
// M = C input channels, M a multiple of 4), read with no transposed copy: the 4 rows m..m+3 of
// one r hold 4*FKH*FKW consecutive floats, FKH*FKW aligned vec4s, fetched once per r. GEMM tap
// (ky, kx) reads the source tap (WY0 - WS*ky, WX0 - WS*kx): the kernel rotated by 180 degrees
// (WS = 1), or one phase's rotated sub-kernel of a stride-WS input gradient.
layout(constant_id = 9) const uint WDIRECT = 0;
layout(constant_id = 10) const int FKH = 1;
layout(constant_id = 11) const int FKW = 1;
layout(constant_id = 12) const int WY0 = 0;
layout(constant_id = 13) const int WX0 = 0;
layout(constant_id = 14) const int WS = 1;
layout(binding = 0) uniform samplerBuffer Xp;  // RGBA32F view of [N, R, Hp, Wp]
layout(binding = 1) uniform samplerBuffer WT;  // RGBA32F view of [R, KH, KW, Mp]
layout(binding = 2) uniform samplerBuffer Bias;
layout(std430, binding = 3) buffer Y { float y[]; };
// ACCUM=2 (input gradient of a reflection-padded conv over the padded grid): cells inside the
// image are added to DX [N, M, OH-2*PADO, OW-2*PADO] directly, border cells are written to Y,
// which conv2d_bwd_fold then folds onto the pixels they mirror to (no full-grid pass).
layout(std430, binding = 4) buffer DX { float dx[]; };
// The old values of what is added to (Y for ACCUM=1, DX for ACCUM=2), read as texels: buffer
// loads are scalarised on lavapipe. Each element is read, then written, by one invocation only.
// OLDTEX=0 (a tensor not aligned for a texel view): plain read-modify-write.
layout(constant_id = 15) const uint OLDTEX = 1;
layout(binding = 5) uniform samplerBuffer Old;
// ACCUM 0/1: output cell (oy, ox) of the GEMM's OH x OW grid goes to row OY0 + OYS*oy, column
// OX0 + OXS*ox of y [N, M, YH, YW] (one phase of a strided input gradient; 0, 1, OH, OW otherwise).
// ACCUM=2 (row subsets of the padded grid): grid row OY0 + oy, the full grid YH x YW.
// IY0: the first input row read (input row oy*S + IY0 + ky); KY0, WKH: the taps run over kernel
// rows KY0 .. KY0+KH-1 of a weight with WKH rows (the reflection grid's outer rows need only one).
layout(push_constant) uniform P {
  int N, R, M, OH, OW, Hp, Wp4, Mp4, XT, OY0, OYS, OX0, OXS, YH, YW, IY0, KY0, WKH, RC;
} p;

const uint TM4 = TM / 4;
const int NF = (S * (int(TN) - 1) + KW + 3) / 4;
const int FKHW = FKH * FKW;
const int NWV = WDIRECT == 1 ? FKHW : 1;

void main() {
  const int tiles = p.N * p.OH * p.XT;
  const int t = int(gl_GlobalInvocationID.x);
  if (t >= tiles) return;
  const int xt = t % p.XT, row = t / p.XT, oy = row % p.OH, n = row / p.OH;
  const int ox0 = xt * int(TN);
  const int m40 = int(gl_WorkGroupID.y * TM4);
  vec4 acc[TN][TM4];
  [[unroll]] for (uint j = 0; j < TN; ++j)
    [[unroll]] for (uint i = 0; i < TM4; ++i) acc[j][i] = vec4(0.0);
  const int HpW4 = p.Hp * p.Wp4;
  const int r0 = int(gl_WorkGroupID.z) * p.RC, r1 = min(p.R, r0 + p.RC);
  int xbase = (n * p.R * p.Hp + oy * S + p.IY0 + r0 * p.Hp) * p.Wp4 + (ox0 * S) / 4;
  int wbase = m40 + p.KY0 * KW * p.Mp4 + r0 * p.WKH * KW * p.Mp4;
  const int wskip = (p.WKH - KH) * KW * p.Mp4;
  // WDIRECT: the first vec4 of row quad m40+i of r (quads past M clamped: their rows are dropped).
  const int M4 = p.M / 4;
  int wq[TM4];
  [[unroll]] for (uint i = 0; i < TM4; ++i) wq[i] = (r0 * M4 + min(m40 + int(i), M4 - 1)) * FKHW;
  if (WDIRECT == 2) {
    // Forward on the weight itself [M, R, KH, KW] (R a multiple of 4): the 4 consecutive r of
    // one row m are 4*KH*KW consecutive floats, KH*KW aligned vec4s, so r runs in groups of 4
    // and each row's group is fetched once (as many fetches as the transposed layout needs).
    const int R4 = p.R / 4;
    int wr[TM];
    [[unroll]] for (uint i = 0; i < TM; ++i) wr[i] = (min(m40 * 4 + int(i), p.M - 1) * R4 + r0 / 4) * FKHW;
    for (int r = r0; r < r1; r += 4) {
      vec4 wg[TM][FKHW];
      [[unroll]] for (uint i = 0; i < TM; ++i) {
        [[unroll]] for (int f = 0; f < FKHW; ++f) wg[i][f] = texelFetch(WT, wr[i] + f);
        wr[i] += FKHW;
      }
      [[unroll]] for (int rr = 0; rr < 4; ++rr) {
        [[unroll]] for (int ky = 0; ky < KH; ++ky) {
          vec4 row4[NF];
          [[unroll]] for (int f = 0; f < NF; ++f) row4[f] = texelFetch(Xp, xbase + rr * HpW4 + ky * p.Wp4 + f);
          [[unroll]] for (int kx = 0; kx < KW; ++kx) {
            const int e = rr * FKHW + ky * KW + kx;
            vec4 a[TM4];
            [[unroll]] for (uint i = 0; i < TM4; ++i)
              [[unroll]] for (int c = 0; c < 4; ++c) a[i][c] = wg[i * 4 + c][e / 4][e % 4];
            [[unroll]] for (uint j = 0; j < TN; ++j) {
              const int ex = S * int(j) + kx;
              const float b = row4[ex / 4][ex % 4];
              [[unroll]] for (uint i = 0; i < TM4; ++i) acc[j][i] = fma(a[i], vec4(b), acc[j][i]);
            }
          }
        }
      }
      xbase += 4 * HpW4;
    }
  }
  if (WDIRECT != 2) for (int r = r0; r < r1; ++r) {
    vec4 wv[TM4][NWV];
    if (WDIRECT == 1) {
      [[unroll]] for (uint i = 0; i < TM4; ++i) {
        [[unroll]] for (int f = 0; f < NWV; ++f) wv[i][f] = texelFetch(WT, wq[i] + f);
        wq[i] += M4 * FKHW;
      }
    }
    [[unroll]] for (int ky = 0; ky < KH; ++ky) {
      vec4 row4[NF];
      [[unroll]] for (int f = 0; f < NF; ++f) row4[f] = texelFetch(Xp, xbase + ky * p.Wp4 + f);
      [[unroll]] for (int kx = 0; kx < KW; ++kx) {
        vec4 a[TM4];
        if (WDIRECT == 1) {
          const int tap = (WY0 - WS * ky) * FKW + WX0 - WS * kx;
          [[unroll]] for (uint i = 0; i < TM4; ++i)
            [[unroll]] for (int c = 0; c < 4; ++c) a[i][c] = wv[i][(c * FKHW + tap) / 4][(c * FKHW + tap) % 4];
        } else {
          [[unroll]] for (uint i = 0; i < TM4; ++i) a[i] = texelFetch(WT, wbase + int(i));
          wbase += p.Mp4;
        }
        [[unroll]] for (uint j = 0; j < TN; ++j) {
          const int e = S * int(j) + kx;
          const float b = row4[e / 4][e % 4];
          [[unroll]] for (uint i = 0; i < TM4; ++i) acc[j][i] = fma(a[i], vec4(b), acc[j][i]);
        }
      }
    }
    xbase += HpW4;
    wbase += wskip;
  }
  // Unrolled (no break) so acc stays in registers: a dynamic index would put it in scratch memory.
  [[unroll]] for (uint i = 0; i < TM4; ++i) {
    [[unroll]] for (int c = 0; c < 4; ++c) {
      const int m = (m40 + int(i)) * 4 + c;
      if (m < p.M) {
        const float bv = BIAS != 0 ? texelFetch(Bias, m).x : 0.0;
        const int ybase = ((n * p.M + m) * p.YH + p.OY0 + p.OYS * oy) * p.YW + p.OX0 +
                          int(gl_WorkGroupID.z) * p.N * p.M * p.YH * p.YW;
        [[unroll]] for (uint j = 0; j < TN; ++j) {
          const int ox = ox0 + int(j);
          if (ox < p.OW) {
            if (ACCUM == 2) {
              const int iy = p.OY0 + oy - PADO, ix = ox - PADO, H = p.YH - 2 * PADO, W = p.YW - 2 * PADO;
              const int d = ((n * p.M + m) * H + iy) * W + ix;
              if (iy >= 0 && iy < H && ix >= 0 && ix < W) dx[d] = (OLDTEX != 0 ? texelFetch(Old, d).x : dx[d]) + acc[j][i][c];
              else y[ybase + ox] = acc[j][i][c];
            } else if (ACCUM == 1) {
              const int d = ybase + p.OXS * ox;
              y[d] = (OLDTEX != 0 ? texelFetch(Old, d).x : y[d]) + acc[j][i][c];
            } else {
              y[ybase + p.OXS * ox] = acc[j][i][c] + bv;
            }
          }
        }
      }
    }
  }
}
