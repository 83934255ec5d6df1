#include "kernels/warp_photometric.h"

#include <algorithm>

#include "host/runtime/split.h"

namespace vkdba::ops {

namespace {

constexpr uint32_t kFwdGroup = 64, kBwdGroup = 256;

void expect_shape(const char* op, const Tensor& t, const Shape& want, const char* role) {
  if (t.shape != want) fail(op, ": ", role, " tensor ", t.describe(), " should be ", shape_text(want));
}

// The warp's geometry, plus what the photometric map needs: 1-4 channels and a target of the
// source's shape.
WarpGeometry check(const char* op, const Tensor& src, const Tensor& depth, const Tensor& pose, int s, const Tensor& K,
                   const Tensor& target) {
  const WarpGeometry g = warp_geometry(op, src, depth, pose, s, K);
  if (g.C < 1 || g.C > 4) fail(op, ": source image ", src.describe(), " must have 1 to 4 channels");
  expect_shape(op, target, src.shape, "target");
  return g;
}

struct Push {
  uint32_t B, H, W, S, s, nrun;
  float z_min, alpha;
};

// Pixels per forward invocation: on lavapipe longer runs cut the recomputed halo (3 (run+2)/run
// warps per pixel) while leaving many workgroups; on GPUs short runs keep more threads busy.
uint32_t run_length(const Device& dev, const WarpPhotometricParams& p) {
  if (p.run > 0) return uint32_t(p.run);
  return dev.info().is_cpu ? 8u : 2u;
}

int64_t coef_stride(int64_t n) { return (n + 63) / 64 * 64; }

Tensor temp(Recorder& rec, Arena* arena, const Shape& shape, const std::string& name) {
  return arena ? arena->alloc(shape, name) : make_tensor(rec.device(), shape, name);
}

Tensor& ensure(Recorder& rec, Tensor& slot, const Shape& shape, const std::string& name) {
  if (!slot.defined() || slot.shape != shape) slot = make_tensor(rec.device(), shape, name);
  return slot;
}

// Images per part when the bindings of either direction exceed the device's limit (B when
// they fit). Forward and backward split alike, so a part's coefficients are where backward
// looks for them: [3, n*C*H*W] blocks one after another.
int64_t images_per_part(const Device& dev, const WarpGeometry& g, const char* op, const Tensor& src) {
  // (The intrinsics' 36-byte rows are copied per part: see read_slice.)
  const uint64_t img = uint64_t(g.H * g.W) * 4, pose = uint64_t(g.S) * 64;
  const uint64_t groups = ceil_div(g.H * g.W, kBwdGroup);
  return items_per_part(dev, g.B, {g.C * img, img, pose, g.C * img, img, img, 3 * g.C * img, g.C * img},
                        std::string(op) + " " + src.describe(), {groups * 48});
}

Tensor slice(const Tensor& t, int64_t n0, int64_t n) { return t.defined() ? batch_slice(t, n0, n) : t; }

// A part's block of the coefficients.
Tensor coef_part(const Tensor& coef, const WarpGeometry& g, int64_t n0, int64_t n) {
  const int64_t per = g.C * g.H * g.W;
  return coef.defined() ? coef.view(3 * n0 * per, {3, n * per}, coef.name) : coef;
}

}  // namespace

void warp_photometric_forward(Recorder& rec, const Tensor& src, const Tensor& depth, const Tensor& pose, int s,
                              const Tensor& K, const Tensor& target, const Tensor& map, const Tensor& mask,
                              const Tensor& coef, const WarpPhotometricParams& params) {
  const char* op = "warp_photometric_forward";
  WarpGeometry g = check(op, src, depth, pose, s, K, target);
  expect_shape(op, map, depth.shape, "map");
  expect_shape(op, mask, depth.shape, "mask");
  if (coef.defined()) expect_shape(op, coef, {3, g.B * g.C * g.H * g.W}, "coefficient");
  const int64_t step = images_per_part(rec.device(), g, "warp_photometric", src);
  if (step < g.B) {
    for (int64_t n0 = 0; n0 < g.B; n0 += step) {
      const int64_t n = std::min(step, g.B - n0);
      warp_photometric_forward(rec, batch_slice(src, n0, n), batch_slice(depth, n0, n), batch_slice(pose, n0, n), s,
                               read_slice(rec, K, n0, n), batch_slice(target, n0, n), batch_slice(map, n0, n),
                               batch_slice(mask, n0, n), coef_part(coef, g, n0, n), params);
    }
    return;
  }
  const uint32_t run = run_length(rec.device(), params), nrun = ceil_div(g.W, run);
  Push p{uint32_t(g.B), uint32_t(g.H), uint32_t(g.W), uint32_t(g.S), uint32_t(s), nrun, params.warp.z_min, params.alpha};
  const double n = double(g.B * g.H * g.W), halo = 3.0 * (run + 2) / run;  // warps per pixel
  rec.dispatch("warp_photometric",
               {texel(src), texel(depth), in(pose), in(K), texel(target), out(map), out(mask),
                coef.defined() ? out(coef) : in(pose)},
               p, {ceil_div(uint64_t(g.H) * nrun, kFwdGroup), uint32_t(g.B), 1},
               {kFwdGroup, params.warp.padding == Padding::Border ? 0u : 1u, uint32_t(g.C), run,
                coef.defined() ? 1u : 0u},
               {n * (halo * (30 + 10.0 * g.C) + 60.0 * g.C), n * (halo * (4 + 20.0 * g.C) + 8 + (coef.defined() ? 12.0 * g.C : 0)),
                shape_text(src.shape) + " run" + std::to_string(run)});
}

void warp_photometric_backward(Recorder& rec, const Tensor& src, const Tensor& depth, const Tensor& pose, int s,
                               const Tensor& K, const Tensor& target, const Tensor& gmap, const Tensor& coef,
                               const Tensor& gsrc, const Tensor& gdepth, const Tensor& gpose,
                               const WarpPhotometricParams& params, Arena* arena) {
  const char* op = "warp_photometric_backward";
  WarpGeometry g = check(op, src, depth, pose, s, K, target);
  expect_shape(op, gmap, depth.shape, "gmap");
  expect_shape(op, coef, {3, g.B * g.C * g.H * g.W}, "coefficient (from the forward)");
  if (gsrc.defined()) expect_shape(op, gsrc, src.shape, "gsrc");
  if (gdepth.defined()) expect_shape(op, gdepth, depth.shape, "gdepth");
  if (gpose.defined()) expect_shape(op, gpose, pose.shape, "gpose");
  if (!gsrc.defined() && !gdepth.defined() && !gpose.defined()) return;
  const int64_t step = images_per_part(rec.device(), g, "warp_photometric", src);
  if (step < g.B) {
    for (int64_t n0 = 0; n0 < g.B; n0 += step) {
      const int64_t n = std::min(step, g.B - n0);
      warp_photometric_backward(rec, batch_slice(src, n0, n), batch_slice(depth, n0, n), batch_slice(pose, n0, n), s,
                                read_slice(rec, K, n0, n), batch_slice(target, n0, n), batch_slice(gmap, n0, n),
                                coef_part(coef, g, n0, n), slice(gsrc, n0, n), slice(gdepth, n0, n),
                                slice(gpose, n0, n), params, arena);
    }
    return;
  }
  const uint32_t groups = ceil_div(g.H * g.W, kBwdGroup);
  // Unused bindings get the pose tensor, read-only: nothing is written to them.
  Tensor part = gpose.defined() ? temp(rec, arena, {g.B, groups, 12}, "warp_photometric.pose_partials") : pose;
  Push p{uint32_t(g.B), uint32_t(g.H), uint32_t(g.W), uint32_t(g.S), uint32_t(s), 0, params.warp.z_min, params.alpha};
  const double n = double(g.B * g.H * g.W);
  rec.dispatch(rec.device().info().atomic_variant("warp_photometric_bwd"),
               {texel(src), texel(depth), in(pose), in(K), texel(target), texel(gmap), texel(coef),
                gdepth.defined() ? inout(gdepth) : in(pose), gsrc.defined() ? inout(gsrc) : in(pose),
                gpose.defined() ? out(part) : in(pose)},
               p, {groups, uint32_t(g.B), 1},
               {kBwdGroup, params.warp.padding == Padding::Border ? 0u : 1u, uint32_t(g.C), 1u, 0u,
                gsrc.defined() ? 1u : 0u, gdepth.defined() ? 1u : 0u, gpose.defined() ? 1u : 0u},
               {n * (80 + 90.0 * g.C), n * (16 + 144.0 * g.C), shape_text(src.shape)});
  if (gpose.defined()) {
    struct { uint32_t B, groups, S, s; } rp{uint32_t(g.B), groups, uint32_t(g.S), uint32_t(s)};
    rec.dispatch("warp_pose_reduce", {in(part), inout(gpose)}, rp, {ceil_div(g.B * 12, 64), 1, 1}, {},
                 {double(g.B) * 12 * groups, 48.0 * g.B * groups, std::to_string(g.B) + "x" + std::to_string(groups)});
  }
}

void warp_photometric_loss_forward(Recorder& rec, const Tensor& target, const std::vector<Tensor>& sources,
                                   const Tensor& depth, const Tensor& pose, const Tensor& K,
                                   const WarpPhotometricParams& params, const PhotometricLossOptions& opts,
                                   const Tensor& out, WarpPhotometricLossState& st) {
  const char* op = "warp_photometric_loss_forward";
  const int64_t S = int64_t(sources.size());
  if (S < 1 || S > 4) fail(op, ": needs 1 to 4 source views, got ", S);
  if (target.rank() != 4) fail(op, ": target ", target.describe(), " must be [B,C,H,W]");
  const int64_t B = target.dim(0), C = target.dim(1), H = target.dim(2), W = target.dim(3), n = B * H * W;
  const int64_t stride = photometric_plane_stride(n), cstride = coef_stride(3 * C * n);
  const Tensor& maps = photometric_reproj_maps(rec, st.loss, S, n);
  ensure(rec, st.masks, {S, stride}, "warp_photometric.masks");
  ensure(rec, st.coef, {S, cstride}, "warp_photometric.coef");
  std::vector<Tensor> masks;
  for (int64_t j = 0; j < S; ++j) {
    masks.push_back(st.masks.view(j * stride, {B, 1, H, W}));
    warp_photometric_forward(rec, sources[j], depth, pose, int(j), K, target, maps.view(j * stride, {B, 1, H, W}),
                             masks[j], st.coef.view(j * cstride, {3, C * n}), {params.warp, opts.alpha, params.run});
  }
  photometric_loss_from_maps(rec, target, S, masks, sources, opts, out, st.loss);
}

void warp_photometric_loss_backward(Recorder& rec, const Tensor& target, const std::vector<Tensor>& sources,
                                    const Tensor& depth, const Tensor& pose, const Tensor& K,
                                    const WarpPhotometricParams& params, const PhotometricLossOptions& opts,
                                    const WarpPhotometricLossState& st, const std::vector<Tensor>& gsrc,
                                    const Tensor& gdepth, const Tensor& gpose, Arena* arena) {
  const char* op = "warp_photometric_loss_backward";
  const int64_t S = int64_t(sources.size());
  if (!gsrc.empty() && int64_t(gsrc.size()) != S) fail(op, ": ", S, " sources but ", gsrc.size(), " source gradients");
  const int64_t B = target.dim(0), C = target.dim(1), H = target.dim(2), W = target.dim(3), n = B * H * W;
  const int64_t stride = photometric_plane_stride(n), cstride = coef_stride(3 * C * n);
  if (!st.coef.defined() || st.coef.shape != Shape{S, cstride})
    fail(op, ": state does not come from a forward with ", S, " sources of ", shape_text(target.shape));
  Tensor gmap = temp(rec, arena, {S, stride}, "warp_photometric.gmap");
  photometric_loss_map_gradients(rec, target, S, opts, st.loss, gmap);
  for (int64_t j = 0; j < S; ++j)
    warp_photometric_backward(rec, sources[j], depth, pose, int(j), K, target, gmap.view(j * stride, {B, 1, H, W}),
                              st.coef.view(j * cstride, {3, C * n}), gsrc.empty() ? Tensor{} : gsrc[j], gdepth, gpose,
                              {params.warp, opts.alpha, params.run}, arena);
}

}  // namespace vkdba::ops
