// vkdba-test: cpu-only
// The double-precision SE(3) exponential: it is a rotation, matches known cases, and its
// vector-Jacobian product passes central finite differences on both sides of the Taylor switch.
#include "kernels/se3_ref.h"
#include "tests/support/testing.h"

using namespace vkdba;
using vkdba::ref::M3;
using vkdba::ref::V3;

TEST(Se3Ref, RotationAboutZ) {
  M3<double> R;
  V3<double> t;
  ref::se3_exp<double>({1, 2, 3}, {0, 0, 0.5}, R, t);
  EXPECT_NEAR(R[0], std::cos(0.5), 1e-12);
  EXPECT_NEAR(R[1], -std::sin(0.5), 1e-12);
  EXPECT_NEAR(R[3], std::sin(0.5), 1e-12);
  EXPECT_NEAR(R[8], 1.0, 1e-12);
  EXPECT_NEAR(t[2], 3.0, 1e-12);  // motion along the axis is unchanged
  ref::se3_exp<double>({1, 2, 3}, {0, 0, 0}, R, t);
  EXPECT_EQ(t[0], 1.0);
  EXPECT_EQ(R[0], 1.0);
}

TEST(Se3Ref, VjpMatchesFiniteDifferences) {
  for (double scale : {1e-3, 0.2, 0.3, 1.5}) {  // small angles use the series, larger the closed form
    std::vector<double> x0 = {0.3, -0.2, 0.5, 0.7 * scale, -0.4 * scale, 0.5 * scale};
    auto wR = vkdba::testing::random_floats(9, 7), wt = vkdba::testing::random_floats(3, 8);
    auto f = [&](const std::vector<double>& x) {
      M3<double> R;
      V3<double> t;
      ref::se3_exp<double>({x[0], x[1], x[2]}, {x[3], x[4], x[5]}, R, t);
      double L = 0;
      for (int i = 0; i < 9; ++i) L += wR[i] * R[i];
      for (int i = 0; i < 3; ++i) L += wt[i] * t[i];
      return L;
    };
    M3<double> gR;
    V3<double> gt, gv, gw;
    for (int i = 0; i < 9; ++i) gR[i] = wR[i];
    for (int i = 0; i < 3; ++i) gt[i] = wt[i];
    ref::se3_exp_vjp<double>({x0[0], x0[1], x0[2]}, {x0[3], x0[4], x0[5]}, gR, gt, gv, gw);
    std::vector<double> g = {gv[0], gv[1], gv[2], gw[0], gw[1], gw[2]};
    vkdba::testing::expect_gradient(f, x0, g, 1e-7, 1e-6, "scale " + std::to_string(scale));
  }
}
