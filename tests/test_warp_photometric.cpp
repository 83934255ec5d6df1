// The fused warp + photometric map against the unfused composition on the device
// (warp_forward -> photometric_map_forward, photometric_map_backward -> warp_backward) and
// against the composition of the double references; the fused loss against
// photometric_loss_forward/backward over warped images. Odd sizes, both paddings, several
// run lengths (the forward's pixels per invocation, including runs that overhang the row).
#include <array>

#include "kernels/photometric_ref.h"
#include "kernels/se3_ops_ref.h"
#include "kernels/warp_photometric.h"
#include "kernels/warp_ref.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::testing;

class WarpPhotometric : public VkTest {};

namespace {

constexpr int B = 2, C = 3, H = 13, W = 17, S = 2;
constexpr size_t kImg = size_t(B) * C * H * W, kPix = size_t(B) * H * W;

struct Scene {
  std::vector<float> src[S], target, depth, pose, K, gmap;
};

// Sources that are the target moved by a few pixels plus noise (so SSIM terms are neither 0 nor
// clamped everywhere), poses from exp(xi) that push some pixels out of the image.
Scene scene(uint64_t seed) {
  Scene sc;
  sc.target = random_floats(kImg, seed, 0, 1);
  for (int j = 0; j < S; ++j) {
    sc.src[j] = random_floats(kImg, seed + 10 + j, 0, 1);
    for (size_t i = 0; i + 1 < kImg; ++i) sc.src[j][i] = 0.6f * sc.target[i + 1] + 0.4f * sc.src[j][i];
  }
  sc.depth = random_floats(kPix, seed + 1, 1.5f, 3.0f);
  auto xi = random_floats(B * S * 6, seed + 2, -0.15f, 0.15f);
  for (int i = 0; i < B * S; ++i) {
    std::array<double, 6> x;
    for (int k = 0; k < 6; ++k) x[k] = xi[6 * i + k] * (k >= 3 ? 0.4 : 1.0);
    for (double v : ref::se3_exp_pose<double>(x)) sc.pose.push_back(float(v));
  }
  for (int b = 0; b < B; ++b) {
    std::vector<float> k = {15.0f + b, 0, 8.2f - b, 0, 14.0f, 6.1f + 0.5f * b, 0, 0, 1};
    sc.K.insert(sc.K.end(), k.begin(), k.end());
  }
  sc.gmap = random_floats(kPix, seed + 3);
  return sc;
}

struct Dev {
  Tensor src[S], target, depth, pose, K, gmap;
};

Dev upload(Device& dev, const Scene& sc) {
  Dev d;
  for (int j = 0; j < S; ++j) d.src[j] = make_tensor(dev, {B, C, H, W}, "src" + std::to_string(j), sc.src[j]);
  d.target = make_tensor(dev, {B, C, H, W}, "target", sc.target);
  d.depth = make_tensor(dev, {B, 1, H, W}, "depth", sc.depth);
  d.pose = make_tensor(dev, {B, S, 4, 4}, "pose", sc.pose);
  d.K = make_tensor(dev, {B, 3, 3}, "K", sc.K);
  d.gmap = make_tensor(dev, {B, 1, H, W}, "gmap", sc.gmap);
  return d;
}

std::vector<float> filled(size_t n, float v) { return std::vector<float>(n, v); }

}  // namespace

