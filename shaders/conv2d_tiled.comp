#version 450
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
// Convolution as a shared-memory tiled implicit GEMM: the GPU variant of conv2d_gemm,
// conv2d_bwd_input and conv2d_wgrad. The workgroup computes a BM x BN tile of C = A * B,
// staging BK columns of A and BK rows of B in shared memory per step, each invocation a TM x TN
// register tile of it. A and B are gathered from the NCHW tensors themselves (padding, stride
// and reflection resolved by index), so no staged copies or transposed weights are needed.
//   MODE 0, forward:         C[k, (n,oy,ox)] = sum_(c,ky,kx) w[k,c,ky,kx] * x[n,c,oy*S-pad+ky,ox*S-pad+kx]
//   MODE 1, input gradient:  C[c, (n,gy,gx)] = sum_(k,ky,kx) w[k,c,ky,kx] * dy[n,k,(gy+P0-ky)/S,(gx+P0-kx)/S]
//                            over the input (P0 = pad) or, for reflection, the padded grid (P0 = 0),
//                            taps whose offset is not a multiple of S or outside dy being zero
//   MODE 2, weight gradient: C[k, (c,ky,kx)] = sum_(n,oy,ox) dy[n,k,oy,ox] * x[n,c,oy*S-pad+ky,ox*S-pad+kx]
// Workgroup z runs reduction columns [z*KCHUNK, (z+1)*KCHUNK) (split-K): with several it writes
// partial sums at z * M * NP, summed in a fixed order by conv2d_splitk_reduce / conv2d_bwd_reduce.
//! variant dgrad -DMODE=1
//! variant wgrad -DMODE=2
#ifndef MODE
#define MODE 0
#endif
layout(local_size_x_id = 0) in;
layout(constant_id = 1) const uint BM = 64;
layout(constant_id = 2) const uint BN = 64;
layout(constant_id = 3) const uint BK = 16;
layout(constant_id = 4) const uint TM = 4;  // BM / TM * BN / TN = the workgroup size
layout(constant_id = 5) const uint TN = 4;
layout(constant_id = 6) const int KH = 3;
layout(constant_id = 7) const int KW = 3;
layout(constant_id = 8) const int S = 1;
layout(constant_id = 9) const uint REFLECT = 0;
layout(constant_id = 10) const uint BIAS = 0;
layout(constant_id = 11) const uint ACCUM = 0;  // 1: add to the output's old values
layout(std430, binding = 0) readonly buffer ABuf { float a_src[]; };  // w (MODE 0, 1), dy (MODE 2)
layout(std430, binding = 1) readonly buffer BBuf { float b_src[]; };  // x (MODE 0, 2), dy (MODE 1)
layout(std430, binding = 2) readonly buffer Bias { float bias[]; };
layout(std430, binding = 3) buffer Out { float o[]; };
// M x NP output, KD reduction length; GH x GW: the input gradient's grid (MODE 1).
layout(push_constant) uniform P { int N, C, H, W, K, OH, OW, pad, GH, GW, M, NP, KD, KCHUNK; } p;

const int KHW = KH * KW;
const uint WG = (BM / TM) * (BN / TN);
// A is contiguous along the reduction in every mode; B along its columns in MODE 0 and 1 (the
// pixels), along the reduction in MODE 2: the load loops walk the contiguous index fastest.
const bool B_K_FAST = MODE == 2;
shared float As[BK * (BM + 1)];  // [k][m], one pad column: the k-fastest stores hit distinct banks
shared float Bs[BK * (BN + 1)];  // [k][n]

int reflect_or_clip(int i, int n) { return i < 0 ? -i : (i >= n ? 2 * n - 2 - i : i); }

// x[n, c, iy, ix] with zero or reflection padding.
float x_at(int n, int c, int iy, int ix) {
  if (REFLECT != 0) {
    iy = reflect_or_clip(iy, p.H);
    ix = reflect_or_clip(ix, p.W);
  } else if (iy < 0 || iy >= p.H || ix < 0 || ix >= p.W) {
    return 0.0;
  }
  return b_src[((n * p.C + c) * p.H + iy) * p.W + ix];
}

float load_a(int m, int k) {
  if (MODE == 0) return a_src[m * p.KD + k];
  if (MODE == 1) {
    const int ko = k / KHW;
    return a_src[(ko * p.C + m) * KHW + (k - ko * KHW)];
  }
  const int plane = p.OH * p.OW, n = k / plane;
  return a_src[(n * p.K + m) * plane + (k - n * plane)];
}

