// Batch norm 2-D in training and evaluation mode against the double reference (outputs,
// running statistics, saved statistics, gradients); the reference backward against finite
// differences.
#include "kernels/batchnorm.h"
#include "kernels/batchnorm_ref.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::testing;

class BatchNorm : public VkTest {};

static void run_case(Device& dev, int N, int C, int H, int W, bool training) {
  SCOPED_TRACE(std::to_string(N) + "x" + std::to_string(C) + "x" + std::to_string(H) + "x" + std::to_string(W) +
               (training ? " train" : " eval"));
  const int HW = H * W;
  // An offset mean: the two-pass variance must not lose it.
  auto xv = random_floats(size_t(N) * C * HW, 1, 2.0f, 5.0f);
  auto gv = random_floats(C, 2, 0.5f, 1.5f), bv = random_floats(C, 3);
  auto rmv = random_floats(C, 4), rvv = random_floats(C, 5, 0.5f, 2.0f);
  auto dyv = random_floats(xv.size(), 6);
  Tensor x = make_tensor(dev, {N, C, H, W}, "x", xv), g = make_tensor(dev, {C}, "gamma", gv);
  Tensor b = make_tensor(dev, {C}, "beta", bv), rm = make_tensor(dev, {C}, "rm", rmv), rv = make_tensor(dev, {C}, "rv", rvv);
  Tensor y = make_tensor(dev, x.shape, "y"), save = make_tensor(dev, {2, C}, "save");
  Tensor dy = make_tensor(dev, x.shape, "dy", dyv);
  auto dx0 = random_floats(xv.size(), 7), dg0 = random_floats(C, 8), db0 = random_floats(C, 9);
  Tensor dx = make_tensor(dev, x.shape, "dx", dx0), dg = make_tensor(dev, {C}, "dg", dg0), db = make_tensor(dev, {C}, "db", db0);
  Recorder rec(dev);
  ops::batchnorm_forward(rec, x, g, b, rm, rv, y, save, {training, 1e-5f, 0.1f});
  ops::batchnorm_backward(rec, x, g, save, dy, dx, dg, db, training);
  rec.run();
  auto r = ref::batchnorm_forward(N, C, HW, to_double(xv), to_double(gv), to_double(bv), to_double(rmv), to_double(rvv),
                                  training);
  EXPECT_CLOSE(y.download(), r.y, 1e-4);
  EXPECT_CLOSE(rm.download(), r.running_mean, 1e-5);
  EXPECT_CLOSE(rv.download(), r.running_var, 1e-5);
  auto s = save.download();
  EXPECT_CLOSE(std::vector<float>(s.begin(), s.begin() + C), r.mean, 1e-5);
  EXPECT_CLOSE(std::vector<float>(s.begin() + C, s.end()), r.invstd, 1e-4);
  auto gr = ref::batchnorm_backward(N, C, HW, to_double(xv), to_double(gv), r.mean, r.invstd, to_double(dyv), training);
  EXPECT_CLOSE(dx.download(), accumulated(dx0, gr.dx), 1e-4);
  EXPECT_CLOSE(dg.download(), accumulated(dg0, gr.dgamma), 1e-4);
  EXPECT_CLOSE(db.download(), accumulated(db0, gr.dbeta), 1e-4);
}

TEST_F(BatchNorm, TrainingMatchesReference) {
  run_case(dev, 3, 7, 13, 11, true);
  run_case(dev, 2, 5, 31, 29, true);  // more pixels per channel than invocations
  run_case(dev, 1, 3, 1, 1, true);    // one value per channel: the running variance stays finite
  run_case(dev, 9, 33, 2, 3, true);   // small maps: the flattened (n, pixel) loop crosses images
}

// A constant channel far from zero: the variance is 0, so gamma * invstd is ~316 and the output
// is beta alone. Any rounding of the mean is multiplied by 316 there: folding the mean into the
// bias (x * a + (beta - mean * a)) was off by 4e-3, and so is a plain float sum of 40 values of
// 97.3 divided by 40. With sums of x - x0 and (x - mean) * a + beta the output is exact.
TEST_F(BatchNorm, ConstantChannelGivesBeta) {
  const int N = 2, C = 3, HW = 20;
  std::vector<float> xv(size_t(N) * C * HW);
  for (int n = 0; n < N; ++n)
    for (int c = 0; c < C; ++c)
      for (int i = 0; i < HW; ++i) xv[(size_t(n) * C + c) * HW + i] = 97.3f + 11.1f * c;
  const auto gv = random_floats(C, 2, 0.5f, 1.5f), bv = random_floats(C, 3);
  Tensor x = make_tensor(dev, {N, C, 4, 5}, "x", xv), g = make_tensor(dev, {C}, "gamma", gv);
  Tensor b = make_tensor(dev, {C}, "beta", bv), rm = make_tensor(dev, {C}, "rm", std::vector<float>(C, 0.0f));
  Tensor rv = make_tensor(dev, {C}, "rv", std::vector<float>(C, 1.0f));
  Tensor y = make_tensor(dev, x.shape, "y"), save = make_tensor(dev, {2, C}, "save");
  Recorder rec(dev);
  ops::batchnorm_forward(rec, x, g, b, rm, rv, y, save, {true, 1e-5f, 0.1f});
  rec.run();
  const auto yv = y.download();
  for (size_t i = 0; i < yv.size(); ++i) EXPECT_WITHIN(yv[i], bv[(i / HW) % C], 1e-6) << "element " << i;
}

TEST_F(BatchNorm, EvaluationMatchesReference) { run_case(dev, 3, 7, 13, 11, false); }

TEST_F(BatchNorm, ReferenceBackwardMatchesFiniteDifferences) {
  const int N = 2, C = 3, HW = 5;
  auto x = to_double(random_floats(N * C * HW, 11, -2, 2)), g = to_double(random_floats(C, 12, 0.5, 1.5));
  auto b = to_double(random_floats(C, 13)), r = to_double(random_floats(N * C * HW, 14));
  std::vector<double> rm(C, 0.1), rv(C, 1.3);
  for (bool training : {true, false}) {
    auto loss = [&](const std::vector<double>& xx, const std::vector<double>& gg, const std::vector<double>& bb) {
      auto y = ref::batchnorm_forward(N, C, HW, xx, gg, bb, rm, rv, training).y;
      double l = 0;
      for (size_t i = 0; i < y.size(); ++i) l += y[i] * r[i];
      return l;
    };
    auto f = ref::batchnorm_forward(N, C, HW, x, g, b, rm, rv, training);
    auto gr = ref::batchnorm_backward(N, C, HW, x, g, f.mean, f.invstd, r, training);
    expect_gradient([&](const std::vector<double>& v) { return loss(v, g, b); }, x, gr.dx, 1e-6, 1e-6, "dx");
    expect_gradient([&](const std::vector<double>& v) { return loss(x, v, b); }, g, gr.dgamma, 1e-6, 1e-6, "dgamma");
    expect_gradient([&](const std::vector<double>& v) { return loss(x, g, v); }, b, gr.dbeta, 1e-6, 1e-6, "dbeta");
  }
}

TEST_F(BatchNorm, RejectsWrongShapes) {
  Tensor x = make_tensor(dev, {2, 3, 4, 4}, "x"), c3 = make_tensor(dev, {3}, "c3"), c4 = make_tensor(dev, {4}, "c4");
  Tensor y = make_tensor(dev, x.shape, "y"), save = make_tensor(dev, {2, 3}, "save");
  Recorder rec(dev);
  EXPECT_THROW(ops::batchnorm_forward(rec, x, c4, c3, c3, c3, y, save, {}), Error);
}
