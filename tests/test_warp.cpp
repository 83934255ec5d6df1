// Inverse warping and the bilinear upsample: device against the double reference, the
// reference's backward against central differences, the device backward against it, and the
// pose gradient chained to the 6-vector through the SE(3) exponential.
#include <array>

#include "kernels/se3.h"
#include "kernels/se3_ops_ref.h"
#include "kernels/warp.h"
#include "kernels/warp_ref.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::testing;

class Warp : public VkTest {};

namespace {

constexpr int B = 2, C = 3, H = 13, W = 17, S = 2;

struct Scene {
  std::vector<float> src, depth, pose, K, xi, gout;
};

// Random image and depth, two source poses from exp(xi) that move pixels by a few pixels (some
// leave the image), intrinsics that differ per batch element.
Scene scene(uint64_t seed) {
  Scene sc;
  sc.src = random_floats(B * C * H * W, seed, 0, 1);
  sc.depth = random_floats(B * H * W, seed + 1, 1.5f, 3.0f);
  sc.xi = random_floats(B * S * 6, seed + 2, -0.15f, 0.15f);
  for (int i = 0; i < B * S; ++i)
    for (int k = 3; k < 6; ++k) sc.xi[6 * i + k] *= 0.4f;
  for (int i = 0; i < B * S; ++i) {
    std::array<double, 6> x;
    for (int k = 0; k < 6; ++k) x[k] = sc.xi[6 * i + k];
    for (double v : ref::se3_exp_pose<double>(x)) sc.pose.push_back(float(v));
  }
  for (int b = 0; b < B; ++b) {
    std::vector<float> k = {15.0f + b, 0, 8.2f - b, 0, 14.0f, 6.1f + 0.5f * b, 0, 0, 1};
    sc.K.insert(sc.K.end(), k.begin(), k.end());
  }
  sc.gout = random_floats(B * C * H * W, seed + 3);
  return sc;
}

double dot(const std::vector<double>& a, const std::vector<double>& b) {
  double s = 0;
  for (size_t i = 0; i < a.size(); ++i) s += a[i] * b[i];
  return s;
}

}  // namespace

TEST_F(Warp, ReferenceBackwardMatchesFiniteDifferences) {
  for (bool zeros : {false, true}) {
    Scene sc = scene(100 + zeros);
    ref::WarpDims d{B, C, H, W, S, 1, zeros};
    auto src = to_double(sc.src), depth = to_double(sc.depth), pose = to_double(sc.pose), K = to_double(sc.K);
    auto g = to_double(sc.gout);
    std::vector<double> gsrc(src.size(), 0), gdepth(depth.size(), 0), gpose(pose.size(), 0);
    ref::warp_backward(d, src, depth, pose, K, g, gsrc, gdepth, gpose);
    auto loss = [&](const std::vector<double>& s_, const std::vector<double>& d_, const std::vector<double>& p_) {
      std::vector<double> w, m;
      ref::warp_forward(d, s_, d_, p_, K, w, m);
      return dot(w, g);
    };
    std::string tag = zeros ? "zeros" : "border";
    expect_gradient([&](const std::vector<double>& x) { return loss(x, depth, pose); }, src, gsrc, 1e-6, 1e-6, tag + " src");
    expect_gradient([&](const std::vector<double>& x) { return loss(src, x, pose); }, depth, gdepth, 1e-5, 1e-6, tag + " depth");
    expect_gradient([&](const std::vector<double>& x) { return loss(src, depth, x); }, pose, gpose, 1e-5, 1e-6, tag + " pose");
    // Source 0 received nothing.
    for (int b = 0; b < B; ++b)
      for (int k = 0; k < 16; ++k) EXPECT_EQ(gpose[16 * (b * S) + k], 0.0);
  }
}

TEST_F(Warp, DeviceMatchesReference) {
  for (bool zeros : {false, true}) {
    Scene sc = scene(200 + zeros);
    for (int s = 0; s < S; ++s) {
      ref::WarpDims d{B, C, H, W, S, s, zeros};
      auto src = to_double(sc.src), depth = to_double(sc.depth), pose = to_double(sc.pose), K = to_double(sc.K);
      std::vector<double> w, m;
      ref::warp_forward(d, src, depth, pose, K, w, m);
      std::vector<double> gsrc(src.size(), 0.25), gdepth(depth.size(), 0.25), gpose(pose.size(), 0);
      ref::warp_backward(d, src, depth, pose, K, to_double(sc.gout), gsrc, gdepth, gpose);
      double valid = 0;
      for (double v : m) valid += v;
      EXPECT_GT(valid, 0.5 * m.size());
      EXPECT_LT(valid, m.size());  // some pixels leave the image

      Tensor st = make_tensor(dev, {B, C, H, W}, "src", sc.src), dt = make_tensor(dev, {B, 1, H, W}, "depth", sc.depth);
      Tensor pt = make_tensor(dev, {B, S, 4, 4}, "pose", sc.pose), Kt = make_tensor(dev, {B, 3, 3}, "K", sc.K);
      Tensor wt = make_tensor(dev, {B, C, H, W}, "warped"), mt = make_tensor(dev, {B, 1, H, W}, "mask");
      Tensor got = make_tensor(dev, {B, C, H, W}, "gwarped", sc.gout);
      std::vector<float> q1(src.size(), 0.25f), q2(depth.size(), 0.25f);
      Tensor gs = make_tensor(dev, {B, C, H, W}, "gsrc", q1), gd = make_tensor(dev, {B, 1, H, W}, "gdepth", q2);
      Tensor gp = make_tensor(dev, {B, S, 4, 4}, "gpose");
      ops::WarpParams wp;
      wp.padding = zeros ? ops::Padding::Zeros : ops::Padding::Border;
      Recorder rec(dev);
      ops::warp_forward(rec, st, dt, pt, s, Kt, wt, mt, wp);
      ops::warp_backward(rec, st, dt, pt, s, Kt, got, gs, gd, gp, wp);
      rec.run();
      EXPECT_CLOSE(wt.download(), w, 1e-5);
      EXPECT_EQ(mt.download(), to_float(m));
      EXPECT_CLOSE(gs.download(), gsrc, 1e-5);
      EXPECT_CLOSE(gd.download(), gdepth, 1e-4);
      EXPECT_CLOSE(gp.download(), gpose, 1e-4);
    }
  }
}

