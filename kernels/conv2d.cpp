#include "kernels/conv2d.h"

#include <algorithm>

namespace vkdba::ops {

namespace {

struct Geometry {
  int N, C, H, W, K, KH, KW, OH, OW, S, pad;
  bool reflect;
};

Geometry geometry(const Shape& x, const Shape& w, const Conv2dParams& p) {
  if (x.size() != 4) fail("conv2d: input must be [N,C,H,W], got ", shape_text(x));
  if (w.size() != 4) fail("conv2d: weight must be [K,C,KH,KW], got ", shape_text(w));
  if (x[1] != w[1]) fail("conv2d: input ", shape_text(x), " has ", x[1], " channels but weight ", shape_text(w), " expects ", w[1]);
  Geometry g{};
  g.N = int(x[0]), g.C = int(x[1]), g.H = int(x[2]), g.W = int(x[3]);
  g.K = int(w[0]), g.KH = int(w[2]), g.KW = int(w[3]);
  g.S = p.stride;
  g.pad = p.pad < 0 ? g.KH / 2 : p.pad;
  g.reflect = p.reflect;
  if (g.KH < 1 || g.KH > 7 || g.KW < 1 || g.KW > 7) fail("conv2d: kernel ", g.KH, "x", g.KW, " is outside 1..7");
  if (g.S < 1 || g.S > 4) fail("conv2d: stride ", g.S, " is outside 1..4");
  if (g.reflect && (g.pad >= g.H || g.pad >= g.W))
    fail("conv2d: reflection padding ", g.pad, " needs a larger image than ", shape_text(x));
  g.OH = (g.H + 2 * g.pad - g.KH) / g.S + 1;
  g.OW = (g.W + 2 * g.pad - g.KW) / g.S + 1;
  if (g.OH < 1 || g.OW < 1) fail("conv2d: input ", shape_text(x), " is smaller than the kernel ", shape_text(w));
  return g;
}

void expect_shape(const char* what, const Tensor& t, const Shape& s) {
  if (t.shape != s) fail("conv2d: ", what, " tensor ", t.describe(), " should be ", shape_text(s));
}

// Register-tile sizes per device. The same register-tiled texel-fetch kernels run everywhere;
// the workgroup is wider on GPUs, where many more invocations are needed in flight. `rows` is
// the GEMM's M (output channels forward, input channels for the input gradient): the tile's M
// side shrinks to it (the 1-channel disparity heads), and on lavapipe it is 16 deep, which
// measured 1.25x faster than 8 (more FMAs per pixel load). The workgroup shrinks (down to 8,
// one lavapipe subgroup) when there are few pixels, so the deep, small layers do not spend
// most lanes on padding.
uint32_t pow2_at_least(uint64_t n, uint32_t cap) {
  uint32_t p = 1;
  while (p < n && p < cap) p *= 2;
  return p;
}
struct Tiles { uint32_t wg, tm, tn; };
Tiles tiles(const Device& dev, uint64_t pixels, uint64_t rows) {
  Tiles t = dev.info().is_cpu ? Tiles{64, 16, 8} : Tiles{128, 8, 4};
  t.tm = pow2_at_least(rows, t.tm);
  const uint64_t need = (pixels + t.tn - 1) / t.tn;
  while (t.wg > 8 && t.wg / 2 >= need) t.wg /= 2;
  return t;
}

std::string label(const Geometry& g) {
  std::string s = std::to_string(g.N) + "x" + std::to_string(g.C) + "x" + std::to_string(g.H) + "x" +
                  std::to_string(g.W) + "->" + std::to_string(g.K) + " k" + std::to_string(g.KH) + "s" +
                  std::to_string(g.S);
  if (g.reflect) s += "r";
  return s;
}

Tensor temp(Recorder& rec, Arena* arena, const Shape& s, const std::string& name) {
  return arena ? arena->alloc(s, name) : make_tensor(rec.device(), s, name);
}

}  // namespace

Shape conv2d_output_shape(const Shape& x, const Shape& w, const Conv2dParams& p) {
  Geometry g = geometry(x, w, p);
  return {g.N, g.K, g.OH, g.OW};
}

void conv2d_forward(Recorder& rec, const Tensor& x, const Tensor& w, const Tensor& bias, const Tensor& y,
                    const Conv2dParams& p) {
  Geometry g = geometry(x.shape, w.shape, p);
  expect_shape("output", y, {g.N, g.K, g.OH, g.OW});
  if (bias.defined()) expect_shape("bias", bias, {g.K});
  struct { int N, C, H, W, K, OH, OW; } pc{g.N, g.C, g.H, g.W, g.K, g.OH, g.OW};
  const uint64_t P = uint64_t(g.N) * g.OH * g.OW;
  Tiles t = tiles(rec.device(), P, g.K);
  Groups grid{ceil_div(P, t.wg * t.tn), ceil_div(g.K, t.tm), 1};
  double flops = 2.0 * P * g.K * g.C * g.KH * g.KW;
  rec.dispatch("conv2d_fwd", {texel(x), texel(w), texel(bias.defined() ? bias : w), out(y)}, pc, grid,
               {t.wg, t.tm, t.tn, uint32_t(g.KH), uint32_t(g.KW), uint32_t(g.S), uint32_t(g.pad), g.reflect ? 1u : 0u,
                bias.defined() ? 1u : 0u},
               {flops, 4.0 * (x.numel() + w.numel() + y.numel()), label(g)});
}

void conv2d_backward(Recorder& rec, const Tensor& x, const Tensor& w, const Tensor& dy, const Tensor& dx,
                     const Tensor& dw, const Tensor& db, const Conv2dParams& p, Arena* arena) {
  Geometry g = geometry(x.shape, w.shape, p);
  expect_shape("output gradient", dy, {g.N, g.K, g.OH, g.OW});
  const uint64_t P = uint64_t(g.N) * g.OH * g.OW;
  const double flops = 2.0 * P * g.K * g.C * g.KH * g.KW;
  const uint32_t refl = g.reflect ? 1u : 0u;

  if (dx.defined()) {
    expect_shape("input gradient", dx, x.shape);
    struct { int N, C, H, W, K, OH, OW; } pc{g.N, g.C, g.H, g.W, g.K, g.OH, g.OW};
    const int GH = g.reflect ? g.H + 2 * g.pad : g.H, GW = g.reflect ? g.W + 2 * g.pad : g.W;
    // The largest phase has ceil(G/S) rows and columns.
    const uint64_t Pmax = uint64_t(g.N) * ((GH + g.S - 1) / g.S) * ((GW + g.S - 1) / g.S);
    Tiles t = tiles(rec.device(), Pmax, g.C);
    Groups grid{ceil_div(Pmax, t.wg * t.tn), ceil_div(g.C, t.tm), uint32_t(g.S * g.S)};
    std::vector<uint32_t> spec{t.wg, t.tm, t.tn, uint32_t(g.KH), uint32_t(g.KW), uint32_t(g.S), uint32_t(g.pad), refl};
    Cost cost{flops, 4.0 * (dy.numel() + w.numel() + 2 * dx.numel()), label(g)};
    if (!g.reflect) {
      rec.dispatch("conv2d_bwd_input", {texel(dy), texel(w), inout(dx)}, pc, grid, spec, cost);
    } else {
      Tensor gpad = temp(rec, arena, {g.N, g.C, GH, GW}, "conv2d.dx_padded");
      rec.dispatch("conv2d_bwd_input", {texel(dy), texel(w), out(gpad)}, pc, grid, spec, cost);
      struct { int NC, H, W, pad; } pf{g.N * g.C, g.H, g.W, g.pad};
      rec.dispatch("conv2d_bwd_fold", {texel(gpad), inout(dx)}, pf, groups_1d(rec.device(), dx.numel(), 256), {},
                   {0, 4.0 * (gpad.numel() + 2 * dx.numel()), label(g)});
    }
  }

  if (dw.defined()) {
    expect_shape("weight gradient", dw, w.shape);
    // Narrower input-channel tiles when there are few input channels (the RGB stem).
    const uint32_t tn = g.C <= 4 ? 4 : 8, tm = pow2_at_least(g.K, 8), wg = 64;
    const uint64_t threads = uint64_t((g.K + tm - 1) / tm) * g.KH * g.KW * ((g.C + tn - 1) / tn);
    const uint64_t target = rec.device().info().is_cpu ? 16384 : 65536;
    uint64_t splits = std::clamp<uint64_t>((target + threads - 1) / threads, 1, std::max<uint64_t>(1, P / 128));
    const uint64_t chunk = (P + splits - 1) / splits;
    splits = (P + chunk - 1) / chunk;
    struct { int N, C, H, W, K, OH, OW, chunk; } pc{g.N, g.C, g.H, g.W, g.K, g.OH, g.OW, int(chunk)};
    Groups grid{ceil_div(threads, wg), uint32_t(splits), 1};
    std::vector<uint32_t> spec{wg, tm, tn, uint32_t(g.KH), uint32_t(g.KW), uint32_t(g.S), uint32_t(g.pad), refl,
                               splits == 1 ? 1u : 0u};
    Cost cost{flops, 4.0 * (dy.numel() + x.numel() + splits * w.numel()), label(g)};
    if (splits == 1) {
      rec.dispatch("conv2d_bwd_weight", {texel(x), texel(dy), inout(dw)}, pc, grid, spec, cost);
    } else {
      Tensor part = temp(rec, arena, {int64_t(splits), w.numel()}, "conv2d.dw_partials");
      rec.dispatch("conv2d_bwd_weight", {texel(x), texel(dy), out(part)}, pc, grid, spec, cost);
      struct { uint32_t n, splits; } pr{uint32_t(w.numel()), uint32_t(splits)};
      rec.dispatch("conv2d_bwd_reduce", {texel(part), inout(dw)}, pr, groups_1d(rec.device(), w.numel(), 256), {},
                   {double(part.numel()), 4.0 * (part.numel() + 2 * w.numel()), label(g)});
    }
  }

  if (db.defined()) {
    expect_shape("bias gradient", db, {g.K});
    struct { int N, C, HW; } pb{g.N, g.K, g.OH * g.OW};
    rec.dispatch("conv2d_bwd_bias", {texel(dy), inout(db)}, pb, {uint32_t(g.K), 1, 1}, {},
                 {double(dy.numel()), 4.0 * dy.numel(), label(g)});
  }
}

}  // namespace vkdba::ops
