// The Vulkan BA layer against the double reference, forward and backward, in float32: one
// level on rendered problems (odd sizes, 7 channels), each option, and the multi-level driver.
#include <cmath>

#include "kernels/ba.h"
#include "kernels/ba_ref.h"
#include "tests/support/testing.h"
#include "tests/test_ba_problem.h"

using namespace vkdba;
using namespace vkdba::testing;
using namespace vkdba::batest;

namespace {

class BALayerTest : public VkTest {};

Vec upstream(size_t n, uint64_t seed, bool pose) {
  Rng r(seed);
  Vec v(n);
  for (size_t i = 0; i < n; ++i) v[i] = (pose && i % 16 >= 12) ? 0.0 : r.sym(1);
  return v;
}

Tensor dev_tensor(Device& dev, const Shape& s, const Vec& v, const std::string& name) {
  return make_tensor(dev, s, name, to_float(v));
}

// Runs one level on the device and the reference; compares outputs and all gradients.
void compare_level(Device& dev, LevelProblem& P, const BAOptions& o, double tol_fwd, double tol_bwd) {
  const auto& lv = P.lv;
  const int B = lv.B, S = lv.S, C = lv.C, H = lv.H, W = lv.W;
  // The reference sees the float-rounded inputs.
  for (Vec* v : {&P.lv.ft, &P.lv.fs, &P.lv.K, &P.d_init, &P.T_init, &P.mlp})
    for (double& x : *v) x = static_cast<float>(x);
  ref::BALevelTrace tr;
  Vec d_ref, T_ref;
  ref::ba_level_forward(lv, P.mlp, P.d_init, P.T_init, o, d_ref, T_ref, &tr);
  Vec wd = upstream(d_ref.size(), 11, false), wT = upstream(T_ref.size(), 12, true);
  ref::BALevelGrads g;
  ref::ba_level_backward(lv, P.mlp, tr, o, wd, wT, g);

  Tensor ft = dev_tensor(dev, {B, C, H, W}, lv.ft, "feat_t"), fs = dev_tensor(dev, {B, S, C, H, W}, lv.fs, "feat_s");
  Tensor d = dev_tensor(dev, {B, 1, H, W}, P.d_init, "depth"), T = dev_tensor(dev, {B, S, 4, 4}, P.T_init, "pose");
  Tensor K = dev_tensor(dev, {B, 3, 3}, lv.K, "K"), mlp = dev_tensor(dev, {BAMlpLayout(C).total}, P.mlp, "mlp");
  Tensor d_out = make_tensor(dev, {B, 1, H, W}, "depth_out"), T_out = make_tensor(dev, {B, S, 4, 4}, "pose_out");
  ops::BALevelOp op(dev, B, S, C, H, W, o);
  {
    Recorder rec(dev);
    op.forward(rec, ft, fs, d, T, K, 1.0f, 1.0f, mlp, d_out, T_out);
    rec.run();
  }
  EXPECT_CLOSE(d_out.download(), d_ref, tol_fwd);
  EXPECT_CLOSE(T_out.download(), T_ref, tol_fwd);
  Vec lam;
  for (int b = 0; b < B; ++b)
    for (int k = 0; k < o.iterations; ++k) lam.push_back(tr.steps[k].lambda[b]);
  EXPECT_CLOSE(op.lambda().download(), lam, tol_fwd);
  for (int b = 0; b < B; ++b) EXPECT_NEAR(op.cost(0)[b], tr.steps[0].cost[b], 1e-4 * (1 + tr.steps[0].cost[b]));

  Tensor gdo = dev_tensor(dev, {B, 1, H, W}, wd, "grad_depth_out"), gTo = dev_tensor(dev, {B, S, 4, 4}, wT, "grad_pose_out");
  Tensor gft = make_tensor(dev, ft.shape, "grad_feat_t"), gfs = make_tensor(dev, fs.shape, "grad_feat_s");
  Tensor gd = make_tensor(dev, d.shape, "grad_depth"), gT = make_tensor(dev, T.shape, "grad_pose");
  Tensor gmlp = make_tensor(dev, mlp.shape, "grad_mlp");
  {
    Recorder rec(dev);
    op.backward(rec, gdo, gTo, gft, gfs, gd, gT, gmlp);
    rec.run();
  }
  EXPECT_CLOSE(gft.download(), g.ft, tol_bwd);
  EXPECT_CLOSE(gfs.download(), g.fs, tol_bwd);
  EXPECT_CLOSE(gd.download(), g.d, tol_bwd);
  EXPECT_CLOSE(gT.download(), g.T, tol_bwd);
  EXPECT_CLOSE(gmlp.download(), g.mlp, tol_bwd);
}

}  // namespace

