// ReLU, ELU and sigmoid forward and backward against the double reference (which is checked
// against finite differences), including large |x| where a naive sigmoid overflows.
#include <cmath>

#include "kernels/activation.h"
#include "kernels/activation_ref.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::testing;

class ActivationTest : public VkTest {};

static const ops::Activation kOps[] = {ops::Activation::ReLU, ops::Activation::ELU, ops::Activation::Sigmoid};

TEST_F(ActivationTest, MatchesReference) {
  const int64_t n = 3 * 7 * 13 * 11;
  auto xv = random_floats(n, 1, -4, 4);
  xv[0] = -100.0f;
  xv[1] = 100.0f;
  auto dyv = random_floats(n, 2);
  for (auto a : kOps) {
    int op = int(a);
    SCOPED_TRACE(op);
    Tensor x = make_tensor(dev, {3, 7, 13, 11}, "x", xv), y = make_tensor(dev, x.shape, "y");
    Tensor dy = make_tensor(dev, x.shape, "dy", dyv);
    auto dx0 = random_floats(n, 3);
    Tensor dx = make_tensor(dev, x.shape, "dx", dx0);
    Recorder rec(dev);
    ops::activation_forward(rec, a, x, y);
    ops::activation_backward(rec, a, y, dy, dx);
    rec.run();
    EXPECT_CLOSE(y.download(), ref::activation_forward(op, to_double(xv)), 1e-6);
    auto g = ref::activation_backward(op, to_double(xv), to_double(dyv));
    for (size_t i = 0; i < g.size(); ++i) g[i] += dx0[i];
    EXPECT_CLOSE(dx.download(), g, 1e-5);
  }
}

TEST_F(ActivationTest, InPlace) {
  auto xv = random_floats(1001, 4, -3, 3);
  Tensor x = make_tensor(dev, {1001}, "x", xv);
  Recorder rec(dev);
  ops::activation_forward(rec, ops::Activation::ELU, x, x);
  rec.run();
  EXPECT_CLOSE(x.download(), ref::activation_forward(1, to_double(xv)), 1e-6);
}

TEST_F(ActivationTest, ReferenceBackwardMatchesFiniteDifferences) {
  auto x = to_double(random_floats(50, 5, -3, 3));
  for (auto& v : x)
    if (std::abs(v) < 1e-3) v = 0.5;  // ReLU and ELU have a kink at 0
  auto r = to_double(random_floats(50, 6));
  for (int op = 0; op < 3; ++op) {
    auto f = [&](const std::vector<double>& xx) {
      auto y = ref::activation_forward(op, xx);
      double l = 0;
      for (size_t i = 0; i < y.size(); ++i) l += y[i] * r[i];
      return l;
    };
    expect_gradient(f, x, ref::activation_backward(op, x, r), 1e-6, 1e-6, "op " + std::to_string(op));
  }
}
