// Batched device SE(3) ops (exp, pose-vector, compose, inverse) against the double reference;
// the reference's backward against central differences; the device backward against it.
#include <array>
#include <functional>

#include "kernels/se3.h"
#include "kernels/se3_ops_ref.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::testing;
using ref::Pose;
using V6 = std::array<double, 6>;

class Se3 : public VkTest {};

namespace {

constexpr int kN = 7;  // poses: odd, not a multiple of the workgroup size

// Random 6-vectors; a few with tiny rotations to exercise the Taylor branch.
std::vector<float> random_xi(uint64_t seed, float rot_scale) {
  auto v = random_floats(kN * 6, seed, -1, 1);
  for (int i = 0; i < kN; ++i)
    for (int k = 3; k < 6; ++k) v[6 * i + k] *= (i % 3 == 0 ? 1e-3f : rot_scale);
  return v;
}
std::vector<float> random_poses(uint64_t seed) {
  auto xi = random_xi(seed, 1.0f);
  std::vector<float> out;
  for (int i = 0; i < kN; ++i) {
    V6 x;
    for (int k = 0; k < 6; ++k) x[k] = xi[6 * i + k];
    auto P = ref::se3_exp_pose<double>(x);
    for (double v : P) out.push_back(static_cast<float>(v));
  }
  return out;
}
template <size_t K>
std::array<double, K> slice(const std::vector<double>& v, int i) {
  std::array<double, K> a;
  for (size_t k = 0; k < K; ++k) a[k] = v[K * i + k];
  return a;
}
template <size_t K>
void put(std::vector<double>& v, int i, const std::array<double, K>& a) {
  for (size_t k = 0; k < K; ++k) v[K * i + k] = a[k];
}
double dot(const std::vector<double>& a, const std::vector<double>& b) {
  double s = 0;
  for (size_t i = 0; i < a.size(); ++i) s += a[i] * b[i];
  return s;
}
// Upstream pose gradients with a zero bottom row (the ops never read it).
std::vector<float> random_pose_grad(uint64_t seed) {
  auto g = random_floats(kN * 16, seed);
  for (int i = 0; i < kN; ++i)
    for (int k = 12; k < 16; ++k) g[16 * i + k] = 0;
  return g;
}

}  // namespace

TEST_F(Se3, ExpAndPoseVector) {
  for (int which = 0; which < 2; ++which) {
    auto xv = random_xi(11 + which, which == 0 ? 1.0f : 30.0f);  // pose-vector angles are times 0.01
    auto gv = random_pose_grad(21 + which);
    auto fwd = [&](const V6& x) { return which == 0 ? ref::se3_exp_pose<double>(x) : ref::pose_vec_pose<double>(x); };
    std::vector<double> x = to_double(xv), want(kN * 16), gwant(kN * 6, 0.5), g = to_double(gv);
    for (int i = 0; i < kN; ++i) {
      put(want, i, fwd(slice<6>(x, i)));
      V6 gx = slice<6>(gwant, i);
      if (which == 0) ref::se3_exp_pose_backward<double>(slice<6>(x, i), slice<16>(g, i), gx);
      else ref::pose_vec_pose_backward<double>(slice<6>(x, i), slice<16>(g, i), gx);
      put(gwant, i, gx);
    }
    // Reference backward vs finite differences (0.5 was the accumulated starting value).
    std::vector<double> ganal(gwant);
    for (double& v : ganal) v -= 0.5;
    expect_gradient(
        [&](const std::vector<double>& xx) {
          std::vector<double> T(kN * 16);
          for (int i = 0; i < kN; ++i) put(T, i, fwd(slice<6>(xx, i)));
          return dot(T, g);
        },
        x, ganal, 1e-7, 1e-6, which ? "pose_vec" : "exp");

    Tensor xt = make_tensor(dev, {kN, 6}, "xi", xv), T = make_tensor(dev, {kN, 4, 4}, "T");
    Tensor gT = make_tensor(dev, {kN, 4, 4}, "gT", gv);
    std::vector<float> half(kN * 6, 0.5f);
    Tensor gx = make_tensor(dev, {kN, 6}, "gxi", half);
    Recorder rec(dev);
    if (which == 0) {
      ops::se3_exp_forward(rec, xt, T);
      ops::se3_exp_backward(rec, xt, gT, gx);
    } else {
      ops::pose_vec_forward(rec, xt, T);
      ops::pose_vec_backward(rec, xt, gT, gx);
    }
    rec.run();
    EXPECT_CLOSE(T.download(), want, 2e-6);
    EXPECT_CLOSE(gx.download(), gwant, 2e-5);
  }
}