TEST_F(BALayerTest, LevelMatchesReference) {
  auto P = make_level(2, 2, 7, 13, 11, 21);
  BAOptions o;
  o.iterations = 3;
  compare_level(dev, P, o, 2e-4, 2e-3);
}

TEST_F(BALayerTest, ThreeSourcesMatchReference) {
  auto P = make_level(1, 3, 4, 9, 14, 22);
  BAOptions o;
  o.iterations = 2;
  compare_level(dev, P, o, 2e-4, 2e-3);
}

TEST_F(BALayerTest, PlainStepDepthPriorMatchReference) {
  auto P = make_level(2, 2, 5, 10, 12, 23);
  BAOptions o;
  o.iterations = 2;
  o.tau = INFINITY;
  o.depth_prior = 0.2;
  o.eps = 1e-3;
  o.lambda_min = 0.05;
  compare_level(dev, P, o, 2e-4, 2e-3);
}

TEST_F(BALayerTest, StopGradientMatchesReference) {
  auto P = make_level(1, 2, 5, 10, 12, 24);
  BAOptions o;
  o.iterations = 2;
  o.stop_grad_jacobian = true;
  compare_level(dev, P, o, 2e-4, 2e-3);
}

TEST_F(BALayerTest, TruncatedBackwardMatchesReference) {
  auto P = make_level(1, 2, 5, 10, 12, 25);
  BAOptions o;
  o.iterations = 3;
  o.truncate = 1;
  compare_level(dev, P, o, 2e-4, 2e-3);
}

// The interleaved feature texture is split into batch chunks when it would exceed one storage
// binding (128 MiB on lavapipe; the paper's sizes need it). A small cap runs the same path
// here: 3 batch elements in chunks of 2 and 1.
TEST_F(BALayerTest, BatchSplitMatchesReference) {
  auto P = make_level(3, 2, 4, 8, 10, 26);
  BAOptions o;
  o.iterations = 2;
  o.max_binding_bytes = 2 * 2 * 4 * 8 * 10 * 16;  // two batch elements' texture (S C H W x 4 floats)
  compare_level(dev, P, o, 2e-4, 2e-3);
}

TEST_F(BALayerTest, MultiLevelMatchesReference) {
  auto p = make_problem(2, 2, 6, 24, 40, 3, 31);
  for (Vec* v : {&p.K, &p.D, &p.T0}) for (double& x : *v) x = static_cast<float>(x);
  for (auto* vs : {&p.ft, &p.fs, &p.mlp}) for (Vec& v : *vs) for (double& x : v) x = static_cast<float>(x);
  BAOptions o;
  o.iterations = 2;
  o.levels = 3;
  ref::BATrace tr;
  Vec D_ref, T_ref;
  ref::ba_forward(p, o, D_ref, T_ref, &tr);
  Vec wD = upstream(D_ref.size(), 5, false), wT = upstream(T_ref.size(), 6, true);
  ref::BAGrads g;
  ref::ba_backward(p, tr, o, wD, wT, g);

  const int B = p.B, S = p.S, H = p.H, W = p.W;
  std::vector<Tensor> ft, fs, mlp, gft, gfs, gmlp;
  for (int l = 0; l < 3; ++l) {
    const int C = p.C[l], h = p.Hl[l], w = p.Wl[l];
    ft.push_back(dev_tensor(dev, {B, C, h, w}, p.ft[l], "feat_t"));
    fs.push_back(dev_tensor(dev, {B, S, C, h, w}, p.fs[l], "feat_s"));
    mlp.push_back(dev_tensor(dev, {BAMlpLayout(C).total}, p.mlp[l], "mlp"));
    gft.push_back(make_tensor(dev, ft.back().shape, "gft"));
    gfs.push_back(make_tensor(dev, fs.back().shape, "gfs"));
    gmlp.push_back(make_tensor(dev, mlp.back().shape, "gmlp"));
  }
  Tensor D = dev_tensor(dev, {B, 1, H, W}, p.D, "D"), T0 = dev_tensor(dev, {B, S, 4, 4}, p.T0, "T0");
  Tensor K = dev_tensor(dev, {B, 3, 3}, p.K, "K");
  Tensor Dh = make_tensor(dev, D.shape, "D_hat"), Th = make_tensor(dev, T0.shape, "T_hat");
  ops::BALayer layer(dev, o);
  {
    Recorder rec(dev);
    layer.forward(rec, ft, fs, D, T0, K, mlp, Dh, Th);
    rec.run();
  }
  EXPECT_CLOSE(Dh.download(), D_ref, 2e-4);
  EXPECT_CLOSE(Th.download(), T_ref, 2e-4);
  Tensor gDh = dev_tensor(dev, D.shape, wD, "gD_hat"), gTh = dev_tensor(dev, T0.shape, wT, "gT_hat");
  Tensor gD = make_tensor(dev, D.shape, "gD"), gT0 = make_tensor(dev, T0.shape, "gT0");
  {
    Recorder rec(dev);
    layer.backward(rec, gDh, gTh, gft, gfs, gD, gT0, gmlp);
    rec.run();
  }
  EXPECT_CLOSE(gD.download(), g.D, 2e-3);
  EXPECT_CLOSE(gT0.download(), g.T0, 2e-3);
  for (int l = 0; l < 3; ++l) {
    EXPECT_CLOSE(gft[l].download(), g.ft[l], 2e-3) << "level " << l;
    EXPECT_CLOSE(gfs[l].download(), g.fs[l], 2e-3) << "level " << l;
    EXPECT_CLOSE(gmlp[l].download(), g.mlp[l], 2e-3) << "level " << l;
  }
}

