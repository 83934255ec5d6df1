#pragma once
// SE(3) exponential map and its vector-Jacobian product, in any scalar type (double for the
// CPU references). shaders/include/se3.glsl is the same math in GLSL, term for term.
// Tangent xi = (v, w): translation part first, then rotation, the order of every 6-vector in the BA layer.
// exp(xi) = (R, t): R = I + A W + B W^2, t = V v, V = I + B W + C W^2, W = [w]x, s = |w|^2,
// A = sin(th)/th, B = (1 - cos th)/th^2, C = (th - sin th)/th^3; Taylor series near th = 0.
#include <array>
#include <cmath>

namespace vkdba::ref {

template <class T>
using M3 = std::array<T, 9>;  // row-major
template <class T>
using V3 = std::array<T, 3>;

template <class T>
M3<T> hat(const V3<T>& w) {
  return {0, -w[2], w[1], w[2], 0, -w[0], -w[1], w[0], 0};
}
template <class T>
M3<T> matmul(const M3<T>& a, const M3<T>& b) {
  M3<T> c{};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 3; ++k) c[3 * i + j] += a[3 * i + k] * b[3 * k + j];
  return c;
}

// A, B, C and their derivatives with respect to s = th^2.
template <class T>
void se3_coeffs(T s, T& A, T& B, T& C, T& dA, T& dB, T& dC) {
  if (s < T(0.1)) {
    A = 1 - s / 6 + s * s / 120 - s * s * s / 5040;
    B = T(0.5) - s / 24 + s * s / 720 - s * s * s / 40320;
    C = T(1) / 6 - s / 120 + s * s / 5040 - s * s * s / 362880;
    dA = -T(1) / 6 + s / 60 - s * s / 1680;
    dB = -T(1) / 24 + s / 360 - s * s / 13440;
    dC = -T(1) / 120 + s / 2520 - s * s / 120960;
    return;
  }
  using std::cos;
  using std::sin;
  using std::sqrt;
  T th = sqrt(s), sn = sin(th), cs = cos(th);
  A = sn / th;
  B = (1 - cs) / s;
  C = (th - sn) / (s * th);
  dA = (th * cs - sn) / (2 * s * th);
  dB = (th * sn - 2 * (1 - cs)) / (2 * s * s);
  dC = ((1 - cs) * th - 3 * (th - sn)) / (2 * s * s * th);
}

template <class T>
void se3_exp(const V3<T>& v, const V3<T>& w, M3<T>& R, V3<T>& t) {
  T s = w[0] * w[0] + w[1] * w[1] + w[2] * w[2], A, B, C, dA, dB, dC;
  se3_coeffs(s, A, B, C, dA, dB, dC);
  M3<T> W = hat(w), W2 = matmul(W, W), V{};
  for (int i = 0; i < 9; ++i) {
    T I = (i % 4 == 0) ? T(1) : T(0);
    R[i] = I + A * W[i] + B * W2[i];
    V[i] = I + B * W[i] + C * W2[i];
  }
  for (int i = 0; i < 3; ++i) t[i] = V[3 * i] * v[0] + V[3 * i + 1] * v[1] + V[3 * i + 2] * v[2];
}

// Given dL/dR (gR) and dL/dt (gt) at (R, t) = exp(v, w), returns dL/dv and dL/dw.
template <class T>
void se3_exp_vjp(const V3<T>& v, const V3<T>& w, const M3<T>& gR, const V3<T>& gt, V3<T>& gv, V3<T>& gw) {
  T s = w[0] * w[0] + w[1] * w[1] + w[2] * w[2], A, B, C, dA, dB, dC;
  se3_coeffs(s, A, B, C, dA, dB, dC);
  M3<T> W = hat(w), W2 = matmul(W, W), V{};
  for (int i = 0; i < 9; ++i) V[i] = ((i % 4 == 0) ? T(1) : T(0)) + B * W[i] + C * W2[i];
  for (int j = 0; j < 3; ++j) gv[j] = V[j] * gt[0] + V[3 + j] * gt[1] + V[6 + j] * gt[2];
  // G = gt v^T turns the t-term into a matrix inner product: <gt, dV v> = <G, dV>.
  M3<T> G{};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) G[3 * i + j] = gt[i] * v[j];
  for (int k = 0; k < 3; ++k) {
    V3<T> e{0, 0, 0};
    e[k] = 1;
    M3<T> E = hat(e), EW = matmul(E, W), WE = matmul(W, E);
    T ds = 2 * w[k], acc = 0;
    for (int i = 0; i < 9; ++i) {
      T dR = dA * ds * W[i] + A * E[i] + dB * ds * W2[i] + B * (EW[i] + WE[i]);
      T dV = dB * ds * W[i] + B * E[i] + dC * ds * W2[i] + C * (EW[i] + WE[i]);
      acc += gR[i] * dR + G[i] * dV;
    }
    gw[k] = acc;
  }
}

}  // namespace vkdba::ref
