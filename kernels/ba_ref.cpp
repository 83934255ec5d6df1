#include "kernels/ba_ref.h"

#include <algorithm>
#include <array>
#include <cmath>

#include "host/common/error.h"
#include "kernels/avgpool_ref.h"
#include "kernels/resample_ref.h"
#include "kernels/se3_ref.h"

namespace vkdba::ref {

namespace {

// ---- bilinear sampling: x0 = min(floor(x), W-2), so an integer sample takes the right-hand
// derivative (spec). Maps need H, W >= 2.
struct Bil {
  int i0 = 0, j0 = 0;
  double ax = 0, ay = 0;  // fractional parts
};
Bil bil(double x, double y, int H, int W) {
  Bil b;
  b.j0 = std::min(static_cast<int>(std::floor(x)), W - 2);
  b.i0 = std::min(static_cast<int>(std::floor(y)), H - 2);
  b.ax = x - b.j0;
  b.ay = y - b.i0;
  return b;
}
// Value and derivatives of the bilinear interpolation of map at(i, j).
template <class F>
void sample(const Bil& b, const F& at, double& v, double& dx, double& dy) {
  double v00 = at(b.i0, b.j0), v01 = at(b.i0, b.j0 + 1), v10 = at(b.i0 + 1, b.j0), v11 = at(b.i0 + 1, b.j0 + 1);
  v = (1 - b.ay) * ((1 - b.ax) * v00 + b.ax * v01) + b.ay * ((1 - b.ax) * v10 + b.ax * v11);
  dx = (1 - b.ay) * (v01 - v00) + b.ay * (v11 - v10);
  dy = (1 - b.ax) * (v10 - v00) + b.ax * (v11 - v01);
}
// The adjoint: add g times each corner weight through add(i, j, value).
template <class F>
void scatter(const Bil& b, double g, const F& add) {
  add(b.i0, b.j0, g * (1 - b.ay) * (1 - b.ax));
  add(b.i0, b.j0 + 1, g * (1 - b.ay) * b.ax);
  add(b.i0 + 1, b.j0, g * b.ay * (1 - b.ax));
  add(b.i0 + 1, b.j0 + 1, g * b.ay * b.ax);
}

// One feature plane and its central-difference gradient maps (border replicated).
struct Plane {
  const double* f;
  int H, W;
  double F(int i, int j) const { return f[i * W + j]; }
  double Gx(int i, int j) const { return 0.5 * (F(i, std::min(j + 1, W - 1)) - F(i, std::max(j - 1, 0))); }
  double Gy(int i, int j) const { return 0.5 * (F(std::min(i + 1, H - 1), j) - F(std::max(i - 1, 0), j)); }
};
struct GPlane {
  double* g;
  int H, W;
  void F(int i, int j, double v) const { g[i * W + j] += v; }
  void Gx(int i, int j, double v) const {
    g[i * W + std::min(j + 1, W - 1)] += 0.5 * v;
    g[i * W + std::max(j - 1, 0)] -= 0.5 * v;
  }
  void Gy(int i, int j, double v) const {
    g[std::min(i + 1, H - 1) * W + j] += 0.5 * v;
    g[std::max(i - 1, 0) * W + j] -= 0.5 * v;
  }
};

using V3d = std::array<double, 3>;
V3d cross(const V3d& a, const V3d& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
double dot3(const V3d& a, const V3d& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

// Projection of pixel (i, j) at depth d through pose T (row-major 4x4) with level intrinsics K.
struct Geo {
  bool valid = false;
  V3d q{}, a{}, X{}, P0{}, P1{};
  double u = 0, v = 0;
  Bil b;
};
Geo geometry(const double* K, const double* T, double d, int i, int j, int H, int W, double z_min) {
  Geo g;
  const double fx = K[0], cx = K[2], fy = K[4], cy = K[5];
  g.q = {(j - cx) / fx, (i - cy) / fy, 1.0};
  for (int r = 0; r < 3; ++r) g.a[r] = T[4 * r] * g.q[0] + T[4 * r + 1] * g.q[1] + T[4 * r + 2] * g.q[2];
  for (int r = 0; r < 3; ++r) g.X[r] = d * g.a[r] + T[4 * r + 3];
  const double Z = g.X[2];
  if (!(Z > z_min)) return g;
  g.u = fx * g.X[0] / Z + cx;
  g.v = fy * g.X[1] / Z + cy;
  if (!(g.u >= 0 && g.u <= W - 1 && g.v >= 0 && g.v <= H - 1)) return g;
  g.valid = true;
  g.P0 = {fx / Z, 0, -fx * g.X[0] / (Z * Z)};
  g.P1 = {0, fy / Z, -fy * g.X[1] / (Z * Z)};
  g.b = bil(g.u, g.v, H, W);
  return g;
}

// Everything one step computes for one batch element.
struct Calc {
  int N = 0, S6 = 0;
  Vec h, e, w;          // raw per-pixel terms: [N], [N], [N, 6S]
  Vec hp, ep, ht;       // after the prior: h', e'; damped h~
  Vec H, g;             // [S, 36], [6S]
  Vec abs;              // [C] sum |r| over valid pairs
  double cnt = 0, sumh = 0, cost = 0, hbar = 0, lambda = 0;
  Vec m;                // [C] MLP input
  Vec M, L, bvec, dxi;  // [6S, 6S], [6S, 6S], [6S], [6S]
  Vec dd_raw, dd;       // per pixel: the solved and the bounded step
};

void accumulate(const BALevel& lv, int b, const double* d, const double* T, const BAOptions& o, Calc& c) {
  const int S = lv.S, C = lv.C, H = lv.H, W = lv.W, N = H * W, S6 = 6 * S;
  c.N = N;
  c.S6 = S6;
  c.h.assign(N, 0);
  c.e.assign(N, 0);
  c.w.assign(static_cast<size_t>(N) * S6, 0);
  c.H.assign(36 * S, 0);
  c.g.assign(S6, 0);
  c.abs.assign(C, 0);
  c.cnt = c.sumh = c.cost = 0;
  const double* K = &lv.K[9 * b];
  for (int p = 0; p < N; ++p) {
    const int i = p / W, j = p % W;
    for (int s = 0; s < S; ++s) {
      Geo G = geometry(K, T + 16 * s, d[p], i, j, H, W, o.z_min);
      if (!G.valid) continue;
      c.cnt += 1;
      for (int ch = 0; ch < C; ++ch) {
        Plane pl{&lv.fs[((static_cast<size_t>(b) * S + s) * C + ch) * N], H, W};
        double f, fdx, fdy, gx, gxx, gxy, gy, gyx, gyy;
        sample(G.b, [&](int a, int bb) { return pl.F(a, bb); }, f, fdx, fdy);
        sample(G.b, [&](int a, int bb) { return pl.Gx(a, bb); }, gx, gxx, gxy);
        sample(G.b, [&](int a, int bb) { return pl.Gy(a, bb); }, gy, gyx, gyy);
        const double r = f - lv.ft[(static_cast<size_t>(b) * C + ch) * N + p];
        V3d B3{gx * G.P0[0] + gy * G.P1[0], gx * G.P0[1] + gy * G.P1[1], gx * G.P0[2] + gy * G.P1[2]};
        V3d Jr = cross(G.X, B3);
        double J[6] = {B3[0], B3[1], B3[2], Jr[0], Jr[1], Jr[2]};
        const double Jd = dot3(B3, G.a);
        for (int x = 0; x < 6; ++x) {
          for (int y = 0; y < 6; ++y) c.H[36 * s + 6 * x + y] += J[x] * J[y];
          c.g[6 * s + x] += J[x] * r;
          c.w[static_cast<size_t>(p) * S6 + 6 * s + x] += J[x] * Jd;
        }
        c.h[p] += Jd * Jd;
        c.e[p] += Jd * r;
        c.abs[ch] += std::abs(r);
        c.cost += r * r;
      }
    }
    c.sumh += c.h[p];
  }
}

// Cholesky M = L L^T in place (lower), pivots floored relative to the diagonal so round-off in
// a near-singular M gives a large finite step rather than NaN.
void cholesky(const Vec& M, int n, Vec& L) {
  L.assign(static_cast<size_t>(n) * n, 0);
  for (int j = 0; j < n; ++j) {
    double piv = M[j * n + j];
    for (int k = 0; k < j; ++k) piv -= L[j * n + k] * L[j * n + k];
    piv = std::max(piv, 1e-7 * std::abs(M[j * n + j]) + 1e-30);
    const double ljj = std::sqrt(piv);
    L[j * n + j] = ljj;
    for (int i = j + 1; i < n; ++i) {
      double v = M[i * n + j];
      for (int k = 0; k < j; ++k) v -= L[i * n + k] * L[j * n + k];
      L[i * n + j] = v / ljj;
    }
  }
}
// x = (L L^T)^-1 rhs.
Vec chol_solve(const Vec& L, int n, const Vec& rhs) {
  Vec z(n), x(n);
  for (int i = 0; i < n; ++i) {
    double v = rhs[i];
    for (int k = 0; k < i; ++k) v -= L[i * n + k] * z[k];
    z[i] = v / L[i * n + i];
  }
  for (int i = n - 1; i >= 0; --i) {
    double v = z[i];
    for (int k = i + 1; k < n; ++k) v -= L[k * n + i] * x[k];
    x[i] = v / L[i * n + i];
  }
  return x;
}

void step_forward(const BALevel& lv, int b, const Vec& mlp, const double* d, const double* d0, const double* T,
                  const BAOptions& o, Calc& c) {
  accumulate(lv, b, d, T, o, c);
  const int N = c.N, S6 = c.S6, S = lv.S, C = lv.C;
  c.hbar = c.sumh / N;
  const double mu = o.depth_prior;
  c.m.assign(C, 0);
  for (int ch = 0; ch < C; ++ch) c.m[ch] = c.abs[ch] / std::max(c.cnt, 1.0);
  c.lambda = ba_mlp_forward(mlp, C, c.m.data(), o.lambda_min);
  const double lam = c.lambda;
  c.hp.resize(N);
  c.ep.resize(N);
  c.ht.resize(N);
  c.M.assign(static_cast<size_t>(S6) * S6, 0);
  c.bvec = c.g;
  for (int s = 0; s < S; ++s)
    for (int x = 0; x < 6; ++x)
      for (int y = 0; y < 6; ++y) {
        double v = c.H[36 * s + 6 * x + y];
        if (x == y) v += lam * v + o.eps;
        c.M[(6 * s + x) * S6 + 6 * s + y] = v;
      }
  for (int p = 0; p < N; ++p) {
    c.hp[p] = c.h[p] + mu * c.hbar;
    c.ep[p] = c.e[p] + mu * c.hbar * (d[p] - d0[p]);
    c.ht[p] = (1 + lam) * c.hp[p] + o.eps;
    const double* wp = &c.w[static_cast<size_t>(p) * S6];
    for (int x = 0; x < S6; ++x) {
      for (int y = 0; y < S6; ++y) c.M[x * S6 + y] -= wp[x] * wp[y] / c.ht[p];
      c.bvec[x] -= wp[x] * c.ep[p] / c.ht[p];
    }
  }
  cholesky(c.M, S6, c.L);
  c.dxi = chol_solve(c.L, S6, c.bvec);
  for (double& v : c.dxi) v = -v;
  c.dd_raw.resize(N);
  c.dd.resize(N);
  for (int p = 0; p < N; ++p) {
    const double* wp = &c.w[static_cast<size_t>(p) * S6];
    double v = c.ep[p];
    for (int x = 0; x < S6; ++x) v += wp[x] * c.dxi[x];
    c.dd_raw[p] = -v / c.ht[p];
    if (!o.bounded())
      c.dd[p] = c.dd_raw[p];
    else if (d[p] == 0)
      c.dd[p] = 0;
    else {
      const double sc = o.tau * d[p];
      c.dd[p] = sc * std::tanh(c.dd_raw[p] / sc);
    }
  }
}

// T_new = exp(xi) T for one source (row-major 4x4).
void pose_update(const double* xi, const double* T, double* Tn) {
  M3<double> R;
  V3<double> t;
  se3_exp<double>({xi[0], xi[1], xi[2]}, {xi[3], xi[4], xi[5]}, R, t);
  for (int r = 0; r < 3; ++r) {
    for (int cc = 0; cc < 4; ++cc) {
      double v = 0;
      for (int k = 0; k < 3; ++k) v += R[3 * r + k] * T[4 * k + cc];
      Tn[4 * r + cc] = v + (cc == 3 ? t[r] : 0.0);
    }
  }
  Tn[12] = Tn[13] = Tn[14] = 0;
  Tn[15] = 1;
}

// Backward of the pose composition T_new = E T, E = exp(dxi): writes gT (S*16) from gTn and
// returns dL/ddxi.
Vec pose_update_backward(const BALevel& lv, const Calc& c, const double* T, const double* gTn, double* gT) {
  const int S6 = c.S6, S = lv.S;
  Vec gdxi(S6, 0);
  for (int s = 0; s < S; ++s) {
    M3<double> Re;
    V3<double> te;
    se3_exp<double>({c.dxi[6 * s], c.dxi[6 * s + 1], c.dxi[6 * s + 2]},
                    {c.dxi[6 * s + 3], c.dxi[6 * s + 4], c.dxi[6 * s + 5]}, Re, te);
    const double* Ts = T + 16 * s;
    const double* G = gTn + 16 * s;
    M3<double> gRe{};
    V3<double> gte{G[3], G[7], G[11]};
    for (int r = 0; r < 3; ++r)
      for (int k = 0; k < 3; ++k) {
        double v = 0;
        for (int cc = 0; cc < 4; ++cc) v += G[4 * r + cc] * Ts[4 * k + cc];  // gRn R^T + gtn t^T
        gRe[3 * r + k] = v;
      }
    for (int k = 0; k < 3; ++k)
      for (int cc = 0; cc < 4; ++cc) {
        double v = 0;
        for (int r = 0; r < 3; ++r) v += Re[3 * r + k] * G[4 * r + cc];  // Re^T [gRn | gtn]
        gT[16 * s + 4 * k + cc] = v;
      }
    for (int k = 12; k < 16; ++k) gT[16 * s + k] = 0;
    V3<double> gv, gw;
    se3_exp_vjp<double>({c.dxi[6 * s], c.dxi[6 * s + 1], c.dxi[6 * s + 2]},
                        {c.dxi[6 * s + 3], c.dxi[6 * s + 4], c.dxi[6 * s + 5]}, gRe, gte, gv, gw);
    for (int k = 0; k < 3; ++k) {
      gdxi[6 * s + k] = gv[k];
      gdxi[6 * s + 3 + k] = gw[k];
    }
  }
  return gdxi;
}

// The gradients of the per-pixel terms and the pose blocks, for the accumulation's backward.
struct TermGrads {
  Vec gh, ge, gw;  // dL/dh, dL/de (N each), dL/dw (N x 6S)
  Vec gH, gg;      // dL/dH_ss (S x 36), dL/dg (6S)
  Vec gm;          // dL/dm, the MLP's input statistics (C)
};

// Backward of the accumulation: residuals, Jacobians and the geometry behind them, into gd,
// gT and the feature gradients.
void accumulation_backward(const BALevel& lv, int b, const double* d, const double* T, const BAOptions& o,
                           const Calc& c, const TermGrads& tg, double* gd, double* gT, BALevelGrads& gr) {
  const int N = c.N, S6 = c.S6, S = lv.S, C = lv.C, H = lv.H, W = lv.W;
  const Vec &gh = tg.gh, &ge = tg.ge, &gw = tg.gw, &gH = tg.gH, &gg = tg.gg, &gm = tg.gm;
  const double inv_cnt = 1.0 / std::max(c.cnt, 1.0);
  const double* K = &lv.K[9 * b];
  const double fx = K[0], fy = K[4];
  for (int p = 0; p < N; ++p) {
    const int i = p / W, j = p % W;
    for (int s = 0; s < S; ++s) {
      const double* Ts = T + 16 * s;
      Geo G = geometry(K, Ts, d[p], i, j, H, W, o.z_min);
      if (!G.valid) continue;
      const double* gws = &gw[static_cast<size_t>(p) * S6 + 6 * s];
      V3d gX{}, ga{};
      double gP0[3] = {0, 0, 0}, gP1[3] = {0, 0, 0}, gu = 0, gv = 0;
      for (int ch = 0; ch < C; ++ch) {
        const size_t off = ((static_cast<size_t>(b) * S + s) * C + ch) * N;
        Plane pl{&lv.fs[off], H, W};
        GPlane gp{&gr.fs[off], H, W};
        double f, fdx, fdy, gx, gxx, gxy, gy, gyx, gyy;
        sample(G.b, [&](int a, int bb) { return pl.F(a, bb); }, f, fdx, fdy);
        sample(G.b, [&](int a, int bb) { return pl.Gx(a, bb); }, gx, gxx, gxy);
        sample(G.b, [&](int a, int bb) { return pl.Gy(a, bb); }, gy, gyx, gyy);
        const size_t toff = (static_cast<size_t>(b) * C + ch) * N + p;
        const double r = f - lv.ft[toff];
        V3d B3{gx * G.P0[0] + gy * G.P1[0], gx * G.P0[1] + gy * G.P1[1], gx * G.P0[2] + gy * G.P1[2]};
        V3d Jr = cross(G.X, B3);
        double J[6] = {B3[0], B3[1], B3[2], Jr[0], Jr[1], Jr[2]};
        const double Jd = dot3(B3, G.a);
        const double sgn = r > 0 ? 1.0 : (r < 0 ? -1.0 : 0.0);
        double gr_c = ge[p] * Jd + gm[ch] * inv_cnt * sgn;
        for (int x = 0; x < 6; ++x) gr_c += J[x] * gg[6 * s + x];
        double ggx = 0, ggy = 0;
        if (!o.stop_grad_jacobian) {
          double gJ[6];
          double gJd = 2 * gh[p] * Jd + ge[p] * r;
          for (int x = 0; x < 6; ++x) {
            double v = r * gg[6 * s + x] + Jd * gws[x];
            for (int z = 0; z < 6; ++z) v += 2 * J[z] * gH[36 * s + 6 * z + x];
            gJ[x] = v;
            gJd += J[x] * gws[x];
          }
          V3d gJr{gJ[3], gJ[4], gJ[5]};
          V3d cx = cross(gJr, G.X);
          V3d gB{gJ[0] + cx[0] + gJd * G.a[0], gJ[1] + cx[1] + gJd * G.a[1], gJ[2] + cx[2] + gJd * G.a[2]};
          V3d bx = cross(B3, gJr);
          for (int k = 0; k < 3; ++k) {
            gX[k] += bx[k];
            ga[k] += B3[k] * gJd;
            gP0[k] += gx * gB[k];
            gP1[k] += gy * gB[k];
          }
          ggx = dot3(gB, G.P0);
          ggy = dot3(gB, G.P1);
        }
        gu += gr_c * fdx + ggx * gxx + ggy * gyx;
        gv += gr_c * fdy + ggx * gxy + ggy * gyy;
        scatter(G.b, gr_c, [&](int a, int bb, double v) { gp.F(a, bb, v); });
        if (ggx != 0) scatter(G.b, ggx, [&](int a, int bb, double v) { gp.Gx(a, bb, v); });
        if (ggy != 0) scatter(G.b, ggy, [&](int a, int bb, double v) { gp.Gy(a, bb, v); });
        gr.ft[toff] -= gr_c;
      }
      // P and (u, v) as functions of X.
      const double X = G.X[0], Y = G.X[1], Z = G.X[2], Z2 = Z * Z, Z3 = Z2 * Z;
      gX[0] += gP0[2] * (-fx / Z2) + gu * fx / Z;
      gX[1] += gP1[2] * (-fy / Z2) + gv * fy / Z;
      gX[2] += gP0[0] * (-fx / Z2) + gP0[2] * (2 * fx * X / Z3) + gP1[1] * (-fy / Z2) + gP1[2] * (2 * fy * Y / Z3) -
               gu * fx * X / Z2 - gv * fy * Y / Z2;
      // X = d (R q) + t, a = R q.
      double* gTs = gT + 16 * s;
      for (int r = 0; r < 3; ++r) {
        for (int k = 0; k < 3; ++k) gTs[4 * r + k] += (gX[r] * d[p] + ga[r]) * G.q[k];
        gTs[4 * r + 3] += gX[r];
      }
      gd[p] += dot3(gX, G.a);
    }
  }
}

// Backward of one step for one batch element. gdn, gTn: gradients of the step's outputs.
// Writes gd (N) and gT (S*16); accumulates gd0 and the feature / MLP gradients.
void step_backward(const BALevel& lv, int b, const Vec& mlp, const double* d, const double* d0, const double* T,
                   const BAOptions& o, const Calc& c, const double* gdn, const double* gTn, double* gd, double* gd0,
                   double* gT, BALevelGrads& gr) {
  const int N = c.N, S6 = c.S6, S = lv.S, C = lv.C;
  const double lam = c.lambda, mu = o.depth_prior;
  Vec gdxi = pose_update_backward(lv, c, T, gTn, gT);
  // Step bound and depth back-substitution.
  Vec gdd(N);
  for (int p = 0; p < N; ++p) {
    gd[p] = gdn[p];
    double g = gdn[p];
    if (o.bounded()) {
      if (d[p] == 0) {
        g = 0;
      } else {
        const double sc = o.tau * d[p], th = std::tanh(c.dd_raw[p] / sc), sech2 = 1 - th * th;
        gd[p] += gdn[p] * (o.tau * th - sech2 * c.dd_raw[p] / d[p]);
        g = gdn[p] * sech2;
      }
    }
    gdd[p] = g;
    const double* wp = &c.w[static_cast<size_t>(p) * S6];
    for (int x = 0; x < S6; ++x) gdxi[x] -= g * wp[x] / c.ht[p];
  }
  // dxi = -M^-1 b: y = M^-1 G, dL/db = -y, dL/dM = -(y dxi^T + dxi y^T) / 2.
  Vec y = chol_solve(c.L, S6, gdxi);
  Vec gM(static_cast<size_t>(S6) * S6);
  for (int x = 0; x < S6; ++x)
    for (int z = 0; z < S6; ++z) gM[x * S6 + z] = -0.5 * (y[x] * c.dxi[z] + c.dxi[x] * y[z]);
  // Per pixel: through M, b and dd to e', w, h~; then damping and the prior.
  TermGrads tg;
  Vec &gh = tg.gh, &ge = tg.ge, &gw = tg.gw;
  gh.resize(N), ge.resize(N), gw.resize(static_cast<size_t>(N) * S6);
  double glam = 0, ghbar = 0;
  for (int p = 0; p < N; ++p) {
    const double* wp = &c.w[static_cast<size_t>(p) * S6];
    const double ht = c.ht[p];
    double yw = 0, wMw = 0;
    for (int x = 0; x < S6; ++x) {
      yw += y[x] * wp[x];
      double Mw = 0;
      for (int z = 0; z < S6; ++z) Mw += gM[x * S6 + z] * wp[z];
      wMw += wp[x] * Mw;
      gw[static_cast<size_t>(p) * S6 + x] = (-gdd[p] * c.dxi[x] - 2 * Mw + y[x] * c.ep[p]) / ht;
    }
    const double gep = (-gdd[p] + yw) / ht;
    const double ght = -gdd[p] * c.dd_raw[p] / ht + (wMw - yw * c.ep[p]) / (ht * ht);
    const double ghp = (1 + lam) * ght;
    glam += ght * c.hp[p];
    ghbar += mu * (ghp + gep * (d[p] - d0[p]));
    gd[p] += gep * mu * c.hbar;
    gd0[p] -= gep * mu * c.hbar;
    gh[p] = ghp;
    ge[p] = gep;
  }
  for (int p = 0; p < N; ++p) gh[p] += ghbar / N;
  // Damped pose blocks: H~ = H + lambda diag(H) + eps I.
  Vec &gH = tg.gH, &gg = tg.gg;
  gH.resize(36 * S), gg.resize(S6);
  for (int s = 0; s < S; ++s)
    for (int x = 0; x < 6; ++x)
      for (int z = 0; z < 6; ++z) {
        double v = gM[(6 * s + x) * S6 + 6 * s + z];
        if (x == z) {
          glam += v * c.H[36 * s + 7 * x];
          v *= 1 + lam;
        }
        gH[36 * s + 6 * x + z] = v;
      }
  for (int x = 0; x < S6; ++x) gg[x] = -y[x];
  // Damping MLP.
  tg.gm.resize(C);
  ba_mlp_backward(mlp, C, c.m.data(), glam, gr.mlp, tg.gm.data());
  accumulation_backward(lv, b, d, T, o, c, tg, gd, gT, gr);
}

}  // namespace

void ba_level_intrinsics(const double* K, int W, int H, int Wl, int Hl, double* Kl) {
  const double sx = static_cast<double>(Wl) / W, sy = static_cast<double>(Hl) / H;
  for (int i = 0; i < 9; ++i) Kl[i] = 0;
  Kl[0] = sx * K[0];
  Kl[4] = sy * K[4];
  Kl[2] = sx * (K[2] + 0.5) - 0.5;
  Kl[5] = sy * (K[5] + 0.5) - 0.5;
  Kl[8] = 1;
}

// gx += v (gx sized to v when empty): the resizes' adjoints accumulate.
static void add_into(Vec& gx, const Vec& v) {
  gx.resize(v.size(), 0.0);
  for (size_t i = 0; i < v.size(); ++i) gx[i] += v[i];
}

// The MLP's hidden activations and its pre-ReLU output z; forward and backward share it.
static double mlp_hidden(const Vec& P, int C, const double* m, double* h1, double* h2) {
  BAMlpLayout l(C);
  const int Hd = kBAHidden;
  for (int o = 0; o < Hd; ++o) {
    double v = P[l.b0 + o];
    for (int c = 0; c < C; ++c) v += P[l.w0 + o * C + c] * m[c];
    h1[o] = std::max(v, 0.0);
  }
  for (int o = 0; o < Hd; ++o) {
    double v = P[l.b1 + o];
    for (int c = 0; c < Hd; ++c) v += P[l.w1 + o * Hd + c] * h1[c];
    h2[o] = std::max(v, 0.0);
  }
  double z = P[l.b2];
  for (int c = 0; c < Hd; ++c) z += P[l.w2 + c] * h2[c];
  return z;
}

double ba_mlp_forward(const Vec& P, int C, const double* m, double lambda_min) {
  double h1[kBAHidden], h2[kBAHidden];
  return std::max(mlp_hidden(P, C, m, h1, h2), 0.0) + lambda_min;
}

void ba_mlp_backward(const Vec& P, int C, const double* m, double g_lambda, Vec& G, double* g_m) {
  BAMlpLayout l(C);
  const int Hd = kBAHidden;
  G.resize(l.total, 0.0);
  double h1[kBAHidden], h2[kBAHidden], g1[kBAHidden], g2[kBAHidden];
  const double z = mlp_hidden(P, C, m, h1, h2);
  const double gz = z > 0 ? g_lambda : 0.0;
  G[l.b2] += gz;
  for (int c = 0; c < Hd; ++c) {
    G[l.w2 + c] += gz * h2[c];
    g2[c] = h2[c] > 0 ? gz * P[l.w2 + c] : 0.0;
  }
  for (int c = 0; c < Hd; ++c) g1[c] = 0;
  for (int o = 0; o < Hd; ++o) {
    G[l.b1 + o] += g2[o];
    for (int c = 0; c < Hd; ++c) {
      G[l.w1 + o * Hd + c] += g2[o] * h1[c];
      g1[c] += g2[o] * P[l.w1 + o * Hd + c];
    }
  }
  for (int c = 0; c < C; ++c) g_m[c] = 0;
  for (int o = 0; o < Hd; ++o) {
    const double g = h1[o] > 0 ? g1[o] : 0.0;
    G[l.b0 + o] += g;
    for (int c = 0; c < C; ++c) {
      G[l.w0 + o * C + c] += g * m[c];
      g_m[c] += g * P[l.w0 + o * C + c];
    }
  }
}

void ba_level_forward(const BALevel& lv, const Vec& mlp, const Vec& d_init, const Vec& T_init, const BAOptions& o,
                      Vec& d_out, Vec& T_out, BALevelTrace* trace) {
  const int B = lv.B, S = lv.S, N = lv.H * lv.W;
  VKDBA_CHECK(lv.H >= 2 && lv.W >= 2, "BA level of size ", lv.H, "x", lv.W, ": needs at least 2x2 pixels");
  VKDBA_CHECK(static_cast<int64_t>(d_init.size()) == static_cast<int64_t>(B) * N, "BA reference: depth size");
  VKDBA_CHECK(static_cast<int64_t>(T_init.size()) == static_cast<int64_t>(B) * S * 16, "BA reference: pose size");
  Vec d = d_init, T = T_init;
  if (trace) {
    trace->d0 = d_init;
    trace->steps.clear();
  }
  Calc c;
  for (int k = 0; k < o.iterations; ++k) {
    BAStep st;
    st.d = d;
    st.T = T;
    st.lambda.resize(B);
    st.dxi.resize(static_cast<size_t>(B) * 6 * S);
    st.cost.resize(B);
    st.count.resize(B);
    for (int b = 0; b < B; ++b) {
      double* db = &d[static_cast<size_t>(b) * N];
      step_forward(lv, b, mlp, db, &d_init[static_cast<size_t>(b) * N], &T[16 * S * b], o, c);
      st.lambda[b] = c.lambda;
      st.cost[b] = c.cost;
      st.count[b] = c.cnt;
      std::copy(c.dxi.begin(), c.dxi.end(), st.dxi.begin() + 6 * S * b);
      for (int p = 0; p < N; ++p) db[p] += c.dd[p];
      for (int s = 0; s < S; ++s) {
        double Tn[16];
        pose_update(&c.dxi[6 * s], &T[16 * (S * b + s)], Tn);
        std::copy(Tn, Tn + 16, &T[16 * (S * b + s)]);
      }
    }
    if (trace) trace->steps.push_back(std::move(st));
  }
  if (trace) {
    trace->d_final = d;
    trace->T_final = T;
    trace->cost_final.assign(B, 0);
    for (int b = 0; b < B; ++b) {
      accumulate(lv, b, &d[static_cast<size_t>(b) * N], &T[16 * S * b], o, c);
      trace->cost_final[b] = c.cost;
    }
  }
  d_out = d;
  T_out = T;
}

void ba_level_backward(const BALevel& lv, const Vec& mlp, const BALevelTrace& tr, const BAOptions& o,
                       const Vec& gd_out, const Vec& gT_out, BALevelGrads& g) {
  const int B = lv.B, S = lv.S, N = lv.H * lv.W;
  g.ft.resize(lv.ft.size(), 0.0);
  g.fs.resize(lv.fs.size(), 0.0);
  g.d.resize(static_cast<size_t>(B) * N, 0.0);
  g.T.resize(static_cast<size_t>(B) * S * 16, 0.0);
  g.mlp.resize(BAMlpLayout(lv.C).total, 0.0);
  Vec gd = gd_out, gT = gT_out, gd0(static_cast<size_t>(B) * N, 0.0);
  Vec gd_prev(N), gT_prev(16 * S);
  Calc c;
  for (int k = static_cast<int>(tr.steps.size()) - 1; k >= 0; --k) {
    const BAStep& st = tr.steps[k];
    for (int b = 0; b < B; ++b) {
      const double* db = &st.d[static_cast<size_t>(b) * N];
      const double* Tb = &st.T[16 * S * b];
      double* gdb = &gd[static_cast<size_t>(b) * N];
      double* gTb = &gT[16 * S * b];
      if (!o.differentiated(k)) {
        // Truncated: the step is a constant; d passes through, T_new = E T with E fixed.
        Vec gTp(16 * S, 0.0);
        for (int s = 0; s < S; ++s) {
          M3<double> Re;
          V3<double> te;
          const double* xi = &st.dxi[6 * (S * b + s)];
          se3_exp<double>({xi[0], xi[1], xi[2]}, {xi[3], xi[4], xi[5]}, Re, te);
          for (int kk = 0; kk < 3; ++kk)
            for (int cc = 0; cc < 4; ++cc) {
              double v = 0;
              for (int r = 0; r < 3; ++r) v += Re[3 * r + kk] * gTb[16 * s + 4 * r + cc];
              gTp[16 * s + 4 * kk + cc] = v;
            }
        }
        std::copy(gTp.begin(), gTp.end(), gTb);
        continue;
      }
      step_forward(lv, b, mlp, db, &tr.d0[static_cast<size_t>(b) * N], Tb, o, c);
      std::fill(gT_prev.begin(), gT_prev.end(), 0.0);
      step_backward(lv, b, mlp, db, &tr.d0[static_cast<size_t>(b) * N], Tb, o, c, gdb, gTb, gd_prev.data(),
                    &gd0[static_cast<size_t>(b) * N], gT_prev.data(), g);
      std::copy(gd_prev.begin(), gd_prev.end(), gdb);
      std::copy(gT_prev.begin(), gT_prev.end(), gTb);
    }
  }
  for (size_t i = 0; i < gd.size(); ++i) g.d[i] += gd[i] + gd0[i];
  for (size_t i = 0; i < gT.size(); ++i) g.T[i] += gT[i];
}

void ba_forward(const BAProblem& p, const BAOptions& o, Vec& D_hat, Vec& T_hat, BATrace* trace) {
  const int L = o.levels;
  VKDBA_CHECK(static_cast<int>(p.ft.size()) >= L && static_cast<int>(p.fs.size()) >= L &&
                  static_cast<int>(p.mlp.size()) >= L,
              "BA reference: ", L, " levels asked, fewer given");
  BATrace local;
  BATrace& t = trace ? *trace : local;
  t.lv.assign(L, {});
  t.tr.assign(L, {});
  t.down.assign(L, {});
  Vec T = p.T0, delta;
  int ph = 0, pw = 0;
  for (int l = L - 1; l >= 0; --l) {
    BALevel& lv = t.lv[l];
    lv.B = p.B;
    lv.S = p.S;
    lv.C = p.C[l];
    lv.H = p.Hl[l];
    lv.W = p.Wl[l];
    lv.ft = p.ft[l];
    lv.fs = p.fs[l];
    lv.K.resize(9 * p.B);
    for (int b = 0; b < p.B; ++b) ba_level_intrinsics(&p.K[9 * b], p.W, p.H, lv.W, lv.H, &lv.K[9 * b]);
    t.down[l] = avgpool_forward(p.B, p.H, p.W, lv.H, lv.W, p.D);
    Vec d = t.down[l];
    if (l != L - 1) {
      Vec up = resample_forward(true, p.B, ph, pw, lv.H, lv.W, delta);
      for (size_t i = 0; i < d.size(); ++i) d[i] += up[i];
    }
    Vec d_out, T_out;
    ba_level_forward(lv, p.mlp[l], d, T, o, d_out, T_out, &t.tr[l]);
    delta.resize(d_out.size());
    for (size_t i = 0; i < d_out.size(); ++i) delta[i] = d_out[i] - t.down[l][i];
    T = T_out;
    ph = lv.H;
    pw = lv.W;
  }
  Vec up = resample_forward(true, p.B, ph, pw, p.H, p.W, delta);
  D_hat = p.D;
  for (size_t i = 0; i < D_hat.size(); ++i) D_hat[i] += up[i];
  T_hat = T;
}

void ba_backward(const BAProblem& p, const BATrace& t, const BAOptions& o, const Vec& gD_hat, const Vec& gT_hat,
                 BAGrads& g) {
  const int L = o.levels;
  g.ft.resize(L);
  g.fs.resize(L);
  g.mlp.resize(L);
  g.D.resize(gD_hat.size(), 0.0);
  for (size_t i = 0; i < gD_hat.size(); ++i) g.D[i] += gD_hat[i];
  g.T0.resize(gT_hat.size(), 0.0);
  // g_delta after level 1 (finest) = up^T(gD_hat).
  Vec gdelta = resample_backward(true, p.B, t.lv[0].H, t.lv[0].W, p.H, p.W, gD_hat);
  Vec gT = gT_hat;
  for (int l = 0; l < L; ++l) {
    const BALevel& lv = t.lv[l];
    // delta = d_out - down_l(D): D gets -down^T(g_delta).
    Vec neg(gdelta.size());
    for (size_t i = 0; i < gdelta.size(); ++i) neg[i] = -gdelta[i];
    add_into(g.D, avgpool_backward(p.B, p.H, p.W, lv.H, lv.W, neg));
    BALevelGrads lg;
    ba_level_backward(lv, p.mlp[l], t.tr[l], o, gdelta, gT, lg);
    g.ft[l] = lg.ft;
    g.fs[l] = lg.fs;
    g.mlp[l] = lg.mlp;
    gT = lg.T;
    // d_start = down_l(D) + up(delta_{l+1}).
    add_into(g.D, avgpool_backward(p.B, p.H, p.W, lv.H, lv.W, lg.d));
    if (l + 1 < L) {
      gdelta = resample_backward(true, p.B, t.lv[l + 1].H, t.lv[l + 1].W, lv.H, lv.W, lg.d);
    }
  }
  for (size_t i = 0; i < gT.size(); ++i) g.T0[i] += gT[i];
}

}  // namespace vkdba::ref