TEST_F(WarpPhotometric, MapAndGradientsMatchTheUnfusedComposition) {
  for (bool zeros : {false, true}) {
    Scene sc = scene(200 + zeros);
    Dev d = upload(dev, sc);
    const int s = 1;
    ops::WarpParams wp{zeros ? ops::Padding::Zeros : ops::Padding::Border, 1e-3f};
    // Unfused on the device: warp, map; map backward, warp backward.
    Tensor warped = make_tensor(dev, {B, C, H, W}, "warped"), mask_u = make_tensor(dev, {B, 1, H, W}, "mask_u");
    Tensor map_u = make_tensor(dev, {B, 1, H, W}, "map_u"), gwarped = make_tensor(dev, {B, C, H, W}, "gwarped");
    Tensor gsrc_u = make_tensor(dev, {B, C, H, W}, "gsrc_u", filled(kImg, 0.5f));
    Tensor gdepth_u = make_tensor(dev, {B, 1, H, W}, "gdepth_u", filled(kPix, 0.25f));
    Tensor gpose_u = make_tensor(dev, {B, S, 4, 4}, "gpose_u", filled(B * S * 16, 0.125f));
    {
      Recorder rec(dev);
      ops::warp_forward(rec, d.src[s], d.depth, d.pose, s, d.K, warped, mask_u, wp);
      ops::photometric_map_forward(rec, warped, d.target, map_u);
      rec.fill_zero(gwarped);
      ops::photometric_map_backward(rec, warped, d.target, d.gmap, gwarped);
      ops::warp_backward(rec, d.src[s], d.depth, d.pose, s, d.K, gwarped, gsrc_u, gdepth_u, gpose_u, wp);
      rec.run();
    }
    // The double references composed.
    ref::WarpDims wd{B, C, H, W, S, s, zeros};
    std::vector<double> rw, rmask;
    auto src = to_double(sc.src[s]), depth = to_double(sc.depth), pose = to_double(sc.pose), K = to_double(sc.K);
    auto target = to_double(sc.target);
    ref::warp_forward(wd, src, depth, pose, K, rw, rmask);
    ref::ImageDims id{B, C, H, W};
    auto rmap = ref::photometric_map(id, rw, target, 0.85);
    std::vector<double> rgw(kImg, 0), rgsrc(kImg, 0.5), rgdepth(kPix, 0.25), rgpose(B * S * 16, 0.125);
    ref::photometric_map_backward(id, rw, target, to_double(sc.gmap), 0.85, rgw);
    ref::warp_backward(wd, src, depth, pose, K, rgw, rgsrc, rgdepth, rgpose);
    auto map_want = to_double(map_u.download()), mask_want = to_double(mask_u.download());
    auto gsrc_want = to_double(gsrc_u.download()), gdepth_want = to_double(gdepth_u.download());
    auto gpose_want = to_double(gpose_u.download());
    EXPECT_CLOSE(mask_u.download(), rmask, 0);
    EXPECT_CLOSE(map_u.download(), rmap, 1e-5);

    for (int run : {0, 1, 3, 4, 8, 32}) {
      const std::string tag = std::string(zeros ? "zeros" : "border") + " run " + std::to_string(run);
      SCOPED_TRACE(tag);
      ops::WarpPhotometricParams fp{wp, 0.85f, run};
      Tensor map = make_tensor(dev, {B, 1, H, W}, "map"), mask = make_tensor(dev, {B, 1, H, W}, "mask");
      Tensor coef = make_tensor(dev, {3, int64_t(kImg)}, "coef");
      Tensor gsrc = make_tensor(dev, {B, C, H, W}, "gsrc", filled(kImg, 0.5f));
      Tensor gdepth = make_tensor(dev, {B, 1, H, W}, "gdepth", filled(kPix, 0.25f));
      Tensor gpose = make_tensor(dev, {B, S, 4, 4}, "gpose", filled(B * S * 16, 0.125f));
      Recorder rec(dev);
      ops::warp_photometric_forward(rec, d.src[s], d.depth, d.pose, s, d.K, d.target, map, mask, coef, fp);
      ops::warp_photometric_backward(rec, d.src[s], d.depth, d.pose, s, d.K, d.target, d.gmap, coef, gsrc, gdepth,
                                     gpose, fp);
      rec.run();
      EXPECT_CLOSE(mask.download(), mask_want, 0);
      EXPECT_CLOSE(map.download(), map_want, 1e-5);
      EXPECT_CLOSE(map.download(), rmap, 1e-5);
      EXPECT_CLOSE(gsrc.download(), gsrc_want, 1e-5);
      EXPECT_CLOSE(gdepth.download(), gdepth_want, 1e-5);
      EXPECT_CLOSE(gpose.download(), gpose_want, 1e-5);
      EXPECT_CLOSE(gsrc.download(), rgsrc, 1e-5);
      EXPECT_CLOSE(gdepth.download(), rgdepth, 1e-4);
      EXPECT_CLOSE(gpose.download(), rgpose, 1e-4);
    }
  }
}

