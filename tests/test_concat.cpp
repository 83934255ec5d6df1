// Channel concatenation, its backward (accumulating split) and split, against the reference.
#include "kernels/concat.h"
#include "kernels/concat_ref.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::testing;

class Concat : public VkTest {};

TEST_F(Concat, ForwardBackwardSplit) {
  const int N = 3, H = 13, W = 11, HW = H * W;
  const std::vector<int> ch{7, 1, 4};
  std::vector<Tensor> xs, gs;
  std::vector<std::vector<double>> xd;
  std::vector<std::vector<float>> g0;
  for (size_t i = 0; i < ch.size(); ++i) {
    auto v = random_floats(size_t(N) * ch[i] * HW, 10 + i);
    xd.push_back(to_double(v));
    xs.push_back(make_tensor(dev, {N, ch[i], H, W}, "x" + std::to_string(i), v));
    g0.push_back(random_floats(v.size(), 20 + i));
    gs.push_back(make_tensor(dev, {N, ch[i], H, W}, "g" + std::to_string(i), g0.back()));
  }
  Tensor y = make_tensor(dev, {N, 12, H, W}, "y");
  auto dyv = random_floats(y.numel(), 3);
  Tensor dy = make_tensor(dev, y.shape, "dy", dyv);
  std::vector<Tensor> parts{make_tensor(dev, {N, 5, H, W}, "p0"), make_tensor(dev, {N, 7, H, W}, "p1")};
  Recorder rec(dev);
  ops::concat_forward(rec, xs, y);
  ops::concat_backward(rec, dy, gs);
  ops::split_forward(rec, y, parts);
  rec.run();
  auto want = ref::concat_forward(N, HW, xd, ch);
  EXPECT_CLOSE(y.download(), want, 0.0);
  auto grads = ref::concat_backward(N, HW, to_double(dyv), ch);
  for (size_t i = 0; i < ch.size(); ++i) {
    for (size_t k = 0; k < grads[i].size(); ++k) grads[i][k] += g0[i][k];
    EXPECT_CLOSE(gs[i].download(), grads[i], 1e-7);
  }
  auto sp = ref::concat_backward(N, HW, want, {5, 7});
  EXPECT_CLOSE(parts[0].download(), sp[0], 0.0);
  EXPECT_CLOSE(parts[1].download(), sp[1], 0.0);
}

TEST_F(Concat, RejectsMismatch) {
  Tensor a = make_tensor(dev, {2, 3, 4, 5}, "a"), b = make_tensor(dev, {2, 3, 4, 6}, "b");
  Tensor y = make_tensor(dev, {2, 6, 4, 5}, "y"), y2 = make_tensor(dev, {2, 7, 4, 5}, "y2");
  Recorder rec(dev);
  EXPECT_THROW(ops::concat_forward(rec, {a, b}, y), Error);
  EXPECT_THROW(ops::concat_forward(rec, {a, a}, y2), Error);
}
