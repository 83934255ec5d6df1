// Adam over one flat arena (L2 and decoupled weight decay, several steps, device-side clip
// scale), the global gradient norm with its clip factor, and gradient zeroing.
#include <cmath>

#include "kernels/adam.h"
#include "kernels/adam_ref.h"
#include "kernels/gradnorm.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::testing;

class Adam : public VkTest {};

TEST_F(Adam, StepsMatchReference) {
  const int64_t n = 100003;  // not a multiple of any workgroup size
  for (bool decoupled : {false, true}) {
    SCOPED_TRACE(decoupled ? "AdamW" : "Adam L2");
    auto pv = random_floats(n, 1), gv = random_floats(n, 2, -1e-3f, 1e-3f);
    Tensor p = make_tensor(dev, {n}, "params", pv), g = make_tensor(dev, {n}, "grads", gv);
    Tensor m = make_tensor(dev, {n}, "m"), v = make_tensor(dev, {n}, "v");
    ops::AdamParams ap{1e-3, 0.9, 0.999, 1e-8, 0.01, decoupled};
    ref::AdamState s{to_double(pv), std::vector<double>(n, 0.0), std::vector<double>(n, 0.0)};
    Recorder rec(dev);
    for (int step = 1; step <= 3; ++step) {
      ops::adam_step(rec, p, g, m, v, step, ap);
      ref::adam_step(s, to_double(gv), step, 1e-3, 0.9, 0.999, 1e-8, 0.01, decoupled);
    }
    rec.run();
    EXPECT_CLOSE(p.download(), s.param, 1e-6);
    EXPECT_CLOSE(m.download(), s.m, 1e-5);
    EXPECT_CLOSE(v.download(), s.v, 1e-5);
  }
}

TEST_F(Adam, GradNormAndDeviceSideClipping) {
  const int64_t n = 300007;
  auto gv = random_floats(n, 3);
  auto gd = to_double(gv);
  const double norm = ref::grad_norm(gd);
  Tensor g = make_tensor(dev, {n}, "grads", gv), res = make_tensor(dev, {4}, "norm");
  auto pv = random_floats(n, 4);
  Tensor p = make_tensor(dev, {n}, "params", pv), m = make_tensor(dev, {n}, "m"), v = make_tensor(dev, {n}, "v");
  const float max_norm = float(norm / 4);
  Recorder rec(dev);
  ops::grad_norm(rec, g, res, max_norm);
  ops::adam_step(rec, p, g, m, v, 1, {}, res);  // reads the clip factor the norm just wrote
  rec.run();
  auto r = res.download();
  EXPECT_NEAR(r[1], norm, 1e-5 * norm);
  EXPECT_NEAR(r[2], norm * norm, 1e-5 * norm * norm);
  const double scale = max_norm / (norm + 1e-6);
  EXPECT_NEAR(r[0], scale, 1e-5);
  ref::AdamState s{to_double(pv), std::vector<double>(n, 0.0), std::vector<double>(n, 0.0)};
  ref::adam_step(s, gd, 1, 1e-4, 0.9, 0.999, 1e-8, 0.0, false, scale);
  EXPECT_CLOSE(m.download(), s.m, 1e-5);
  EXPECT_CLOSE(p.download(), s.param, 1e-6);

  Recorder rec2(dev);
  ops::grad_norm(rec2, g, res, 0.0f);  // no clipping: the factor is 1
  ops::zero_grad(rec2, g);
  rec2.run();
  EXPECT_EQ(res.download()[0], 1.0f);
  for (float x : g.download()) ASSERT_EQ(x, 0.0f);
}

TEST_F(Adam, RejectsMismatchedArenas) {
  Tensor p = make_tensor(dev, {10}, "p"), g = make_tensor(dev, {9}, "g");
  Recorder rec(dev);
  EXPECT_THROW(ops::adam_step(rec, p, g, p, p, 1, {}), Error);
  EXPECT_THROW(ops::adam_step(rec, p, p, p, p, 0, {}), Error);
}
