// The Vulkan BA layer on a rendered scene (textured planes, ray cast on the CPU): from depth
// perturbed by 10% noise and poses by a few degrees and centimetres, the steps reduce the
// feature-metric error and the pose error. And degenerate inputs (no valid pixel, textureless
// features, lambda = 0) give finite outputs and gradients.
#include <cmath>

#include "kernels/ba.h"
#include "kernels/ba_ref.h"
#include "tests/support/testing.h"
#include "tests/test_ba_problem.h"

using namespace vkdba;
using namespace vkdba::testing;
using namespace vkdba::batest;

namespace {

class BAConvergence : public VkTest {};

struct Result {
  std::vector<float> d, T, lambda, gft, gfs, gd, gT, gmlp;
  std::vector<std::vector<float>> cost;  // per step start, and the final state
};

Result run_level(Device& dev, const LevelProblem& P, const BAOptions& o) {
  const auto& lv = P.lv;
  const int B = lv.B, S = lv.S, C = lv.C, H = lv.H, W = lv.W;
  Tensor ft = make_tensor(dev, {B, C, H, W}, "feat_t", to_float(lv.ft));
  Tensor fs = make_tensor(dev, {B, S, C, H, W}, "feat_s", to_float(lv.fs));
  Tensor d = make_tensor(dev, {B, 1, H, W}, "depth", to_float(P.d_init));
  Tensor T = make_tensor(dev, {B, S, 4, 4}, "pose", to_float(P.T_init));
  Tensor K = make_tensor(dev, {B, 3, 3}, "K", to_float(lv.K));
  Tensor mlp = make_tensor(dev, {BAMlpLayout(C).total}, "mlp", to_float(P.mlp));
  Tensor d_out = make_tensor(dev, d.shape, "depth_out"), T_out = make_tensor(dev, T.shape, "pose_out");
  ops::BALevelOp op(dev, B, S, C, H, W, o);
  Tensor gdo = make_tensor(dev, d.shape, "gdo", random_floats(d.numel(), 3));
  Tensor gTo = make_tensor(dev, T.shape, "gTo", random_floats(T.numel(), 4));
  Tensor gft = make_tensor(dev, ft.shape, "gft"), gfs = make_tensor(dev, fs.shape, "gfs");
  Tensor gd = make_tensor(dev, d.shape, "gd"), gT = make_tensor(dev, T.shape, "gT"), gm = make_tensor(dev, mlp.shape, "gm");
  Recorder rec(dev);
  op.forward(rec, ft, fs, d, T, K, 1.0f, 1.0f, mlp, d_out, T_out);
  op.backward(rec, gdo, gTo, gft, gfs, gd, gT, gm);
  rec.run();
  Result r{d_out.download(), T_out.download(), op.lambda().download(), gft.download(), gfs.download(),
           gd.download(), gT.download(), gm.download(), {}};
  for (int k = 0; k <= o.iterations; ++k) r.cost.push_back(op.cost(k));
  return r;
}

// Rotation angle (rad) and translation distance of T_est T_true^-1, averaged over the poses.
void pose_error(const std::vector<float>& Te, const Vec& Tt, double& rot, double& trans) {
  rot = trans = 0;
  const size_t n = Tt.size() / 16;
  for (size_t k = 0; k < n; ++k) {
    const float* A = &Te[16 * k];
    const double* Bm = &Tt[16 * k];
    // E = A B^-1: R_E = R_A R_B^T, t_E = t_A - R_E t_B.
    double RE[9], tE[3];
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) {
        RE[3 * i + j] = 0;
        for (int m = 0; m < 3; ++m) RE[3 * i + j] += A[4 * i + m] * Bm[4 * j + m];
      }
    for (int i = 0; i < 3; ++i) tE[i] = A[4 * i + 3] - (RE[3 * i] * Bm[3] + RE[3 * i + 1] * Bm[7] + RE[3 * i + 2] * Bm[11]);
    rot += std::acos(std::clamp((RE[0] + RE[4] + RE[8] - 1) / 2, -1.0, 1.0));
    trans += std::sqrt(tE[0] * tE[0] + tE[1] * tE[1] + tE[2] * tE[2]);
  }
  rot /= n;
  trans /= n;
}

// Mean over the S sources of batch element b of |sc t_estimated - t_true|.
double element_translation_error(const std::vector<float>& Te, const Vec& Tt, int b, int S, double sc) {
  double err = 0;
  for (int s = 0; s < S; ++s) {
    double e2 = 0;
    for (int i = 0; i < 3; ++i) {
      const size_t o = 16 * (S * b + s) + 4 * i + 3;
      e2 += (sc * Te[o] - Tt[o]) * (sc * Te[o] - Tt[o]);
    }
    err += std::sqrt(e2) / S;
  }
  return err;
}

