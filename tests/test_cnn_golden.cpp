// The CNN kernels against fixtures written by PyTorch (tools/gen_cnn_golden.py): conv2d with
// zero and reflection padding and stride 2, batch norm in training mode, bilinear resizing,
// max pooling and two Adam steps. Gradients are of sum(y * r) with the stored r.
#include "host/common/safetensors.h"
#include "kernels/adam.h"
#include "kernels/batchnorm.h"
#include "kernels/conv2d.h"
#include "kernels/maxpool.h"
#include "kernels/resample.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::testing;

class CnnGolden : public VkTest {
 protected:
  Tensor load(const TensorFile& f, const std::string& name) {
    const HostTensor& h = f.get(name);
    return make_tensor(dev, h.shape, name, h.data);
  }
  Tensor zeros_like(const TensorFile& f, const std::string& name) { return make_tensor(dev, f.get(name).shape, name); }
  static std::vector<double> want(const TensorFile& f, const std::string& name) { return to_double(f.get(name).data); }
};

TEST_F(CnnGolden, Conv2d) {
  TensorFile f = read_safetensors(test_data("cnn_conv2d.safetensors"));
  for (std::string c : {"zero_s1", "reflect_s1", "zero_s2", "stem_k7s2"}) {
    SCOPED_TRACE(c);
    Tensor x = load(f, c + ".x"), w = load(f, c + ".w"), r = load(f, c + ".r");
    const bool bias = f.has(c + ".b");
    Tensor b = bias ? load(f, c + ".b") : Tensor{};
    ops::Conv2dParams p{std::stoi(f.metadata.at(c + ".stride")), std::stoi(f.metadata.at(c + ".pad")),
                        f.metadata.at(c + ".reflect") == "1"};
    Tensor y = zeros_like(f, c + ".y"), dx = zeros_like(f, c + ".x"), dw = zeros_like(f, c + ".w");
    Tensor db = bias ? zeros_like(f, c + ".b") : Tensor{};
    Recorder rec(dev);
    ops::conv2d_forward(rec, x, w, b, y, p);
    ops::conv2d_backward(rec, x, w, r, dx, dw, db, p);
    rec.run();
    EXPECT_CLOSE(y.download(), want(f, c + ".y"), 1e-5);
    EXPECT_CLOSE(dx.download(), want(f, c + ".dx"), 1e-5);
    EXPECT_CLOSE(dw.download(), want(f, c + ".dw"), 1e-5);
    if (bias) {
      EXPECT_CLOSE(db.download(), want(f, c + ".db"), 1e-5);
    }
  }
}

TEST_F(CnnGolden, BatchNormTraining) {
  TensorFile f = read_safetensors(test_data("cnn_batchnorm.safetensors"));
  Tensor x = load(f, "bn.x"), g = load(f, "bn.gamma"), b = load(f, "bn.beta"), r = load(f, "bn.r");
  Tensor rm = load(f, "bn.running_mean_in"), rv = load(f, "bn.running_var_in");
  const int64_t C = x.dim(1);
  Tensor y = zeros_like(f, "bn.x"), save = make_tensor(dev, {2, C}, "save"), dx = zeros_like(f, "bn.x");
  Tensor dg = make_tensor(dev, {C}, "dg"), db = make_tensor(dev, {C}, "db");
  Recorder rec(dev);
  ops::batchnorm_forward(rec, x, g, b, rm, rv, y, save, {true, 1e-5f, 0.1f});
  ops::batchnorm_backward(rec, x, g, save, r, dx, dg, db, true);
  rec.run();
  EXPECT_CLOSE(y.download(), want(f, "bn.y"), 1e-5);
  EXPECT_CLOSE(rm.download(), want(f, "bn.running_mean_out"), 1e-6);
  EXPECT_CLOSE(rv.download(), want(f, "bn.running_var_out"), 1e-6);
  EXPECT_CLOSE(dx.download(), want(f, "bn.dx"), 1e-5);
  EXPECT_CLOSE(dg.download(), want(f, "bn.dgamma"), 1e-5);
  EXPECT_CLOSE(db.download(), want(f, "bn.dbeta"), 1e-5);
}

TEST_F(CnnGolden, BilinearResize) {
  TensorFile f = read_safetensors(test_data("cnn_resample.safetensors"));
  for (std::string c : {"up", "down"}) {
    SCOPED_TRACE(c);
    Tensor x = load(f, c + ".x"), r = load(f, c + ".r"), y = zeros_like(f, c + ".y"), dx = zeros_like(f, c + ".x");
    Recorder rec(dev);
    ops::resample_forward(rec, ops::Resample::Bilinear, x, y);
    ops::resample_backward(rec, ops::Resample::Bilinear, r, dx);
    rec.run();
    EXPECT_CLOSE(y.download(), want(f, c + ".y"), 1e-5);
    EXPECT_CLOSE(dx.download(), want(f, c + ".dx"), 1e-5);
  }
}

TEST_F(CnnGolden, MaxPool) {
  TensorFile f = read_safetensors(test_data("cnn_maxpool.safetensors"));
  Tensor x = load(f, "x"), r = load(f, "r"), y = zeros_like(f, "y"), arg = zeros_like(f, "y"), dx = zeros_like(f, "x");
  Recorder rec(dev);
  ops::maxpool_forward(rec, x, y, arg);
  ops::maxpool_backward(rec, r, arg, dx);
  rec.run();
  EXPECT_CLOSE(y.download(), want(f, "y"), 1e-7);  // a copy of the maximum: exact
  // Overlapping 3x3 windows at stride 2: an element of dx sums up to four values of r, in
  // PyTorch's order or ours, up to 3 roundings apart (3 * 2^-24 = 1.8e-7 of the sum; observed
  // 7.5e-8, which left no margin under the former 1e-7).
  EXPECT_CLOSE(dx.download(), want(f, "dx"), 3e-7);
}

TEST_F(CnnGolden, AdamTwoSteps) {
  TensorFile f = read_safetensors(test_data("cnn_adam.safetensors"));
  Tensor p = load(f, "p0"), g1 = load(f, "g1"), g2 = load(f, "g2");
  Tensor m = zeros_like(f, "p0"), v = zeros_like(f, "p0");
  ops::AdamParams ap{std::stod(f.metadata.at("lr")), 0.9, 0.999, 1e-8, std::stod(f.metadata.at("weight_decay")), false};
  Recorder rec(dev);
  ops::adam_step(rec, p, g1, m, v, 1, ap);
  rec.run();
  EXPECT_CLOSE(p.download(), want(f, "p1"), 1e-6);
  Recorder rec2(dev);
  ops::adam_step(rec2, p, g2, m, v, 2, ap);
  rec2.run();
  EXPECT_CLOSE(p.download(), want(f, "p2"), 1e-6);
  EXPECT_CLOSE(m.download(), want(f, "m2"), 1e-6);
  EXPECT_CLOSE(v.download(), want(f, "v2"), 1e-6);
}
