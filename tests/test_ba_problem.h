#pragma once
// Problems for the BA-layer tests: a small CPU ray caster renders textured planes seen by a
// target camera and S source cameras with known poses, so depth and poses have a ground truth
// and features are consistent between views. Features are the texture channels, or for
// convergence tests the image and blurred copies of it.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <vector>

#include "kernels/ba.h"
#include "kernels/ba_ref.h"
#include "kernels/se3_ref.h"

namespace vkdba::batest {

using ref::Vec;

struct Rng {
  uint64_t s;
  explicit Rng(uint64_t seed) : s(seed * 0x9E3779B97F4A7C15ull + 7) {}
  double uni() {
    uint64_t z = (s += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return static_cast<double>((z ^ (z >> 31)) >> 11) / 9007199254740992.0;
  }
  double sym(double a) { return a * (2 * uni() - 1); }
  double normal() { return std::sqrt(-2 * std::log(std::max(uni(), 1e-300))) * std::cos(6.283185307179586 * uni()); }
};

// Planes n . X = c in the target frame; a bounded patch in front of a back wall.
struct Scene {
  struct Plane {
    std::array<double, 3> n;
    double c;
    double xmin, xmax, ymin, ymax;  // extent in target-frame X, Y
  };
  std::vector<Plane> planes;
  int channels = 3;
  std::vector<std::array<double, 8>> tex;  // per channel: 2 waves (kx, ky, kz, phase)

  // rich: more patches at depths 1.2 - 2.2 (strong parallax, so the pose is well determined).
  static Scene make(int C, uint64_t seed, double freq = 3.0, bool rich = false) {
    Scene sc;
    sc.channels = C;
    sc.planes.push_back({{-0.15, -0.1, 1.0}, 3.0, -1e9, 1e9, -1e9, 1e9});
    sc.planes.push_back({{0.25, 0.1, 1.0}, 2.2, -0.35, 0.3, -0.3, 0.25});
    if (rich) {
      sc.planes.push_back({{-0.3, 0.2, 1.0}, 1.2, -0.7, -0.2, -0.45, 0.0});
      sc.planes.push_back({{0.2, -0.3, 1.0}, 1.5, 0.25, 0.8, 0.05, 0.5});
      sc.planes.push_back({{0.0, 0.4, 1.0}, 1.7, -0.6, 0.0, 0.15, 0.6});
    }
    Rng r(seed);
    for (int c = 0; c < C; ++c) {
      std::array<double, 8> t{};
      for (int k = 0; k < 8; ++k) t[k] = (k % 4 == 3) ? r.sym(3.14) : r.sym(freq);
      sc.tex.push_back(t);
    }
    return sc;
  }
  double texture(int c, const double* P) const {
    const auto& t = tex[c];
    return 0.6 * std::sin(t[0] * P[0] + t[1] * P[1] + t[2] * P[2] + t[3]) +
           0.4 * std::sin(t[4] * P[0] + t[5] * P[1] + t[6] * P[2] + t[7]);
  }
  // Nearest hit of the ray o + s dir (s > 0) in the target frame; returns s or -1.
  double cast(const double* o, const double* dir, double* P) const {
    double best = -1;
    for (const auto& pl : planes) {
      double den = pl.n[0] * dir[0] + pl.n[1] * dir[1] + pl.n[2] * dir[2];
      if (std::abs(den) < 1e-12) continue;
      double s = (pl.c - pl.n[0] * o[0] - pl.n[1] * o[1] - pl.n[2] * o[2]) / den;
      if (s <= 0) continue;
      double X = o[0] + s * dir[0], Y = o[1] + s * dir[1];
      if (X < pl.xmin || X > pl.xmax || Y < pl.ymin || Y > pl.ymax) continue;
      if (best < 0 || s < best) best = s;
    }
    if (best > 0)
      for (int k = 0; k < 3; ++k) P[k] = o[k] + best * dir[k];
    return best;
  }
};

// A pose (row-major 4x4, target -> source) from rotation angles and a translation.
inline Vec pose_from(const std::array<double, 3>& w, const std::array<double, 3>& t) {
  ref::M3<double> R;
  ref::V3<double> tt;
  ref::se3_exp<double>({0, 0, 0}, {w[0], w[1], w[2]}, R, tt);
  Vec T(16, 0);
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) T[4 * r + c] = R[3 * r + c];
    T[4 * r + 3] = t[r];
  }
  T[15] = 1;
  return T;
}

