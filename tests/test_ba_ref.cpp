// vkdba-test: cpu-only
// The double-precision BA reference: each piece and the unrolled iterations against central
// finite differences, on rendered problems (C = 3, 6 x 8 pixels, S = 2, 2 iterations) and one
// two-level problem; and the approximate options against what they claim to compute.
#include <gtest/gtest.h>

#include <cmath>

#include "kernels/avgpool_ref.h"
#include "kernels/ba_ref.h"
#include "kernels/resample_ref.h"
#include "tests/support/testing.h"
#include "tests/test_ba_problem.h"

using namespace vkdba;
using namespace vkdba::batest;
using vkdba::testing::expect_gradient;

namespace {

// Random upstream weights: L = sum wd . d_out + sum wT . T_out.
struct Upstream {
  Vec wd, wT;
  Upstream(size_t nd, size_t nT, uint64_t seed) {
    Rng r(seed);
    for (size_t i = 0; i < nd; ++i) wd.push_back(r.sym(1));
    for (size_t i = 0; i < nT; ++i) wT.push_back(i % 16 >= 12 ? 0.0 : r.sym(1));
  }
  double loss(const Vec& d, const Vec& T) const {
    double L = 0;
    for (size_t i = 0; i < d.size(); ++i) L += wd[i] * d[i];
    for (size_t i = 0; i < T.size(); ++i) L += wT[i] * T[i];
    return L;
  }
};

// FD check of every input of one level.
void check_level(LevelProblem& P, const BAOptions& o, double tol, bool check_mlp = true) {
  ref::BALevelTrace tr;
  Vec d, T;
  ref::ba_level_forward(P.lv, P.mlp, P.d_init, P.T_init, o, d, T, &tr);
  Upstream up(d.size(), T.size(), 17);
  ref::BALevelGrads g;
  ref::ba_level_backward(P.lv, P.mlp, tr, o, up.wd, up.wT, g);
  auto run = [&](const ref::BALevel& lv, const Vec& mlp, const Vec& d0, const Vec& T0) {
    Vec a, b;
    ref::ba_level_forward(lv, mlp, d0, T0, o, a, b);
    return up.loss(a, b);
  };
  expect_gradient([&](const Vec& x) { auto lv = P.lv; lv.ft = x; return run(lv, P.mlp, P.d_init, P.T_init); },
                  P.lv.ft, g.ft, tol, 1e-6, "feat_t");
  expect_gradient([&](const Vec& x) { auto lv = P.lv; lv.fs = x; return run(lv, P.mlp, P.d_init, P.T_init); },
                  P.lv.fs, g.fs, tol, 1e-6, "feat_s");
  expect_gradient([&](const Vec& x) { return run(P.lv, P.mlp, x, P.T_init); }, P.d_init, g.d, tol, 1e-6, "depth");
  expect_gradient([&](const Vec& x) { return run(P.lv, P.mlp, P.d_init, x); }, P.T_init, g.T, tol, 1e-6, "pose");
  for (size_t i = 0; i < g.T.size(); ++i)
    if (i % 16 >= 12) {
      EXPECT_EQ(g.T[i], 0.0) << "bottom row of pose gradient, entry " << i;
    }
  if (check_mlp) {
    // The MLP's first layer only (its gradient passes through every other layer).
    BAMlpLayout l(P.lv.C);
    Vec sub(P.mlp.begin(), P.mlp.begin() + l.w1), gsub(g.mlp.begin(), g.mlp.begin() + l.w1);
    expect_gradient([&](const Vec& x) { Vec m = P.mlp; std::copy(x.begin(), x.end(), m.begin()); return run(P.lv, m, P.d_init, P.T_init); },
                    sub, gsub, tol, 1e-5, "mlp.0");
    Vec last(P.mlp.begin() + l.w2, P.mlp.end()), glast(g.mlp.begin() + l.w2, g.mlp.end());
    expect_gradient([&](const Vec& x) { Vec m = P.mlp; std::copy(x.begin(), x.end(), m.begin() + l.w2); return run(P.lv, m, P.d_init, P.T_init); },
                    last, glast, tol, 1e-5, "mlp.2");
  }
}

}  // namespace

