// The per-pixel L1+SSIM map and the loss over source views (sum / minimum, validity mask,
// auto-masking with noise): device against the double reference, the reference's backward
// against central differences, the device backward against the reference's.
#include "kernels/photometric.h"
#include "kernels/photometric_ref.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::testing;

class Photometric : public VkTest {};

namespace {

constexpr int B = 2, C = 3, H = 13, W = 11, S = 2;
constexpr size_t kImg = size_t(B) * C * H * W, kPix = size_t(B) * H * W;

double dot(const std::vector<double>& a, const std::vector<double>& b) {
  double s = 0;
  for (size_t i = 0; i < a.size(); ++i) s += a[i] * b[i];
  return s;
}

}  // namespace

TEST_F(Photometric, Map) {
  ref::ImageDims d{B, C, H, W};
  auto pv = random_floats(kImg, 1, 0, 1), tv = random_floats(kImg, 2, 0, 1), gv = random_floats(kPix, 3);
  auto pred = to_double(pv), target = to_double(tv), g = to_double(gv);
  for (double alpha : {0.85, 0.0, 1.0}) {
    auto map = ref::photometric_map(d, pred, target, alpha);
    std::vector<double> gp(kImg, 0);
    ref::photometric_map_backward(d, pred, target, g, alpha, gp);
    expect_gradient([&](const std::vector<double>& x) { return dot(ref::photometric_map(d, x, target, alpha), g); },
                    pred, gp, 1e-6, 1e-6, "alpha " + std::to_string(alpha));
    Tensor pt = make_tensor(dev, {B, C, H, W}, "pred", pv), tt = make_tensor(dev, {B, C, H, W}, "target", tv);
    Tensor mt = make_tensor(dev, {B, 1, H, W}, "map"), gt = make_tensor(dev, {B, 1, H, W}, "gmap", gv);
    std::vector<float> half(kImg, 0.5f);
    Tensor gpt = make_tensor(dev, {B, C, H, W}, "gpred", half);
    Recorder rec(dev);
    ops::photometric_map_forward(rec, pt, tt, mt, float(alpha));
    ops::photometric_map_backward(rec, pt, tt, gt, gpt, float(alpha));
    rec.run();
    EXPECT_CLOSE(mt.download(), map, 1e-5);
    for (double& v : gp) v += 0.5;
    EXPECT_CLOSE(gpt.download(), gp, 1e-5);
  }
}

TEST_F(Photometric, MapOfIdenticalImagesIsZero) {
  auto v = random_floats(kImg, 4, 0, 1);
  Tensor a = make_tensor(dev, {B, C, H, W}, "a", v), m = make_tensor(dev, {B, 1, H, W}, "map");
  Recorder rec(dev);
  ops::photometric_map_forward(rec, a, a, m);
  rec.run();
  for (float x : m.download()) EXPECT_NEAR(x, 0.0f, 1e-5f);
}

