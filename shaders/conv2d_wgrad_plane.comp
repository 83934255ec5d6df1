#version 450
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
// Convolution backward to the weight over blocks of whole output rows (OH x OW pixels, a
// multiple of 4 and at most 192; a small image's whole plane, or OHT/OH blocks of a larger one): the reduction runs over whole planes, so dy is read in place
// (a plane is OH*OW/4 aligned vec4s) and there is no row padding (conv2d_wgrad rounds each row
// up to 4 pixels: 8 for 6 on the 2x6 layers). Each invocation holds TM output x TN input
// channels x all KH*KW taps; per image it fetches the TM dy planes and, per input channel, the
// S*(OH-1)+KH padded input rows (Xp staged as for the forward) that every tap of the plane reads.
// The 4 pixels of a dy vec4 may straddle two rows: their input values are picked from the
// fetched rows by constant indices, which cost nothing in registers.
#include "common.glsl"
layout(local_size_x_id = 0) in;
layout(constant_id = 1) const uint TM = 8;
layout(constant_id = 2) const uint TN = 2;
layout(constant_id = 3) const int KH = 3;
layout(constant_id = 4) const int KW = 3;
layout(constant_id = 5) const int OH = 2;  // rows per block: the plane runs in blocks of OH x OW
layout(constant_id = 6) const int OW = 6;
layout(constant_id = 7) const uint OLDTEX = 1;  // dw's old values read as texels
layout(constant_id = 8) const int S = 1;
layout(binding = 0) uniform samplerBuffer Xp;  // RGBA32F view of [N, C, Hp, Wp]
layout(binding = 1) uniform samplerBuffer DY;  // RGBA32F view of dy [N, K, OH, OW]
layout(std430, binding = 2) buffer DW { float dw[]; };
layout(binding = 3) uniform samplerBuffer DWold;
// OHT: the plane's rows, a multiple of the block's OH (blocks of up to 192 pixels).
layout(push_constant) uniform P { int N, C, K, Hp, Wp4, OHT; } p;

const int PL4 = OH * OW / 4;
const int XR = S * (OH - 1) + KH;
const int NX = (S * (OW - 1) + KW + 3) / 4;
const int KHW = KH * KW;

void main() {
  const int ctiles = (p.C + int(TN) - 1) / int(TN), ktiles = (p.K + int(TM) - 1) / int(TM);
  const int t = int(gl_GlobalInvocationID.x);
  if (t >= ktiles * ctiles) return;
  const int ct = t % ctiles, kt = t / ctiles;
  const int co0 = kt * int(TM), ci0 = ct * int(TN);
  float acc[TM][TN][KHW];
  [[unroll]] for (uint i = 0; i < TM; ++i)
    [[unroll]] for (uint j = 0; j < TN; ++j)
      [[unroll]] for (int k = 0; k < KHW; ++k) acc[i][j][k] = 0.0;
  const int blocks = p.OHT / OH;
  for (int nb = 0; nb < p.N * blocks; ++nb) {
    const int n = nb / blocks, b = nb - n * blocks;
    vec4 d[TM][PL4];
    [[unroll]] for (uint i = 0; i < TM; ++i) {
      const int base = ((n * p.K + min(co0 + int(i), p.K - 1)) * blocks + b) * PL4;
      [[unroll]] for (int q = 0; q < PL4; ++q) d[i][q] = texelFetch(DY, base + q);
    }
    [[unroll]] for (uint j = 0; j < TN; ++j) {
      const int xb = ((n * p.C + min(ci0 + int(j), p.C - 1)) * p.Hp + b * OH * S) * p.Wp4;
      vec4 xr[XR][NX];
      [[unroll]] for (int r = 0; r < XR; ++r)
        [[unroll]] for (int f = 0; f < NX; ++f) xr[r][f] = texelFetch(Xp, xb + r * p.Wp4 + f);
      [[unroll]] for (int ky = 0; ky < KH; ++ky)
        [[unroll]] for (int kx = 0; kx < KW; ++kx)
          [[unroll]] for (int q = 0; q < PL4; ++q) {
            vec4 b;
            [[unroll]] for (int c = 0; c < 4; ++c) {
              const int pix = 4 * q + c, oy = pix / OW, ox = pix % OW;
              b[c] = xr[S * oy + ky][(S * ox + kx) / 4][(S * ox + kx) % 4];
            }
            [[unroll]] for (uint i = 0; i < TM; ++i) acc[i][j][ky * KW + kx] += dot(d[i][q], b);
          }
    }
  }
  [[unroll]] for (uint i = 0; i < TM; ++i) {
    const int co = co0 + int(i);
    [[unroll]] for (uint j = 0; j < TN; ++j) {
      const int ci = ci0 + int(j);
      if (co < p.K && ci < p.C) {
        [[unroll]] for (int k = 0; k < KHW; ++k) {
          const int idx = (co * p.C + ci) * KHW + k;
          dw[idx] = (OLDTEX != 0 ? texelFetch(DWold, idx).x : dw[idx]) + acc[i][j][k];
        }
      }
    }
  }
}
