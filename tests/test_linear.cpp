// Fully connected forward and backward against the double reference; reference backward
// against finite differences.
#include "kernels/linear.h"
#include "kernels/linear_ref.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::testing;

class Linear : public VkTest {};

TEST_F(Linear, MatchesReference) {
  for (bool bias : {true, false}) {
    const int B = 3, I = 77, O = 13;
    auto xv = random_floats(B * I, 1), wv = random_floats(O * I, 2), bv = random_floats(O, 3), dyv = random_floats(B * O, 4);
    auto dx0 = random_floats(B * I, 5), dw0 = random_floats(O * I, 6), db0 = random_floats(O, 7);
    Tensor x = make_tensor(dev, {B, I}, "x", xv), w = make_tensor(dev, {O, I}, "w", wv);
    Tensor b = bias ? make_tensor(dev, {O}, "b", bv) : Tensor{};
    Tensor y = make_tensor(dev, {B, O}, "y"), dy = make_tensor(dev, {B, O}, "dy", dyv);
    Tensor dx = make_tensor(dev, x.shape, "dx", dx0), dw = make_tensor(dev, w.shape, "dw", dw0);
    Tensor db = make_tensor(dev, {O}, "db", db0);
    Recorder rec(dev);
    ops::linear_forward(rec, x, w, b, y);
    ops::linear_backward(rec, x, w, dy, dx, dw, bias ? db : Tensor{});
    rec.run();
    EXPECT_CLOSE(y.download(), ref::linear_forward(B, I, O, to_double(xv), to_double(wv), bias ? to_double(bv) : std::vector<double>{}), 1e-5);
    auto g = ref::linear_backward(B, I, O, to_double(xv), to_double(wv), to_double(dyv));
    EXPECT_CLOSE(dx.download(), accumulated(dx0, g.dx), 1e-5);
    EXPECT_CLOSE(dw.download(), accumulated(dw0, g.dw), 1e-5);
    if (bias) EXPECT_CLOSE(db.download(), accumulated(db0, g.db), 1e-5);
    else EXPECT_EQ(db.download(), db0);
  }
}

TEST_F(Linear, ReferenceBackwardMatchesFiniteDifferences) {
  const int B = 2, I = 5, O = 3;
  auto x = to_double(random_floats(B * I, 8)), w = to_double(random_floats(O * I, 9)), b = to_double(random_floats(O, 10));
  auto r = to_double(random_floats(B * O, 11));
  auto loss = [&](const std::vector<double>& xx, const std::vector<double>& ww, const std::vector<double>& bb) {
    auto y = ref::linear_forward(B, I, O, xx, ww, bb);
    double l = 0;
    for (size_t i = 0; i < y.size(); ++i) l += y[i] * r[i];
    return l;
  };
  auto g = ref::linear_backward(B, I, O, x, w, r);
  expect_gradient([&](const std::vector<double>& v) { return loss(v, w, b); }, x, g.dx, 1e-7, 1e-6, "dx");
  expect_gradient([&](const std::vector<double>& v) { return loss(x, v, b); }, w, g.dw, 1e-7, 1e-6, "dw");
  expect_gradient([&](const std::vector<double>& v) { return loss(x, w, v); }, b, g.db, 1e-7, 1e-6, "db");
}
