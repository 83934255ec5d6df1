// conv2d forward and backward (input, weight, bias) against the double reference, and the
// reference's backward against finite differences. Odd sizes, channel counts that are not
// multiples of the register tiles, strides 1 and 2, zero and reflection padding.
#include "kernels/conv2d.h"
#include "kernels/conv2d_ref.h"
#include "tests/support/testing.h"

#include <set>

using namespace vkdba;
using namespace vkdba::testing;

class Conv2d : public VkTest {};

struct Case {
  int N, C, H, W, K, k, s, pad;
  bool reflect, bias;
};

static std::string name(const Case& c) {
  return std::to_string(c.N) + "x" + std::to_string(c.C) + "x" + std::to_string(c.H) + "x" + std::to_string(c.W) +
         "->" + std::to_string(c.K) + " k" + std::to_string(c.k) + " s" + std::to_string(c.s) + " p" +
         std::to_string(c.pad) + (c.reflect ? " reflect" : " zero") + (c.bias ? " bias" : "");
}

static ref::Conv2dShape ref_shape(const Case& c) { return {c.N, c.C, c.H, c.W, c.K, c.k, c.k, c.s, c.pad, c.reflect}; }

static std::vector<double> add(const std::vector<float>& a, const std::vector<double>& b) {
  std::vector<double> r(b.size());
  for (size_t i = 0; i < b.size(); ++i) r[i] = a[i] + b[i];
  return r;
}

static void check_vulkan(Device& dev, const Case& c) {
  SCOPED_TRACE(name(c));
  auto rs = ref_shape(c);
  const int OH = rs.OH(), OW = rs.OW();
  auto xv = random_floats(size_t(c.N) * c.C * c.H * c.W, 1), wv = random_floats(size_t(c.K) * c.C * c.k * c.k, 2);
  auto bv = random_floats(c.K, 3), dyv = random_floats(size_t(c.N) * c.K * OH * OW, 4);
  Tensor x = make_tensor(dev, {c.N, c.C, c.H, c.W}, "x", xv), w = make_tensor(dev, {c.K, c.C, c.k, c.k}, "w", wv);
  Tensor b = c.bias ? make_tensor(dev, {c.K}, "b", bv) : Tensor{};
  ops::Conv2dParams p{c.s, c.pad, c.reflect};
  ASSERT_EQ(ops::conv2d_output_shape(x.shape, w.shape, p), (Shape{c.N, c.K, OH, OW}));
  Tensor y = make_tensor(dev, {c.N, c.K, OH, OW}, "y");
  Tensor dy = make_tensor(dev, y.shape, "dy", dyv);
  // Gradients start non-zero: the backward must add to them.
  auto dx0 = random_floats(x.numel(), 5), dw0 = random_floats(w.numel(), 6), db0 = random_floats(c.K, 7);
  Tensor dx = make_tensor(dev, x.shape, "dx", dx0), dw = make_tensor(dev, w.shape, "dw", dw0);
  Tensor db = make_tensor(dev, {c.K}, "db", db0);
  Recorder rec(dev);
  ops::conv2d_forward(rec, x, w, b, y, p);
  ops::conv2d_backward(rec, x, w, dy, dx, dw, c.bias ? db : Tensor{}, p);
  rec.run();
  auto want = ref::conv2d_forward(rs, to_double(xv), to_double(wv), c.bias ? to_double(bv) : std::vector<double>{});
  EXPECT_CLOSE(y.download(), want, 1e-4);
  auto g = ref::conv2d_backward(rs, to_double(xv), to_double(wv), to_double(dyv));
  EXPECT_CLOSE(dx.download(), add(dx0, g.dx), 1e-4);
  EXPECT_CLOSE(dw.download(), add(dw0, g.dw), 1e-4);
  if (c.bias) EXPECT_CLOSE(db.download(), add(db0, g.db), 1e-4);
  else EXPECT_EQ(db.download(), db0);
}

