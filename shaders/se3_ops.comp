#version 450
#extension GL_GOOGLE_include_directive : require
// Batched SE(3) ops on [N,4,4] row-major poses (bottom row (0,0,0,1) assumed, never read; its
// gradient stays zero). One invocation per pose. OP (constant 1) selects:
//   0 exp        a = xi [N,6] (v then w)            -> c = T
//   1 exp bwd    a = xi, b = gT                     -> c = gxi (+=)
//   2 posevec    a = p [N,6] (tx,ty,tz,rx,ry,rz)    -> c = T, t = 0.01 p[0:3], R = Rx Ry Rz(0.01 p[3:6])
//   3 posevec bwd a = p, b = gT                     -> c = gp (+=)
//   4 compose    a = A, b = B                       -> c = A B
//   5 compose bwd a = A, b = B, c = gC              -> d = gA (+=), e = gB (+=)
//   6 inverse    a = A                              -> c = A^-1
//   7 inverse bwd a = A, b = gAinv                  -> c = gA (+=)
// Unused bindings get a dummy tensor from the host.
#include "common.glsl"
#include "se3.glsl"
layout(local_size_x_id = 0) in;
layout(constant_id = 1) const uint OP = 0;
layout(std430, binding = 0) readonly buffer A_ { float a[]; };
layout(std430, binding = 1) readonly buffer B_ { float b[]; };
layout(std430, binding = 2) buffer C_ { float c[]; };
layout(std430, binding = 3) buffer D_ { float d[]; };
layout(std430, binding = 4) buffer E_ { float e[]; };
layout(push_constant) uniform P { uint n; } p;

// GLSL mat3 is column-major: M[col][row]; storage is row-major.
mat3 load_R(uint which, uint base) {
  mat3 M;
  for (int r = 0; r < 3; ++r)
    for (int k = 0; k < 3; ++k) M[k][r] = which == 0 ? a[base + r * 4 + k] : which == 1 ? b[base + r * 4 + k] : c[base + r * 4 + k];
  return M;
}
vec3 load_t(uint which, uint base) {
  vec3 t;
  for (int r = 0; r < 3; ++r) t[r] = which == 0 ? a[base + r * 4 + 3] : which == 1 ? b[base + r * 4 + 3] : c[base + r * 4 + 3];
  return t;
}
void store_T(uint base, mat3 R, vec3 t) {
  for (int r = 0; r < 3; ++r) {
    for (int k = 0; k < 3; ++k) c[base + r * 4 + k] = R[k][r];
    c[base + r * 4 + 3] = t[r];
    c[base + 12 + r] = 0.0;
  }
  c[base + 15] = 1.0;
}
// Accumulates gradients into the 3x4 top block; the bottom row is left untouched.
void acc_D(uint base, mat3 gR, vec3 gt) {
  for (int r = 0; r < 3; ++r) {
    for (int k = 0; k < 3; ++k) d[base + r * 4 + k] += gR[k][r];
    d[base + r * 4 + 3] += gt[r];
  }
}
void acc_E(uint base, mat3 gR, vec3 gt) {
  for (int r = 0; r < 3; ++r) {
    for (int k = 0; k < 3; ++k) e[base + r * 4 + k] += gR[k][r];
    e[base + r * 4 + 3] += gt[r];
  }
}

mat3 rot_x(float q) { float cq = cos(q), sq = sin(q); return mat3(1, 0, 0, 0, cq, sq, 0, -sq, cq); }
mat3 rot_y(float q) { float cq = cos(q), sq = sin(q); return mat3(cq, 0, -sq, 0, 1, 0, sq, 0, cq); }
mat3 rot_z(float q) { float cq = cos(q), sq = sin(q); return mat3(cq, sq, 0, -sq, cq, 0, 0, 0, 1); }
mat3 drot_x(float q) { float cq = cos(q), sq = sin(q); return mat3(0, 0, 0, 0, -sq, cq, 0, -cq, -sq); }
mat3 drot_y(float q) { float cq = cos(q), sq = sin(q); return mat3(-sq, 0, -cq, 0, 0, 0, cq, 0, -sq); }
mat3 drot_z(float q) { float cq = cos(q), sq = sin(q); return mat3(-sq, cq, 0, -cq, -sq, 0, 0, 0, 0); }

void main() {
  uint i = linear_id();
  if (i >= p.n) return;
  uint v6 = i * 6, m = i * 16;
  if (OP == 0 || OP == 1) {
    vec3 v = vec3(a[v6], a[v6 + 1], a[v6 + 2]), w = vec3(a[v6 + 3], a[v6 + 4], a[v6 + 5]);
    if (OP == 0) {
      mat3 R;
      vec3 t;
      se3_exp(v, w, R, t);
      store_T(m, R, t);
    } else {
      vec3 gv, gw;
      se3_exp_vjp(v, w, load_R(1, m), load_t(1, m), gv, gw);
      for (int k = 0; k < 3; ++k) { c[v6 + k] += gv[k]; c[v6 + 3 + k] += gw[k]; }
    }
  } else if (OP == 2 || OP == 3) {
    vec3 t = 0.01 * vec3(a[v6], a[v6 + 1], a[v6 + 2]);
    vec3 q = 0.01 * vec3(a[v6 + 3], a[v6 + 4], a[v6 + 5]);
    mat3 X = rot_x(q.x), Y = rot_y(q.y), Z = rot_z(q.z);
    if (OP == 2) {
      store_T(m, X * Y * Z, t);
    } else {
      mat3 gR = load_R(1, m);
      vec3 gt = load_t(1, m);
      for (int k = 0; k < 3; ++k) c[v6 + k] += 0.01 * gt[k];
      c[v6 + 3] += 0.01 * se3_inner(gR, drot_x(q.x) * Y * Z);
      c[v6 + 4] += 0.01 * se3_inner(gR, X * drot_y(q.y) * Z);
      c[v6 + 5] += 0.01 * se3_inner(gR, X * Y * drot_z(q.z));
    }
  } else if (OP == 4 || OP == 5) {
    mat3 RA = load_R(0, m), RB = load_R(1, m);
    vec3 tA = load_t(0, m), tB = load_t(1, m);
    if (OP == 4) {
      store_T(m, RA * RB, RA * tB + tA);
    } else {
      mat3 gR = load_R(2, m);
      vec3 gt = load_t(2, m);
      // C = (RA RB, RA tB + tA)
      acc_D(m, gR * transpose(RB) + outerProduct(gt, tB), gt);
      acc_E(m, transpose(RA) * gR, transpose(RA) * gt);
    }
  } else {
    mat3 R = load_R(0, m);
    vec3 t = load_t(0, m);
    if (OP == 6) {
      store_T(m, transpose(R), -(transpose(R) * t));
    } else {
      // A^-1 = (R^T, -R^T t)
      mat3 gRi = load_R(1, m);
      vec3 gti = load_t(1, m);
      mat3 gR = transpose(gRi) - outerProduct(t, gti);
      vec3 gt = -(R * gti);
      for (int r = 0; r < 3; ++r) {
        for (int k = 0; k < 3; ++k) c[m + r * 4 + k] += gR[k][r];
        c[m + r * 4 + 3] += gt[r];
      }
    }
  }
}
