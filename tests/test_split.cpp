// Ops over tensors larger than one binding may span: with the device's limit forced small
// (Device::set_binding_limit, as VKDBA_MAX_BINDING_BYTES does), each op family splits its work
// along the batch or the flattened range. The split results must equal the unsplit ones (bit
// for bit where nothing is summed across parts) and the double references.
#include <cmath>

#include "host/runtime/split.h"
#include "kernels/activation.h"
#include "kernels/activation_ref.h"
#include "kernels/adam.h"
#include "kernels/avgpool.h"
#include "kernels/basic.h"
#include "kernels/batchnorm.h"
#include "kernels/concat.h"
#include "kernels/conv2d.h"
#include "kernels/conv2d_ref.h"
#include "kernels/gradnorm.h"
#include "kernels/linear.h"
#include "kernels/maxpool.h"
#include "kernels/resample.h"
#include "kernels/resample_ref.h"
#include "kernels/se3_ops_ref.h"
#include "kernels/smoothness.h"
#include "kernels/warp_photometric.h"
#include "tests/support/testing.h"

#include <array>

using namespace vkdba;
using namespace vkdba::testing;

class Split : public VkTest {
 protected:
  // Records fn under a binding limit (0: the driver's), runs it and returns the dispatch count.
  size_t run(uint64_t limit, const std::function<void(Recorder&)>& fn) {
    struct Restore {
      Device& d;
      ~Restore() { d.set_binding_limit(0); }
    } restore{dev};
    dev.set_binding_limit(limit);
    Recorder rec(dev);
    fn(rec);
    rec.run();
    return rec.dispatches();
  }
  Tensor tensor(const Shape& s, const std::string& name, uint64_t seed) {
    return make_tensor(dev, s, name, random_floats(static_cast<size_t>(shape_numel(s)), seed));
  }
};

TEST_F(Split, PartsFitAndStayAligned) {
  struct Restore {
    Device& d;
    ~Restore() { d.set_binding_limit(0); }
  } restore{dev};
  dev.set_binding_limit(4096);
  EXPECT_EQ(binding_limit(dev), 4096u);
  EXPECT_EQ(items_per_part(dev, 10, {400}, "t"), 10);  // 4000 bytes fit
  EXPECT_EQ(items_per_part(dev, 100, {400}, "t"), 10);
  EXPECT_EQ(items_per_part(dev, 100, {400, 1000}, "t"), 4);
  // 36-byte items: starts must fall on 16-byte boundaries, so parts hold a multiple of 4.
  EXPECT_EQ(items_per_part(dev, 1000, {36}, "t"), 112);
  // Temporaries bound the part size but not its alignment.
  EXPECT_EQ(items_per_part(dev, 100, {16}, "t", {1000}), 4);
  try {
    items_per_part(dev, 4, {8192}, "conv2d big");
    FAIL() << "an item over the limit was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("conv2d big"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("4096"), std::string::npos) << e.what();
  }
  dev.set_binding_limit(0);
  EXPECT_GE(binding_limit(dev), 65536u);
}

TEST_F(Split, PointwiseOps) {
  const int64_t n = 10003;  // not a multiple of the part size or of 4
  Tensor x = tensor({n}, "x", 1), y = tensor({n}, "y", 2);
  Tensor z0 = make_tensor(dev, {n}, "z0"), z1 = make_tensor(dev, {n}, "z1");
  Tensor c0 = make_tensor(dev, {n}, "c0"), c1 = make_tensor(dev, {n}, "c1");
  Tensor a0 = make_tensor(dev, {n}, "a0"), a1 = make_tensor(dev, {n}, "a1");
  Tensor f1 = make_tensor(dev, {n}, "f1");
  Tensor dx0 = tensor({n}, "dx0", 3), dx1 = tensor({n}, "dx1", 3);
  auto work = [&](Tensor z, Tensor c, Tensor a, Tensor dx) {
    return [=](Recorder& rec) {
      ops::axpby(rec, 0.5f, x, -2.0f, y, z);
      ops::copy(rec, x, c);
      ops::activation_forward(rec, ops::Activation::ELU, x, a);
      ops::activation_backward(rec, ops::Activation::ELU, a, y, dx);
    };
  };
  const size_t whole = run(0, work(z0, c0, a0, dx0));
  const size_t parts = run(8192, work(z1, c1, a1, dx1));
  EXPECT_GT(parts, whole) << "the small limit should have split the dispatches";
  run(8192, [&](Recorder& rec) { ops::fill(rec, f1, 7.0f); });
  EXPECT_EQ(z1.download(), z0.download());
  EXPECT_EQ(c1.download(), x.download());
  EXPECT_EQ(a1.download(), a0.download());
  EXPECT_EQ(dx1.download(), dx0.download());
  for (float v : f1.download()) ASSERT_EQ(v, 7.0f);
  auto xd = to_double(x.download());
  EXPECT_CLOSE(a1.download(), ref::activation_forward(int(ops::Activation::ELU), xd), 1e-6);
}