static const Case kCases[] = {
    {3, 7, 13, 11, 5, 3, 1, 1, false, true},   {3, 7, 13, 11, 5, 3, 1, 1, true, false},
    {3, 7, 13, 11, 9, 3, 2, 1, false, false},  {3, 7, 13, 11, 9, 3, 2, 1, true, true},
    {3, 9, 13, 11, 17, 1, 1, 0, false, true},  {3, 7, 13, 11, 6, 1, 2, 0, false, false},
    {3, 3, 13, 11, 10, 7, 2, 3, false, false}, {2, 3, 15, 17, 4, 7, 1, 3, true, true},
    {3, 3, 13, 11, 5, 3, 1, 1, false, true},  // few threads: the weight gradient splits K
    {1, 20, 5, 7, 19, 3, 1, 1, true, true},    // several channel tiles, tiny image
    {3, 7, 13, 11, 1, 3, 1, 1, true, true},    // a 1-channel head: the narrowest tiles
    // Stride 2, zero padding: the input gradient runs per phase through the GEMM. Even and odd
    // sizes, pad 0 (the copy of dy starts inside it), phases with no taps (1x1), rows of 1-8
    // and more than 8 pixels per phase.
    {2, 5, 8, 12, 6, 3, 2, 1, false, false},   {1, 4, 6, 9, 5, 3, 2, 0, false, true},
    {2, 3, 16, 20, 9, 7, 2, 3, false, false},  {2, 6, 8, 10, 7, 1, 2, 0, false, false},
    {1, 9, 4, 5, 13, 3, 2, 1, false, false},   {2, 3, 9, 40, 5, 7, 2, 3, false, true},
    // Deep channels on a 2 x 6 image (the 512-channel layers' shape, scaled down).
    {2, 40, 2, 6, 36, 3, 1, 1, false, false},  {2, 40, 2, 6, 20, 3, 1, 1, true, true},
    {2, 24, 4, 12, 40, 3, 2, 1, false, false},
    // Rows of whole vec4s: dy (and a 1x1 stride-2 phase's dy) is read without a staged copy.
    {2, 6, 8, 16, 5, 3, 1, 1, true, true},     {2, 5, 12, 8, 7, 3, 1, 1, false, false},
    {2, 6, 8, 8, 10, 1, 2, 0, false, false},
    {2, 8, 6, 8, 12, 1, 1, 0, false, true},    // 1x1, channels a multiple of 4: vec4 weight reads
    // Output rows whose taps reach the zero padding run with fewer kernel rows: one-row images,
    // 7x7 at stride 1 (several row groups).
    {2, 8, 1, 6, 5, 3, 1, 1, false, true},     {1, 3, 9, 10, 4, 7, 1, 3, false, false},
    {2, 5, 1, 9, 6, 3, 2, 1, false, true},
    // Input channels a multiple of 4: the input gradient reads the weight in place (7x7 phases,
    // 7x7 reflection, a channel tile past C).
    {2, 4, 16, 20, 6, 7, 2, 3, false, true},   {1, 4, 9, 10, 3, 7, 1, 3, true, false},
    {2, 12, 7, 9, 5, 3, 1, 1, false, false},   {2, 12, 7, 9, 5, 3, 1, 1, true, false},
    // Rows over 16 pixels: tiles of 16 or 12 (lavapipe), a partial last tile, stride 2.
    {1, 8, 5, 26, 6, 3, 1, 1, true, false},    {1, 5, 4, 36, 7, 3, 1, 1, false, true},
    {1, 8, 6, 48, 5, 3, 2, 1, false, false},
};

TEST_F(Conv2d, MatchesReference) {
  for (const Case& c : kCases) check_vulkan(dev, c);
}

// The small-image paths (the forward reading the weight in place, the whole-plane weight
// gradient; by default only with few output pixels and many channels), forced on.
TEST_F(Conv2d, SmallImagePathsMatchReference) {
  ops::conv2d_force_small_paths(true);
  for (const Case& c : kCases) check_vulkan(dev, c);
  // Planes of 4 to 192 pixels, strides 1 and 2, 1x1 to 3x3, channels past the 8 x 2 tiles.
  const Case planes[] = {
      {2, 9, 2, 6, 13, 3, 1, 1, true, true},   {3, 5, 4, 12, 7, 3, 2, 1, false, false},
      {1, 6, 8, 24, 9, 3, 1, 1, false, true},  {2, 7, 4, 12, 10, 1, 2, 0, false, false},
      {2, 3, 1, 4, 5, 3, 1, 1, false, false},
      // Planes over 192 pixels in blocks of rows: 16 x 20 in blocks of 8 rows, 12 x 28 of 6.
      {1, 5, 16, 20, 6, 3, 1, 1, true, false}, {2, 4, 24, 56, 3, 3, 2, 1, false, true},
  };
  for (const Case& c : planes) check_vulkan(dev, c);
  ops::conv2d_force_small_paths(false);
}

// Split-K (on by default only on GPUs): forced here, with split counts that do not divide the
// channel counts, on odd shapes, the deep small-image shapes it is meant for, with and without
// bias, and on the paths that keep one pass (reflection, stride 2) alongside.
TEST_F(Conv2d, SplitKMatchesReference) {
  const Case cases[] = {
      {3, 7, 13, 11, 5, 3, 1, 1, false, true},  {2, 40, 2, 6, 36, 3, 1, 1, false, false},
      {2, 40, 2, 6, 20, 3, 1, 1, true, true},   {1, 20, 5, 7, 19, 3, 1, 1, false, true},
      {3, 9, 13, 11, 17, 1, 1, 0, false, true}, {2, 24, 4, 12, 40, 3, 2, 1, false, true},
      {2, 33, 3, 5, 7, 3, 1, 1, false, false},
  };
  for (int splits : {2, 3, 5}) {
    SCOPED_TRACE("splits " + std::to_string(splits));
    ops::conv2d_force_split_k(splits);
    for (const Case& c : cases) check_vulkan(dev, c);
  }
  ops::conv2d_force_split_k(0);
}