TEST_F(Se3, ComposeAndInverse) {
  auto av = random_poses(31), bv = random_poses(32), gv = random_pose_grad(33);
  std::vector<double> A = to_double(av), B = to_double(bv), g = to_double(gv);
  std::vector<double> C(kN * 16), I(kN * 16), gA(kN * 16, 0), gB(kN * 16, 0), gI(kN * 16, 0);
  for (int i = 0; i < kN; ++i) {
    put(C, i, ref::compose_pose(slice<16>(A, i), slice<16>(B, i)));
    put(I, i, ref::inverse_pose(slice<16>(A, i)));
    Pose<double> ga = slice<16>(gA, i), gb = slice<16>(gB, i), gi = slice<16>(gI, i);
    ref::compose_pose_backward(slice<16>(A, i), slice<16>(B, i), slice<16>(g, i), ga, gb);
    ref::inverse_pose_backward(slice<16>(A, i), slice<16>(g, i), gi);
    put(gA, i, ga);
    put(gB, i, gb);
    put(gI, i, gi);
  }
  // A A^-1 = I.
  for (int i = 0; i < kN; ++i) {
    auto E = ref::compose_pose(slice<16>(A, i), slice<16>(I, i));
    for (int k = 0; k < 16; ++k) EXPECT_NEAR(E[k], (k % 5 == 0) ? 1.0 : 0.0, 1e-6);
  }
  // Finite differences over the 12 free entries (the bottom row is never read).
  auto composed = [&](const std::vector<double>& a, const std::vector<double>& b) {
    std::vector<double> c(kN * 16);
    for (int i = 0; i < kN; ++i) put(c, i, ref::compose_pose(slice<16>(a, i), slice<16>(b, i)));
    return dot(c, g);
  };
  expect_gradient([&](const std::vector<double>& a) { return composed(a, B); }, A, gA, 1e-7, 1e-6, "compose dA");
  expect_gradient([&](const std::vector<double>& b) { return composed(A, b); }, B, gB, 1e-7, 1e-6, "compose dB");
  expect_gradient(
      [&](const std::vector<double>& a) {
        std::vector<double> c(kN * 16);
        for (int i = 0; i < kN; ++i) put(c, i, ref::inverse_pose(slice<16>(a, i)));
        return dot(c, g);
      },
      A, gI, 1e-7, 1e-6, "inverse");

  Tensor At = make_tensor(dev, {kN, 4, 4}, "A", av), Bt = make_tensor(dev, {kN, 4, 4}, "B", bv);
  Tensor Ct = make_tensor(dev, {kN, 4, 4}, "C"), It = make_tensor(dev, {kN, 4, 4}, "Ainv");
  Tensor gt = make_tensor(dev, {kN, 4, 4}, "g", gv);
  Tensor gAt = make_tensor(dev, {kN, 4, 4}, "gA"), gBt = make_tensor(dev, {kN, 4, 4}, "gB");
  Tensor gIt = make_tensor(dev, {kN, 4, 4}, "gAinv");
  Recorder rec(dev);
  ops::se3_compose_forward(rec, At, Bt, Ct);
  ops::se3_inverse_forward(rec, At, It);
  ops::se3_compose_backward(rec, At, Bt, gt, gAt, gBt);
  ops::se3_inverse_backward(rec, At, gt, gIt);
  ops::se3_inverse_backward(rec, At, gt, gIt);  // accumulates: twice the gradient
  rec.run();
  EXPECT_CLOSE(Ct.download(), C, 1e-6);
  EXPECT_CLOSE(It.download(), I, 1e-6);
  EXPECT_CLOSE(gAt.download(), gA, 1e-6);
  EXPECT_CLOSE(gBt.download(), gB, 1e-6);
  for (double& v : gI) v *= 2;
  EXPECT_CLOSE(gIt.download(), gI, 1e-6);
}

TEST_F(Se3, RejectsWrongShapes) {
  Tensor x = make_tensor(dev, {3, 5}, "xi"), T = make_tensor(dev, {3, 4, 4}, "T");
  Recorder rec(dev);
  EXPECT_THROW(ops::se3_exp_forward(rec, x, T), Error);
  Tensor x6 = make_tensor(dev, {2, 6}, "xi6");
  EXPECT_THROW(ops::pose_vec_forward(rec, x6, T), Error);
}