TEST_F(Split, ConcatAndChannelSlices) {
  const int N = 6, H = 8, W = 12;
  Tensor a = tensor({N, 5, H, W}, "a", 4), b = tensor({N, 3, H, W}, "b", 5);
  Tensor y0 = make_tensor(dev, {N, 8, H, W}, "y0"), y1 = make_tensor(dev, {N, 8, H, W}, "y1");
  Tensor dy = tensor({N, 8, H, W}, "dy", 6);
  Tensor ga0 = tensor(a.shape, "ga0", 7), gb0 = tensor(b.shape, "gb0", 8);
  Tensor ga1 = tensor(a.shape, "ga1", 7), gb1 = tensor(b.shape, "gb1", 8);
  // The frames slice: channels of a batch regrouped as [N/3, 3C, H, W].
  Tensor s0 = make_tensor(dev, {N / 3, 8, H, W}, "s0"), s1 = make_tensor(dev, {N / 3, 8, H, W}, "s1");
  auto work = [&](Tensor y, Tensor ga, Tensor gb, Tensor s) {
    return [=](Recorder& rec) {
      ops::concat_forward(rec, {a, b}, y);
      ops::concat_backward(rec, dy, {ga, gb});
      ops::copy_channels(rec, y.reshape({N / 3, 24, H, W}), 8, s, 0, 8, false);
    };
  };
  const size_t whole = run(0, work(y0, ga0, gb0, s0));
  // 12 KiB: an item of the 8-channel tensors is 3 KiB (parts of 4), of the regrouped 9 KiB.
  const size_t parts = run(12288, work(y1, ga1, gb1, s1));
  EXPECT_GT(parts, whole);
  EXPECT_EQ(y1.download(), y0.download());
  EXPECT_EQ(ga1.download(), ga0.download());
  EXPECT_EQ(gb1.download(), gb0.download());
  EXPECT_EQ(s1.download(), s0.download());
  // And y is the concatenation: frame 1 of each group of 3 is y's image 3g + 1.
  auto yv = y1.download(), sv = s1.download();
  const size_t img = size_t(8) * H * W;
  for (int g = 0; g < N / 3; ++g)
    for (size_t i = 0; i < img; ++i) ASSERT_EQ(sv[g * img + i], yv[(3 * g + 1) * img + i]);
}

TEST_F(Split, ResampleBilinear) {
  const int N = 6, C = 4, H = 8, W = 12, OH = 16, OW = 24;
  Tensor x = tensor({N, C, H, W}, "x", 9), dy = tensor({N, C, OH, OW}, "dy", 10);
  Tensor y0 = make_tensor(dev, dy.shape, "y0"), y1 = make_tensor(dev, dy.shape, "y1");
  Tensor dx0 = make_tensor(dev, x.shape, "dx0"), dx1 = make_tensor(dev, x.shape, "dx1");
  auto work = [&](Tensor y, Tensor dx) {
    return [=](Recorder& rec) {
      ops::resample_forward(rec, ops::Resample::Bilinear, x, y);
      ops::resample_backward(rec, ops::Resample::Bilinear, dy, dx);
    };
  };
  const size_t whole = run(0, work(y0, dx0));
  const size_t parts = run(16384, work(y1, dx1));  // a 4x16x24 output image is 6 KiB
  EXPECT_GT(parts, whole);
  EXPECT_EQ(y1.download(), y0.download());
  EXPECT_EQ(dx1.download(), dx0.download());
  EXPECT_CLOSE(y1.download(), ref::resample_forward(true, N * C, H, W, OH, OW, to_double(x.download())), 1e-5);
  EXPECT_CLOSE(dx1.download(), ref::resample_backward(true, N * C, H, W, OH, OW, to_double(dy.download())), 1e-5);
}