TEST(BARef, MlpGradient) {
  const int C = 5;
  Vec P = ops::ba_mlp_init(C, 3);
  Vec m = {0.3, 0.1, 0.7, 0.2, 0.05};
  EXPECT_GT(ref::ba_mlp_forward(P, C, m.data(), 0.01), 0.01 + 0.05) << "the initial MLP must output > lambda_min";
  Vec G;
  Vec gm(C);
  ref::ba_mlp_backward(P, C, m.data(), 1.0, G, gm.data());
  expect_gradient([&](const Vec& x) { return ref::ba_mlp_forward(x, C, m.data(), 0.01); }, P, G, 1e-6, 1e-6, "params");
  expect_gradient([&](const Vec& x) { return ref::ba_mlp_forward(P, C, x.data(), 0.01); }, m, gm, 1e-6, 1e-6, "input");
}

TEST(BARef, ResamplingAdjoints) {
  // <A x, y> = <x, A^T y> for the area average and the bilinear resize, odd sizes.
  const int B = 2, H = 13, W = 11, h = 5, w = 4;
  Rng r(1);
  Vec x(B * H * W), y(B * h * w);
  for (double& v : x) v = r.sym(1);
  for (double& v : y) v = r.sym(1);
  Vec Ax = ref::avgpool_forward(B, H, W, h, w, x), Aty = ref::avgpool_backward(B, H, W, h, w, y);
  double l = 0, rr = 0;
  for (size_t i = 0; i < y.size(); ++i) l += Ax[i] * y[i];
  for (size_t i = 0; i < x.size(); ++i) rr += x[i] * Aty[i];
  EXPECT_NEAR(l, rr, 1e-12);
  Vec Uy = ref::resample_forward(true, B, h, w, H, W, y), Utx = ref::resample_backward(true, B, h, w, H, W, x);
  l = rr = 0;
  for (size_t i = 0; i < x.size(); ++i) l += Uy[i] * x[i];
  for (size_t i = 0; i < y.size(); ++i) rr += y[i] * Utx[i];
  EXPECT_NEAR(l, rr, 1e-12);
  // Integer factor: the area average of a 2x2 block.
  Vec z = {1, 2, 3, 4, 5, 6, 7, 8};  // 2 x 4
  Vec a = ref::avgpool_forward(1, 2, 4, 1, 2, z);
  EXPECT_DOUBLE_EQ(a[0], (1 + 2 + 5 + 6) / 4.0);
  EXPECT_DOUBLE_EQ(a[1], (3 + 4 + 7 + 8) / 4.0);
}

TEST(BARef, LevelIntrinsics) {
  double K[9] = {100, 0, 63.5, 0, 90, 31.5, 0, 0, 1}, Kl[9];
  ref::ba_level_intrinsics(K, 128, 64, 64, 32, Kl);
  EXPECT_DOUBLE_EQ(Kl[0], 50);
  EXPECT_DOUBLE_EQ(Kl[4], 45);
  EXPECT_DOUBLE_EQ(Kl[2], 31.5);  // the image centre stays the centre
  EXPECT_DOUBLE_EQ(Kl[5], 15.5);
}

TEST(BARef, OneStepGradients) {
  auto P = make_level(1, 2, 3, 6, 8, 1);
  BAOptions o;
  o.iterations = 1;
  check_level(P, o, 2e-5);
}

TEST(BARef, TwoStepGradients) {
  auto P = make_level(2, 2, 3, 6, 8, 2);
  BAOptions o;
  o.iterations = 2;
  check_level(P, o, 2e-5);
}

TEST(BARef, PlainStepAndDepthPriorGradients) {
  auto P = make_level(1, 2, 3, 6, 8, 3);
  BAOptions o;
  o.iterations = 2;
  o.tau = INFINITY;
  o.depth_prior = 0.3;
  o.lambda_min = 0.05;
  o.eps = 1e-3;
  check_level(P, o, 2e-5, false);
}

TEST(BARef, StepsReduceTheError) {
  auto P = make_level(1, 2, 3, 12, 16, 4, 0, 0.1, 0.03, 0.03, 2.0);
  BAOptions o;
  o.iterations = 4;
  ref::BALevelTrace tr;
  Vec d, T;
  ref::ba_level_forward(P.lv, P.mlp, P.d_init, P.T_init, o, d, T, &tr);
  EXPECT_LT(tr.cost_final[0], 0.5 * tr.steps[0].cost[0]);
}

