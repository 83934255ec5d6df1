#include "kernels/conv2d.h"

#include "kernels/conv2d_tiled.h"

#include <algorithm>
#include <cstdint>
#include <optional>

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

// Bytes per batch item of the temporaries a pass stages (padded input, padded output gradient,
// reflection-padded input gradient), bounded from above, so a batch split leaves them in limits.
std::vector<uint64_t> staged_bytes_per_item(const Geometry& g) {
  const uint64_t x = uint64_t(g.C) * (g.H + 2 * g.pad + g.KH) * (g.W + 2 * g.pad + g.KW + 16) * 4;
  const uint64_t dy = uint64_t(g.K) * (g.OH + 2 * g.KH) * (g.OW + 2 * g.KW + 16) * 4;
  return {x, dy};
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

// A padded copy of src [NC, H, W] as [NC, Hp, 4*Wp4] (conv2d_stage): reflection or zero padding
// `pad` on each side, zeros beyond.
Tensor stage(Recorder& rec, Arena* arena, const Tensor& src, int NC, int H, int W, int pad, bool reflect, int Hp,
             int Wp4, const std::string& name, const std::string& lbl, int padx = INT32_MIN) {
  if (padx == INT32_MIN) padx = pad;
  // Nothing to pad or align (dy of a layer whose rows are whole vec4s, for the weight
  // gradient; a 1x1 stride-2 phase): read the source itself.
  const uint64_t align = std::max<uint64_t>(16, rec.device().info().min_texel_align);
  if (pad == 0 && padx == 0 && Hp == H && 4 * Wp4 == W && src.offset % align == 0) return src;
  Tensor t = temp(rec, arena, {int64_t(NC), Hp, 4 * int64_t(Wp4)}, name);
  struct { int NC, H, W, Hp, Wp4, pad, padx; } pc{NC, H, W, Hp, Wp4, pad, padx};
  rec.dispatch("conv2d_stage", {texel(src), out(t)}, pc, groups_1d(rec.device(), t.numel() / 4, 256),
               {reflect ? 1u : 0u}, {0, 4.0 * (src.numel() + t.numel()), lbl});
  return t;
}

// The weight in GEMM layout [R, KH, KW, Mp] (conv2d_wtrans), Mp a whole number of row tiles;
// flip: the input-gradient form.
// phase (ry, rx, Ty, Tx): the flipped Ty x Tx sub-kernel of one phase of a stride-S input gradient.
struct Phase { int ry, rx, Ty, Tx; };
Tensor transpose_weight(Recorder& rec, Arena* arena, const Tensor& w, const Geometry& g, bool flip, int Mp,
                        const std::string& lbl, const Phase* ph = nullptr) {
  const int R = flip ? g.K : g.C, taps = ph ? ph->Ty * ph->Tx : g.KH * g.KW;
  Tensor t = temp(rec, arena, {int64_t(R) * taps * Mp}, flip ? "conv2d.w_flipped" : "conv2d.w_gemm");
  struct { int K, C, Mp4, KH, KW, ry, rx, Tx, S; } pc{g.K, g.C, Mp / 4, g.KH, g.KW, ph ? ph->ry : 0, ph ? ph->rx : 0,
                                                     ph ? ph->Tx : 0, g.S};
  const uint64_t align = std::max<uint64_t>(16, rec.device().info().min_texel_align);
  const bool vec = !flip && g.C % 4 == 0 && w.offset % align == 0;  // whole vec4s of 4 consecutive r
  rec.dispatch("conv2d_wtrans", {texel(w), out(t), vec ? texel4(w) : texel(w)}, pc,
               groups_1d(rec.device(), uint64_t(vec ? R / 4 : R) * Mp / 4, 64),
               {ph ? 2u : flip ? 1u : 0u, uint32_t(taps), vec ? 1u : 0u}, {0, 4.0 * (w.numel() + t.numel()), lbl});
  return t;
}

// The GEMM tiles of conv2d_gemm: TM output rows (a multiple of 4, narrowed for few rows), TN
// consecutive pixels of a row (4 when the row is not a multiple of 8), and the workgroup
// shrunk to the number of pixel tiles (down to 8, one lavapipe subgroup) for the small layers.
// Measured on lavapipe (64x192 shapes): 8 x 8 runs 2.4x faster than 16 x 8 (128 accumulators
// spill), 4 x 8 about the same as 8 x 8, 8 x 12 and 4 x 16 4-10x slower; the 7x7 stem wants 4 x 4
// (its input row segment is longer).
struct GemmTiles { uint32_t wg, tm, tn; int xt; };
GemmTiles gemm_tiles(const Device& dev, int rows_out, int OW, int M, int KW) {
  GemmTiles t{dev.info().is_cpu ? 64u : 128u, 8, 8, 0};
  const bool wide = KW >= 5;
  t.tm = std::max<uint32_t>(4, pow2_at_least(M, wide ? 4 : 8));
  const int w8 = (OW + 7) / 8 * 8, w4 = (OW + 3) / 4 * 4;
  if (wide || w8 > w4) t.tn = 4;  // 4 runs about as fast as 8: avoid any padding waste
  // A row of at most 8 pixels is one tile of exactly its width (no aligned start to keep): the
  // 2x6 deep layers computed 8 pixels for 6 at TN = 4.
  if (!wide && OW <= 8) t.tn = uint32_t(OW);
  // lavapipe, with the tile loops unrolled: 12-16 pixels run 1.1-1.5x faster than 8 (forward, 8x24
  // to 32x96 layers), 4 slower still. Rows up to 16 are one exact tile; longer rows take the
  // width of 16, 12, 8 or 4 that wastes least, weighted by that speed.
  if (dev.info().is_cpu && !wide && OW > 8) {
    if (OW <= 16) {
      t.tn = uint32_t(OW);
    } else {
      double best = 1e30;
      for (uint32_t tn : {16u, 12u, 8u, 4u}) {
        const double cost = double((OW + tn - 1) / tn * tn) * (tn >= 12 ? 1.0 : tn == 8 ? 1.15 : 1.5);
        if (cost < best) best = cost, t.tn = tn;
      }
    }
  }
  t.xt = (OW + int(t.tn) - 1) / int(t.tn);
  const uint64_t need = uint64_t(rows_out) * t.xt;
  while (t.wg > 8 && t.wg / 2 >= need) t.wg /= 2;
  return t;
}

// Staged width (in vec4s) that conv2d_gemm reads for an output row of OW pixels at stride S.
int gemm_width4(const GemmTiles& t, int S, int KW) {
  const int nf = (S * (int(t.tn) - 1) + KW + 3) / 4;
  return (S * (t.xt - 1) * int(t.tn)) / 4 + nf;
}

// One conv2d_gemm dispatch: out [N, M, OH, OW] (+)= conv(Xp [N, R, Hp, 4*Wp4], WT).
// mode 0: y = conv + bias; 1: y += conv; 2: y is the reflection-padded grid (pad `pado`) of
// the input gradient: cells inside the image are added to *dx, the border cells written to y.
// `place`: where the OH x OW grid lands in y (modes 0, 1: {OY0, OYS, OX0, OXS, YH, YW}; mode 2:
// rows OY0.. of the YH x YW padded grid), and which input rows / kernel rows it reads (IY0, KY0
// of WKH rows; KH is then the number of kernel rows run).
struct Place { int oy0, oys, ox0, oxs, yh, yw, iy0, ky0, wkh; };
// The input gradient reading the weight [K, C, FKH, FKW] itself (WDIRECT): GEMM tap (ky, kx) is
// source tap (wy0 - ws*ky, wx0 - ws*kx).
struct WDirect { int fkh, fkw, wy0, wx0, ws; };
// Every argument of one GEMM: the operands, the output grid and staged input size, the kernel
// taps, tiles and mode; `dx`, `pado` in mode 2; `place` unset: the whole grid at the origin.
struct Gemm {
  Tensor xp, wt, bias, y;  // bias: undefined for none
  int N, R, M, OH, OW, Hp, Wp4, KH, KW, S;
  GemmTiles t;
  uint32_t mode;
  double flops;
  std::string lbl;
  Tensor dx{};
  int pado = 0;
  std::optional<Place> place{};
  int splits = 1;
  const WDirect* wd = nullptr;
};
bool texel_ok(const Device& dev, const Tensor& t);
void gemm(Recorder& rec, const Gemm& a) {
  const GemmTiles& t = a.t;
  const WDirect* wd = a.wd;
  const bool bias = a.bias.defined();
  const int Mp4 = int(ceil_div(a.M, t.tm) * t.tm / 4);  // the weight's rows, padded to whole tiles
  const Place pl = a.place ? *a.place : Place{0, 1, 0, 1, a.OH, a.OW, 0, 0, a.KH};
  const int RC = (a.R + a.splits - 1) / a.splits;  // input channels per split (workgroup z)
  struct { int N, R, M, OH, OW, Hp, Wp4, Mp4, XT, OY0, OYS, OX0, OXS, YH, YW, IY0, KY0, WKH, RC; } pc{
      a.N, a.R, a.M, a.OH, a.OW, a.Hp, a.Wp4, Mp4, t.xt, pl.oy0, pl.oys, pl.ox0, pl.oxs, pl.yh, pl.yw, pl.iy0, pl.ky0, pl.wkh, RC};
  Groups grid{ceil_div(uint64_t(a.N) * a.OH * t.xt, t.wg), ceil_div(a.M, t.tm), uint32_t((a.R + RC - 1) / RC)};
  const Tensor& old = a.mode == 2 ? a.dx : a.y;
  const bool oldtex = a.mode != 0 && texel_ok(rec.device(), old);
  // Binding 4 is only written in mode 2; otherwise it is bound to the bias/weight (read-only).
  rec.dispatch("conv2d_gemm",
               {texel4(a.xp), texel4(a.wt), texel(bias ? a.bias : a.wt), a.mode == 1 ? inout(a.y) : out(a.y),
                a.mode == 2 ? inout(a.dx) : in(bias ? a.bias : a.wt), texel(oldtex ? old : a.wt)},
               pc, grid,
               {t.wg, t.tm, t.tn, uint32_t(a.KH), uint32_t(a.KW), uint32_t(a.S), bias ? 1u : 0u, a.mode, uint32_t(a.pado),
                wd ? (wd->ws == 0 ? 2u : 1u) : 0u, uint32_t(wd ? wd->fkh : 1), uint32_t(wd ? wd->fkw : 1), uint32_t(wd ? wd->wy0 : 0),
                uint32_t(wd ? wd->wx0 : 0), uint32_t(wd ? wd->ws : 1), oldtex ? 1u : 0u},
               {a.flops, 4.0 * (a.xp.numel() + a.wt.numel() + (a.mode == 1 ? 2 : 1) * a.y.numel()), a.lbl});
}

// Split-K: the GEMM's reduction over R input channels split over workgroups (z), partial
// outputs [splits, N, M, OH, OW] summed in a fixed order by conv2d_splitk_reduce (no float
// atomics). For GPUs, where a small output grid (the 2x6 and 4x12 layers at 256-512 channels: 64
// workgroups of 8-32 invocations) leaves most of the device idle. Off on lavapipe: measured no
// gain there (enc.layer4 forward, CPU time: 9.8 ms unsplit, 9.6-11.3 ms with 2-8 splits), since
// 64 workgroups already keep its 2 threads busy and the split adds a pass over the partials.
int g_forced_splits = 0;
int gemm_splits(const Device& dev, const GemmTiles& t, int N, int OH, int M, int R, int KH, int KW) {
  if (g_forced_splits > 0) return std::min(g_forced_splits, R);
  if (dev.info().is_cpu) return 1;
  const uint64_t groups = uint64_t(ceil_div(uint64_t(N) * OH * t.xt, t.wg)) * ceil_div(M, t.tm);
  const uint64_t target = 1024;  // workgroups to keep a large GPU busy
  if (groups >= target || R * KH * KW < 2048) return 1;
  return int(std::clamp<uint64_t>(ceil_div(target, groups), 1, std::max(1, R / 32)));
}

// gemm() in mode 0 (y = conv + bias) or 1 (y += conv) with the reduction split when
// gemm_splits() asks for it.
void gemm_split(Recorder& rec, Arena* arena, const Gemm& a) {
  int splits = gemm_splits(rec.device(), a.t, a.N, a.OH, a.M, a.R, a.KH, a.KW);
  const int R = a.R;
  if (splits > 1) splits = (R + (R + splits - 1) / splits - 1) / ((R + splits - 1) / splits);  // no empty split
  if (splits <= 1) {
    gemm(rec, a);
    return;
  }
  if (a.wd && a.wd->ws == 0) fail("conv2d: the in-place forward weight cannot split its reduction");
  const Tensor& y = a.y;
  const bool bias = a.bias.defined();
  Tensor part = temp(rec, arena, {int64_t(splits), y.numel()}, "conv2d.gemm_partials");
  Gemm p = a;
  p.bias = Tensor{}, p.y = part, p.mode = 0, p.splits = splits;
  gemm(rec, p);
  struct { uint32_t n, splits, plane, M; } pr{uint32_t(y.numel()), uint32_t(splits), uint32_t(a.OH * a.OW), uint32_t(a.M)};
  rec.dispatch("conv2d_splitk_reduce", {texel(part), texel(bias ? a.bias : part), a.mode == 1 ? inout(y) : out(y)}, pr,
               groups_1d(rec.device(), y.numel(), 256), {a.mode == 1 ? 1u : 0u, bias ? 1u : 0u},
               {double(part.numel()), 4.0 * (part.numel() + (a.mode == 1 ? 2 : 1) * y.numel()), a.lbl});
}

// Whether t can be bound as a texel buffer (the accumulating kernels then read its old values as
// texels, not as scalarised buffer loads).
bool texel_ok(const Device& dev, const Tensor& t) {
  return dev.info().min_texel_align == 0 || t.offset % dev.info().min_texel_align == 0;
}

// The input-gradient GEMMs read the weight in place (no flipped transpose) when 4 input
// channels of one tap are 4 floats apart in whole vec4s: C a multiple of 4, w vec4-aligned.
bool g_no_direct = false, g_force_in_place = false;
bool weight_direct(const Device& dev, const Tensor& w, const Geometry& g) {
  const uint64_t align = std::max<uint64_t>(16, dev.info().min_texel_align);
  return !g_no_direct && g.C % 4 == 0 && w.offset % align == 0;
}

}  // namespace

