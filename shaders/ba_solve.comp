#version 450
#extension GL_GOOGLE_include_directive : require
// One workgroup per batch element: sums the Schur partials, forms
// M = blockdiag(H_ss + lambda diag(H_ss) + eps I) - sum w w^T / h~ and b = g - sum w e' / h~,
// factorises M = L L^T (pivots floored at 1e-7 of the diagonal so round-off never gives NaN),
// solves M dxi = -b and updates the poses T <- exp(dxi^) T. Stores L and dxi for the backward.
#include "common.glsl"
#include "ba_common.glsl"
#include "se3.glsl"
layout(local_size_x = 64) in;
layout(constant_id = 0) const uint S = 2;
#include "ba_push.glsl"
layout(std430, binding = 0) readonly buffer PT { float part[]; };
layout(std430, binding = 1) readonly buffer TT { float tot[]; };
layout(std430, binding = 2) readonly buffer LA { float lam[]; };
layout(std430, binding = 3) readonly buffer TI { vec4 Tin[]; };
layout(std430, binding = 4) writeonly buffer TO { vec4 Tout[]; };
layout(std430, binding = 5) writeonly buffer LO { float Lout[]; };
layout(std430, binding = 6) writeonly buffer XO { float xout[]; };
const uint n = 6 * S, K2 = n * (n + 1) / 2 + n;
shared float sums[K2];
shared float M[n * n], L[n * n], rhs[n], z[n], xi[n];

void main() {
  const uint b = gl_WorkGroupID.x, lid = gl_LocalInvocationID.x;
  for (uint k = lid; k < K2; k += 64u) {
    float acc = 0.0;
    for (uint g = 0; g < p.G; ++g) acc += part[(b * p.G + g) * K2 + k];
    sums[k] = acc;
  }
  barrier();
  if (lid != 0) return;
  const float l = lam[b * p.iters + p.k];
  uint kk = 0;
  for (uint x = 0; x < n; ++x)
    for (uint y = x; y < n; ++y) {
      float v = -sums[kk++];
      if (x / 6 == y / 6) {
        const uint s = x / 6, a = x % 6, c = y % 6;
        const uint hi = a * 6 - a * (a - 1) / 2 + (c - a);  // upper-triangle index of (a, c)
        float hv = tot[b * BA_K1 + 27 * s + hi];
        if (a == c) hv += l * hv + p.eps;
        v += hv;
      }
      M[x * n + y] = v;
      M[y * n + x] = v;
    }
  for (uint x = 0; x < n; ++x) rhs[x] = tot[b * BA_K1 + 27 * (x / 6) + 21 + x % 6] - sums[kk + x];
  for (uint j = 0; j < n; ++j) {
    float piv = M[j * n + j];
    for (uint k = 0; k < j; ++k) piv -= L[j * n + k] * L[j * n + k];
    piv = max(piv, 1e-7 * abs(M[j * n + j]) + 1e-30);
    const float ljj = sqrt(piv);
    L[j * n + j] = ljj;
    for (uint i = j + 1; i < n; ++i) {
      float v = M[i * n + j];
      for (uint k = 0; k < j; ++k) v -= L[i * n + k] * L[j * n + k];
      L[i * n + j] = v / ljj;
    }
    for (uint i = 0; i < j; ++i) L[i * n + j] = 0.0;
  }
  for (uint i = 0; i < n; ++i) {
    float v = rhs[i];
    for (uint k = 0; k < i; ++k) v -= L[i * n + k] * z[k];
    z[i] = v / L[i * n + i];
  }
  for (int i = int(n) - 1; i >= 0; --i) {
    float v = z[i];
    for (uint k = uint(i) + 1; k < n; ++k) v -= L[k * n + uint(i)] * xi[k];
    xi[i] = v / L[uint(i) * n + uint(i)];
  }
  for (uint x = 0; x < n; ++x) {
    xi[x] = -xi[x];
    xout[b * n + x] = xi[x];
  }
  for (uint k = 0; k < n * n; ++k) Lout[b * n * n + k] = L[k];
  for (uint s = 0; s < S; ++s) {
    mat3 Re, R;
    vec3 te, t;
    se3_exp(vec3(xi[6 * s], xi[6 * s + 1], xi[6 * s + 2]), vec3(xi[6 * s + 3], xi[6 * s + 4], xi[6 * s + 5]), Re, te);
    const uint o = (b * S + s) * 4;
    ba_pose(Tin[o], Tin[o + 1], Tin[o + 2], R, t);
    const mat3 Rn = Re * R;
    const vec3 tn = Re * t + te;
    for (int r = 0; r < 3; ++r) Tout[o + r] = vec4(Rn[0][r], Rn[1][r], Rn[2][r], tn[r]);
    Tout[o + 3] = vec4(0.0, 0.0, 0.0, 1.0);
  }
}
