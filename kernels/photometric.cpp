#include "kernels/photometric.h"

#include <algorithm>

#include "host/runtime/split.h"

namespace vkdba::ops {

namespace {

struct MapPush {
  uint32_t B, C, H, W;
  float alpha;
};

MapPush map_check(const char* op, const Tensor& pred, const Tensor& target, const Tensor& map) {
  if (pred.rank() != 4) fail(op, ": prediction ", pred.describe(), " must be [B,C,H,W]");
  if (target.shape != pred.shape) fail(op, ": target ", target.describe(), " and prediction ", pred.describe(), " differ in shape");
  if (pred.dim(2) < 2 || pred.dim(3) < 2) fail(op, ": image ", pred.describe(), " must be at least 2x2 (reflection padding)");
  Shape ms{pred.dim(0), 1, pred.dim(2), pred.dim(3)};
  if (map.shape != ms) fail(op, ": map ", map.describe(), " should be ", shape_text(ms));
  return {uint32_t(pred.dim(0)), uint32_t(pred.dim(1)), uint32_t(pred.dim(2)), uint32_t(pred.dim(3)), 0};
}

Tensor temp(Recorder& rec, Arena* arena, const Shape& shape, const std::string& name) {
  return arena ? arena->alloc(shape, name) : make_tensor(rec.device(), shape, name);
}

// A tensor of `shape` in `slot`, reusing it when it already fits.
Tensor& ensure(Recorder& rec, Tensor& slot, const Shape& shape, const std::string& name) {
  if (!slot.defined() || slot.shape != shape) slot = make_tensor(rec.device(), shape, name);
  return slot;
}

// Per-source planes of the state start 256 bytes aligned (storage views need 16).
int64_t plane_stride(int64_t n) { return (n + 63) / 64 * 64; }

}  // namespace

void photometric_map_forward(Recorder& rec, const Tensor& pred, const Tensor& target, const Tensor& map, float alpha) {
  MapPush p = map_check("photometric_map_forward", pred, target, map);
  p.alpha = alpha;
  if (split_batch(rec.device(), {&pred, &target, &map}, "photometric map " + pred.describe(), [&](int64_t n0, int64_t n) {
        photometric_map_forward(rec, batch_slice(pred, n0, n), batch_slice(target, n0, n), batch_slice(map, n0, n), alpha);
      }))
    return;
  const uint64_t n = uint64_t(p.B) * p.H * p.W;
  rec.dispatch("photometric", {texel(pred), texel(target), out(map)}, p, groups_1d(rec.device(), n, 256), {},
               {n * p.C * 60.0, n * (p.C * 8.0 + 4), shape_text(pred.shape)});
}

void photometric_map_backward(Recorder& rec, const Tensor& pred, const Tensor& target, const Tensor& gmap,
                              const Tensor& gpred, float alpha, Arena* arena) {
  const char* op = "photometric_map_backward";
  MapPush p = map_check(op, pred, target, gmap);
  p.alpha = alpha;
  if (gpred.shape != pred.shape) fail(op, ": gradient ", gpred.describe(), " should be ", shape_text(pred.shape));
  const uint64_t item = uint64_t(p.C) * p.H * p.W * 4;
  if (split_batch(rec.device(), {&pred, &target, &gmap, &gpred}, "photometric map backward " + pred.describe(),
                  [&](int64_t n0, int64_t n) {
                    photometric_map_backward(rec, batch_slice(pred, n0, n), batch_slice(target, n0, n),
                                             batch_slice(gmap, n0, n), batch_slice(gpred, n0, n), alpha, arena);
                  },
                  {3 * item}))
    return;
  const uint64_t n = uint64_t(p.B) * p.C * p.H * p.W;
  Tensor coef = temp(rec, arena, {3, int64_t(n)}, "photometric.coef");
  rec.dispatch("photometric_coef", {texel(pred), texel(target), texel(gmap), out(coef)}, p,
               groups_1d(rec.device(), n, 256), {}, {n * 80.0, n * 24.0, shape_text(pred.shape)});
  rec.dispatch("photometric_bwd", {texel(pred), texel(target), texel(gmap), texel(coef), inout(gpred)}, p,
               groups_1d(rec.device(), n, 256), {}, {n * 60.0, n * 20.0, shape_text(pred.shape)});
}

void loss_finalize(Recorder& rec, const Tensor& partials, int64_t groups, int cols, int slots,
                   const std::vector<float>& fixed_den, float weight, bool accumulate, const Tensor& sums,
                   const Tensor& out) {
  struct {
    uint32_t groups, cols, slots, accumulate;
    float weight;
    float den[4];
  } p{uint32_t(groups), uint32_t(cols), uint32_t(slots), accumulate ? 1u : 0u, weight, {1, 1, 1, 1}};
  for (size_t k = 0; k < fixed_den.size() && k < 4; ++k) p.den[k] = fixed_den[k];
  rec.dispatch("loss_finalize", {in(partials), inout(sums), inout(out.view(0, {1}))}, p, {1, 1, 1}, {},
               {double(groups) * cols, 4.0 * groups * cols, std::to_string(groups) + "x" + std::to_string(cols)});
}

namespace {

struct CombinePush {
  uint32_t n, base;
  float noise;
  uint32_t seed;
  float weight;
};

// Pixels per combine pass: the whole map when each source's plane fits one binding, else a
// multiple of the workgroup so that every part fills whole rows of the partial sums.
int64_t combine_part(const Device& dev, int64_t n, const char* op) {
  int64_t k = items_per_part(dev, n, {4}, op);
  if (k >= n) return n;
  k -= k % 256;
  if (k == 0) fail(op, ": a part of 256 pixels is over the device's binding limit");
  return k;
}

// The bindings of a combine pass over pixels [e0, e0 + k): the S maps, identity maps and masks
// (absent ones repeat an existing view: they are never read).
std::vector<Arg> combine_inputs(const PhotometricLossState& st, const PhotometricLossOptions& opts, size_t S,
                                    int64_t stride, int64_t e0, int64_t k) {
  std::vector<Arg> b;
  auto plane = [&](const Tensor& t, size_t s) { return t.view(std::min(s, S - 1) * stride + e0, {k}); };
  for (size_t s = 0; s < 4; ++s) b.push_back(texel(plane(st.reproj, s)));
  for (size_t s = 0; s < 4; ++s) b.push_back(texel(opts.automask ? plane(st.identity, s) : plane(st.reproj, s)));
  for (size_t s = 0; s < 4; ++s)
    b.push_back(texel(opts.use_valid_mask ? st.masks[std::min(s, S - 1)].view(e0, {k}) : plane(st.reproj, s)));
  return b;
}

void check_list(const char* op, const char* what, const std::vector<Tensor>& v, size_t S, const Shape& shape) {
  if (v.size() != S) fail(op, ": ", S, " warped views but ", v.size(), " ", what);
  for (auto& t : v)
    if (t.shape != shape) fail(op, ": ", what, " tensor ", t.describe(), " should be ", shape_text(shape));
}

}  // namespace

int64_t photometric_plane_stride(int64_t n) { return plane_stride(n); }

const Tensor& photometric_reproj_maps(Recorder& rec, PhotometricLossState& st, int64_t S, int64_t n) {
  return ensure(rec, st.reproj, {S, plane_stride(n)}, "photometric.reproj");
}

void photometric_loss_forward(Recorder& rec, const Tensor& target, const std::vector<Tensor>& warped,
                              const std::vector<Tensor>& masks, const std::vector<Tensor>& sources,
                              const PhotometricLossOptions& opts, const Tensor& out, PhotometricLossState& st) {
  const char* op = "photometric_loss_forward";
  const size_t S = warped.size();
  if (S < 1 || S > 4) fail(op, ": needs 1 to 4 warped views, got ", S);
  if (target.rank() != 4) fail(op, ": target ", target.describe(), " must be [B,C,H,W]");
  const int64_t B = target.dim(0), H = target.dim(2), W = target.dim(3), n = B * H * W;
  check_list(op, "warped", warped, S, target.shape);
  const int64_t stride = plane_stride(n);
  photometric_reproj_maps(rec, st, int64_t(S), n);
  for (size_t s = 0; s < S; ++s)
    photometric_map_forward(rec, warped[s], target, st.reproj.view(s * stride, {B, 1, H, W}), opts.alpha);
  photometric_loss_from_maps(rec, target, int64_t(S), masks, sources, opts, out, st);
}

void photometric_loss_from_maps(Recorder& rec, const Tensor& target, int64_t S_, const std::vector<Tensor>& masks,
                                const std::vector<Tensor>& sources, const PhotometricLossOptions& opts,
                                const Tensor& out, PhotometricLossState& st) {
  const char* op = "photometric_loss_forward";
  const size_t S = size_t(S_);
  if (S < 1 || S > 4) fail(op, ": needs 1 to 4 views, got ", S);
  if (target.rank() != 4) fail(op, ": target ", target.describe(), " must be [B,C,H,W]");
  const int64_t B = target.dim(0), H = target.dim(2), W = target.dim(3), n = B * H * W;
  if (out.numel() < 1) fail(op, ": output ", out.describe(), " is empty");
  const int64_t stride = plane_stride(n);
  if (!st.reproj.defined() || st.reproj.shape != Shape{int64_t(S), stride})
    fail(op, ": state.reproj ", st.reproj.describe(), " should hold ", S, " maps of ", n, " pixels");
  if (opts.automask) {
    check_list(op, "sources", sources, S, target.shape);
    ensure(rec, st.identity, {int64_t(S), stride}, "photometric.identity");
    for (size_t s = 0; s < S; ++s)
      photometric_map_forward(rec, sources[s], target, st.identity.view(s * stride, {B, 1, H, W}), opts.alpha);
  }
  if (opts.use_valid_mask) {
    check_list(op, "masks", masks, S, {B, 1, H, W});
    st.masks = masks;  // views: the caller keeps them until backward
  }
  const uint32_t groups = ceil_div(n, 256);
  const int slots = opts.reduce == SourceReduce::Sum ? int(S) : 1;
  ensure(rec, st.partials, {int64_t(groups), 2 * slots}, "photometric.partials");
  ensure(rec, st.sums, {8}, "photometric.sums");
  const int64_t part = combine_part(rec.device(), n, op);
  for (int64_t e0 = 0; e0 < n; e0 += part) {
    const int64_t k = std::min(part, n - e0);
    CombinePush p{uint32_t(k), uint32_t(e0), opts.identity_noise, opts.noise_seed, opts.weight};
    std::vector<Arg> b = combine_inputs(st, opts, S, stride, e0, k);
    const int64_t g0 = e0 / 256, gk = ceil_div(k, 256);
    b.push_back(vkdba::out(st.partials.view(g0 * 2 * slots, {gk, 2 * slots})));
    rec.dispatch("photometric_combine", b, p, {uint32_t(gk), 1, 1},
                 {uint32_t(S), opts.reduce == SourceReduce::Sum ? 0u : 1u, opts.automask ? 1u : 0u,
                  opts.use_valid_mask ? 1u : 0u},
                 {double(k) * S * 4, double(k) * S * 12, shape_text(st.reproj.shape)});
  }
  loss_finalize(rec, st.partials, groups, 2 * slots, slots, {}, opts.weight, opts.accumulate, st.sums, out);
}

void photometric_loss_backward(Recorder& rec, const Tensor& target, const std::vector<Tensor>& warped,
                               const PhotometricLossOptions& opts, const PhotometricLossState& st,
                               const std::vector<Tensor>& gwarped, Arena* arena) {
  const char* op = "photometric_loss_backward";
  const size_t S = warped.size();
  const int64_t B = target.dim(0), H = target.dim(2), W = target.dim(3), n = B * H * W;
  check_list(op, "warped", warped, S, target.shape);
  check_list(op, "gwarped", gwarped, S, target.shape);
  const int64_t stride = plane_stride(n);
  Tensor gmap = temp(rec, arena, {int64_t(S), stride}, "photometric.gmap");
  photometric_loss_map_gradients(rec, target, int64_t(S), opts, st, gmap);
  for (size_t s = 0; s < S; ++s)
    photometric_map_backward(rec, warped[s], target, gmap.view(s * stride, {B, 1, H, W}), gwarped[s], opts.alpha, arena);
}

void photometric_loss_map_gradients(Recorder& rec, const Tensor& target, int64_t S, const PhotometricLossOptions& opts,
                                    const PhotometricLossState& st, const Tensor& gmap) {
  const char* op = "photometric_loss_backward";
  if (!st.reproj.defined() || st.reproj.dim(0) != S) fail(op, ": state does not come from a forward with ", S, " views");
  const int64_t B = target.dim(0), H = target.dim(2), W = target.dim(3), n = B * H * W;
  if (opts.automask && !st.identity.defined()) fail(op, ": automask needs the identity maps of forward");
  if (opts.use_valid_mask && st.masks.size() != size_t(S)) fail(op, ": the valid mask needs the masks of forward");
  const int64_t stride = plane_stride(n);
  if (gmap.numel() < S * stride) fail(op, ": map gradient ", gmap.describe(), " should hold ", S, " planes of ", stride);
  const int64_t part = combine_part(rec.device(), n, op);
  for (int64_t e0 = 0; e0 < n; e0 += part) {
    const int64_t k = std::min(part, n - e0);
    CombinePush p{uint32_t(k), uint32_t(e0), opts.identity_noise, opts.noise_seed, opts.weight};
    std::vector<Arg> b = combine_inputs(st, opts, size_t(S), stride, e0, k);
    b.push_back(in(st.sums));
    for (int64_t s = 0; s < 4; ++s) b.push_back(out(gmap.view(std::min(s, S - 1) * stride + e0, {k})));
    rec.dispatch("photometric_combine_bwd", b, p, {ceil_div(k, 256), 1, 1},
                 {uint32_t(S), opts.reduce == SourceReduce::Sum ? 0u : 1u, opts.automask ? 1u : 0u,
                  opts.use_valid_mask ? 1u : 0u},
                 {double(k) * S * 4, double(k) * S * 16, shape_text(st.reproj.shape)});
  }
}

}  // namespace vkdba::ops