void conv2d_force_split_k(int splits) { g_forced_splits = std::max(0, splits); }
void conv2d_force_small_paths(bool on) { g_force_in_place = on; }

Shape conv2d_output_shape(const Shape& x, const Shape& w, const Conv2dParams& p) {
  Geometry g = geometry(x, w, p);
  return {g.N, g.K, g.OH, g.OW};
}

void conv2d_forward(Recorder& rec, const Tensor& x, const Tensor& w, const Tensor& bias, const Tensor& y,
                    const Conv2dParams& p) {
  Geometry g = geometry(x.shape, w.shape, p);
  expect_shape("output", y, {g.N, g.K, g.OH, g.OW});
  if (bias.defined()) expect_shape("bias", bias, {g.K});
  const std::string lbl = label(g);
  // Over the binding limit: convolve parts of the batch (each part an ordinary convolution).
  if (split_batch(rec.device(), {&x, &y}, "conv2d " + lbl, [&](int64_t n0, int64_t n) {
        conv2d_forward(rec, batch_slice(x, n0, n), w, bias, batch_slice(y, n0, n), p);
      }, staged_bytes_per_item(g)))
    return;
  if (detail::conv2d_tiled_chosen(rec.device())) {
    detail::conv2d_tiled_forward(rec, x, w, bias, y, p, g_forced_splits);
    return;
  }
  const uint64_t P = uint64_t(g.N) * g.OH * g.OW;
  const double flops = 2.0 * P * g.K * g.C * g.KH * g.KW;
  GemmTiles t = gemm_tiles(rec.device(), g.N * g.OH, g.OW, g.K, g.KW);
  const int Hp = g.H + 2 * g.pad;
  const int Wp4 = std::max(gemm_width4(t, g.S, g.KW), (g.W + 2 * g.pad + 3) / 4);
  Tensor xp = stage(rec, nullptr, x, g.N * g.C, g.H, g.W, g.pad, g.reflect, Hp, Wp4, "conv2d.x_padded", lbl);
  // The weight read in place (WDIRECT=2, ws = 0 marks it; not with a split reduction) where the
  // transpose would cost more than the in-place GEMM loses: few output pixels per weight. On
  // lavapipe the transpose costs about as much as the GEMM on the 2x6 layers (P = 48: forward
  // 10 -> 5.5 ms), breaks even at 4x12 (P = 192) and the in-place GEMM is 10-20% slower from
  // 8x24 (P = 768) up. lavapipe only (the 4-group weight registers are untuned on GPUs);
  // forced on in tests (conv2d_force_small_paths).
  const bool direct = weight_direct(rec.device(), w, g) && gemm_splits(rec.device(), t, g.N, g.OH, g.K, g.C, g.KH, g.KW) <= 1 &&
                      (g_force_in_place || (rec.device().info().is_cpu && P < 512));
  const WDirect wd{g.KH, g.KW, 0, 0, 0};
  Tensor wt = direct ? w : transpose_weight(rec, nullptr, w, g, false, int(ceil_div(g.K, t.tm) * t.tm), lbl);
  gemm_split(rec, nullptr, {.xp = xp, .wt = wt, .bias = bias, .y = y, .N = g.N, .R = g.C, .M = g.K, .OH = g.OH, .OW = g.OW,
                            .Hp = Hp, .Wp4 = Wp4, .KH = g.KH, .KW = g.KW, .S = g.S, .t = t, .mode = 0, .flops = flops,
                            .lbl = lbl, .wd = direct ? &wd : nullptr});
}