float load_b(int k, int j) {
  if (MODE == 0 || MODE == 2) {
    const int q = MODE == 0 ? k : j, pix = MODE == 0 ? j : k;  // q: (c, ky, kx); pix: (n, oy, ox)
    const int c = q / KHW, t = q - c * KHW, ky = t / KW, kx = t - ky * KW;
    const int plane = p.OH * p.OW, n = pix / plane, r = pix - n * plane, oy = r / p.OW, ox = r - oy * p.OW;
    return x_at(n, c, oy * S - p.pad + ky, ox * S - p.pad + kx);
  }
  const int ko = k / KHW, t = k - ko * KHW, ky = t / KW, kx = t - ky * KW;
  const int plane = p.GH * p.GW, n = j / plane, r = j - n * plane, gy = r / p.GW, gx = r - gy * p.GW;
  const int p0 = REFLECT != 0 ? 0 : p.pad;
  const int dy_ = gy + p0 - ky, dx_ = gx + p0 - kx;
  if (dy_ < 0 || dx_ < 0) return 0.0;
  const int oy = dy_ / S, ox = dx_ / S;
  if (oy * S != dy_ || ox * S != dx_ || oy >= p.OH || ox >= p.OW) return 0.0;
  return b_src[((n * p.K + ko) * p.OH + oy) * p.OW + ox];
}

void main() {
  const uint lid = gl_LocalInvocationID.x;
  const uint tx = lid % (BN / TN), ty = lid / (BN / TN);
  const int m0 = int(gl_WorkGroupID.y * BM), j0 = int(gl_WorkGroupID.x * BN);
  const int k0 = int(gl_WorkGroupID.z) * p.KCHUNK, k1 = min(p.KD, k0 + p.KCHUNK);
  float acc[TM][TN];
  [[unroll]] for (uint i = 0; i < TM; ++i)
    [[unroll]] for (uint j = 0; j < TN; ++j) acc[i][j] = 0.0;

  for (int kt = k0; kt < k1; kt += int(BK)) {
    for (uint e = lid; e < BK * BM; e += WG) {
      const uint kk = e % BK, mm = e / BK;
      const int k = kt + int(kk), m = m0 + int(mm);
      As[kk * (BM + 1) + mm] = k < k1 && m < p.M ? load_a(m, k) : 0.0;
    }
    for (uint e = lid; e < BK * BN; e += WG) {
      const uint kk = B_K_FAST ? e % BK : e / BN, nn = B_K_FAST ? e / BK : e % BN;
      const int k = kt + int(kk), j = j0 + int(nn);
      Bs[kk * (BN + 1) + nn] = k < k1 && j < p.NP ? load_b(k, j) : 0.0;
    }
    barrier();
    // Rows ty + i*(BM/TM), columns tx + j*(BN/TN): neighbouring invocations read neighbouring
    // shared words and write neighbouring outputs.
    [[unroll]] for (uint kk = 0; kk < BK; ++kk) {
      float a[TM], b[TN];
      [[unroll]] for (uint i = 0; i < TM; ++i) a[i] = As[kk * (BM + 1) + ty + i * (BM / TM)];
      [[unroll]] for (uint j = 0; j < TN; ++j) b[j] = Bs[kk * (BN + 1) + tx + j * (BN / TN)];
      [[unroll]] for (uint i = 0; i < TM; ++i)
        [[unroll]] for (uint j = 0; j < TN; ++j) acc[i][j] = fma(a[i], b[j], acc[i][j]);
    }
    barrier();
  }

  const int part = int(gl_WorkGroupID.z) * p.M * p.NP;
  [[unroll]] for (uint i = 0; i < TM; ++i) {
    const int m = m0 + int(ty + i * (BM / TM));
    if (m >= p.M) continue;
    const float bv = BIAS != 0 ? bias[m] : 0.0;
    [[unroll]] for (uint j = 0; j < TN; ++j) {
      const int jj = j0 + int(tx + j * (BN / TN));
      if (jj >= p.NP) continue;
      int d;
      if (MODE == 2) {
        d = m * p.NP + jj;
      } else {
        const int plane = MODE == 0 ? p.OH * p.OW : p.GH * p.GW, n = jj / plane;
        d = (n * p.M + m) * plane + (jj - n * plane);
      }
      d += part;
      o[d] = (ACCUM != 0 ? o[d] : 0.0) + acc[i][j] + bv;
    }
  }
}