TEST_F(Split, Conv2dForwardAndBackward) {
  struct Case { int N, C, H, W, K, k, s, pad; bool reflect; };
  for (const Case c : {Case{3, 3, 13, 12, 6, 3, 1, 1, false}, Case{3, 3, 13, 12, 6, 3, 1, 1, true},
                       Case{4, 3, 14, 12, 4, 3, 2, 1, false}, Case{3, 4, 12, 12, 6, 1, 1, 0, false}}) {
    SCOPED_TRACE(std::to_string(c.k) + "x" + std::to_string(c.k) + " s" + std::to_string(c.s) +
                 (c.reflect ? " reflect" : ""));
    ref::Conv2dShape rs{c.N, c.C, c.H, c.W, c.K, c.k, c.k, c.s, c.pad, c.reflect};
    const Shape ys{c.N, c.K, rs.OH(), rs.OW()};
    Tensor x = tensor({c.N, c.C, c.H, c.W}, "x", 11), w = tensor({c.K, c.C, c.k, c.k}, "w", 12);
    Tensor b = tensor({c.K}, "b", 13), dy = tensor(ys, "dy", 14);
    Tensor y[2], dx[2], dw[2], db[2];
    size_t n[2];
    for (int i = 0; i < 2; ++i) {
      y[i] = make_tensor(dev, ys, "y");
      dx[i] = make_tensor(dev, x.shape, "dx");
      dw[i] = make_tensor(dev, w.shape, "dw");
      db[i] = make_tensor(dev, {c.K}, "db");
      const ops::Conv2dParams p{c.s, c.pad, c.reflect};
      // 24 KiB: one image and its staged copies fit, two do not.
      n[i] = run(i == 0 ? 0 : 24576, [&](Recorder& rec) {
        ops::conv2d_forward(rec, x, w, b, y[i], p);
        ops::conv2d_backward(rec, x, w, dy, dx[i], dw[i], db[i], p);
      });
    }
    EXPECT_GT(n[1], n[0]);
    EXPECT_EQ(y[1].download(), y[0].download());
    EXPECT_EQ(dx[1].download(), dx[0].download());
    // dw and db sum over the batch: the parts add their shares in another order.
    EXPECT_CLOSE(dw[1].download(), to_double(dw[0].download()), 1e-5);
    EXPECT_CLOSE(db[1].download(), to_double(db[0].download()), 1e-5);
    auto want = ref::conv2d_forward(rs, to_double(x.download()), to_double(w.download()), to_double(b.download()));
    EXPECT_CLOSE(y[1].download(), want, 1e-4);
    auto g = ref::conv2d_backward(rs, to_double(x.download()), to_double(w.download()), to_double(dy.download()));
    EXPECT_CLOSE(dx[1].download(), g.dx, 1e-4);
    EXPECT_CLOSE(dw[1].download(), g.dw, 1e-4);
    EXPECT_CLOSE(db[1].download(), g.db, 1e-4);
  }
}

TEST_F(Split, OversizedSingleItemNamesTheOp) {
  Tensor x = tensor({1, 4, 32, 32}, "one_big_image", 15);
  Tensor y = make_tensor(dev, {1, 4, 64, 64}, "y");
  try {
    run(8192, [&](Recorder& rec) { ops::resample_forward(rec, ops::Resample::Bilinear, x, y); });
    FAIL() << "an image over the limit was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("resample"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("8192"), std::string::npos) << e.what();
  }
}

TEST_F(Split, BatchNormTrainingAndEvaluation) {
  const int N = 6, C = 3, H = 8, W = 12;
  for (bool training : {true, false}) {
    SCOPED_TRACE(training ? "training" : "evaluation");
    Tensor x = tensor({N, C, H, W}, "x", 16), dy = tensor(x.shape, "dy", 17);
    Tensor gamma = tensor({C}, "gamma", 18), beta = tensor({C}, "beta", 19);
    std::vector<float> rv0 = random_floats(C, 20, 0.5f, 2.0f);
    Tensor rm[2], rv[2], y[2], save[2], dx[2], dg[2], db[2];
    size_t n[2];
    for (int i = 0; i < 2; ++i) {
      rm[i] = tensor({C}, "running_mean", 21);
      rv[i] = make_tensor(dev, {C}, "running_var", rv0);
      y[i] = make_tensor(dev, x.shape, "y");
      save[i] = make_tensor(dev, {2, C}, "save");
      dx[i] = tensor(x.shape, "dx", 22);  // gradients start non-zero: the backward adds
      dg[i] = tensor({C}, "dgamma", 23);
      db[i] = tensor({C}, "dbeta", 24);
      ops::BatchNormParams p;
      p.training = training;
      n[i] = run(i == 0 ? 0 : 4096, [&](Recorder& rec) {  // an image is 1152 bytes: parts of 3
        ops::batchnorm_forward(rec, x, gamma, beta, rm[i], rv[i], y[i], save[i], p);
        ops::batchnorm_backward(rec, x, gamma, save[i], dy, dx[i], dg[i], db[i], training);
      });
    }
    EXPECT_GT(n[1], n[0]);
    for (auto [a, b] : {std::pair{&y[1], &y[0]}, std::pair{&save[1], &save[0]}, std::pair{&rm[1], &rm[0]},
                        std::pair{&rv[1], &rv[0]}, std::pair{&dx[1], &dx[0]}, std::pair{&dg[1], &dg[0]},
                        std::pair{&db[1], &db[0]}})
      EXPECT_CLOSE(a->download(), to_double(b->download()), 2e-5) << a->name;
  }
}