TEST(BARef, StopGradientThroughJ) {
  // With one step, J does not depend on feat_t, so the stop-gradient backward gives the exact
  // gradient for feat_t but not for the depth (whose exact gradient follows J).
  auto P = make_level(1, 2, 3, 6, 8, 5);
  BAOptions o;
  o.iterations = 1;
  ref::BALevelTrace tr;
  Vec d, T;
  ref::ba_level_forward(P.lv, P.mlp, P.d_init, P.T_init, o, d, T, &tr);
  Upstream up(d.size(), T.size(), 3);
  ref::BALevelGrads exact, sg;
  ref::ba_level_backward(P.lv, P.mlp, tr, o, up.wd, up.wT, exact);
  BAOptions os = o;
  os.stop_grad_jacobian = true;
  ref::ba_level_backward(P.lv, P.mlp, tr, os, up.wd, up.wT, sg);
  for (size_t i = 0; i < exact.ft.size(); ++i) EXPECT_NEAR(sg.ft[i], exact.ft[i], 1e-9 * (1 + std::abs(exact.ft[i])));
  double diff = 0, mag = 0;
  for (size_t i = 0; i < exact.d.size(); ++i) {
    diff = std::max(diff, std::abs(sg.d[i] - exact.d[i]));
    mag = std::max(mag, std::abs(exact.d[i]));
  }
  EXPECT_GT(diff, 1e-3 * mag) << "stop-gradient changed nothing in the depth gradient";
}

TEST(BARef, TruncatedBackward) {
  // truncate = 1 of 2 steps: the gradient of the last step alone, passed through step 0 as if
  // its step were a constant.
  auto P = make_level(1, 2, 3, 6, 8, 6);
  BAOptions o;
  o.iterations = 2;
  ref::BALevelTrace tr;
  Vec d, T;
  ref::ba_level_forward(P.lv, P.mlp, P.d_init, P.T_init, o, d, T, &tr);
  Upstream up(d.size(), T.size(), 4);
  BAOptions ot = o;
  ot.truncate = 1;
  ref::BALevelGrads gt;
  ref::ba_level_backward(P.lv, P.mlp, tr, ot, up.wd, up.wT, gt);
  // The same from the state after step 0, one step.
  BAOptions o1 = o;
  o1.iterations = 1;
  ref::BALevelTrace tr1;
  Vec d1, T1;
  ref::ba_level_forward(P.lv, P.mlp, tr.steps[1].d, tr.steps[1].T, o1, d1, T1, &tr1);
  ref::BALevelGrads g1;
  ref::ba_level_backward(P.lv, P.mlp, tr1, o1, up.wd, up.wT, g1);
  EXPECT_CLOSE(vkdba::testing::to_float(gt.fs), g1.fs, 1e-6);
  EXPECT_CLOSE(vkdba::testing::to_float(gt.mlp), g1.mlp, 1e-6);
  EXPECT_CLOSE(vkdba::testing::to_float(gt.d), g1.d, 1e-6);
  // And truncate = iterations is the full backward.
  ot.truncate = 2;
  ref::BALevelGrads gf, ge;
  ref::ba_level_backward(P.lv, P.mlp, tr, ot, up.wd, up.wT, gf);
  ref::ba_level_backward(P.lv, P.mlp, tr, o, up.wd, up.wT, ge);
  EXPECT_EQ(gf.fs, ge.fs);
}

TEST(BARef, MultiLevelGradients) {
  auto p = make_problem(1, 2, 3, 12, 16, 2, 7);
  BAOptions o;
  o.iterations = 2;
  o.levels = 2;
  ref::BATrace tr;
  Vec D, T;
  ref::ba_forward(p, o, D, T, &tr);
  Upstream up(D.size(), T.size(), 9);
  ref::BAGrads g;
  ref::ba_backward(p, tr, o, up.wd, up.wT, g);
  auto run = [&](const ref::BAProblem& q) {
    Vec a, b;
    ref::ba_forward(q, o, a, b);
    return up.loss(a, b);
  };
  expect_gradient([&](const Vec& x) { auto q = p; q.D = x; return run(q); }, p.D, g.D, 2e-5, 1e-6, "D");
  expect_gradient([&](const Vec& x) { auto q = p; q.T0 = x; return run(q); }, p.T0, g.T0, 2e-5, 1e-6, "T0");
  for (int l = 0; l < 2; ++l) {
    expect_gradient([&](const Vec& x) { auto q = p; q.fs[l] = x; return run(q); }, p.fs[l], g.fs[l], 2e-5, 1e-6, "fs");
    expect_gradient([&](const Vec& x) { auto q = p; q.ft[l] = x; return run(q); }, p.ft[l], g.ft[l], 2e-5, 1e-6, "ft");
  }
}
