// A geometric check of the whole chain: a textured plane rendered from two known cameras.
// Warping the source with the true depth and pose reproduces the target (the photometric loss
// is near zero inside the valid mask); a pose error raises the loss, and the loss's gradient
// with respect to the pose error (through compose and exp) points back towards the truth.
#include <array>
#include <cmath>

#include "kernels/photometric.h"
#include "kernels/se3.h"
#include "kernels/se3_ops_ref.h"
#include "kernels/warp.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::testing;

class Geometry : public VkTest {};

namespace {

constexpr int H = 48, W = 64, C = 3;
constexpr double kFx = 50, kFy = 50, kCx = 31.5, kCy = 23.5;

// The plane Z = 3 + 0.3 X (target camera frame), textured by smooth functions of (X, Y).
double texture(int c, double X, double Y) {
  return 0.5 + 0.2 * std::sin(6.0 * X + 1.3 * c) * std::cos(5.0 * Y - 0.7 * c) + 0.15 * std::sin(2.5 * (X + Y) + c);
}

// Renders the plane from a camera whose pose maps target-frame points to its frame (X_c = R X_t + t).
std::vector<float> render(const ref::Pose<double>& T, std::vector<float>* depth) {
  auto R = ref::pose_R(T);
  auto t = ref::pose_t(T);
  auto Rt = ref::transpose3(R);
  auto o = ref::matvec(Rt, t);  // camera centre in the target frame is -R^T t
  for (double& v : o) v = -v;
  std::vector<float> img(C * H * W);
  if (depth) depth->assign(H * W, 0);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      auto dir = ref::matvec(Rt, ref::V3<double>{(x - kCx) / kFx, (y - kCy) / kFy, 1.0});
      double lam = (3.0 - o[2] + 0.3 * o[0]) / (dir[2] - 0.3 * dir[0]);
      double X = o[0] + lam * dir[0], Y = o[1] + lam * dir[1];
      for (int c = 0; c < C; ++c) img[(c * H + y) * W + x] = float(texture(c, X, Y));
      if (depth) (*depth)[y * W + x] = float(lam);  // for the target camera, lam is the depth Z
    }
  return img;
}

}  // namespace

TEST_F(Geometry, TexturedPlane) {
  const std::array<double, 6> xi_true{0.12, -0.04, 0.08, 0.02, -0.05, 0.03};
  auto T_true = ref::se3_exp_pose<double>(xi_true);
  std::vector<float> depth;
  auto target = render(ref::Pose<double>{1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1}, &depth);
  auto source = render(T_true, nullptr);
  std::vector<float> pose_true(T_true.begin(), T_true.end());
  std::vector<float> K{float(kFx), 0, float(kCx), 0, float(kFy), float(kCy), 0, 0, 1};

  Tensor tt = make_tensor(dev, {1, C, H, W}, "target", target), st = make_tensor(dev, {1, C, H, W}, "source", source);
  Tensor dt = make_tensor(dev, {1, 1, H, W}, "depth", depth), Kt = make_tensor(dev, {1, 3, 3}, "K", K);
  Tensor Ttrue = make_tensor(dev, {1, 1, 4, 4}, "pose_true", pose_true);

  // Loss at pose exp(s * delta) T_true, and its gradient with respect to delta at that point.
  const std::vector<float> delta{0.02f, 0.015f, -0.02f, 0.01f, 0.008f, -0.01f};
  auto evaluate = [&](float s, std::vector<float>* grad, float* valid_fraction) {
    std::vector<float> d(6);
    for (int k = 0; k < 6; ++k) d[k] = s * delta[k];
    Tensor xt = make_tensor(dev, {1, 1, 6}, "delta", d), E = make_tensor(dev, {1, 1, 4, 4}, "E");
    Tensor T = make_tensor(dev, {1, 1, 4, 4}, "T"), w = make_tensor(dev, {1, C, H, W}, "warped");
    Tensor m = make_tensor(dev, {1, 1, H, W}, "mask"), L = make_tensor(dev, {1}, "loss");
    Tensor gw = make_tensor(dev, {1, C, H, W}, "gwarped"), gT = make_tensor(dev, {1, 1, 4, 4}, "gT");
    Tensor gE = make_tensor(dev, {1, 1, 4, 4}, "gE"), gTt = make_tensor(dev, {1, 1, 4, 4}, "gTtrue");
    Tensor gx = make_tensor(dev, {1, 1, 6}, "gdelta");
    ops::PhotometricLossOptions o;  // sum over sources, masked mean
    ops::PhotometricLossState state;
    Recorder rec(dev);
    ops::se3_exp_forward(rec, xt, E);
    ops::se3_compose_forward(rec, E, Ttrue, T);
    ops::warp_forward(rec, st, dt, T, 0, Kt, w, m);
    ops::photometric_loss_forward(rec, tt, {w}, {m}, {}, o, L, state);
    ops::photometric_loss_backward(rec, tt, {w}, o, state, {gw});
    ops::warp_backward(rec, st, dt, T, 0, Kt, gw, {}, {}, gT);
    ops::se3_compose_backward(rec, E, Ttrue, gT, gE, gTt);
    ops::se3_exp_backward(rec, xt, gE, gx);
    rec.run();
    if (grad) *grad = gx.download();
    if (valid_fraction) {
      double v = 0;
      for (float x : m.download()) v += x;
      *valid_fraction = float(v / (H * W));
    }
    return L.download()[0];
  };

  float valid = 0;
  std::vector<float> g0;
  float L0 = evaluate(0, &g0, &valid);
  EXPECT_GT(valid, 0.6f);
  EXPECT_LT(L0, 0.01f) << "the true depth and pose should reproduce the target";
  float prev = L0;
  for (float s : {0.5f, 1.0f, 2.0f}) {
    std::vector<float> g;
    float L = evaluate(s, &g, nullptr);
    EXPECT_GT(L, prev) << "pose error scale " << s;
    EXPECT_GT(L, 3 * L0) << "pose error scale " << s;
    // Descent direction: the gradient has a positive component along the error.
    double dir = 0;
    for (int k = 0; k < 6; ++k) dir += double(g[k]) * delta[k];
    EXPECT_GT(dir, 0.0) << "pose error scale " << s;
    prev = L;
  }
}
