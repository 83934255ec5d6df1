#include "kernels/conv2d_tiled.h"

#include <algorithm>

namespace vkdba::ops {

namespace {
int g_force_tiled = -1;  // -1: by the device; 0: never; 1: wherever it fits
}

void conv2d_force_tiled(int on) { g_force_tiled = on; }

namespace detail {

namespace {

// BM x BN output tile, BK reduction steps, TM x TN per invocation ((BM/TM) * (BN/TN) invocations).
struct TiledTiles { uint32_t bm, bn, bk, tm, tn; };

uint32_t invocations(const TiledTiles& t) { return (t.bm / t.tm) * (t.bn / t.tn); }
uint64_t shared_bytes(const TiledTiles& t) { return 4ull * t.bk * ((t.bm + 1) + (t.bn + 1)); }

// 64 x 64 tiles of 4 x 4 per invocation (256 invocations, 8 KiB of shared memory), the common
// shape on desktop GPUs; 128 x 128 of 8 x 8 (16 KiB) where the GEMM has enough such tiles to
// fill a large GPU; narrower M tiles for few rows (the 1-channel disparity heads, 4 x 256; the
// 3-channel stem's input gradient). The reduction step halves until the tiles fit the device's
// shared memory, and the tile narrows until its workgroup fits.
TiledTiles pick_tiles(const DeviceInfo& d, uint64_t M, uint64_t NP) {
  TiledTiles t{64, 64, 16, 4, 4};
  if (g_force_tiled == 2) t = {128, 128, 16, 8, 8};
  else if (M <= 4) t = {4, 256, 16, 1, 4};  // the disparity heads: 4 x 256, 16.4 KiB
  else if (M <= 16) t.bm = 16, t.tm = 1;
  else if (M <= 32) t.bm = 32, t.tm = 2;
  else if (M >= 128 && uint64_t(ceil_div(M, 128)) * ceil_div(NP, 128) >= 256) t = {128, 128, 16, 8, 8};
  while (shared_bytes(t) > d.max_shared_bytes && t.bk > 4) t.bk /= 2;
  while (invocations(t) > d.max_workgroup_invocations && t.bn > 16) t.bn /= 2;
  return t;
}

bool fits(const DeviceInfo& d, const TiledTiles& t) {
  return shared_bytes(t) <= d.max_shared_bytes && invocations(t) <= d.max_workgroup_invocations;
}

// Reduction splits for a grid of `groups` workgroups: enough to give a large GPU about 512
// workgroups, each at least 8 reduction steps long; none on a CPU device (its few threads are
// busy with a handful of workgroups, and the split adds a pass over the partials).
uint32_t pick_splits(const DeviceInfo& d, const TiledTiles& t, uint64_t groups, uint64_t KD, int forced) {
  const uint64_t steps = (KD + t.bk - 1) / t.bk;
  if (forced > 0) return uint32_t(std::clamp<uint64_t>(uint64_t(forced), 1, steps));
  if (d.is_cpu || groups >= 512) return 1;
  const uint64_t most = std::max<uint64_t>(1, std::min<uint64_t>(64, steps / 8));
  return uint32_t(std::clamp<uint64_t>(ceil_div(512, groups), 1, most));
}

struct Geo {
  int N, C, H, W, K, KH, KW, OH, OW, S, pad;
  bool reflect;
};

Geo geo(const Tensor& x, const Tensor& w, const Conv2dParams& p) {
  const Shape y = conv2d_output_shape(x.shape, w.shape, p);
  return {int(x.shape[0]), int(x.shape[1]), int(x.shape[2]), int(x.shape[3]), int(w.shape[0]), int(w.shape[2]),
          int(w.shape[3]), int(y[2]), int(y[3]), p.stride, p.pad < 0 ? int(w.shape[2]) / 2 : p.pad, p.reflect};
}

std::string label(const Geo& g) {
  return std::to_string(g.N) + "x" + std::to_string(g.C) + "x" + std::to_string(g.H) + "x" + std::to_string(g.W) +
         "->" + std::to_string(g.K) + " k" + std::to_string(g.KH) + "s" + std::to_string(g.S) + (g.reflect ? "r" : "");
}

Tensor temp(Recorder& rec, Arena* arena, const Shape& s, const std::string& name) {
  return arena ? arena->alloc(s, name) : make_tensor(rec.device(), s, name);
}

struct Gemm {
  uint32_t mode;  // 0 forward, 1 input gradient, 2 weight gradient
  int M, NP, KD, GH, GW;
};

// One conv2d_tiled dispatch: out = A * B (+ bias) (accumulate: +=), or with `splits` > 1
// partial sums [splits, M * NP] into `out`.
void tiled_gemm(Recorder& rec, const Geo& g, const Gemm& q, const TiledTiles& t, uint32_t splits, const Tensor& a,
                const Tensor& b, const Tensor* bias, const Tensor& dst, bool accum, const std::string& lbl) {
  static const char* names[] = {"conv2d_tiled", "conv2d_tiled_dgrad", "conv2d_tiled_wgrad"};
  const int steps = int(ceil_div(q.KD, t.bk));
  const int chunk = int(ceil_div(steps, splits)) * int(t.bk);
  struct { int N, C, H, W, K, OH, OW, pad, GH, GW, M, NP, KD, KCHUNK; } pc{
      g.N, g.C, g.H, g.W, g.K, g.OH, g.OW, g.pad, q.GH, q.GW, q.M, q.NP, q.KD, chunk};
  const Groups grid{ceil_div(q.NP, t.bn), ceil_div(q.M, t.bm), uint32_t(ceil_div(q.KD, chunk))};
  const double flops = 2.0 * q.M * double(q.NP) * q.KD;
  rec.dispatch(names[q.mode], {in(a), in(b), in(bias ? *bias : a), accum ? inout(dst) : out(dst)}, pc, grid,
               {invocations(t), t.bm, t.bn, t.bk, t.tm, t.tn, uint32_t(g.KH), uint32_t(g.KW), uint32_t(g.S),
                g.reflect ? 1u : 0u, bias ? 1u : 0u, accum ? 1u : 0u},
               {flops, 4.0 * (a.numel() + b.numel() + (accum ? 2.0 : 1.0) * q.M * double(q.NP) * splits), lbl});
}

// out (=, or += with accum) A * B (+ bias), through partial sums when the reduction splits.
void tiled_gemm_split(Recorder& rec, Arena* arena, const Geo& g, const Gemm& q, const Tensor& a, const Tensor& b,
                      const Tensor* bias, const Tensor& dst, bool accum, int forced, const std::string& lbl) {
  const DeviceInfo& d = rec.device().info();
  const TiledTiles t = pick_tiles(d, q.M, q.NP);
  const uint64_t groups = uint64_t(ceil_div(q.NP, t.bn)) * ceil_div(q.M, t.bm);
  uint32_t splits = pick_splits(d, t, groups, q.KD, forced);
  if (splits > 1) {
    const int steps = int(ceil_div(q.KD, t.bk));
    splits = ceil_div(steps, ceil_div(steps, splits));  // no empty split
  }
  if (splits <= 1) {
    tiled_gemm(rec, g, q, t, 1, a, b, bias, dst, accum, lbl);
    return;
  }
  const uint64_t n = uint64_t(q.M) * q.NP;
  Tensor part = temp(rec, arena, {int64_t(splits), int64_t(n)}, "conv2d.tiled_partials");
  tiled_gemm(rec, g, q, t, splits, a, b, nullptr, part, false, lbl);
  // Modes 1 and 2 have no bias: plane and M only place mode 0's.
  struct { uint32_t n, splits, plane, M; } pr{uint32_t(n), splits, uint32_t(g.OH * g.OW), uint32_t(q.M)};
  rec.dispatch("conv2d_splitk_reduce", {texel(part), texel(bias ? *bias : part), accum ? inout(dst) : out(dst)}, pr,
               groups_1d(rec.device(), n, 256), {accum ? 1u : 0u, bias ? 1u : 0u},
               {double(part.numel()), 4.0 * (part.numel() + 2.0 * n), lbl});
}

}  // namespace

bool conv2d_tiled_chosen(const Device& dev) {
  const DeviceInfo& d = dev.info();
  const bool want = g_force_tiled >= 0 ? g_force_tiled == 1 : d.gpu_kernels();
  return want && fits(d, pick_tiles(d, 1, 1)) && fits(d, pick_tiles(d, 64, 64));
}

void conv2d_tiled_forward(Recorder& rec, const Tensor& x, const Tensor& w, const Tensor& bias, const Tensor& y,
                          const Conv2dParams& p, int forced_splits) {
  const Geo g = geo(x, w, p);
  const Gemm q{0, g.K, g.N * g.OH * g.OW, g.C * g.KH * g.KW, 0, 0};
  tiled_gemm_split(rec, nullptr, g, q, w, x, bias.defined() ? &bias : nullptr, y, false, forced_splits, label(g));
}

void conv2d_tiled_backward(Recorder& rec, const Tensor& x, const Tensor& w, const Tensor& dy, const Tensor& dx,
                           const Tensor& dw, const Tensor& db, const Conv2dParams& p, Arena* arena, int forced_splits) {
  const Geo g = geo(x, w, p);
  const std::string lbl = label(g);
  if (dw.defined() && dw.shape != w.shape)
    fail("conv2d: weight gradient tensor ", dw.describe(), " should be ", shape_text(w.shape));
  if (db.defined() && db.shape != Shape{g.K})
    fail("conv2d: bias gradient tensor ", db.describe(), " should be [", g.K, "]");
  if (dx.defined()) {
    // Reflection: the gradient of the padded grid, then folded onto the pixels it mirrors to.
    const int GH = g.reflect ? g.H + 2 * g.pad : g.H, GW = g.reflect ? g.W + 2 * g.pad : g.W;
    const Gemm q{1, g.C, g.N * GH * GW, g.K * g.KH * g.KW, GH, GW};
    if (!g.reflect) {
      tiled_gemm_split(rec, arena, g, q, w, dy, nullptr, dx, true, forced_splits, lbl);
    } else {
      Tensor gpad = temp(rec, arena, {g.N, g.C, GH, GW}, "conv2d.dx_padded");
      tiled_gemm_split(rec, arena, g, q, w, dy, nullptr, gpad, false, forced_splits, lbl);
      struct { int NC, H, W, pad, BY, BX, interior; } pf{g.N * g.C, g.H, g.W, g.pad, g.H, g.W, 1};
      const uint64_t n = uint64_t(g.N) * g.C * g.H * g.W;
      rec.dispatch("conv2d_bwd_fold", {texel(gpad), inout(dx), texel(gpad)}, pf, groups_1d(rec.device(), n, 256), {0u},
                   {0, 4.0 * 3 * n, lbl});
    }
  }
  if (dw.defined()) {
    const Gemm q{2, g.K, g.C * g.KH * g.KW, g.N * g.OH * g.OW, 0, 0};
    tiled_gemm_split(rec, arena, g, q, dy, x, nullptr, dw, true, forced_splits, lbl);
  }
  if (db.defined()) {
    struct { int N, C, HW; } pb{g.N, g.K, g.OH * g.OW};
    rec.dispatch("conv2d_bwd_bias", {texel(dy), inout(db)}, pb, {uint32_t(g.K), 1, 1}, {},
                 {double(dy.numel()), 4.0 * dy.numel(), lbl});
  }
}

}  // namespace detail
}  // namespace vkdba::ops