// The layer's per-call temporaries taken from a per-step arena (the graph executor's) give the
// same bits as buffers of their own, though the arena holds another step's leftovers: the
// temporaries that are accumulated into start from zero.
TEST_F(BALayerTest, ArenaTemporariesMatchOwnBuffers) {
  auto p = make_problem(2, 2, 6, 24, 40, 3, 32);
  BAOptions o;
  o.iterations = 2;
  o.levels = 3;
  const int B = p.B, S = p.S, H = p.H, W = p.W;
  std::vector<Tensor> ft, fs, mlp;
  for (int l = 0; l < 3; ++l) {
    const int C = p.C[l], h = p.Hl[l], w = p.Wl[l];
    ft.push_back(dev_tensor(dev, {B, C, h, w}, p.ft[l], "feat_t"));
    fs.push_back(dev_tensor(dev, {B, S, C, h, w}, p.fs[l], "feat_s"));
    mlp.push_back(dev_tensor(dev, {BAMlpLayout(C).total}, p.mlp[l], "mlp"));
  }
  Tensor D = dev_tensor(dev, {B, 1, H, W}, p.D, "D"), T0 = dev_tensor(dev, {B, S, 4, 4}, p.T0, "T0");
  Tensor K = dev_tensor(dev, {B, 3, 3}, p.K, "K");
  Tensor gDh = dev_tensor(dev, D.shape, upstream(D.numel(), 5, false), "gD_hat");
  Tensor gTh = dev_tensor(dev, T0.shape, upstream(T0.numel(), 6, true), "gT_hat");
  // Every output and gradient of one forward and backward, downloaded in one list.
  auto run = [&](ops::BALayer& layer, Arena* arena) {
    std::vector<Tensor> gft, gfs, gmlp;
    for (int l = 0; l < 3; ++l) {
      gft.push_back(make_tensor(dev, ft[l].shape, "gft"));
      gfs.push_back(make_tensor(dev, fs[l].shape, "gfs"));
      gmlp.push_back(make_tensor(dev, mlp[l].shape, "gmlp"));
    }
    Tensor Dh = make_tensor(dev, D.shape, "D_hat"), Th = make_tensor(dev, T0.shape, "T_hat");
    Tensor gD = make_tensor(dev, D.shape, "gD"), gT0 = make_tensor(dev, T0.shape, "gT0");
    if (arena) arena->reset();
    Recorder rec(dev);
    layer.forward(rec, ft, fs, D, T0, K, mlp, Dh, Th, arena);
    layer.backward(rec, gDh, gTh, gft, gfs, gD, gT0, gmlp, arena);
    rec.run();
    std::vector<float> all;
    for (const Tensor& t : {Dh, Th, gD, gT0}) for (float v : t.download()) all.push_back(v);
    for (const auto* ts : {&gft, &gfs, &gmlp}) for (const Tensor& t : *ts) for (float v : t.download()) all.push_back(v);
    return all;
  };
  ops::BALayer own(dev, o), planned(dev, o);
  const std::vector<float> want = run(own, nullptr);
  Arena arena(dev, 1 << 20, "test.scratch");
  // Leftovers: the arena's memory full of large values before the first step.
  Tensor junk = arena.alloc({4 << 20}, "junk");
  junk.upload(std::vector<float>(junk.numel(), 1e30f));
  for (int step = 0; step < 2; ++step) {
    const std::vector<float> got = run(planned, &arena);
    ASSERT_EQ(got.size(), want.size());
    for (size_t i = 0; i < got.size(); ++i) ASSERT_EQ(got[i], want[i]) << "step " << step << ", value " << i;
  }
  EXPECT_GT(arena.peak(), 0u);
}