TEST_F(Split, AdamGradNormAndPools) {
  // Adam and the gradient norm over a flat parameter arena; pools along the batch.
  const int64_t n = 70001;
  Tensor g = tensor({n}, "grads", 25);
  Tensor w[2], m[2], v[2], norm[2];
  const int N = 6, C = 8, H = 32, W = 48, OH = 16, OW = 24;
  Tensor x = tensor({N, C, H, W}, "x", 26), dy = tensor({N, C, OH, OW}, "dy", 27);
  Tensor my[2], am[2], mdx[2], ay[2], adx[2];
  size_t k[2];
  for (int i = 0; i < 2; ++i) {
    w[i] = tensor({n}, "params", 28);
    m[i] = tensor({n}, "m", 29);
    v[i] = make_tensor(dev, {n}, "v", random_floats(n, 30, 0.0f, 1.0f));
    norm[i] = make_tensor(dev, {4}, "norm");
    my[i] = make_tensor(dev, dy.shape, "maxpool.y");
    am[i] = make_tensor(dev, dy.shape, "maxpool.argmax");
    mdx[i] = make_tensor(dev, x.shape, "maxpool.dx");
    ay[i] = make_tensor(dev, dy.shape, "avgpool.y");
    adx[i] = make_tensor(dev, x.shape, "avgpool.dx");
    // 64 KiB: parts of four 4096-element slices of the gradient norm, one 48 KiB pool image.
    k[i] = run(i == 0 ? 0 : 65536, [&](Recorder& rec) {
      ops::grad_norm(rec, g, norm[i], 1.0f);
      ops::adam_step(rec, w[i], g, m[i], v[i], 3, {}, norm[i]);
      ops::maxpool_forward(rec, x, my[i], am[i]);
      ops::maxpool_backward(rec, dy, am[i], mdx[i]);
      ops::avgpool_forward(rec, x, ay[i]);
      ops::avgpool_backward(rec, dy, adx[i]);
    });
  }
  EXPECT_GT(k[1], k[0]);
  for (auto [a, b] : {std::pair{&norm[1], &norm[0]}, std::pair{&w[1], &w[0]}, std::pair{&m[1], &m[0]},
                      std::pair{&v[1], &v[0]}, std::pair{&my[1], &my[0]}, std::pair{&am[1], &am[0]},
                      std::pair{&mdx[1], &mdx[0]}, std::pair{&ay[1], &ay[0]}, std::pair{&adx[1], &adx[0]}})
    EXPECT_EQ(a->download(), b->download()) << a->name;
  double ss = 0;
  for (float f : g.download()) ss += double(f) * f;
  EXPECT_NEAR(norm[1].download()[1], std::sqrt(ss), 1e-4 * std::sqrt(ss));
}

namespace {

// Poses from exp(xi) that move some pixels out of the image, K per image.
std::vector<float> test_poses(int B, int S, uint64_t seed) {
  auto xi = random_floats(size_t(B) * S * 6, seed, -0.15f, 0.15f);
  std::vector<float> pose;
  for (int i = 0; i < B * S; ++i) {
    std::array<double, 6> x;
    for (int k = 0; k < 6; ++k) x[k] = xi[6 * i + k] * (k >= 3 ? 0.4 : 1.0);
    for (double v : ref::se3_exp_pose<double>(x)) pose.push_back(float(v));
  }
  return pose;
}
std::vector<float> test_K(int B, int H, int W) {
  std::vector<float> K;
  for (int b = 0; b < B; ++b) {
    std::vector<float> k = {float(W) + b, 0, 0.5f * W - 0.3f * b, 0, float(W) - 1, 0.5f * H + 0.2f * b, 0, 0, 1};
    K.insert(K.end(), k.begin(), k.end());
  }
  return K;
}

}  // namespace

