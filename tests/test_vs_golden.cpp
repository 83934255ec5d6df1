// View synthesis and losses against PyTorch golden fixtures (tools/gen_vs_golden.py):
// F.grid_sample warping (align_corners=False) with autograd gradients, Monodepth2's SSIM
// reprojection loss and smoothness, and F.interpolate upsampling.
#include "host/common/safetensors.h"
#include "kernels/photometric.h"
#include "kernels/resample.h"
#include "kernels/smoothness.h"
#include "kernels/warp.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::testing;

class VsGolden : public VkTest {
 protected:
  Tensor load(const TensorFile& f, const std::string& name) {
    const HostTensor& h = f.get(name);
    return make_tensor(dev, h.shape, name, h.data);
  }
  static std::vector<double> want(const TensorFile& f, const std::string& name) { return to_double(f.get(name).data); }
};

TEST_F(VsGolden, WarpMatchesGridSample) {
  TensorFile f = read_safetensors(test_data("vs_warp.safetensors"));
  Tensor src = load(f, "src"), depth = load(f, "depth"), pose = load(f, "pose"), K = load(f, "K"), g = load(f, "grad_out");
  for (std::string pad : {"border", "zeros"}) {
    ops::WarpParams wp;
    wp.padding = pad == "border" ? ops::Padding::Border : ops::Padding::Zeros;
    Tensor w = make_tensor(dev, src.shape, "warped"), m = make_tensor(dev, depth.shape, "mask");
    Tensor gs = make_tensor(dev, src.shape, "gsrc"), gd = make_tensor(dev, depth.shape, "gdepth");
    Tensor gp = make_tensor(dev, pose.shape, "gpose");
    Recorder rec(dev);
    ops::warp_forward(rec, src, depth, pose, 0, K, w, m, wp);
    ops::warp_backward(rec, src, depth, pose, 0, K, g, gs, gd, gp, wp);
    rec.run();
    EXPECT_CLOSE(w.download(), want(f, "warped_" + pad), 1e-5) << pad;
    EXPECT_EQ(m.download(), f.get("mask").data) << pad;
    EXPECT_CLOSE(gs.download(), want(f, "grad_src_" + pad), 1e-5) << pad;
    EXPECT_CLOSE(gd.download(), want(f, "grad_depth_" + pad), 1e-4) << pad;
    EXPECT_CLOSE(gp.download(), want(f, "grad_pose_" + pad), 1e-4) << pad;
  }
}

TEST_F(VsGolden, ReprojectionLossMatchesMonodepth2) {
  TensorFile f = read_safetensors(test_data("vs_ssim.safetensors"));
  Tensor pred = load(f, "pred"), target = load(f, "target"), gm = load(f, "grad_map");
  Tensor map = make_tensor(dev, gm.shape, "map"), gp = make_tensor(dev, pred.shape, "gpred");
  Recorder rec(dev);
  ops::photometric_map_forward(rec, pred, target, map, 0.85f);
  ops::photometric_map_backward(rec, pred, target, gm, gp, 0.85f);
  rec.run();
  EXPECT_CLOSE(map.download(), want(f, "map"), 1e-5);
  EXPECT_CLOSE(gp.download(), want(f, "grad_pred"), 1e-4);
}

TEST_F(VsGolden, SmoothnessMatchesMonodepth2) {
  TensorFile f = read_safetensors(test_data("vs_smooth.safetensors"));
  Tensor disp = load(f, "disp"), img = load(f, "img");
  Tensor L = make_tensor(dev, {1}, "loss"), gd = make_tensor(dev, disp.shape, "gdisp");
  ops::SmoothnessState st;
  Recorder rec(dev);
  ops::smoothness_forward(rec, disp, img, 1.0f, L, false, st);
  ops::smoothness_backward(rec, disp, img, 1.0f, st, gd);
  rec.run();
  EXPECT_CLOSE(L.download(), want(f, "loss"), 1e-5);
  EXPECT_CLOSE(gd.download(), want(f, "grad_disp"), 1e-4);
}

TEST_F(VsGolden, UpsampleMatchesInterpolate) {
  TensorFile f = read_safetensors(test_data("vs_upsample.safetensors"));
  Tensor coarse = load(f, "coarse"), gf = load(f, "grad_fine");
  Tensor fine = make_tensor(dev, gf.shape, "fine"), gc = make_tensor(dev, coarse.shape, "gcoarse");
  Recorder rec(dev);
  ops::resample_forward(rec, ops::Resample::Bilinear, coarse, fine);
  ops::resample_backward(rec, ops::Resample::Bilinear, gf, gc);
  rec.run();
  EXPECT_CLOSE(fine.download(), want(f, "fine"), 1e-6);
  EXPECT_CLOSE(gc.download(), want(f, "grad_coarse"), 1e-5);
}