// Renders the target view's depth and features and each source view's features.
// Kl: intrinsics [9] at H x W. T: [S,16] target -> source. feat: texture (blur = 0) or the
// texture's first channel blurred by Gaussians of growing width (blur > 0: channel c has
// sigma = c * blur pixels).
inline void render_view(const Scene& sc, const double* Kl, const double* T, int H, int W, int C, double blur,
                        double* feat, double* depth) {
  // Camera centre and ray directions in the target frame: X_t = R^T (X_s - t).
  double o[3], Rt[9];
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) Rt[3 * r + c] = T[4 * c + r];
  for (int r = 0; r < 3; ++r) o[r] = -(Rt[3 * r] * T[3] + Rt[3 * r + 1] * T[7] + Rt[3 * r + 2] * T[11]);
  Vec img(static_cast<size_t>(C) * H * W, 0.0);
  for (int i = 0; i < H; ++i)
    for (int j = 0; j < W; ++j) {
      double q[3] = {(j - Kl[2]) / Kl[0], (i - Kl[5]) / Kl[4], 1.0}, dir[3], P[3];
      for (int r = 0; r < 3; ++r) dir[r] = Rt[3 * r] * q[0] + Rt[3 * r + 1] * q[1] + Rt[3 * r + 2] * q[2];
      double s = sc.cast(o, dir, P);
      if (depth) depth[i * W + j] = s > 0 ? s : 0;  // z in the target camera when T = I
      for (int c = 0; c < C; ++c) img[(static_cast<size_t>(c) * H + i) * W + j] = s > 0 ? sc.texture(blur > 0 ? 0 : c, P) : 0;
    }
  if (blur <= 0) {
    std::copy(img.begin(), img.end(), feat);
    return;
  }
  for (int c = 0; c < C; ++c) {
    const double sig = c * blur;
    const int rad = static_cast<int>(std::ceil(3 * sig));
    std::vector<double> k(2 * rad + 1);
    double ks = 0;
    for (int a = -rad; a <= rad; ++a) ks += k[a + rad] = sig > 0 ? std::exp(-0.5 * a * a / (sig * sig)) : 1.0;
    for (double& v : k) v /= ks;
    Vec tmp(static_cast<size_t>(H) * W);
    const double* src = &img[0];
    for (int i = 0; i < H; ++i)
      for (int j = 0; j < W; ++j) {
        double v = 0;
        for (int a = -rad; a <= rad; ++a) v += k[a + rad] * src[i * W + std::clamp(j + a, 0, W - 1)];
        tmp[i * W + j] = v;
      }
    for (int i = 0; i < H; ++i)
      for (int j = 0; j < W; ++j) {
        double v = 0;
        for (int a = -rad; a <= rad; ++a) v += k[a + rad] * tmp[std::clamp(i + a, 0, H - 1) * W + j];
        feat[(static_cast<size_t>(c) * H + i) * W + j] = v;
      }
  }
}

struct LevelProblem {
  ref::BALevel lv;
  Vec d_init, T_init, d_true, T_true, mlp;
};

inline Vec identity_pose() { return pose_from({0, 0, 0}, {0, 0, 0}); }

inline void default_K(int H, int W, double* K) {
  for (int i = 0; i < 9; ++i) K[i] = 0;
  K[0] = 0.9 * W;
  K[4] = 0.9 * W;
  K[2] = 0.5 * (W - 1);
  K[5] = 0.5 * (H - 1);
  K[8] = 1;
}

// True source poses: small motions, mostly sideways and forward (a driving-like snippet).
inline Vec true_poses(int B, int S, uint64_t seed) {
  Rng r(seed);
  Vec T;
  for (int b = 0; b < B; ++b)
    for (int s = 0; s < S; ++s) {
      double sgn = (s % 2 == 0) ? 1.0 : -1.0;
      Vec P = pose_from({r.sym(0.02), r.sym(0.03), r.sym(0.01)}, {sgn * 0.08 + r.sym(0.02), r.sym(0.02), sgn * 0.1});
      T.insert(T.end(), P.begin(), P.end());
    }
  return T;
}