TEST_F(WarpPhotometric, ForwardWithoutCoefficientsAndGradientSubsets) {
  Scene sc = scene(300);
  Dev d = upload(dev, sc);
  Tensor map_a = make_tensor(dev, {B, 1, H, W}, "map_a"), map_b = make_tensor(dev, {B, 1, H, W}, "map_b");
  Tensor mask = make_tensor(dev, {B, 1, H, W}, "mask"), coef = make_tensor(dev, {3, int64_t(kImg)}, "coef");
  Tensor gdepth_all = make_tensor(dev, {B, 1, H, W}, "gdepth_all", filled(kPix, 0)),
         gdepth_only = make_tensor(dev, {B, 1, H, W}, "gdepth_only", filled(kPix, 0));
  Tensor gpose_all = make_tensor(dev, {B, S, 4, 4}, "gpose_all", filled(B * S * 16, 0)),
         gpose_only = make_tensor(dev, {B, S, 4, 4}, "gpose_only", filled(B * S * 16, 0));
  Tensor gsrc = make_tensor(dev, {B, C, H, W}, "gsrc", filled(kImg, 0));
  Recorder rec(dev);
  ops::warp_photometric_forward(rec, d.src[0], d.depth, d.pose, 0, d.K, d.target, map_a, mask, Tensor{});
  ops::warp_photometric_forward(rec, d.src[0], d.depth, d.pose, 0, d.K, d.target, map_b, mask, coef);
  ops::warp_photometric_backward(rec, d.src[0], d.depth, d.pose, 0, d.K, d.target, d.gmap, coef, gsrc, gdepth_all,
                                 gpose_all);
  ops::warp_photometric_backward(rec, d.src[0], d.depth, d.pose, 0, d.K, d.target, d.gmap, coef, {}, gdepth_only, {});
  ops::warp_photometric_backward(rec, d.src[0], d.depth, d.pose, 0, d.K, d.target, d.gmap, coef, {}, {}, gpose_only);
  rec.run();
  EXPECT_CLOSE(map_a.download(), to_double(map_b.download()), 1e-6);  // the coefficient writes may change contraction
  EXPECT_EQ(gdepth_all.download(), gdepth_only.download());
  // Pose gradients are summed with float atomics, whose order differs between the two runs.
  EXPECT_CLOSE(gpose_all.download(), to_double(gpose_only.download()), 1e-5);
  double norm = 0;
  for (float v : gdepth_all.download()) norm += std::abs(v);
  EXPECT_GT(norm, 1e-3);  // the scene gives gradients (the equalities above are not vacuous)
}