TEST_F(Warp, PoseGradientChainsToTheSixVector) {
  // L(xi) = <warp(src, depth, exp(xi)), g>: device warp_backward + se3_exp_backward against
  // finite differences of the reference composition.
  Scene sc = scene(301);  // a seed whose differences cross no bilinear kink (tap or clamp)
  ref::WarpDims d{B, C, H, W, S, 0, false};
  auto src = to_double(sc.src), depth = to_double(sc.depth), K = to_double(sc.K), g = to_double(sc.gout);
  auto loss = [&](const std::vector<double>& xi) {
    std::vector<double> pose;
    for (int i = 0; i < B * S; ++i) {
      std::array<double, 6> x;
      for (int k = 0; k < 6; ++k) x[k] = xi[6 * i + k];
      for (double v : ref::se3_exp_pose<double>(x)) pose.push_back(v);
    }
    std::vector<double> w, m, w2, m2;
    ref::warp_forward(d, src, depth, pose, K, w, m);
    ref::WarpDims d1 = d;
    d1.s = 1;
    ref::warp_forward(d1, src, depth, pose, K, w2, m2);
    return dot(w, g) + 0.5 * dot(w2, g);
  };
  auto num = numeric_gradient(loss, to_double(sc.xi));
  // The analytic reference chain: warp's pose gradient, then the exponential's VJP.
  std::vector<double> pose, gpose(B * S * 16, 0), none, gxi_ref;
  for (int i = 0; i < B * S; ++i) {
    std::array<double, 6> x;
    for (int k = 0; k < 6; ++k) x[k] = sc.xi[6 * i + k];
    for (double v : ref::se3_exp_pose<double>(x)) pose.push_back(v);
  }
  std::vector<double> g_half(g);
  for (double& v : g_half) v *= 0.5;
  ref::warp_backward(d, src, depth, pose, K, g, none, none, gpose);
  ref::WarpDims d1 = d;
  d1.s = 1;
  ref::warp_backward(d1, src, depth, pose, K, g_half, none, none, gpose);
  for (int i = 0; i < B * S; ++i) {
    std::array<double, 6> x, gx{};
    ref::Pose<double> gT;
    for (int k = 0; k < 6; ++k) x[k] = sc.xi[6 * i + k];
    for (int k = 0; k < 16; ++k) gT[k] = gpose[16 * i + k];
    ref::se3_exp_pose_backward<double>(x, gT, gx);
    gxi_ref.insert(gxi_ref.end(), gx.begin(), gx.end());
  }
  EXPECT_CLOSE(to_float(gxi_ref), num, 1e-5);

  Tensor xt = make_tensor(dev, {B, S, 6}, "xi", sc.xi), pt = make_tensor(dev, {B, S, 4, 4}, "pose");
  Tensor st = make_tensor(dev, {B, C, H, W}, "src", sc.src), dt = make_tensor(dev, {B, 1, H, W}, "depth", sc.depth);
  Tensor Kt = make_tensor(dev, {B, 3, 3}, "K", sc.K), wt = make_tensor(dev, {B, C, H, W}, "warped");
  Tensor mt = make_tensor(dev, {B, 1, H, W}, "mask"), got = make_tensor(dev, {B, C, H, W}, "g", sc.gout);
  std::vector<float> halfg(sc.gout);
  for (float& v : halfg) v *= 0.5f;
  Tensor got2 = make_tensor(dev, {B, C, H, W}, "g2", halfg);
  Tensor gp = make_tensor(dev, {B, S, 4, 4}, "gpose"), gx = make_tensor(dev, {B, S, 6}, "gxi");
  Recorder rec(dev);
  ops::se3_exp_forward(rec, xt, pt);
  ops::warp_forward(rec, st, dt, pt, 0, Kt, wt, mt);
  ops::warp_backward(rec, st, dt, pt, 0, Kt, got, {}, {}, gp);
  ops::warp_backward(rec, st, dt, pt, 1, Kt, got2, {}, {}, gp);
  ops::se3_exp_backward(rec, xt, gp, gx);
  rec.run();
  EXPECT_CLOSE(gx.download(), gxi_ref, 1e-4);
}

TEST_F(Warp, RejectsWrongShapes) {
  Tensor st = make_tensor(dev, {B, C, H, W}, "src"), dt = make_tensor(dev, {B, 1, H, W - 1}, "depth");
  Tensor pt = make_tensor(dev, {B, S, 4, 4}, "pose"), Kt = make_tensor(dev, {B, 3, 3}, "K");
  Tensor wt = make_tensor(dev, {B, C, H, W}, "warped"), mt = make_tensor(dev, {B, 1, H, W}, "mask");
  Recorder rec(dev);
  EXPECT_THROW(ops::warp_forward(rec, st, dt, pt, 0, Kt, wt, mt), Error);
  Tensor dok = make_tensor(dev, {B, 1, H, W}, "depth");
  EXPECT_THROW(ops::warp_forward(rec, st, dok, pt, 2, Kt, wt, mt), Error);
}