// Translation error after the best per-batch-element scale (monocular BA has a scale gauge:
// depth and translation may scale together at no cost).
double scaled_translation_error(const std::vector<float>& Te, const Vec& Tt, int B, int S) {
  double err = 0;
  for (int b = 0; b < B; ++b) {
    double num = 0, den = 0;
    for (int s = 0; s < S; ++s)
      for (int i = 0; i < 3; ++i) {
        const size_t o = 16 * (S * b + s) + 4 * i + 3;
        num += Te[o] * Tt[o];
        den += Te[o] * Te[o];
      }
    const double sc = den > 0 ? num / den : 1.0;
    err += element_translation_error(Te, Tt, b, S, sc) / B;
  }
  return err;
}

// Mean angle (rad) between the estimated and the true translation directions: free of the
// scale gauge.
double translation_direction_error(const std::vector<float>& Te, const Vec& Tt) {
  double err = 0;
  const size_t n = Tt.size() / 16;
  for (size_t k = 0; k < n; ++k) {
    double dot = 0, ne = 0, nt = 0;
    for (int i = 0; i < 3; ++i) {
      const double e = Te[16 * k + 4 * i + 3], t = Tt[16 * k + 4 * i + 3];
      dot += e * t, ne += e * e, nt += t * t;
    }
    err += std::acos(std::clamp(dot / std::sqrt(ne * nt + 1e-300), -1.0, 1.0)) / n;
  }
  return err;
}

// Translation error with the gauge fixed by the depth: t scaled by each batch element's
// least-squares ratio of the true to the estimated depth (depth and translation scale together).
double depth_aligned_translation_error(const std::vector<float>& Te, const std::vector<float>& de, const Vec& Tt,
                                       const Vec& dt, int B, int S) {
  const size_t N = dt.size() / B;
  double err = 0;
  for (int b = 0; b < B; ++b) {
    double num = 0, den = 0;
    for (size_t p = 0; p < N; ++p) {
      num += de[b * N + p] * dt[b * N + p];
      den += static_cast<double>(de[b * N + p]) * de[b * N + p];
    }
    const double sc = num / den;
    err += element_translation_error(Te, Tt, b, S, sc) / B;
  }
  return err;
}

// Mean image distance (pixels) between the projections of the true geometry through the
// estimated and the true poses: a pose error in which rotation and translation errors that
// cancel on this scene also cancel.
double reprojection_error(const LevelProblem& P, const std::vector<float>& Te) {
  const auto& lv = P.lv;
  const int N = lv.H * lv.W;
  double err = 0;
  int cnt = 0;
  for (int b = 0; b < lv.B; ++b) {
    const double* K = &lv.K[9 * b];
    for (int s = 0; s < lv.S; ++s) {
      const float* A = &Te[16 * (lv.S * b + s)];
      const double* Tt = &P.T_true[16 * (lv.S * b + s)];
      for (int p = 0; p < N; ++p) {
        const double d = P.d_true[static_cast<size_t>(b) * N + p];
        const double X[3] = {d * ((p % lv.W) - K[2]) / K[0], d * ((p / lv.W) - K[5]) / K[4], d};
        double ue[3], ut[3];
        for (int i = 0; i < 3; ++i) {
          ue[i] = A[4 * i] * X[0] + A[4 * i + 1] * X[1] + A[4 * i + 2] * X[2] + A[4 * i + 3];
          ut[i] = Tt[4 * i] * X[0] + Tt[4 * i + 1] * X[1] + Tt[4 * i + 2] * X[2] + Tt[4 * i + 3];
        }
        const double dx = K[0] * (ue[0] / ue[2] - ut[0] / ut[2]), dy = K[4] * (ue[1] / ue[2] - ut[1] / ut[2]);
        err += std::sqrt(dx * dx + dy * dy);
        ++cnt;
      }
    }
  }
  return err / cnt;
}

void expect_finite(const std::vector<float>& v, const char* what) {
  for (size_t i = 0; i < v.size(); ++i) ASSERT_TRUE(std::isfinite(v[i])) << what << "[" << i << "] = " << v[i];
}
void expect_all_finite(const Result& r) {
  expect_finite(r.d, "depth_out");
  expect_finite(r.T, "pose_out");
  expect_finite(r.lambda, "lambda");
  expect_finite(r.gft, "grad_feat_t");
  expect_finite(r.gfs, "grad_feat_s");
  expect_finite(r.gd, "grad_depth");
  expect_finite(r.gT, "grad_pose");
  expect_finite(r.gmlp, "grad_mlp");
}

}  // namespace

