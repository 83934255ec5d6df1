#version 450
#extension GL_GOOGLE_include_directive : require
// Backward of the pose update and the solve, one workgroup per batch element.
// T_{k+1} = exp(dxi) T_k: dL/dT_k = Re^T dL/dT_{k+1} (written), dL/ddxi from the exponential's
// VJP plus the depth back-substitution's partials; then y = M^-1 dL/ddxi (with the stored L),
// dL/db = -y, dL/dM = -(y dxi^T + dxi y^T) / 2, and the damping's share of dL/dlambda,
// sum diag(dL/dM_ss) diag(H_ss). TRUNC = 1: the step is a constant, only dL/dT_k is formed.
#include "common.glsl"
#include "ba_common.glsl"
#include "se3.glsl"
layout(local_size_x = 64) in;
layout(constant_id = 0) const uint S = 2;
layout(constant_id = 1) const uint TRUNC = 0;
#include "ba_push.glsl"
layout(std430, binding = 0) readonly buffer PT { float part[]; };
layout(std430, binding = 1) readonly buffer XI { float xi[]; };
layout(std430, binding = 2) readonly buffer LB { float Lm[]; };
layout(std430, binding = 3) readonly buffer TI { vec4 T[]; };
layout(std430, binding = 4) readonly buffer GN { vec4 gTn[]; };
layout(std430, binding = 5) readonly buffer TT { float tot[]; };
layout(std430, binding = 6) readonly buffer LA { float lam[]; };
layout(std430, binding = 7) writeonly buffer GT { vec4 gT[]; };
layout(std430, binding = 8) writeonly buffer YO { float yout[]; };
layout(std430, binding = 9) writeonly buffer GM { float gMout[]; };
layout(std430, binding = 10) writeonly buffer GL { float glam[]; };
const uint n = 6 * S, KP = 12 * S;
shared float G[n], z[n], y[n];

void main() {
  const uint b = gl_WorkGroupID.x, lid = gl_LocalInvocationID.x;
  if (TRUNC == 0) {
    for (uint k = lid; k < n; k += 64u) {
      float acc = 0.0;
      for (uint g = 0; g < p.G; ++g) acc += part[(b * p.G + g) * KP + k];
      G[k] = acc;
    }
  }
  barrier();
  if (lid != 0) return;
  for (uint s = 0; s < S; ++s) {
    const vec3 v = vec3(xi[b * n + 6 * s], xi[b * n + 6 * s + 1], xi[b * n + 6 * s + 2]);
    const vec3 w = vec3(xi[b * n + 6 * s + 3], xi[b * n + 6 * s + 4], xi[b * n + 6 * s + 5]);
    mat3 Re, R, gRn;
    vec3 te, t, gtn;
    se3_exp(v, w, Re, te);
    const uint o = (b * S + s) * 4;
    ba_pose(T[o], T[o + 1], T[o + 2], R, t);
    ba_pose(gTn[o], gTn[o + 1], gTn[o + 2], gRn, gtn);
    const mat3 gR = transpose(Re) * gRn;
    const vec3 gt = transpose(Re) * gtn;
    for (int r = 0; r < 3; ++r) gT[o + r] = vec4(gR[0][r], gR[1][r], gR[2][r], gt[r]);
    gT[o + 3] = vec4(0.0);
    if (TRUNC == 0) {
      const mat3 gRe = gRn * transpose(R) + outerProduct(gtn, t);
      vec3 gv, gw;
      se3_exp_vjp(v, w, gRe, gtn, gv, gw);
      for (int k = 0; k < 3; ++k) {
        G[6 * s + k] += gv[k];
        G[6 * s + 3 + k] += gw[k];
      }
    }
  }
  if (TRUNC != 0) return;
  const uint Lo = b * n * n;
  for (uint i = 0; i < n; ++i) {
    float a = G[i];
    for (uint k = 0; k < i; ++k) a -= Lm[Lo + i * n + k] * z[k];
    z[i] = a / Lm[Lo + i * n + i];
  }
  for (int i = int(n) - 1; i >= 0; --i) {
    float a = z[i];
    for (uint k = uint(i) + 1; k < n; ++k) a -= Lm[Lo + k * n + uint(i)] * y[k];
    y[i] = a / Lm[Lo + uint(i) * n + uint(i)];
  }
  float gl = 0.0;
  for (uint x = 0; x < n; ++x) {
    yout[b * n + x] = y[x];
    for (uint c = 0; c < n; ++c) {
      const float gm = -0.5 * (y[x] * xi[b * n + c] + xi[b * n + x] * y[c]);
      gMout[Lo + x * n + c] = gm;
      if (x == c) {
        const uint s = x / 6, a = x % 6;
        gl += gm * tot[b * BA_K1 + 27 * s + a * 6 - a * (a - 1) / 2];
      }
    }
  }
  glam[b] = gl;
}
