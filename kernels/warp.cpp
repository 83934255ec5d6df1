#include "kernels/warp.h"

#include "host/runtime/split.h"

namespace vkdba::ops {

namespace {

constexpr uint32_t kWarpGroup = 256;

void expect_shape(const char* op, const Tensor& t, const Shape& want, const char* role) {
  if (t.shape != want) fail(op, ": ", role, " tensor ", t.describe(), " should be ", shape_text(want));
}

}  // namespace

WarpGeometry warp_geometry(const char* op, const Tensor& src, const Tensor& depth, const Tensor& pose, int s,
                           const Tensor& K) {
  if (src.rank() != 4) fail(op, ": source image ", src.describe(), " must be [B,C,H,W]");
  WarpGeometry g{src.dim(0), src.dim(1), src.dim(2), src.dim(3), 1};
  if (g.H < 2 || g.W < 2) fail(op, ": image ", src.describe(), " must be at least 2x2 for bilinear sampling");
  expect_shape(op, depth, {g.B, 1, g.H, g.W}, "depth");
  if (pose.rank() == 4 && pose.dim(0) == g.B && pose.dim(2) == 4 && pose.dim(3) == 4) g.S = pose.dim(1);
  else if (pose.shape != Shape{g.B, 4, 4}) fail(op, ": pose tensor ", pose.describe(), " should be [", g.B, ",S,4,4] or [", g.B, ",4,4]");
  if (s < 0 || s >= g.S) fail(op, ": source index ", s, " outside pose tensor ", pose.describe());
  expect_shape(op, K, {g.B, 3, 3}, "intrinsics");
  return g;
}

namespace {

struct WarpPush {
  uint32_t B, C, H, W, S, s;
  float z_min;
};

Tensor temp(Recorder& rec, Arena* arena, const Shape& shape, const std::string& name) {
  return arena ? arena->alloc(shape, name) : make_tensor(rec.device(), shape, name);
}

}  // namespace

void warp_forward(Recorder& rec, const Tensor& src, const Tensor& depth, const Tensor& pose, int s, const Tensor& K,
                  const Tensor& warped, const Tensor& mask, const WarpParams& params) {
  const char* op = "warp_forward";
  WarpGeometry g = warp_geometry(op, src, depth, pose, s, K);
  expect_shape(op, warped, src.shape, "warped");
  expect_shape(op, mask, depth.shape, "mask");
  if (split_batch(rec.device(), {&src, &depth, &pose, &warped, &mask}, "warp " + src.describe(),
                  [&](int64_t n0, int64_t n) {
                    warp_forward(rec, batch_slice(src, n0, n), batch_slice(depth, n0, n), batch_slice(pose, n0, n), s,
                                 read_slice(rec, K, n0, n), batch_slice(warped, n0, n), batch_slice(mask, n0, n), params);
                  }))
    return;
  WarpPush p{uint32_t(g.B), uint32_t(g.C), uint32_t(g.H), uint32_t(g.W), uint32_t(g.S), uint32_t(s), params.z_min};
  const double n = double(g.B * g.H * g.W);
  rec.dispatch("warp", {texel(src), texel(depth), in(pose), in(K), out(warped), out(mask)}, p,
               {ceil_div(g.H * g.W, kWarpGroup), uint32_t(g.B), 1},
               {kWarpGroup, params.padding == Padding::Border ? 0u : 1u, 1, 1, 1},
               {n * (40 + 10.0 * g.C), n * (8 + 20.0 * g.C), shape_text(src.shape)});
}

void warp_backward(Recorder& rec, const Tensor& src, const Tensor& depth, const Tensor& pose, int s, const Tensor& K,
                   const Tensor& gwarped, const Tensor& gsrc, const Tensor& gdepth, const Tensor& gpose,
                   const WarpParams& params, Arena* arena) {
  const char* op = "warp_backward";
  WarpGeometry g = warp_geometry(op, src, depth, pose, s, K);
  expect_shape(op, gwarped, src.shape, "gwarped");
  if (gsrc.defined()) expect_shape(op, gsrc, src.shape, "gsrc");
  if (gdepth.defined()) expect_shape(op, gdepth, depth.shape, "gdepth");
  if (gpose.defined()) expect_shape(op, gpose, pose.shape, "gpose");
  if (!gsrc.defined() && !gdepth.defined() && !gpose.defined()) return;
  const uint32_t groups = ceil_div(g.H * g.W, kWarpGroup);
  auto slice = [](const Tensor& t, int64_t n0, int64_t n) { return t.defined() ? batch_slice(t, n0, n) : t; };
  if (split_batch(rec.device(), {&src, &depth, &pose, &gwarped, &gsrc, &gdepth, &gpose}, "warp backward " + src.describe(),
                  [&](int64_t n0, int64_t n) {
                    warp_backward(rec, batch_slice(src, n0, n), batch_slice(depth, n0, n), batch_slice(pose, n0, n), s,
                                  read_slice(rec, K, n0, n), batch_slice(gwarped, n0, n), slice(gsrc, n0, n),
                                  slice(gdepth, n0, n), slice(gpose, n0, n), params, arena);
                  },
                  {gpose.defined() ? uint64_t(groups) * 48 : 0}))
    return;
  // Unused bindings get the pose tensor, read-only: nothing is written to them.
  Tensor part = gpose.defined() ? temp(rec, arena, {g.B, groups, 12}, "warp.pose_partials") : pose;
  WarpPush p{uint32_t(g.B), uint32_t(g.C), uint32_t(g.H), uint32_t(g.W), uint32_t(g.S), uint32_t(s), params.z_min};
  const double n = double(g.B * g.H * g.W);
  rec.dispatch(rec.device().info().atomic_variant("warp_bwd"),
               {texel(src), texel(depth), in(pose), in(K), texel(gwarped), gdepth.defined() ? inout(gdepth) : in(pose),
                gsrc.defined() ? inout(gsrc) : in(pose), gpose.defined() ? out(part) : in(pose)},
               p, {groups, uint32_t(g.B), 1},
               {kWarpGroup, params.padding == Padding::Border ? 0u : 1u, gsrc.defined() ? 1u : 0u,
                gdepth.defined() ? 1u : 0u, gpose.defined() ? 1u : 0u},
               {n * (80 + 30.0 * g.C), n * (12 + 24.0 * g.C), shape_text(src.shape)});
  if (gpose.defined()) {
    struct { uint32_t B, groups, S, s; } rp{uint32_t(g.B), groups, uint32_t(g.S), uint32_t(s)};
    rec.dispatch("warp_pose_reduce", {in(part), inout(gpose)}, rp, {ceil_div(g.B * 12, 64), 1, 1}, {},
                 {double(g.B) * 12 * groups, 48.0 * g.B * groups, std::to_string(g.B) + "x" + std::to_string(groups)});
  }
}

}  // namespace vkdba::ops