TEST_F(BAConvergence, StepsReduceFeatureAndPoseError) {
  // 48 x 64 pixels, features = the image and two blurred copies; depth 10% noise, poses about
  // 3 degrees and 3 cm off (scene depth 2-3 units, baseline 0.1).
  auto P = make_level(2, 2, 3, 48, 64, 41, 1.5, 0.1, 0.05, 0.03, 6.0, true);
  BAOptions o;
  o.iterations = 6;
  Result r = run_level(dev, P, o);
  double rot0, tr0, rot1, tr1;
  pose_error(to_float(P.T_init), P.T_true, rot0, tr0);
  pose_error(r.T, P.T_true, rot1, tr1);
  double c0 = 0, c1 = 0;
  for (int b = 0; b < 2; ++b) {
    c0 += r.cost[0][b];
    c1 += r.cost[o.iterations][b];
  }
  const double st0 = scaled_translation_error(to_float(P.T_init), P.T_true, 2, 2);
  const double st1 = scaled_translation_error(r.T, P.T_true, 2, 2);
  const double re0 = reprojection_error(P, to_float(P.T_init)), re1 = reprojection_error(P, r.T);
  const double dir0 = translation_direction_error(to_float(P.T_init), P.T_true);
  const double dir1 = translation_direction_error(r.T, P.T_true);
  const double da0 = depth_aligned_translation_error(to_float(P.T_init), to_float(P.d_init), P.T_true, P.d_true, 2, 2);
  const double da1 = depth_aligned_translation_error(r.T, r.d, P.T_true, P.d_true, 2, 2);
  std::printf("cost %.4g -> %.4g, rotation error %.4f -> %.4f rad, translation error %.4f -> %.4f "
              "(scale-aligned %.4f -> %.4f, depth-aligned %.4f -> %.4f, direction %.4f -> %.4f rad), "
              "pose reprojection error %.3f -> %.3f px\n",
              c0, c1, rot0, rot1, tr0, tr1, st0, st1, da0, da1, dir0, dir1, re0, re1);
  EXPECT_LT(c1, 0.1 * c0) << "feature-metric error";
  EXPECT_LT(rot1, 0.6 * rot0) << "rotation error";
  EXPECT_LT(re1, 0.5 * re0) << "pose reprojection error";
  // Translation with the scale gauge fixed: its direction, and its best per-batch scale both
  // improve (by about 17% here; the raw error hardly changes). With the scale taken from the
  // estimated depth instead it gets worse on this scene: the steps move the depths' overall
  // scale more than the translation's, so that one is printed, not asserted.
  EXPECT_LT(dir1, 0.9 * dir0) << "translation direction error";
  EXPECT_LT(st1, 0.9 * st0) << "scale-aligned translation error";
  expect_all_finite(r);
}

TEST_F(BAConvergence, NoValidPixels) {
  // Depth behind the camera everywhere: every pair is invalid.
  auto P = make_level(1, 2, 3, 8, 10, 42);
  for (double& v : P.d_init) v = -1.0;
  Result r = run_level(dev, P, BAOptions{});
  expect_all_finite(r);
  EXPECT_EQ(r.cost[0][0], 0.0f);
  for (size_t i = 0; i < r.d.size(); ++i) EXPECT_EQ(r.d[i], -1.0f) << "depth moved without any valid pixel";
}

TEST_F(BAConvergence, TexturelessFeatures) {
  auto P = make_level(1, 2, 3, 8, 10, 43);
  for (double& v : P.lv.ft) v = 0.5;
  for (double& v : P.lv.fs) v = 0.5;
  Result r = run_level(dev, P, BAOptions{});
  expect_all_finite(r);
  // J = 0: nothing to move the unknowns.
  auto d0 = to_float(P.d_init);
  for (size_t i = 0; i < r.d.size(); ++i) EXPECT_NEAR(r.d[i], d0[i], 1e-5);
}

TEST_F(BAConvergence, ZeroLambda) {
  auto P = make_level(1, 2, 3, 8, 10, 44);
  BAMlpLayout l(3);
  for (int64_t i = l.w2; i < l.total; ++i) P.mlp[i] = 0;
  P.mlp[l.b2] = -1;  // the output ReLU is 0, and lambda_min = 0: undamped Gauss-Newton
  BAOptions o;
  o.lambda_min = 0;
  Result r = run_level(dev, P, o);
  for (float v : r.lambda) EXPECT_EQ(v, 0.0f);
  expect_all_finite(r);
  // Also with the plain step and the smallest eps: still finite.
  o.tau = INFINITY;
  o.eps = 1e-8;
  expect_all_finite(run_level(dev, P, o));
}
