// Max pooling (3x3 stride 2 pad 1), adaptive/area and global average pooling, forward and
// backward against the double reference; the reference backward against finite differences.
#include "kernels/avgpool.h"
#include "kernels/avgpool_ref.h"
#include "kernels/maxpool.h"
#include "kernels/maxpool_ref.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::testing;

class Pool : public VkTest {};

TEST_F(Pool, MaxPoolMatchesReference) {
  for (auto [H, W] : {std::pair{13, 11}, std::pair{12, 10}, std::pair{1, 2}}) {
    SCOPED_TRACE(std::to_string(H) + "x" + std::to_string(W));
    const int N = 3, C = 7;
    auto xv = random_floats(size_t(N) * C * H * W, 1);
    xv[5 % xv.size()] = xv[0];  // a tie somewhere: the first in scan order wins
    Tensor x = make_tensor(dev, {N, C, H, W}, "x", xv);
    Shape os = ops::maxpool_output_shape(x.shape);
    ASSERT_EQ(os, (Shape{N, C, (H + 1) / 2, (W + 1) / 2}));
    Tensor y = make_tensor(dev, os, "y"), arg = make_tensor(dev, os, "argmax");
    auto dyv = random_floats(shape_numel(os), 2), dx0 = random_floats(x.numel(), 3);
    Tensor dy = make_tensor(dev, os, "dy", dyv), dx = make_tensor(dev, x.shape, "dx", dx0);
    Recorder rec(dev);
    ops::maxpool_forward(rec, x, y, arg);
    ops::maxpool_backward(rec, dy, arg, dx);
    rec.run();
    auto r = ref::maxpool_forward(N * C, H, W, to_double(xv));
    EXPECT_CLOSE(y.download(), r.y, 1e-7);
    auto a = arg.download();
    for (size_t i = 0; i < a.size(); ++i) ASSERT_EQ(int(a[i]), r.argmax[i]) << "output " << i;
    EXPECT_CLOSE(dx.download(), accumulated(dx0, ref::maxpool_backward(N * C, H, W, r, to_double(dyv))), 1e-6);
  }
}

TEST_F(Pool, AvgPoolMatchesReference) {
  struct Case { int H, W, OH, OW; };
  // Area downsampling by 2 and 4 (exact), odd adaptive sizes, and global pooling.
  for (Case c : {Case{12, 8, 6, 4}, Case{16, 12, 4, 3}, Case{13, 11, 5, 4}, Case{13, 11, 1, 1}, Case{7, 9, 7, 9}}) {
    SCOPED_TRACE(std::to_string(c.H) + "x" + std::to_string(c.W) + "->" + std::to_string(c.OH) + "x" + std::to_string(c.OW));
    const int N = 3, C = 7;
    auto xv = random_floats(size_t(N) * C * c.H * c.W, 4);
    Tensor x = make_tensor(dev, {N, C, c.H, c.W}, "x", xv), y = make_tensor(dev, {N, C, c.OH, c.OW}, "y");
    auto dyv = random_floats(y.numel(), 5), dx0 = random_floats(x.numel(), 6);
    Tensor dy = make_tensor(dev, y.shape, "dy", dyv), dx = make_tensor(dev, x.shape, "dx", dx0);
    Recorder rec(dev);
    ops::avgpool_forward(rec, x, y);
    ops::avgpool_backward(rec, dy, dx);
    rec.run();
    EXPECT_CLOSE(y.download(), ref::avgpool_forward(N * C, c.H, c.W, c.OH, c.OW, to_double(xv)), 1e-6);
    EXPECT_CLOSE(dx.download(), accumulated(dx0, ref::avgpool_backward(N * C, c.H, c.W, c.OH, c.OW, to_double(dyv))), 1e-6);
  }
}

TEST_F(Pool, GlobalAvgPoolTo2D) {
  auto xv = random_floats(3 * 7 * 6 * 20, 7);
  Tensor x = make_tensor(dev, {3, 7, 6, 20}, "x", xv), y = make_tensor(dev, {3, 7}, "y");
  Tensor dy = make_tensor(dev, {3, 7}, "dy", random_floats(21, 8)), dx = make_tensor(dev, x.shape, "dx");
  Recorder rec(dev);
  ops::global_avgpool_forward(rec, x, y);
  ops::global_avgpool_backward(rec, dy, dx);
  rec.run();
  EXPECT_CLOSE(y.download(), ref::avgpool_forward(21, 6, 20, 1, 1, to_double(xv)), 1e-6);
  auto d = dy.download(), g = dx.download();
  for (size_t i = 0; i < g.size(); ++i) ASSERT_NEAR(g[i], d[i / 120] / 120.0f, 1e-7);
}

TEST_F(Pool, ReferenceBackwardMatchesFiniteDifferences) {
  const int NC = 2, H = 7, W = 6;
  auto x = to_double(random_floats(NC * H * W, 9));  // distinct values: max pooling is smooth here
  auto rm = to_double(random_floats(NC * 4 * 3, 10)), ra = to_double(random_floats(NC * 3 * 4, 11));
  auto fm = [&](const std::vector<double>& xx) {
    auto y = ref::maxpool_forward(NC, H, W, xx).y;
    double l = 0;
    for (size_t i = 0; i < y.size(); ++i) l += y[i] * rm[i];
    return l;
  };
  expect_gradient(fm, x, ref::maxpool_backward(NC, H, W, ref::maxpool_forward(NC, H, W, x), rm), 1e-6, 1e-6, "maxpool");
  auto fa = [&](const std::vector<double>& xx) {
    auto y = ref::avgpool_forward(NC, H, W, 3, 4, xx);
    double l = 0;
    for (size_t i = 0; i < y.size(); ++i) l += y[i] * ra[i];
    return l;
  };
  expect_gradient(fa, x, ref::avgpool_backward(NC, H, W, 3, 4, ra), 1e-6, 1e-6, "avgpool");
}
