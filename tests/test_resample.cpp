// Nearest (x2 to odd sizes and arbitrary sizes), bilinear (align_corners=False, up and down)
// and area resizing, forward and backward against the double reference; the reference
// backward against finite differences.
#include "kernels/avgpool_ref.h"
#include "kernels/resample.h"
#include "kernels/resample_ref.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::testing;

class ResampleTest : public VkTest {};

struct Case { int H, W, OH, OW; };
static const Case kCases[] = {{13, 11, 26, 22}, {6, 5, 13, 11}, {13, 11, 7, 6}, {13, 11, 40, 9}, {5, 4, 5, 4}, {1, 1, 3, 2}};

TEST_F(ResampleTest, MatchesReference) {
  const int N = 3, C = 7;
  for (auto mode : {ops::Resample::Nearest, ops::Resample::Bilinear}) {
    const bool bl = mode == ops::Resample::Bilinear;
    for (Case c : kCases) {
      SCOPED_TRACE(std::string(bl ? "bilinear " : "nearest ") + std::to_string(c.H) + "x" + std::to_string(c.W) + "->" +
                   std::to_string(c.OH) + "x" + std::to_string(c.OW));
      auto xv = random_floats(size_t(N) * C * c.H * c.W, 1);
      Tensor x = make_tensor(dev, {N, C, c.H, c.W}, "x", xv), y = make_tensor(dev, {N, C, c.OH, c.OW}, "y");
      auto dyv = random_floats(y.numel(), 2), dx0 = random_floats(x.numel(), 3);
      Tensor dy = make_tensor(dev, y.shape, "dy", dyv), dx = make_tensor(dev, x.shape, "dx", dx0);
      Recorder rec(dev);
      ops::resample_forward(rec, mode, x, y);
      ops::resample_backward(rec, mode, dy, dx);
      rec.run();
      EXPECT_CLOSE(y.download(), ref::resample_forward(bl, N * C, c.H, c.W, c.OH, c.OW, to_double(xv)), 1e-5);
      EXPECT_CLOSE(dx.download(), accumulated(dx0, ref::resample_backward(bl, N * C, c.H, c.W, c.OH, c.OW, to_double(dyv))), 1e-5);
    }
  }
}

TEST_F(ResampleTest, NearestDoublesOddSizes) {
  auto xv = random_floats(2 * 3 * 5, 4);
  Tensor x = make_tensor(dev, {1, 2, 3, 5}, "x", xv), y = make_tensor(dev, {1, 2, 6, 10}, "y");
  Recorder rec(dev);
  ops::resample_forward(rec, ops::Resample::Nearest, x, y);
  rec.run();
  auto v = y.download();
  for (int c = 0; c < 2; ++c)
    for (int oy = 0; oy < 6; ++oy)
      for (int ox = 0; ox < 10; ++ox) ASSERT_EQ(v[(c * 6 + oy) * 10 + ox], xv[(c * 3 + oy / 2) * 5 + ox / 2]);
}

TEST_F(ResampleTest, AreaIsAveragePooling) {
  auto xv = random_floats(3 * 7 * 16 * 12, 5);
  Tensor x = make_tensor(dev, {3, 7, 16, 12}, "x", xv), y = make_tensor(dev, {3, 7, 4, 3}, "y");
  Recorder rec(dev);
  ops::resample_forward(rec, ops::Resample::Area, x, y);
  rec.run();
  EXPECT_CLOSE(y.download(), ref::avgpool_forward(21, 16, 12, 4, 3, to_double(xv)), 1e-6);
}

TEST_F(ResampleTest, ReferenceBackwardMatchesFiniteDifferences) {
  for (bool bl : {false, true})
    for (Case c : {Case{5, 4, 11, 7}, Case{7, 6, 3, 4}}) {
      auto x = to_double(random_floats(2 * c.H * c.W, 6));
      auto r = to_double(random_floats(2 * c.OH * c.OW, 7));
      auto f = [&](const std::vector<double>& xx) {
        auto y = ref::resample_forward(bl, 2, c.H, c.W, c.OH, c.OW, xx);
        double l = 0;
        for (size_t i = 0; i < y.size(); ++i) l += y[i] * r[i];
        return l;
      };
      expect_gradient(f, x, ref::resample_backward(bl, 2, c.H, c.W, c.OH, c.OW, r), 1e-6, 1e-6, bl ? "bilinear" : "nearest");
    }
}