TEST_F(Split, WarpAndFusedWarpPhotometric) {
  const int B = 6, C = 3, H = 8, W = 12, S = 2;
  Tensor target = tensor({B, C, H, W}, "target", 20), depth = make_tensor(dev, {B, 1, H, W}, "depth",
                                                                          random_floats(size_t(B) * H * W, 21, 1.5f, 3));
  std::vector<Tensor> src = {tensor(target.shape, "src0", 22), tensor(target.shape, "src1", 23)};
  Tensor pose = make_tensor(dev, {B, S, 4, 4}, "pose", test_poses(B, S, 24));
  Tensor K = make_tensor(dev, {B, 3, 3}, "K", test_K(B, H, W));
  Tensor gw = tensor(target.shape, "gwarped", 25);
  struct Out {
    Tensor warped, mask, gsrc, gdepth, gpose, loss, fsrc0, fsrc1, fdepth, fpose;
    ops::WarpPhotometricLossState st;
  } o[2];
  size_t n[2];
  for (int i = 0; i < 2; ++i) {
    o[i].warped = make_tensor(dev, target.shape, "warped");
    o[i].mask = make_tensor(dev, depth.shape, "mask");
    o[i].gsrc = make_tensor(dev, target.shape, "gsrc");
    o[i].gdepth = make_tensor(dev, depth.shape, "gdepth");
    o[i].gpose = make_tensor(dev, pose.shape, "gpose");
    o[i].loss = make_tensor(dev, {1}, "loss");
    o[i].fsrc0 = make_tensor(dev, target.shape, "fsrc0");
    o[i].fsrc1 = make_tensor(dev, target.shape, "fsrc1");
    o[i].fdepth = make_tensor(dev, depth.shape, "fdepth");
    o[i].fpose = make_tensor(dev, pose.shape, "fpose");
    ops::PhotometricLossOptions po;
    po.automask = true;
    // 8 KiB: two of the fused op's coefficient blocks (3.4 KiB an image) fit, three do not.
    n[i] = run(i == 0 ? 0 : 8192, [&](Recorder& rec) {
      ops::warp_forward(rec, src[1], depth, pose, 1, K, o[i].warped, o[i].mask);
      ops::warp_backward(rec, src[1], depth, pose, 1, K, gw, o[i].gsrc, o[i].gdepth, o[i].gpose);
      ops::warp_photometric_loss_forward(rec, target, src, depth, pose, K, {}, po, o[i].loss, o[i].st);
      ops::warp_photometric_loss_backward(rec, target, src, depth, pose, K, {}, po, o[i].st, {o[i].fsrc0, o[i].fsrc1},
                                          o[i].fdepth, o[i].fpose);
    });
  }
  EXPECT_GT(n[1], n[0]);
  EXPECT_EQ(o[1].warped.download(), o[0].warped.download());
  EXPECT_EQ(o[1].mask.download(), o[0].mask.download());
  EXPECT_EQ(o[1].gdepth.download(), o[0].gdepth.download());
  // Scatters (float compare-and-swap adds) and the batch's pose sums: another order.
  EXPECT_CLOSE(o[1].gsrc.download(), to_double(o[0].gsrc.download()), 1e-5);
  EXPECT_CLOSE(o[1].gpose.download(), to_double(o[0].gpose.download()), 1e-5);
  EXPECT_EQ(o[1].loss.download(), o[0].loss.download());
  EXPECT_CLOSE(o[1].fsrc0.download(), to_double(o[0].fsrc0.download()), 1e-5);
  EXPECT_CLOSE(o[1].fsrc1.download(), to_double(o[0].fsrc1.download()), 1e-5);
  EXPECT_EQ(o[1].fdepth.download(), o[0].fdepth.download());
  EXPECT_CLOSE(o[1].fpose.download(), to_double(o[0].fpose.download()), 1e-5);
}

