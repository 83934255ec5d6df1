// The depth maps' pointwise ops (disparity to depth, reciprocal, per-image mean normalisation),
// forward and accumulating backward against the double reference; the reference backward
// against finite differences.
#include <functional>

#include "kernels/depth_map.h"
#include "kernels/depth_map_ref.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::testing;

class DepthMapTest : public VkTest {};

// Maps of fewer and of more values than the mean's 256-wide workgroup.
static const Shape kShapes[] = {{2, 1, 5, 7}, {3, 1, 40, 48}, {1, 1, 1, 1}};

using Pointwise = std::function<void(Recorder&, const Tensor&, const Tensor&)>;
using PointwiseBackward = std::function<void(Recorder&, const Tensor&, const Tensor&, const Tensor&)>;
using Ref = std::function<std::vector<double>(const std::vector<double>&)>;
using RefBackward = std::function<std::vector<double>(const std::vector<double>&, const std::vector<double>&)>;

// A pointwise op y = f(x) on every shape, x drawn from [lo, hi]: the forward against the
// reference, the backward (which reads y) added onto a random gradient against the reference's.
static void check_pointwise(Device& dev, float lo, float hi, const Pointwise& fwd, const PointwiseBackward& bwd,
                            const Ref& ref_fwd, const RefBackward& ref_bwd) {
  for (const Shape& s : kShapes) {
    SCOPED_TRACE(shape_text(s));
    const int64_t n = shape_numel(s);
    auto xv = random_floats(n, 1, lo, hi), gyv = random_floats(n, 2), g0 = random_floats(n, 3);
    Tensor x = make_tensor(dev, s, "x", xv), y = make_tensor(dev, s, "y");
    Tensor gy = make_tensor(dev, s, "gy", gyv), gx = make_tensor(dev, s, "gx", g0);
    Recorder rec(dev);
    fwd(rec, x, y);
    bwd(rec, y, gy, gx);
    rec.run();
    EXPECT_CLOSE(y.download(), ref_fwd(to_double(xv)), 1e-6);
    EXPECT_CLOSE(gx.download(), accumulated(g0, ref_bwd(to_double(xv), to_double(gyv))), 1e-5);
  }
}

TEST_F(DepthMapTest, DispToDepthMatchesReference) {
  const float lo = 0.1f, hi = 100.0f;
  check_pointwise(
      dev, 0.0f, 1.0f, [&](Recorder& r, const Tensor& x, const Tensor& y) { ops::disp_to_depth_forward(r, x, y, lo, hi); },
      [&](Recorder& r, const Tensor& y, const Tensor& gy, const Tensor& gx) {
        ops::disp_to_depth_backward(r, y, gy, gx, lo, hi);
      },
      [&](const std::vector<double>& x) { return ref::disp_to_depth(x, lo, hi); },
      [&](const std::vector<double>& x, const std::vector<double>& g) { return ref::disp_to_depth_backward(x, g, lo, hi); });
}

TEST_F(DepthMapTest, ReciprocalMatchesReference) {
  check_pointwise(dev, 0.2f, 5.0f, ops::reciprocal_forward, ops::reciprocal_backward, ref::reciprocal,
                  ref::reciprocal_backward);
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
    EXPECT_CLOSE(gx.download(), accumulated(g0, ref::mean_norm_backward(to_double(xv), to_double(gyv), int(B))), 1e-5);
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