TEST_F(Photometric, LossOverSources) {
  ref::ImageDims d{B, C, H, W};
  auto tv = random_floats(kImg, 10, 0, 1);
  std::vector<std::vector<float>> wv, sv, mv;
  for (int s = 0; s < S; ++s) {
    wv.push_back(random_floats(kImg, 20 + s, 0, 1));
    // Sources that resemble the target in places so auto-masking selects both ways.
    auto src = random_floats(kImg, 30 + s, 0, 1);
    for (size_t i = 0; i < kImg; ++i)
      if ((i / 29) % 2 == size_t(s)) src[i] = 0.9f * tv[i] + 0.05f;
    sv.push_back(src);
    auto m = random_floats(kPix, 40 + s, 0, 1);
    for (float& x : m) x = x < 0.8f ? 1.0f : 0.0f;
    mv.push_back(m);
  }
  auto target = to_double(tv);
  Tensor tt = make_tensor(dev, {B, C, H, W}, "target", tv);
  std::vector<Tensor> warped, sources, masks;
  for (int s = 0; s < S; ++s) {
    warped.push_back(make_tensor(dev, {B, C, H, W}, "warped" + std::to_string(s), wv[s]));
    sources.push_back(make_tensor(dev, {B, C, H, W}, "source" + std::to_string(s), sv[s]));
    masks.push_back(make_tensor(dev, {B, 1, H, W}, "mask" + std::to_string(s), mv[s]));
  }
  for (int cfg = 0; cfg < 8; ++cfg) {
    ops::PhotometricLossOptions o;
    o.reduce = (cfg & 1) ? ops::SourceReduce::Min : ops::SourceReduce::Sum;
    o.use_valid_mask = (cfg & 2) != 0;
    o.automask = (cfg & 4) != 0;
    o.identity_noise = 1e-3f;
    o.noise_seed = 7;
    o.weight = 0.75f;
    o.accumulate = cfg == 3;
    ref::LossOptions ro{!(cfg & 1), o.use_valid_mask, o.automask, o.identity_noise, o.weight, o.noise_seed};
    std::string tag = "config " + std::to_string(cfg);

    // Reference: maps, loss, and the chain back to the warped images.
    auto loss_of = [&](const std::vector<std::vector<double>>& w, std::vector<std::vector<double>>* gm) {
      std::vector<std::vector<double>> rp, id, mk;
      for (int s = 0; s < S; ++s) {
        rp.push_back(ref::photometric_map(d, w[s], target, o.alpha));
        id.push_back(ref::photometric_map(d, to_double(sv[s]), target, o.alpha));
        mk.push_back(to_double(mv[s]));
      }
      return ref::photometric_loss(rp, id, mk, ro, gm);
    };
    std::vector<std::vector<double>> w;
    for (int s = 0; s < S; ++s) w.push_back(to_double(wv[s]));
    std::vector<std::vector<double>> gm(S, std::vector<double>(kPix, 0)), gw(S, std::vector<double>(kImg, 0));
    double L = loss_of(w, &gm);
    for (int s = 0; s < S; ++s) ref::photometric_map_backward(d, w[s], target, gm[s], o.alpha, gw[s]);
    if (cfg == 5 || cfg == 2) {  // finite differences through selection and masks, on one view
      expect_gradient(
          [&](const std::vector<double>& x) {
            auto w2 = w;
            w2[1] = x;
            return loss_of(w2, nullptr);
          },
          w[1], gw[1], 1e-5, 1e-6, tag);
    }

    Tensor outv = make_tensor(dev, {4}, "loss", std::vector<float>{1, 0, 0, 0});
    std::vector<Tensor> gwt;
    for (int s = 0; s < S; ++s) gwt.push_back(make_tensor(dev, {B, C, H, W}, "gwarped" + std::to_string(s)));
    ops::PhotometricLossState st;
    Recorder rec(dev);
    ops::photometric_loss_forward(rec, tt, warped, masks, sources, o, outv, st);
    ops::photometric_loss_backward(rec, tt, warped, o, st, gwt);
    rec.run();
    float got = outv.download()[0];
    double want = L + (o.accumulate ? 1.0 : 0.0);
    EXPECT_NEAR(got, want, 1e-5 * (1 + std::abs(want))) << tag;
    for (int s = 0; s < S; ++s) EXPECT_CLOSE(gwt[s].download(), gw[s], 1e-4) << tag << " view " << s;
    if (o.use_valid_mask) {
      // Masks are read in place (views of another buffer here): same answer.
      const int64_t step = 296;
      std::vector<float> packed(step * S, 0);
      for (int s = 0; s < S; ++s) std::copy(mv[s].begin(), mv[s].end(), packed.begin() + s * step);
      Tensor pk = make_tensor(dev, {S, step}, "packed_masks", packed);
      std::vector<Tensor> views;
      for (int s = 0; s < S; ++s) views.push_back(pk.view(s * step, {B, 1, H, W}));
      ops::PhotometricLossState st2;
      Recorder rec2(dev);
      ops::photometric_loss_forward(rec2, tt, warped, views, sources, o, outv, st2);
      rec2.run();
      ASSERT_EQ(st2.masks.size(), size_t(S));
      for (int s = 0; s < S; ++s) EXPECT_EQ(st2.masks[s].buf, pk.buf);
      EXPECT_NEAR(outv.download()[0], want + (o.accumulate ? L : 0.0), 1e-5 * (1 + std::abs(want))) << tag;
    }
  }
}

TEST_F(Photometric, RejectsMismatchedViews) {
  Tensor t = make_tensor(dev, {B, C, H, W}, "target"), w = make_tensor(dev, {B, C, H, W + 1}, "warped");
  Tensor outv = make_tensor(dev, {1}, "loss");
  ops::PhotometricLossState st;
  ops::PhotometricLossOptions o;
  o.use_valid_mask = false;
  Recorder rec(dev);
  EXPECT_THROW(ops::photometric_loss_forward(rec, t, {w}, {}, {}, o, outv, st), Error);
  o.use_valid_mask = true;
  EXPECT_THROW(ops::photometric_loss_forward(rec, t, {t}, {}, {}, o, outv, st), Error);
}