TEST_F(WarpPhotometric, LossMatchesTheUnfusedLoss) {
  struct Case {
    ops::SourceReduce reduce;
    bool automask, valid;
  };
  for (Case cs : {Case{ops::SourceReduce::Min, true, false}, Case{ops::SourceReduce::Sum, false, true},
                  Case{ops::SourceReduce::Sum, true, true}}) {
    SCOPED_TRACE(std::string(cs.reduce == ops::SourceReduce::Min ? "min" : "sum") + (cs.automask ? " automask" : "") +
                 (cs.valid ? " valid" : ""));
    Scene sc = scene(400);
    Dev d = upload(dev, sc);
    ops::PhotometricLossOptions po;
    po.reduce = cs.reduce;
    po.automask = cs.automask;
    po.use_valid_mask = cs.valid;
    po.identity_noise = 1e-5f;
    po.weight = 0.25f;
    std::vector<Tensor> sources(d.src, d.src + S);
    // Unfused.
    Tensor loss_u = make_tensor(dev, {1}, "loss_u"), gdepth_u = make_tensor(dev, {B, 1, H, W}, "gdepth_u");
    Tensor gpose_u = make_tensor(dev, {B, S, 4, 4}, "gpose_u");
    std::vector<Tensor> warped, masks, gwarped;
    for (int j = 0; j < S; ++j) {
      warped.push_back(make_tensor(dev, {B, C, H, W}, "warped"));
      masks.push_back(make_tensor(dev, {B, 1, H, W}, "mask"));
      gwarped.push_back(make_tensor(dev, {B, C, H, W}, "gwarped"));
    }
    ops::PhotometricLossState pst;
    {
      Recorder rec(dev);
      for (int j = 0; j < S; ++j) ops::warp_forward(rec, d.src[j], d.depth, d.pose, j, d.K, warped[j], masks[j]);
      ops::photometric_loss_forward(rec, d.target, warped, masks, sources, po, loss_u, pst);
      rec.fill_zero(gdepth_u);
      rec.fill_zero(gpose_u);
      for (auto& g : gwarped) rec.fill_zero(g);
      ops::photometric_loss_backward(rec, d.target, warped, po, pst, gwarped);
      for (int j = 0; j < S; ++j)
        ops::warp_backward(rec, d.src[j], d.depth, d.pose, j, d.K, gwarped[j], {}, gdepth_u, gpose_u);
      rec.run();
    }
    // Fused, twice through one state (the second reuses its tensors).
    Tensor loss = make_tensor(dev, {1}, "loss", std::vector<float>{7.0f}), gdepth = make_tensor(dev, {B, 1, H, W}, "gdepth");
    Tensor gpose = make_tensor(dev, {B, S, 4, 4}, "gpose");
    ops::WarpPhotometricLossState st;
    for (int rep = 0; rep < 2; ++rep) {
      Recorder rec(dev);
      ops::warp_photometric_loss_forward(rec, d.target, sources, d.depth, d.pose, d.K, {}, po, loss, st);
      rec.fill_zero(gdepth);
      rec.fill_zero(gpose);
      ops::warp_photometric_loss_backward(rec, d.target, sources, d.depth, d.pose, d.K, {}, po, st, {}, gdepth, gpose);
      rec.run();
    }
    EXPECT_CLOSE(loss.download(), to_double(loss_u.download()), 1e-5);
    EXPECT_CLOSE(gdepth.download(), to_double(gdepth_u.download()), 1e-5);
    EXPECT_CLOSE(gpose.download(), to_double(gpose_u.download()), 1e-5);
    EXPECT_GT(std::abs(loss_u.download()[0]), 1e-3);
  }
}

TEST_F(WarpPhotometric, RejectsWrongShapes) {
  Scene sc = scene(500);
  Dev d = upload(dev, sc);
  Tensor map = make_tensor(dev, {B, 1, H, W}, "map"), mask = make_tensor(dev, {B, 1, H, W}, "mask");
  Tensor bad_map = make_tensor(dev, {B, 1, H, W + 1}, "bad_map"), bad_coef = make_tensor(dev, {3, 5}, "bad_coef");
  Tensor five = make_tensor(dev, {B, 5, H, W}, "five_channels");
  Recorder rec(dev);
  EXPECT_THROW(ops::warp_photometric_forward(rec, d.src[0], d.depth, d.pose, 0, d.K, d.target, bad_map, mask, {}),
               Error);
  EXPECT_THROW(ops::warp_photometric_forward(rec, d.src[0], d.depth, d.pose, 0, d.K, d.target, map, mask, bad_coef),
               Error);
  EXPECT_THROW(ops::warp_photometric_forward(rec, d.src[0], d.depth, d.pose, 2, d.K, d.target, map, mask, {}), Error);
  EXPECT_THROW(ops::warp_photometric_forward(rec, five, d.depth, d.pose, 0, d.K, five, map, mask, {}), Error);
  EXPECT_THROW(ops::warp_photometric_backward(rec, d.src[0], d.depth, d.pose, 0, d.K, d.target, d.gmap, bad_coef, {},
                                              map, {}),
               Error);
}
