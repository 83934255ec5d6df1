// fill, copy, elementwise and reductions against the CPU reference, on sizes that are not
// multiples of the workgroup or subgroup size.
#include "kernels/basic.h"
#include "kernels/basic_ref.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::testing;

class Basic : public VkTest {};

static const int64_t kSizes[] = {1, 7, 255, 257, 4095, 4097, 100003};

TEST_F(Basic, FillAndCopy) {
  for (int64_t n : kSizes) {
    Tensor a = make_tensor(dev, {n}, "a"), b = make_tensor(dev, {n}, "b");
    Recorder rec(dev);
    ops::fill(rec, a, 2.5f);
    ops::copy(rec, a, b);
    rec.run();
    for (float v : b.download()) ASSERT_EQ(v, 2.5f) << "n=" << n;
    auto x = random_floats(n, 1);
    a.upload(x);
    Recorder rec2(dev);
    ops::copy(rec2, a, b);
    rec2.run();
    EXPECT_EQ(b.download(), x);
  }
}

TEST_F(Basic, Elementwise) {
  for (int64_t n : kSizes) {
    auto xv = random_floats(n, 2), yv = random_floats(n, 3);
    Tensor x = make_tensor(dev, {n}, "x", xv), y = make_tensor(dev, {n}, "y", yv);
    Tensor z = make_tensor(dev, {n}, "z"), w = make_tensor(dev, {n}, "w");
    Recorder rec(dev);
    ops::axpby(rec, 0.5f, x, -2.0f, y, z);
    ops::mul(rec, x, y, w);
    rec.run();
    EXPECT_CLOSE(z.download(), ref::axpby(0.5, to_double(xv), -2.0, to_double(yv)), 1e-6);
    EXPECT_CLOSE(w.download(), ref::mul(to_double(xv), to_double(yv)), 1e-6);
  }
}

TEST_F(Basic, InPlaceAxpyChain) {
  // y += x three times: each dispatch reads what the previous wrote, so barriers must be there.
  const int64_t n = 1000;
  auto xv = random_floats(n, 4), yv = random_floats(n, 5);
  Tensor x = make_tensor(dev, {n}, "x", xv), y = make_tensor(dev, {n}, "y", yv);
  Recorder rec(dev);
  for (int i = 0; i < 3; ++i) ops::axpby(rec, 1.0f, x, 1.0f, y, y);
  rec.run();
  EXPECT_CLOSE(y.download(), ref::axpby(3.0, to_double(xv), 1.0, to_double(yv)), 1e-6);
}

TEST_F(Basic, Reductions) {
  for (int64_t n : kSizes) {
    auto xv = random_floats(n, 6, -3, 2);
    Tensor x = make_tensor(dev, {n}, "x", xv);
    Tensor s = make_tensor(dev, {12}, "s");  // results 4 floats apart: views stay 16-byte aligned
    Recorder rec(dev);
    ops::reduce(rec, x, s.view(0, {1}), ops::ReduceOp::Sum);
    ops::reduce(rec, x, s.view(4, {1}), ops::ReduceOp::Mean);
    ops::reduce(rec, x, s.view(8, {1}), ops::ReduceOp::Max);
    rec.run();
    auto r = s.download();
    auto xd = to_double(xv);
    double sum = ref::sum(xd);
    EXPECT_NEAR(r[0], sum, 1e-5 * (1 + std::abs(sum)) + 1e-6 * n) << "n=" << n;
    EXPECT_NEAR(r[4], sum / n, 1e-5 * (1 + std::abs(sum / n))) << "n=" << n;
    EXPECT_EQ(r[8], static_cast<float>(ref::max(xd))) << "n=" << n;
  }
}

TEST_F(Basic, AllNegativeMax) {
  std::vector<float> v(333, -7.0f);
  v[200] = -1.5f;
  Tensor x = make_tensor(dev, {333}, "x", v), m = make_tensor(dev, {1}, "m");
  Recorder rec(dev);
  ops::reduce(rec, x, m, ops::ReduceOp::Max);
  rec.run();
  EXPECT_EQ(m.download()[0], -1.5f);
}