// Perturbs depth by relative noise `dn` and each pose by about `rot` radians and `trans` units.
inline void perturb(Vec& d, Vec& T, double dn, double rot, double trans, uint64_t seed) {
  Rng r(seed);
  for (double& v : d) v *= 1 + dn * r.sym(1.0);
  for (size_t k = 0; k + 16 <= T.size(); k += 16) {
    Vec E = pose_from({r.sym(rot), r.sym(rot), r.sym(rot)}, {r.sym(trans), r.sym(trans), r.sym(trans)});
    Vec n(16, 0);
    for (int a = 0; a < 4; ++a)
      for (int c = 0; c < 4; ++c)
        for (int m = 0; m < 4; ++m) n[4 * a + c] += E[4 * a + m] * T[k + 4 * m + c];
    std::copy(n.begin(), n.end(), T.begin() + k);
  }
}

// One level of size H x W: rendered features, true depth / poses, perturbed starts.
inline LevelProblem make_level(int B, int S, int C, int H, int W, uint64_t seed, double blur = 0, double dn = 0.1,
                               double rot = 0.03, double trans = 0.03, double freq = 3.0, bool rich = false) {
  LevelProblem p;
  auto& lv = p.lv;
  lv.B = B, lv.S = S, lv.C = C, lv.H = H, lv.W = W;
  const size_t N = static_cast<size_t>(H) * W;
  lv.ft.resize(B * C * N);
  lv.fs.resize(B * S * C * N);
  lv.K.resize(9 * B);
  p.d_true.resize(B * N);
  p.T_true = true_poses(B, S, seed);
  Vec I = identity_pose();
  for (int b = 0; b < B; ++b) {
    Scene sc = Scene::make(C, seed * 31 + b, freq, rich);
    default_K(H, W, &lv.K[9 * b]);
    render_view(sc, &lv.K[9 * b], I.data(), H, W, C, blur, &lv.ft[b * C * N], &p.d_true[b * N]);
    for (int s = 0; s < S; ++s)
      render_view(sc, &lv.K[9 * b], &p.T_true[16 * (S * b + s)], H, W, C, blur, &lv.fs[(b * S + s) * C * N], nullptr);
  }
  p.d_init = p.d_true;
  p.T_init = p.T_true;
  perturb(p.d_init, p.T_init, dn, rot, trans, seed + 99);
  p.mlp = ops::ba_mlp_init(C, seed + 5);
  return p;
}

// A multi-level problem: input H x W, level l (1-based) at H / 2^l x W / 2^l.
inline ref::BAProblem make_problem(int B, int S, int C, int H, int W, int levels, uint64_t seed, double blur = 0) {
  ref::BAProblem p;
  p.B = B, p.S = S, p.H = H, p.W = W;
  p.K.resize(9 * B);
  for (int b = 0; b < B; ++b) default_K(H, W, &p.K[9 * b]);
  Vec T_true = true_poses(B, S, seed);
  p.D.resize(static_cast<size_t>(B) * H * W);
  Vec I = identity_pose();
  for (int b = 0; b < B; ++b) {
    Scene sc = Scene::make(C, seed * 31 + b);
    Vec f(static_cast<size_t>(C) * H * W);
    render_view(sc, &p.K[9 * b], I.data(), H, W, C, blur, f.data(), &p.D[static_cast<size_t>(b) * H * W]);
  }
  p.T0 = T_true;
  perturb(p.D, p.T0, 0.1, 0.03, 0.03, seed + 99);
  for (int l = 1; l <= levels; ++l) {
    int h = H >> l, w = W >> l;
    const size_t N = static_cast<size_t>(h) * w;
    p.Hl.push_back(h);
    p.Wl.push_back(w);
    p.C.push_back(C);
    Vec ft(B * C * N), fs(B * S * C * N);
    for (int b = 0; b < B; ++b) {
      Scene sc = Scene::make(C, seed * 31 + b);
      double Kl[9];
      ref::ba_level_intrinsics(&p.K[9 * b], W, H, w, h, Kl);
      render_view(sc, Kl, I.data(), h, w, C, blur, &ft[b * C * N], nullptr);
      for (int s = 0; s < S; ++s) render_view(sc, Kl, &T_true[16 * (S * b + s)], h, w, C, blur, &fs[(b * S + s) * C * N], nullptr);
    }
    p.ft.push_back(ft);
    p.fs.push_back(fs);
    p.mlp.push_back(ops::ba_mlp_init(C, seed + 5 + l));
  }
  return p;
}

}  // namespace vkdba::batest
