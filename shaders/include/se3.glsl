// SE(3) exponential map and its vector-Jacobian product; kernels/se3_ref.h is the same math in
// double. xi = (v, w), translation first. GLSL matrices are column-major: R[c][r].
#ifndef VKDBA_SE3_GLSL
#define VKDBA_SE3_GLSL

mat3 se3_hat(vec3 w) { return mat3(0, w.z, -w.y, -w.z, 0, w.x, w.y, -w.x, 0); }

// A, B, C of the exponential and their derivatives with respect to s = |w|^2.
void se3_coeffs(float s, out float A, out float B, out float C, out float dA, out float dB, out float dC) {
  if (s < 0.1) {
    A = 1.0 - s / 6.0 + s * s / 120.0 - s * s * s / 5040.0;
    B = 0.5 - s / 24.0 + s * s / 720.0 - s * s * s / 40320.0;
    C = 1.0 / 6.0 - s / 120.0 + s * s / 5040.0 - s * s * s / 362880.0;
    dA = -1.0 / 6.0 + s / 60.0 - s * s / 1680.0;
    dB = -1.0 / 24.0 + s / 360.0 - s * s / 13440.0;
    dC = -1.0 / 120.0 + s / 2520.0 - s * s / 120960.0;
    return;
  }
  float th = sqrt(s), sn = sin(th), cs = cos(th);
  A = sn / th;
  B = (1.0 - cs) / s;
  C = (th - sn) / (s * th);
  dA = (th * cs - sn) / (2.0 * s * th);
  dB = (th * sn - 2.0 * (1.0 - cs)) / (2.0 * s * s);
  dC = ((1.0 - cs) * th - 3.0 * (th - sn)) / (2.0 * s * s * th);
}

void se3_exp(vec3 v, vec3 w, out mat3 R, out vec3 t) {
  float A, B, C, dA, dB, dC;
  se3_coeffs(dot(w, w), A, B, C, dA, dB, dC);
  mat3 W = se3_hat(w), W2 = W * W;
  R = mat3(1.0) + A * W + B * W2;
  t = (mat3(1.0) + B * W + C * W2) * v;
}

float se3_inner(mat3 a, mat3 b) { return dot(a[0], b[0]) + dot(a[1], b[1]) + dot(a[2], b[2]); }

// Given dL/dR (gR) and dL/dt (gt) at (R, t) = exp(v, w): dL/dv (gv) and dL/dw (gw).
void se3_exp_vjp(vec3 v, vec3 w, mat3 gR, vec3 gt, out vec3 gv, out vec3 gw) {
  float A, B, C, dA, dB, dC;
  se3_coeffs(dot(w, w), A, B, C, dA, dB, dC);
  mat3 W = se3_hat(w), W2 = W * W;
  mat3 V = mat3(1.0) + B * W + C * W2;
  gv = transpose(V) * gt;
  mat3 G = outerProduct(gt, v);  // <gt, dV v> = <G, dV>
  for (int k = 0; k < 3; ++k) {
    vec3 e = vec3(0.0);
    e[k] = 1.0;
    mat3 E = se3_hat(e), S = E * W + W * E;
    float ds = 2.0 * w[k];
    mat3 dR = (dA * ds) * W + A * E + (dB * ds) * W2 + B * S;
    mat3 dV = (dB * ds) * W + B * E + (dC * ds) * W2 + C * S;
    gw[k] = se3_inner(gR, dR) + se3_inner(G, dV);
  }
}

#endif
