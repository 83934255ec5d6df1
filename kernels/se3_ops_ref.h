#pragma once
// Double references for kernels/se3 (batched SE(3) ops on row-major 4x4 poses). Each function
// handles one pose; Pose = 16 numbers, row-major, bottom row (0,0,0,1). Backward functions
// ACCUMULATE into their gradient arguments, like the device ops.
#include <array>
#include <cmath>

#include "kernels/se3_ref.h"

namespace vkdba::ref {

template <class T>
using Pose = std::array<T, 16>;

template <class T>
M3<T> pose_R(const Pose<T>& P) {
  return {P[0], P[1], P[2], P[4], P[5], P[6], P[8], P[9], P[10]};
}
template <class T>
V3<T> pose_t(const Pose<T>& P) {
  return {P[3], P[7], P[11]};
}
template <class T>
Pose<T> make_pose(const M3<T>& R, const V3<T>& t) {
  return {R[0], R[1], R[2], t[0], R[3], R[4], R[5], t[1], R[6], R[7], R[8], t[2], 0, 0, 0, 1};
}
template <class T>
M3<T> transpose3(const M3<T>& a) {
  return {a[0], a[3], a[6], a[1], a[4], a[7], a[2], a[5], a[8]};
}
template <class T>
V3<T> matvec(const M3<T>& a, const V3<T>& v) {
  return {a[0] * v[0] + a[1] * v[1] + a[2] * v[2], a[3] * v[0] + a[4] * v[1] + a[5] * v[2],
          a[6] * v[0] + a[7] * v[1] + a[8] * v[2]};
}
template <class T>
void acc_pose(Pose<T>& g, const M3<T>& gR, const V3<T>& gt) {
  for (int r = 0; r < 3; ++r) {
    for (int k = 0; k < 3; ++k) g[4 * r + k] += gR[3 * r + k];
    g[4 * r + 3] += gt[r];
  }
}

template <class T>
Pose<T> se3_exp_pose(const std::array<T, 6>& xi) {
  M3<T> R;
  V3<T> t;
  se3_exp<T>({xi[0], xi[1], xi[2]}, {xi[3], xi[4], xi[5]}, R, t);
  return make_pose(R, t);
}
template <class T>
void se3_exp_pose_backward(const std::array<T, 6>& xi, const Pose<T>& gT, std::array<T, 6>& gxi) {
  V3<T> gv, gw;
  se3_exp_vjp<T>({xi[0], xi[1], xi[2]}, {xi[3], xi[4], xi[5]}, pose_R(gT), pose_t(gT), gv, gw);
  for (int k = 0; k < 3; ++k) {
    gxi[k] += gv[k];
    gxi[3 + k] += gw[k];
  }
}

// Elementary rotations and their derivatives with respect to the angle.
template <class T>
M3<T> rot_axis(int axis, T q, bool derivative) {
  T c = std::cos(q), s = std::sin(q);
  if (derivative) {
    T dc = -s, ds = c;
    if (axis == 0) return {0, 0, 0, 0, dc, -ds, 0, ds, dc};
    if (axis == 1) return {dc, 0, ds, 0, 0, 0, -ds, 0, dc};
    return {dc, -ds, 0, ds, dc, 0, 0, 0, 0};
  }
  if (axis == 0) return {1, 0, 0, 0, c, -s, 0, s, c};
  if (axis == 1) return {c, 0, s, 0, 1, 0, -s, 0, c};
  return {c, -s, 0, s, c, 0, 0, 0, 1};
}

template <class T>
Pose<T> pose_vec_pose(const std::array<T, 6>& p) {
  M3<T> R = matmul(matmul(rot_axis<T>(0, T(0.01) * p[3], false), rot_axis<T>(1, T(0.01) * p[4], false)),
                   rot_axis<T>(2, T(0.01) * p[5], false));
  return make_pose(R, V3<T>{T(0.01) * p[0], T(0.01) * p[1], T(0.01) * p[2]});
}
template <class T>
void pose_vec_pose_backward(const std::array<T, 6>& p, const Pose<T>& gT, std::array<T, 6>& gp) {
  M3<T> gR = pose_R(gT);
  for (int k = 0; k < 3; ++k) gp[k] += T(0.01) * gT[4 * k + 3];
  for (int a = 0; a < 3; ++a) {
    M3<T> M{1, 0, 0, 0, 1, 0, 0, 0, 1};
    for (int b = 0; b < 3; ++b) M = matmul(M, rot_axis<T>(b, T(0.01) * p[3 + b], a == b));
    T s = 0;
    for (int i = 0; i < 9; ++i) s += gR[i] * M[i];
    gp[3 + a] += T(0.01) * s;
  }
}

template <class T>
Pose<T> compose_pose(const Pose<T>& A, const Pose<T>& B) {
  M3<T> RA = pose_R(A);
  V3<T> tB = matvec(RA, pose_t(B)), tA = pose_t(A);
  return make_pose(matmul(RA, pose_R(B)), V3<T>{tB[0] + tA[0], tB[1] + tA[1], tB[2] + tA[2]});
}
template <class T>
void compose_pose_backward(const Pose<T>& A, const Pose<T>& B, const Pose<T>& gC, Pose<T>& gA, Pose<T>& gB) {
  M3<T> RA = pose_R(A), RB = pose_R(B), gR = pose_R(gC);
  V3<T> tB = pose_t(B), gt = pose_t(gC);
  M3<T> gRA = matmul(gR, transpose3(RB));
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) gRA[3 * i + j] += gt[i] * tB[j];
  acc_pose(gA, gRA, gt);
  acc_pose(gB, matmul(transpose3(RA), gR), matvec(transpose3(RA), gt));
}

template <class T>
Pose<T> inverse_pose(const Pose<T>& A) {
  M3<T> Rt = transpose3(pose_R(A));
  V3<T> t = matvec(Rt, pose_t(A));
  return make_pose(Rt, V3<T>{-t[0], -t[1], -t[2]});
}
template <class T>
void inverse_pose_backward(const Pose<T>& A, const Pose<T>& gAinv, Pose<T>& gA) {
  M3<T> R = pose_R(A), gR = transpose3(pose_R(gAinv));
  V3<T> t = pose_t(A), gti = pose_t(gAinv), gt = matvec(R, gti);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) gR[3 * i + j] -= t[i] * gti[j];
  acc_pose(gA, gR, V3<T>{-gt[0], -gt[1], -gt[2]});
}

}  // namespace vkdba::ref