// The kernels one forward and backward of `c` dispatches, from the profiler's events.
static std::set<std::string> kernels_run(Device& dev, const Case& c) {
  Tensor x = make_tensor(dev, {c.N, c.C, c.H, c.W}, "x"), w = make_tensor(dev, {c.K, c.C, c.k, c.k}, "w");
  ops::Conv2dParams p{c.s, c.pad, c.reflect};
  Tensor y = make_tensor(dev, ops::conv2d_output_shape(x.shape, w.shape, p), "y");
  Tensor dx = make_tensor(dev, x.shape, "dx"), dw = make_tensor(dev, w.shape, "dw");
  dev.profiler().clear();
  dev.set_profiling(true);
  Recorder rec(dev);
  ops::conv2d_forward(rec, x, w, Tensor{}, y, p);
  ops::conv2d_backward(rec, x, w, y, dx, dw, Tensor{}, p);
  rec.run();
  dev.set_profiling(false);
  std::set<std::string> names;
  for (const auto& e : dev.profiler().events()) names.insert(e.kernel);
  dev.profiler().clear();
  return names;
}

// The shared-memory tiled implicit GEMM (the GPU variant, by default only on GPUs), forced:
// every shape family above; its split reduction (forced, as the GPU heuristic splits the small
// grids) with counts that leave a short last part; and the 128 x 128 tiles on the same shapes.
TEST_F(Conv2d, TiledMatchesReference) {
  if (!dev.info().timestamps) GTEST_SKIP() << "no timestamps to list the kernels with";
  // By default a CPU device takes the register-tiled kernels; forced, only the tiled ones run.
  const std::set<std::string> tiled{"conv2d_tiled", "conv2d_tiled_dgrad", "conv2d_tiled_wgrad"};
  if (!dev.info().gpu_kernels()) {
    EXPECT_FALSE(kernels_run(dev, kCases[0]).count("conv2d_tiled"));
  }
  ops::conv2d_force_tiled(1);
  EXPECT_EQ(kernels_run(dev, kCases[0]), tiled);
  for (const Case& c : kCases) check_vulkan(dev, c);
  const Case wide[] = {{1, 5, 9, 30, 70, 3, 1, 1, false, true}, {2, 3, 11, 13, 33, 3, 2, 1, true, false}};
  for (const Case& c : wide) check_vulkan(dev, c);  // 70 and 33 rows: 64-row tiles, the last part filled
  for (int splits : {2, 3}) {
    SCOPED_TRACE("splits " + std::to_string(splits));
    ops::conv2d_force_split_k(splits);
    for (const Case& c : {kCases[0], kCases[1], kCases[3], kCases[7], kCases[17], wide[1]}) check_vulkan(dev, c);
  }
  ops::conv2d_force_split_k(0);
  ops::conv2d_force_tiled(2);
  for (const Case& c : {kCases[0], kCases[3], kCases[6], kCases[18], wide[0], wide[1]}) check_vulkan(dev, c);
  ops::conv2d_force_tiled(-1);
}

TEST_F(Conv2d, ReferenceBackwardMatchesFiniteDifferences) {
  const Case cases[] = {{2, 3, 7, 6, 4, 3, 1, 1, false, true}, {2, 3, 7, 6, 4, 3, 2, 1, true, true},
                        {1, 2, 9, 8, 3, 7, 2, 3, false, true}, {1, 2, 9, 8, 3, 3, 2, 1, true, false}};
  for (const Case& c : cases) {
    auto rs = ref_shape(c);
    auto x = to_double(random_floats(size_t(c.N) * c.C * c.H * c.W, 11));
    auto w = to_double(random_floats(size_t(c.K) * c.C * c.k * c.k, 12));
    auto b = to_double(random_floats(c.K, 13));
    auto r = to_double(random_floats(size_t(c.N) * c.K * rs.OH() * rs.OW(), 14));
    auto loss = [&](const std::vector<double>& xx, const std::vector<double>& ww, const std::vector<double>& bb) {
      auto y = ref::conv2d_forward(rs, xx, ww, bb);
      double l = 0;
      for (size_t i = 0; i < y.size(); ++i) l += y[i] * r[i];
      return l;
    };
    auto g = ref::conv2d_backward(rs, x, w, r);
    expect_gradient([&](const std::vector<double>& v) { return loss(v, w, b); }, x, g.dx, 1e-6, 1e-5, name(c) + " dx");
    expect_gradient([&](const std::vector<double>& v) { return loss(x, v, b); }, w, g.dw, 1e-6, 1e-5, name(c) + " dw");
    expect_gradient([&](const std::vector<double>& v) { return loss(x, w, v); }, b, g.db, 1e-6, 1e-5, name(c) + " db");
  }
}

TEST_F(Conv2d, RejectsMismatchedShapes) {
  Tensor x = make_tensor(dev, {1, 3, 8, 8}, "x"), w = make_tensor(dev, {4, 5, 3, 3}, "w");
  Tensor y = make_tensor(dev, {1, 4, 8, 8}, "y");
  Recorder rec(dev);
  EXPECT_THROW(ops::conv2d_forward(rec, x, w, Tensor{}, y, {}), Error);
  Tensor w2 = make_tensor(dev, {4, 3, 3, 3}, "w2"), y2 = make_tensor(dev, {1, 4, 7, 8}, "y2");
  EXPECT_THROW(ops::conv2d_forward(rec, x, w2, Tensor{}, y2, {}), Error);
}
