// Edge-aware smoothness on mean-normalised disparity: device against the double reference, the
// reference's backward against central differences, the device backward against it.
#include "kernels/smoothness.h"
#include "kernels/smoothness_ref.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::testing;

class Smoothness : public VkTest {};

static void run_cases(Device& dev, int order) {
  struct Case { int B, C, h, w; };
  // The last case spans several 4096-pixel chunks per image; the second is the smallest allowed.
  for (Case c : {Case{2, 3, 13, 17}, Case{3, 1, order + 1, 5}, Case{1, 3, 70, 91}}) {
    SCOPED_TRACE("order " + std::to_string(order) + ", " + std::to_string(c.h) + "x" + std::to_string(c.w));
    const size_t hw = size_t(c.h) * c.w;
    auto dv = random_floats(c.B * hw, 1, 0.05f, 1.0f), iv = random_floats(c.B * c.C * hw, 2, 0, 1);
    auto disp = to_double(dv), img = to_double(iv);
    const double weight = ops::smoothness_weight(1);
    double L = ref::smoothness(disp, img, c.B, c.C, c.h, c.w, weight, order);
    std::vector<double> g(disp.size(), 0);
    ref::smoothness_backward(disp, img, c.B, c.C, c.h, c.w, weight, g, order);
    if (hw < 1000)
      expect_gradient([&](const std::vector<double>& x) { return ref::smoothness(x, img, c.B, c.C, c.h, c.w, weight, order); },
                      disp, g, 1e-6, 1e-7, "smoothness " + std::to_string(c.h) + "x" + std::to_string(c.w));

    Tensor dt = make_tensor(dev, {c.B, 1, c.h, c.w}, "disp", dv), it = make_tensor(dev, {c.B, c.C, c.h, c.w}, "img", iv);
    Tensor outv = make_tensor(dev, {1}, "loss", std::vector<float>{2.0f});
    std::vector<float> half(disp.size(), 0.5f);
    Tensor gt = make_tensor(dev, {c.B, 1, c.h, c.w}, "gdisp", half);
    ops::SmoothnessState st;
    Recorder rec(dev);
    ops::smoothness_forward(rec, dt, it, float(weight), outv, true, st, order);
    ops::smoothness_backward(rec, dt, it, float(weight), st, gt, nullptr, order);
    rec.run();
    EXPECT_NEAR(outv.download()[0], 2.0 + L, 1e-5 * (2 + L));
    for (double& v : g) v += 0.5;
    EXPECT_CLOSE(gt.download(), g, 1e-5);
  }
}

TEST_F(Smoothness, MatchesReference) { run_cases(dev, 1); }
TEST_F(Smoothness, SecondOrderMatchesReference) { run_cases(dev, 2); }

// Second order is blind to a disparity linear in the row (a ground plane's) and in the column;
// first order is not.
TEST_F(Smoothness, SecondOrderIgnoresPlanes) {
  const int B = 2, h = 9, w = 8;
  std::vector<float> d(B * h * w);
  for (int b = 0; b < B; ++b)
    for (int i = 0; i < h; ++i)
      for (int j = 0; j < w; ++j) d[(b * h + i) * w + j] = 0.1f + 0.05f * i + 0.02f * j;
  Tensor dt = make_tensor(dev, {B, 1, h, w}, "disp", d), it = make_tensor(dev, {B, 3, h, w}, "img", random_floats(B * 3 * h * w, 3));
  Tensor o1 = make_tensor(dev, {1}, "loss1"), o2 = make_tensor(dev, {1}, "loss2");
  ops::SmoothnessState s1, s2;
  Recorder rec(dev);
  ops::smoothness_forward(rec, dt, it, 0.1f, o1, false, s1, 1);
  ops::smoothness_forward(rec, dt, it, 0.1f, o2, false, s2, 2);
  rec.run();
  EXPECT_GT(o1.download()[0], 1e-3f);
  EXPECT_NEAR(o2.download()[0], 0.0f, 1e-6f);
}

TEST_F(Smoothness, ConstantDisparityIsFree) {
  std::vector<float> d(2 * 9 * 8, 0.3f);
  Tensor dt = make_tensor(dev, {2, 1, 9, 8}, "disp", d), it = make_tensor(dev, {2, 3, 9, 8}, "img", random_floats(2 * 3 * 72, 3));
  Tensor outv = make_tensor(dev, {1}, "loss");
  ops::SmoothnessState st;
  Recorder rec(dev);
  ops::smoothness_forward(rec, dt, it, 0.1f, outv, false, st);
  rec.run();
  EXPECT_NEAR(outv.download()[0], 0.0f, 1e-7f);
  EXPECT_NEAR(ops::smoothness_weight(3, 1e-3f), 1.25e-4f, 1e-10f);
}

TEST_F(Smoothness, RejectsMismatch) {
  Tensor dt = make_tensor(dev, {2, 1, 9, 8}, "disp"), it = make_tensor(dev, {2, 3, 9, 7}, "img");
  Tensor outv = make_tensor(dev, {1}, "loss");
  ops::SmoothnessState st;
  Recorder rec(dev);
  EXPECT_THROW(ops::smoothness_forward(rec, dt, it, 0.1f, outv, false, st), Error);
  Tensor thin = make_tensor(dev, {2, 1, 2, 8}, "disp"), thin_img = make_tensor(dev, {2, 3, 2, 8}, "img");
  EXPECT_THROW(ops::smoothness_forward(rec, thin, thin_img, 0.1f, outv, false, st, 2), Error);  // needs 3 rows
}