TEST_F(Split, PhotometricLossCombinesInPartsOfPixels) {
  // One-channel maps of 8 x 96 pixels (3 KiB a plane): under a 2 KiB limit the combine runs
  // over parts of 512 pixels, the map passes over parts of the batch.
  const int B = 8, C = 1, H = 8, W = 12, S = 2;
  Tensor target = tensor({B, C, H, W}, "target", 30);
  std::vector<Tensor> warped, masks, sources;
  for (int s = 0; s < S; ++s) {
    warped.push_back(tensor(target.shape, "warped", 31 + s));
    sources.push_back(tensor(target.shape, "source", 33 + s));
    auto m = random_floats(size_t(B) * H * W, 35 + s, 0, 1);
    for (float& v : m) v = v < 0.2f ? 0.0f : 1.0f;
    masks.push_back(make_tensor(dev, {B, 1, H, W}, "mask", m));
  }
  for (const auto reduce : {ops::SourceReduce::Sum, ops::SourceReduce::Min}) {
    SCOPED_TRACE(reduce == ops::SourceReduce::Sum ? "sum" : "min");
    ops::PhotometricLossOptions po;
    po.reduce = reduce;
    po.automask = true;
    po.identity_noise = 1e-3f;  // the noise follows the pixel, whichever part reads it
    Tensor loss[2], g[2][S];
    size_t n[2];
    for (int i = 0; i < 2; ++i) {
      loss[i] = make_tensor(dev, {1}, "loss");
      for (int s = 0; s < S; ++s) g[i][s] = make_tensor(dev, target.shape, "g");
      ops::PhotometricLossState st;
      n[i] = run(i == 0 ? 0 : 2048, [&](Recorder& rec) {
        ops::photometric_loss_forward(rec, target, warped, masks, sources, po, loss[i], st);
        ops::photometric_loss_backward(rec, target, warped, po, st, {g[i][0], g[i][1]});
      });
    }
    EXPECT_GT(n[1], n[0]);
    // Parts of whole workgroups fill the same rows of partial sums: the same loss, bit for bit.
    EXPECT_EQ(loss[1].download(), loss[0].download());
    for (int s = 0; s < S; ++s) EXPECT_EQ(g[1][s].download(), g[0][s].download());
  }
}

TEST_F(Split, SmoothnessAndLinear) {
  const int B = 6, C = 3, H = 8, W = 12;
  Tensor disp = make_tensor(dev, {B, 1, H, W}, "disp", random_floats(size_t(B) * H * W, 40, 0.1f, 1));
  Tensor img = tensor({B, C, H, W}, "img", 41);
  Tensor x = tensor({B, 100}, "x", 42), w = tensor({5, 100}, "w", 43), bias = tensor({5}, "bias", 44);
  Tensor dy = tensor({B, 5}, "dy", 45);
  for (int order : {1, 2}) {
    SCOPED_TRACE("order " + std::to_string(order));
    Tensor loss[2], gd[2], y[2], dx[2], dw[2], db[2];
    size_t n[2];
    for (int i = 0; i < 2; ++i) {
      loss[i] = make_tensor(dev, {1}, "loss");
      gd[i] = make_tensor(dev, disp.shape, "gdisp");
      y[i] = make_tensor(dev, {B, 5}, "y");
      dx[i] = make_tensor(dev, x.shape, "dx");
      dw[i] = make_tensor(dev, w.shape, "dw");
      db[i] = make_tensor(dev, {5}, "db");
      ops::SmoothnessState st;
      // 2 KiB: one 3x8x12 image (1152 bytes) a part; rows of x (400 bytes) in parts of 5, the
      // second starting unaligned (y's 20-byte rows are copied).
      n[i] = run(i == 0 ? 0 : 2048, [&](Recorder& rec) {
        ops::smoothness_forward(rec, disp, img, 0.5f, loss[i], false, st, order);
        ops::smoothness_backward(rec, disp, img, 0.5f, st, gd[i], nullptr, order);
        ops::linear_forward(rec, x, w, bias, y[i]);
        ops::linear_backward(rec, x, w, dy, dx[i], dw[i], db[i]);
      });
    }
    EXPECT_GT(n[1], n[0]);
    // The per-image sums land in the same rows: the loss and its gradient bit for bit.
    EXPECT_EQ(loss[1].download(), loss[0].download());
    EXPECT_EQ(gd[1].download(), gd[0].download());
    EXPECT_EQ(y[1].download(), y[0].download());
    EXPECT_EQ(dx[1].download(), dx[0].download());
    EXPECT_CLOSE(dw[1].download(), to_double(dw[0].download()), 1e-5);
    EXPECT_CLOSE(db[1].download(), to_double(db[0].download()), 1e-5);
  }
}
