// Edge-aware smoothness on mean-normalised disparity: device against the double reference, the
// reference's backward against central differences, the device backward against it.
#include "kernels/smoothness.h"
#include "kernels/smoothness_ref.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::testing;

class Smoothness : public VkTest {};

TEST_F(Smoothness, MatchesReference) {
  struct Case { int B, C, h, w; };
  // The last case spans several 4096-pixel chunks per image.
  for (Case c : {Case{2, 3, 13, 17}, Case{3, 1, 2, 5}, Case{1, 3, 70, 91}}) {
    const size_t hw = size_t(c.h) * c.w;
    auto dv = random_floats(c.B * hw, 1, 0.05f, 1.0f), iv = random_floats(c.B * c.C * hw, 2, 0, 1);
    auto disp = to_double(dv), img = to_double(iv);
    const double weight = ops::smoothness_weight(1);
    double L = ref::smoothness(disp, img, c.B, c.C, c.h, c.w, weight);
    std::vector<double> g(disp.size(), 0);
    ref::smoothness_backward(disp, img, c.B, c.C, c.h, c.w, weight, g);
    if (hw < 1000)
      expect_gradient([&](const std::vector<double>& x) { return ref::smoothness(x, img, c.B, c.C, c.h, c.w, weight); },
                      disp, g, 1e-6, 1e-7, "smoothness " + std::to_string(c.h) + "x" + std::to_string(c.w));

    Tensor dt = make_tensor(dev, {c.B, 1, c.h, c.w}, "disp", dv), it = make_tensor(dev, {c.B, c.C, c.h, c.w}, "img", iv);
    Tensor outv = make_tensor(dev, {1}, "loss", std::vector<float>{2.0f});
    std::vector<float> half(disp.size(), 0.5f);
    Tensor gt = make_tensor(dev, {c.B, 1, c.h, c.w}, "gdisp", half);
    ops::SmoothnessState st;
    Recorder rec(dev);
    ops::smoothness_forward(rec, dt, it, float(weight), outv, true, st);
    ops::smoothness_backward(rec, dt, it, float(weight), st, gt);
    rec.run();
    EXPECT_NEAR(outv.download()[0], 2.0 + L, 1e-5 * (2 + L));
    for (double& v : g) v += 0.5;
    EXPECT_CLOSE(gt.download(), g, 1e-5);
  }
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
}