namespace {

// The input gradient of a stride-2 convolution with zero padding, phase by phase.
void input_gradient_phases(Recorder& rec, Arena* arena, const Tensor& w, const Tensor& dy, const Tensor& dx,
                           const Geometry& g, bool direct, const std::string& lbl) {
  struct Ph { Phase ph; int iy0, ix0, Ha, Wa, pady, padx; GemmTiles t; int Ws4; };
  std::vector<Ph> phs;
  int Hs = 1, Ws4 = 1;
  for (int ry = 0; ry < g.S; ++ry)
    for (int rx = 0; rx < g.S; ++rx) {
      Ph q{};
      q.ph = {ry, rx, (g.KH - ry + g.S - 1) / g.S, (g.KW - rx + g.S - 1) / g.S};
      // The phase's input pixels: iy = iy0 + S*a (a < Ha); (iy + pad - ry) / S = u0 + a.
      q.iy0 = ((ry - g.pad) % g.S + g.S) % g.S, q.ix0 = ((rx - g.pad) % g.S + g.S) % g.S;
      q.Ha = q.iy0 < g.H ? (g.H - q.iy0 + g.S - 1) / g.S : 0;
      q.Wa = q.ix0 < g.W ? (g.W - q.ix0 + g.S - 1) / g.S : 0;
      if (q.ph.Ty < 1 || q.ph.Tx < 1 || q.Ha < 1 || q.Wa < 1) continue;  // no tap reaches this phase
      // dy staged so that GEMM cell (a, b) tap (i, j) reads dy[u0 + a - (T-1) + i]: zero
      // outside dy; the offset T-1-u0 may be negative (the copy starts inside dy).
      q.pady = q.ph.Ty - 1 - (q.iy0 + g.pad - ry) / g.S;
      q.padx = q.ph.Tx - 1 - (q.ix0 + g.pad - rx) / g.S;
      q.t = gemm_tiles(rec.device(), g.N * q.Ha, q.Wa, g.C, q.ph.Tx);
      q.Ws4 = gemm_width4(q.t, 1, q.ph.Tx);
      Hs = std::max(Hs, q.Ha + q.ph.Ty - 1), Ws4 = std::max(Ws4, q.Ws4);
      phs.push_back(q);
    }
  // The offsets agree across phases for every kernel tried (they are ceil((K - pad - 1) / S)
  // rounded alike); one staged dy then serves all phases.
  Tensor shared;
  for (const Ph& q : phs) {
    const bool same = q.pady == phs[0].pady && q.padx == phs[0].padx;
    Tensor dyp = same && shared.defined() ? shared
                 : stage(rec, arena, dy, g.N * g.K, g.OH, g.OW, q.pady, false, same ? Hs : q.Ha + q.ph.Ty - 1,
                         same ? Ws4 : q.Ws4, "conv2d.dy_phase", lbl, q.padx);
    if (same) shared = dyp;
    const int hs = same ? Hs : q.Ha + q.ph.Ty - 1, ws4 = same ? Ws4 : q.Ws4;
    const WDirect wd{g.KH, g.KW, q.ph.ry + g.S * (q.ph.Ty - 1), q.ph.rx + g.S * (q.ph.Tx - 1), g.S};
    Tensor wt = direct ? w : transpose_weight(rec, arena, w, g, true, int(ceil_div(g.C, q.t.tm) * q.t.tm), lbl, &q.ph);
    const Place pl{q.iy0, g.S, q.ix0, g.S, g.H, g.W, 0, 0, q.ph.Ty};
    const double f = 2.0 * g.N * q.Ha * q.Wa * g.C * g.K * q.ph.Ty * q.ph.Tx;
    gemm(rec, {.xp = dyp, .wt = wt, .y = dx, .N = g.N, .R = g.K, .M = g.C, .OH = q.Ha, .OW = q.Wa, .Hp = hs, .Wp4 = ws4,
               .KH = q.ph.Ty, .KW = q.ph.Tx, .S = 1, .t = q.t, .mode = 1, .flops = f, .lbl = lbl, .place = pl,
               .wd = direct ? &wd : nullptr});
  }
}

// dx += the input gradient (dx is written whole where padding reflects).
void input_gradient(Recorder& rec, Arena* arena, const Tensor& w, const Tensor& dy, const Tensor& dx, const Geometry& g,
                    double flops, const std::string& lbl) {
  const uint32_t refl = g.reflect ? 1u : 0u;
  const int GH = g.reflect ? g.H + 2 * g.pad : g.H, GW = g.reflect ? g.W + 2 * g.pad : g.W;
  Tensor gpad = g.reflect ? temp(rec, arena, {g.N, g.C, GH, GW}, "conv2d.dx_padded") : dx;
  const bool gemm_path = g.S == 1 && g.KH == g.KW;
  // Strided, zero padding: each of the S x S phases of dx (input pixels whose padded
  // coordinate is (ry, rx) mod S) is a stride-1 convolution of dy with a Ty x Tx sub-kernel,
  // run through the same GEMM (4 dispatches for S = 2) instead of the scalar-fetch gather.
  const bool phase_path = g.S > 1 && !g.reflect && g.S <= 2;
  const bool direct = weight_direct(rec.device(), w, g);
  if (phase_path) {
    input_gradient_phases(rec, arena, w, dy, dx, g, direct, lbl);
  } else if (gemm_path) {
    // Stride 1: the input gradient (over the padded grid for reflection) is the convolution of
    // dy, zero-padded by KH-1-pad (KH-1 for the padded grid), with the kernel rotated by 180
    // degrees and its channel roles swapped: the same GEMM as the forward.
    const int dpad = g.reflect ? g.KH - 1 : g.KH - 1 - g.pad;
    GemmTiles t = gemm_tiles(rec.device(), g.N * GH, GW, g.C, g.KW);
    const int Hp = g.OH + 2 * dpad;
    const int Wp4 = std::max(gemm_width4(t, 1, g.KW), (g.OW + 2 * dpad + 3) / 4);
    Tensor dyp = stage(rec, arena, dy, g.N * g.K, g.OH, g.OW, dpad, false, Hp, Wp4, "conv2d.dy_padded", lbl);
    Tensor wt = direct ? w : transpose_weight(rec, arena, w, g, true, int(ceil_div(g.C, t.tm) * t.tm), lbl);
    // Kernel rows KY0.. of the flipped kernel: source rows KH-1-KY0 downwards.
    const WDirect wd0{g.KH, g.KW, g.KH - 1, g.KW - 1, 1}, wd2{g.KH, g.KW, 0, g.KW - 1, 1};
    const WDirect* d0 = direct ? &wd0 : nullptr;
    if (g.reflect && g.pad == 1 && g.KH == 3) {
      // The padded grid's outer rows read only the one kernel row that meets dy (the rest is
      // its zero padding): run them with that row alone, the image rows with all three.
      const double fr = 2.0 * g.N * g.K * g.C * g.KW * GW;
      const GemmTiles t1 = gemm_tiles(rec.device(), g.N, GW, g.C, g.KW);  // same tile, narrower group
      const Place mid{1, 1, 0, 1, GH, GW, 1, 0, 3}, top{0, 1, 0, 1, GH, GW, 2, 2, 3},
          bot{GH - 1, 1, 0, 1, GH, GW, GH - 1, 0, 3};
      const Gemm rows{.xp = dyp, .wt = wt, .y = gpad, .N = g.N, .R = g.K, .M = g.C, .OH = 1, .OW = GW, .Hp = Hp, .Wp4 = Wp4,
                      .KH = 1, .KW = g.KW, .S = 1, .t = t1, .mode = 2, .flops = fr, .lbl = lbl, .dx = dx, .pado = 1};
      Gemm a = rows;
      a.OH = g.H, a.KH = 3, a.t = t, a.flops = flops, a.place = mid, a.wd = d0;
      gemm(rec, a);
      a = rows;
      a.place = top, a.wd = direct ? &wd2 : nullptr;
      gemm(rec, a);
      a = rows;
      a.place = bot, a.wd = d0;
      gemm(rec, a);
    } else {
      Gemm a{.xp = dyp, .wt = wt, .y = dx, .N = g.N, .R = g.K, .M = g.C, .OH = GH, .OW = GW, .Hp = Hp, .Wp4 = Wp4,
             .KH = g.KH, .KW = g.KW, .S = 1, .t = t, .mode = 1, .flops = flops, .lbl = lbl, .wd = d0};
      if (g.reflect) {
        a.y = gpad, a.mode = 2, a.dx = dx, a.pado = g.pad;
        gemm(rec, a);
      } else {
        gemm_split(rec, arena, a);
      }
    }
  } else {
    // The largest phase has ceil(G/S) rows and columns.
    const uint64_t Pmax = uint64_t(g.N) * ((GH + g.S - 1) / g.S) * ((GW + g.S - 1) / g.S);
    Tiles t = tiles(rec.device(), Pmax, g.C);
    t.tm = std::max<uint32_t>(4, t.tm);  // whole vec4s of the flipped weight
    const int Mp = int(ceil_div(g.C, t.tm) * t.tm);
    Tensor wt = transpose_weight(rec, arena, w, g, true, Mp, lbl);
    struct { int N, C, H, W, K, OH, OW, Mp4; } pc{g.N, g.C, g.H, g.W, g.K, g.OH, g.OW, Mp / 4};
    Groups grid{ceil_div(Pmax, t.wg * t.tn), ceil_div(g.C, t.tm), uint32_t(g.S * g.S)};
    std::vector<uint32_t> spec{t.wg, t.tm, t.tn, uint32_t(g.KH), uint32_t(g.KW), uint32_t(g.S), uint32_t(g.pad), refl};
    Cost cost{flops, 4.0 * (dy.numel() + w.numel() + 2 * dx.numel()), lbl};
    rec.dispatch("conv2d_bwd_input", {texel(dy), texel4(wt), g.reflect ? out(gpad) : inout(dx)}, pc, grid, spec, cost);
  }
  if (g.reflect && !phase_path) {
    // The gemm path left only the border cells to fold: visit the pad+1 frame of the image.
    const bool all = !gemm_path;
    const int BY = all ? g.H : std::min(g.H, 2 * (g.pad + 1)), BX = all ? g.W : std::min(g.W, 2 * (g.pad + 1));
    struct { int NC, H, W, pad, BY, BX, interior; } pf{g.N * g.C, g.H, g.W, g.pad, BY, BX, all ? 1 : 0};
    const uint64_t n = uint64_t(g.N) * g.C * (uint64_t(g.H) * BX + uint64_t(BY) * (g.W - BX));
    const bool oldtex = texel_ok(rec.device(), dx);
    rec.dispatch("conv2d_bwd_fold", {texel(gpad), inout(dx), texel(oldtex ? dx : gpad)}, pf,
                 groups_1d(rec.device(), n, 256), {oldtex ? 1u : 0u},
                 {0, 4.0 * 3 * n, lbl});
  }
}

// dw += the weight gradient.
void weight_gradient(Recorder& rec, Arena* arena, const Tensor& x, const Tensor& w, const Tensor& dy, const Tensor& dw,
                     const Geometry& g, double flops, const std::string& lbl) {
  const uint64_t align16 = std::max<uint64_t>(16, rec.device().info().min_texel_align);
  const uint32_t ptm = 8, ptn = 2;
  const uint64_t pthreads = uint64_t(ceil_div(g.K, ptm)) * ceil_div(g.C, ptn);
  // Small images (output planes of up to 192 pixels, 8x24): the whole-plane weight gradient. On
  // lavapipe (CPU time): enc.layer4 13.5 -> 6.4 ms, enc.layer3 6.0 -> 4.5, enc.layer2 5.1 -> 4.0,
  // dec.upconv3_1 11.0 -> 9.0. Its tap loops unroll over the plane: at 768 pixels the shader took
  // 150 s to compile and ran slower. Needs 256+ invocations (else the split kernel below).
  // Larger planes run in blocks of rows (the most rows, dividing OH, of at most 192 pixels and a
  // multiple of 4), at least 4 rows: the 16x48 layers (enc.layer1 4.4 -> 3.4 ms, dec.upconv2_1
  // 8.8 -> 6.9); blocks of 1-2 rows (32x96, 64x192) refetch too many input rows and were no better.
  int brows = 0;
  for (int r = g.OH; r >= 1 && !brows; --r)
    if (g.OH % r == 0 && r * g.OW <= 192 && (r * g.OW) % 4 == 0) brows = r;
  if (brows < 4 && brows != g.OH) brows = 0;
  // Chosen on lavapipe only (its register-heavy tiles are untuned on GPUs); tests force it anywhere.
  if (brows > 0 && g.KH * g.KW <= 9 &&
      ((rec.device().info().is_cpu && pthreads >= 256) || g_force_in_place) &&
      dy.offset % align16 == 0) {
    expect_shape("weight gradient", dw, w.shape);
    const int Hp = std::max(g.H + 2 * g.pad, g.S * (g.OH - 1) + g.KH);
    const int Wp4 = std::max((g.S * (g.OW - 1) + g.KW + 3) / 4, (g.W + 2 * g.pad + 3) / 4);
    Tensor xp = stage(rec, arena, x, g.N * g.C, g.H, g.W, g.pad, g.reflect, Hp, Wp4, "conv2d.x_padded", lbl);
    const bool oldtex = texel_ok(rec.device(), dw);
    struct { int N, C, K, Hp, Wp4, OHT; } pc{g.N, g.C, g.K, Hp, Wp4, g.OH};
    rec.dispatch("conv2d_wgrad_plane", {texel4(xp), texel4(dy), inout(dw), oldtex ? texel(dw) : texel(xp)}, pc,
                 {ceil_div(pthreads, 64), 1, 1},
                 {64u, ptm, ptn, uint32_t(g.KH), uint32_t(g.KW), uint32_t(brows), uint32_t(g.OW), oldtex ? 1u : 0u,
                  uint32_t(g.S)},
                 {flops, 4.0 * (dy.numel() + xp.numel() + 2 * w.numel()), lbl});
  } else {
    expect_shape("weight gradient", dw, w.shape);
    // Both operands staged so they are vec4-fetchable along the pixels: x padded (as the
    // forward) and dy with its rows rounded up to 4 pixels (zeros). Each invocation holds TM
    // output x TN input channels x the KW taps of one kernel row; fewer channels for 7x7.
    const int OW4 = (g.OW + 3) / 4, rows = g.N * g.OH;
    const uint32_t tn = g.KW >= 5 ? 4 : (g.KW == 1 ? 8 : 4);
    const uint32_t tm = pow2_at_least(g.K, g.KW >= 5 ? 4 : 8), wg = 64;
    const int nf = (3 * g.S + g.KW + 3) / 4;
    const int Hp = g.H + 2 * g.pad;
    const int Wp4 = std::max(g.S * (OW4 - 1) + nf, (g.W + 2 * g.pad + 3) / 4);
    Tensor xp = stage(rec, arena, x, g.N * g.C, g.H, g.W, g.pad, g.reflect, Hp, Wp4, "conv2d.x_padded", lbl);
    Tensor dyp = stage(rec, arena, dy, g.N * g.K, g.OH, g.OW, 0, false, g.OH, OW4, "conv2d.dy_rows4", lbl);
    const uint64_t threads = uint64_t((g.K + tm - 1) / tm) * g.KH * ((g.C + tn - 1) / tn);
    // lavapipe: 1024 (from 16384) cut the 64-128-channel layers' weight gradient by a third: fewer partial
    // sums to store and reduce, and 2 threads need few workgroups.
    const uint64_t target = rec.device().info().is_cpu ? 1024 : 65536;
    uint64_t splits = std::clamp<uint64_t>((target + threads - 1) / threads, 1,
                                           std::max<uint64_t>(1, uint64_t(rows) * OW4 * 4 / 128));
    splits = std::min<uint64_t>(splits, rows);
    const uint64_t chunk = (rows + splits - 1) / splits;
    splits = (rows + chunk - 1) / chunk;
    struct { int N, C, K, OH, Hp, Wp4, OW4, chunk; } pc{g.N, g.C, g.K, g.OH, Hp, Wp4, OW4, int(chunk)};
    Groups grid{ceil_div(threads, wg), uint32_t(splits), 1};
    const bool oldtex = texel_ok(rec.device(), dw);
    std::vector<uint32_t> spec{wg, tm, tn, uint32_t(g.KH), uint32_t(g.KW), uint32_t(g.S), splits == 1 ? 1u : 0u,
                               oldtex ? 1u : 0u};
    Cost cost{flops, 4.0 * (dyp.numel() + xp.numel() + splits * w.numel()), lbl};
    if (splits == 1) {
      rec.dispatch("conv2d_wgrad", {texel4(xp), texel4(dyp), inout(dw), oldtex ? texel(dw) : texel(xp)}, pc, grid, spec,
                   cost);
    } else {
      Tensor part = temp(rec, arena, {int64_t(splits), w.numel()}, "conv2d.dw_partials");
      rec.dispatch("conv2d_wgrad", {texel4(xp), texel4(dyp), out(part), texel(part)}, pc, grid, spec, cost);
      struct { uint32_t n, splits; } pr{uint32_t(w.numel()), uint32_t(splits)};
      rec.dispatch("conv2d_bwd_reduce", {texel(part), inout(dw), texel(oldtex ? dw : part)}, pr,
                   groups_1d(rec.device(), w.numel(), 256), {oldtex ? 1u : 0u},
                   {double(part.numel()), 4.0 * (part.numel() + 2 * w.numel()), lbl});
    }
  }
}

}  // namespace

