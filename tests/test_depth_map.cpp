// The depth maps' pointwise ops (disparity to depth, reciprocal, per-image mean normalisation),
// forward and accumulating backward against the double reference; the reference backward
// against finite differences.
#include "kernels/depth_map.h"
#include "kernels/depth_map_ref.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::testing;

class DepthMapTest : public VkTest {};

static std::vector<double> plus(const std::vector<float>& a, const std::vector<double>& b) {
  std::vector<double> r(b.size());
  for (size_t i = 0; i < b.size(); ++i) r[i] = a[i] + b[i];
  return r;
}

// Maps of fewer and of more values than the mean's 256-wide workgroup.
static const Shape kShapes[] = {{2, 1, 5, 7}, {3, 1, 40, 48}, {1, 1, 1, 1}};

TEST_F(DepthMapTest, DispToDepthMatchesReference) {
  const float lo = 0.1f, hi = 100.0f;
  for (const Shape& s : kShapes) {
    SCOPED_TRACE(shape_text(s));
    const int64_t n = shape_numel(s);
    auto disp = random_floats(n, 1, 0.0f, 1.0f), gdepth = random_floats(n, 2), g0 = random_floats(n, 3);
    Tensor x = make_tensor(dev, s, "disp", disp), y = make_tensor(dev, s, "depth");
    Tensor gy = make_tensor(dev, s, "gdepth", gdepth), gx = make_tensor(dev, s, "gdisp", g0);
    Recorder rec(dev);
    ops::disp_to_depth_forward(rec, x, y, lo, hi);
    ops::disp_to_depth_backward(rec, y, gy, gx, lo, hi);
    rec.run();
    EXPECT_CLOSE(y.download(), ref::disp_to_depth(to_double(disp), lo, hi), 1e-6);
    EXPECT_CLOSE(gx.download(), plus(g0, ref::disp_to_depth_backward(to_double(disp), to_double(gdepth), lo, hi)), 1e-5);
  }
}

TEST_F(DepthMapTest, ReciprocalMatchesReference) {
  for (const Shape& s : kShapes) {
    SCOPED_TRACE(shape_text(s));
    const int64_t n = shape_numel(s);
    auto xv = random_floats(n, 4, 0.2f, 5.0f), gyv = random_floats(n, 5), g0 = random_floats(n, 6);
    Tensor x = make_tensor(dev, s, "x", xv), y = make_tensor(dev, s, "y");
    Tensor gy = make_tensor(dev, s, "gy", gyv), gx = make_tensor(dev, s, "gx", g0);
    Recorder rec(dev);
    ops::reciprocal_forward(rec, x, y);
    ops::reciprocal_backward(rec, y, gy, gx);
    rec.run();
    EXPECT_CLOSE(y.download(), ref::reciprocal(to_double(xv)), 1e-6);
    EXPECT_CLOSE(gx.download(), plus(g0, ref::reciprocal_backward(to_double(xv), to_double(gyv))), 1e-5);
  }
}

TEST_F(DepthMapTest, MeanNormMatchesReference) {
  for (const Shape& s : kShapes) {
    SCOPED_TRACE(shape_text(s));
    const int64_t n = shape_numel(s), B = s[0];
    auto xv = random_floats(n, 7, 0.5f, 20.0f), gyv = random_floats(n, 8), g0 = random_floats(n, 9);
    Tensor x = make_tensor(dev, s, "x", xv), y = make_tensor(dev, s, "y"), m = make_tensor(dev, {B}, "mean");
    Tensor gy = make_tensor(dev, s, "gy", gyv), gx = make_tensor(dev, s, "gx", g0);
    Recorder rec(dev);
    ops::mean_norm_forward(rec, x, y, m);
    ops::mean_norm_backward(rec, y, m, gy, gx);
    rec.run();
    EXPECT_CLOSE(y.download(), ref::mean_norm(to_double(xv), int(B)), 1e-5);
    EXPECT_CLOSE(gx.download(), plus(g0, ref::mean_norm_backward(to_double(xv), to_double(gyv), int(B))), 1e-5);
  }
}

TEST_F(DepthMapTest, MeanNormRefusesAWrongMeanTensor) {
  Tensor x = make_tensor(dev, {2, 1, 3, 4}, "x"), y = make_tensor(dev, {2, 1, 3, 4}, "y"), m = make_tensor(dev, {3}, "mean");
  Recorder rec(dev);
  try {
    ops::mean_norm_forward(rec, x, y, m);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("mean"), std::string::npos) << e.what();
  }
}

TEST(DepthMapRef, BackwardMatchesFiniteDifferences) {
  const int B = 2, n = 6;
  const auto r = to_double(random_floats(B * n, 10));
  auto dot = [&](const std::vector<double>& y) {
    double l = 0;
    for (size_t i = 0; i < y.size(); ++i) l += y[i] * r[i];
    return l;
  };
  const auto disp = to_double(random_floats(B * n, 11, 0.05f, 0.95f));
  expect_gradient([&](const std::vector<double>& v) { return dot(ref::disp_to_depth(v, 0.1, 100)); }, disp,
                  ref::disp_to_depth_backward(disp, r, 0.1, 100), 1e-6, 1e-6, "disp_to_depth");
  const auto x = to_double(random_floats(B * n, 12, 0.5f, 3.0f));
  expect_gradient([&](const std::vector<double>& v) { return dot(ref::reciprocal(v)); }, x, ref::reciprocal_backward(x, r),
                  1e-6, 1e-6, "reciprocal");
  expect_gradient([&](const std::vector<double>& v) { return dot(ref::mean_norm(v, B)); }, x,
                  ref::mean_norm_backward(x, r, B), 1e-6, 1e-6, "mean_norm");
}