void conv2d_backward(Recorder& rec, const Tensor& x, const Tensor& w, const Tensor& dy, const Tensor& dx,
                     const Tensor& dw, const Tensor& db, const Conv2dParams& p, Arena* arena) {
  Geometry g = geometry(x.shape, w.shape, p);
  expect_shape("output gradient", dy, {g.N, g.K, g.OH, g.OW});
  const uint64_t P = uint64_t(g.N) * g.OH * g.OW;
  const double flops = 2.0 * P * g.K * g.C * g.KH * g.KW;
  const std::string lbl = label(g);
  // Over the binding limit: parts of the batch, each adding its share to dw and db.
  if (dx.defined()) expect_shape("input gradient", dx, x.shape);
  if (split_batch(rec.device(), {&x, &dy, &dx}, "conv2d backward " + lbl, [&](int64_t n0, int64_t n) {
        conv2d_backward(rec, batch_slice(x, n0, n), w, batch_slice(dy, n0, n),
                        dx.defined() ? batch_slice(dx, n0, n) : Tensor{}, dw, db, p, arena);
      }, staged_bytes_per_item(g)))
    return;
  if (detail::conv2d_tiled_chosen(rec.device())) {
    detail::conv2d_tiled_backward(rec, x, w, dy, dx, dw, db, p, arena, g_forced_splits);
    return;
  }

  if (dx.defined()) {
    expect_shape("input gradient", dx, x.shape);
    input_gradient(rec, arena, w, dy, dx, g, flops, lbl);
  }
  if (dw.defined()) weight_gradient(rec, arena, x, w, dy, dw, g, flops, lbl);
  if (db.defined()) {
    expect_shape("bias gradient", db, {g.K});
    struct { int N, C, HW; } pb{g.N, g.K, g.OH * g.OW};
    rec.dispatch("conv2d_bwd_bias", {texel(dy), inout(db)}, pb, {uint32_t(g.K), 1, 1}, {},
                 {double(dy.numel()), 4.0 * dy.numel(), lbl});
  }
}

}  // namespace vkdba::ops
