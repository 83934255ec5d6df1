#include "kernels/ba.h"

#include <algorithm>
#include <cmath>

#include "kernels/basic.h"
#include "kernels/resample.h"

namespace vkdba::ops {

std::vector<double> ba_mlp_init(int C, uint64_t seed) {
  BAMlpLayout l(C);
  std::vector<double> P(l.total);
  uint64_t st = seed * 0x9E3779B97F4A7C15ull + 1;
  auto uni = [&]() {  // splitmix64 -> [0, 1)
    uint64_t z = (st += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return static_cast<double>((z ^ (z >> 31)) >> 11) / 9007199254740992.0;
  };
  const double a0 = 1.0 / std::sqrt(static_cast<double>(C)), a1 = 1.0 / std::sqrt(static_cast<double>(kBAHidden));
  for (int64_t i = 0; i < kBAHidden * C; ++i) P[l.w0 + i] = a0 * (2 * uni() - 1);
  for (int i = 0; i < kBAHidden; ++i) P[l.b0 + i] = 0.1;
  for (int64_t i = 0; i < kBAHidden * kBAHidden; ++i) P[l.w1 + i] = a1 * (2 * uni() - 1);
  for (int i = 0; i < kBAHidden; ++i) P[l.b1 + i] = 0.1;
  // Non-negative last weights and a positive bias: the pre-activation is >= the bias, so the
  // output ReLU starts alive (lambda ~ 0.1 + lambda_min) whatever the input.
  for (int i = 0; i < kBAHidden; ++i) P[l.w2 + i] = 0.002 * uni();
  P[l.b2] = 0.1;
  return P;
}

// The shaders' push-constant block (shaders/include/ba_push.glsl), from the same field list.
struct BALevelOp::Push {
  using uint = uint32_t;
#define BA_PUSH_FIELD(type, name) type name;
#include "shaders/include/ba_push_fields.h"
#undef BA_PUSH_FIELD
};

// A temporary of one call: from the caller's per-step arena when given, else a buffer of its own
// (freed with the recorder's work). zero: cleared in the recording itself when it is accumulated
// into, so that a replayed recording (Recorder::replay) starts it at zero too.
static Tensor temp(Recorder& rec, Arena* arena, const Shape& s, const std::string& name, bool zero = false) {
  Tensor t = arena ? arena->alloc(s, name) : make_tensor(rec.device(), s, name);
  if (zero) rec.fill_zero(t);
  return t;
}

static void expect_numel(const char* what, const Tensor& t, int64_t n, const std::string& want) {
  if (!t.defined()) fail("BA layer: ", what, " is not given (expected ", want, ")");
  if (t.numel() != n) fail("BA layer: ", what, " tensor ", t.describe(), " should be ", want);
}

BALevelOp::BALevelOp(Device& dev, int b, int s, int c, int h, int w, const BAOptions& o)
    : B(b), S(s), C(c), H(h), W(w), opts(o), dev_(dev) {
  VKDBA_CHECK(B >= 1 && S >= 1 && C >= 1, "BA level: batch ", B, ", sources ", S, ", channels ", C, " must be >= 1");
  VKDBA_CHECK(H >= 2 && W >= 2, "BA level of size ", H, "x", W, ": needs at least 2x2 pixels");
  VKDBA_CHECK(S <= 4, "BA level: ", S, " sources; at most 4 are supported (the 6S x 6S solve is per workgroup)");
  VKDBA_CHECK(C <= 256, "BA level: ", C, " channels; at most 256 are supported");
  VKDBA_CHECK(o.iterations >= 1, "BA level: iterations must be >= 1, got ", o.iterations);
  const int64_t N = static_cast<int64_t>(H) * W;
  // The backward's gather lists hold pixel indices and offsets as floats (exact below 2^24).
  VKDBA_CHECK(N < (int64_t{1} << 24), "BA level of size ", H, "x", W, ": at most 2^24 pixels are supported");
  G_ = ceil_div(N, 64);
  n_ = 6 * S;
  K1_ = 27 * S + C + 3;
  K2_ = n_ * (n_ + 1) / 2 + n_;
  spec_ = {static_cast<uint32_t>(S)};
  const int it = o.iterations;
  for (int k = 0; k <= it; ++k) {
    d_.push_back(make_tensor(dev, {B, 1, H, W}, "ba.d" + std::to_string(k)));
    T_.push_back(make_tensor(dev, {B, S, 4, 4}, "ba.T" + std::to_string(k)));
    tot_.push_back(make_tensor(dev, {B, K1_}, "ba.tot" + std::to_string(k)));
    if (k < it) {
      L_.push_back(make_tensor(dev, {B, n_, n_}, "ba.L" + std::to_string(k)));
      dxi_.push_back(make_tensor(dev, {B, n_}, "ba.dxi" + std::to_string(k)));
    }
  }
  lambda_ = make_tensor(dev, {B, it}, "ba.lambda");
  Tensor scratch;
  for (int k = 0; k < it; ++k) {
    if (o.differentiated(k)) {
      pix_.push_back(make_tensor(dev, {B, N, 2 + n_}, "ba.pix" + std::to_string(k)));
    } else {
      if (!scratch.defined()) scratch = make_tensor(dev, {B, N, 2 + n_}, "ba.pix");
      pix_.push_back(scratch);
    }
  }
  part_ = make_tensor(dev, {B, G_, K1_}, "ba.part");
  part2_ = make_tensor(dev, {B, G_, std::max(K2_, 12u * S)}, "ba.part2");
}

BALevelOp::Push BALevelOp::push(int k) const {
  static_assert(sizeof(Push) == 16 * 4, "the BA push constants are 16 packed 4-byte fields");
  Push p{};
  p.H = H, p.W = W, p.C = C, p.G = G_;
  p.sx = sx_, p.sy = sy_;
  p.z_min = static_cast<float>(opts.z_min);
  p.eps = static_cast<float>(opts.eps);
  p.tau = opts.bounded() ? static_cast<float>(opts.tau) : 0.0f;
  p.lambda_min = static_cast<float>(opts.lambda_min);
  p.mu = static_cast<float>(opts.depth_prior);
  p.flags = (opts.bounded() ? 1u : 0u) | (opts.stop_grad_jacobian ? 2u : 0u);
  p.k = k;
  p.iters = opts.iterations;
  p.B = B;
  return p;
}

// Batch chunks whose interleaved feature texture fits one storage binding (the texture is 4
// floats per feature value; at the paper's sizes the whole batch does not fit 128 MiB).
static std::vector<std::pair<int, int>> batch_chunks(const Device& dev, const BAOptions& o, int B,
                                                     int64_t per_batch_bytes) {
  uint64_t lim = std::min<uint64_t>(dev.info().max_storage_range, 16 * dev.info().max_texel_elements);
  if (o.max_binding_bytes > 0) lim = std::min<uint64_t>(lim, static_cast<uint64_t>(o.max_binding_bytes));
  const int per = static_cast<int>(std::max<uint64_t>(1, lim / static_cast<uint64_t>(per_batch_bytes)));
  if (static_cast<uint64_t>(per_batch_bytes) > lim)
    fail("BA layer: one batch element's feature maps need ", per_batch_bytes, " bytes of interleaved texture, over the device's ",
         lim, "-byte binding limit");
  std::vector<std::pair<int, int>> r;
  for (int b = 0; b < B; b += per) r.push_back({b, std::min(per, B - b)});
  if (r.size() > 1 && (per_batch_bytes / 4) % 16 != 0)
    fail("BA layer: splitting the batch needs per-batch views 64-byte aligned; S*C*H*W = ", per_batch_bytes / 16,
         " is not a multiple of 4");
  return r;
}

static std::string shape_label(int B, int S, int C, int H, int W) {
  return std::to_string(B) + "x" + std::to_string(S) + "x" + std::to_string(C) + "x" + std::to_string(H) + "x" +
         std::to_string(W);
}

void BALevelOp::accumulate(Recorder& rec, const Tensor& d, const Tensor& T, const Tensor& pix, const Tensor& tot,
                           int k, bool final_cost) {
  const double pairs = static_cast<double>(B) * S * H * W, cp = pairs * C;
  const std::string lbl = shape_label(B, S, C, H, W);
  const int64_t per = static_cast<int64_t>(S) * C * H * W * 4;
  for (auto [b0, nb] : batch_chunks(dev_, opts, B, per * 4)) {
    Push pu = push(k);
    pu.b0 = b0;
    rec.dispatch(final_cost ? "ba_accum_cost" : "ba_accum",
                 {texel4(fg_.view(b0 * per, {nb * per})), texel(ft_), in(K_), in(d), in(T), out(pix), out(part_)}, pu,
                 {G_, static_cast<uint32_t>(nb), 1}, {static_cast<uint32_t>(S), static_cast<uint32_t>(C)},
                 {cp * (final_cost ? 12 : 110) * nb / B, (cp * 20 + (final_cost ? 0 : pix.bytes()) + part_.bytes()) * nb / B, lbl});
  }
  const uint32_t mlp = final_cost ? 0u : 1u;
  rec.dispatch("ba_reduce", {in(part_), in(mlp_), out(tot), out(lambda_)}, push(k), {static_cast<uint32_t>(B), 1, 1},
               {static_cast<uint32_t>(S), static_cast<uint32_t>(C), mlp},
               {mlp * 2.0 * B * (128.0 * C + 128 * 128 + 128), part_.bytes() + mlp * mlp_.bytes() * 1.0, lbl});
}

void BALevelOp::forward(Recorder& rec, const Tensor& ft, const Tensor& fs, const Tensor& d_init,
                        const Tensor& T_init, const Tensor& K, float sx, float sy, const Tensor& mlp,
                        const Tensor& d_out, const Tensor& T_out) {
  const int64_t N = static_cast<int64_t>(H) * W;
  const std::string sz = std::to_string(H) + "x" + std::to_string(W);
  expect_numel("feat_t", ft, B * C * N, "[" + std::to_string(B) + "," + std::to_string(C) + "," + sz + "]");
  expect_numel("feat_s", fs, B * S * C * N,
               "[" + std::to_string(B) + "," + std::to_string(S) + "," + std::to_string(C) + "," + sz + "]");
  expect_numel("depth", d_init, B * N, "[" + std::to_string(B) + ",1," + sz + "]");
  expect_numel("pose", T_init, B * S * 16, "[" + std::to_string(B) + "," + std::to_string(S) + ",4,4]");
  expect_numel("K", K, B * 9, "[" + std::to_string(B) + ",3,3]");
  expect_numel("mlp", mlp, BAMlpLayout(C).total, std::to_string(BAMlpLayout(C).total) + " parameters");
  expect_numel("depth_out", d_out, B * N, "[" + std::to_string(B) + ",1," + sz + "]");
  expect_numel("pose_out", T_out, B * S * 16, "[" + std::to_string(B) + "," + std::to_string(S) + ",4,4]");
  ft_ = ft, fs_ = fs, K_ = K, mlp_ = mlp, sx_ = sx, sy_ = sy;
  const std::string lbl = shape_label(B, S, C, H, W);
  if (!fg_.defined()) fg_ = make_tensor(dev_, {B, S, C, N, 4}, "ba.fg");
  const int64_t per = static_cast<int64_t>(S) * C * N;
  for (auto [b0, nb] : batch_chunks(dev_, opts, B, per * 16)) {
    struct { uint32_t n, H, W; } pp{static_cast<uint32_t>(nb * per), static_cast<uint32_t>(H), static_cast<uint32_t>(W)};
    rec.dispatch("ba_prep", {texel(fs.view(b0 * per, {nb * per})), out(fg_.view(4 * b0 * per, {4 * nb * per}))}, pp,
                 groups_1d(dev_, nb * per, 256), {}, {4.0 * nb * per, 20.0 * nb * per, lbl});
  }
  copy(rec, d_init, d_[0]);
  copy(rec, T_init, T_[0]);
  const uint32_t Bu = static_cast<uint32_t>(B);
  const double pix = static_cast<double>(B) * N;
  for (int k = 0; k < opts.iterations; ++k) {
    const Tensor& pix_k = pix_[k];
    accumulate(rec, d_[k], T_[k], pix_k, tot_[k], k, false);
    rec.dispatch("ba_schur", {in(pix_k), in(d_[k]), in(d_[0]), in(tot_[k]), in(lambda_), out(part2_)}, push(k),
                 {G_, Bu, 1}, spec_, {pix * 3.0 * K2_, pix_k.bytes() + part2_.bytes() * 1.0, lbl});
    rec.dispatch("ba_solve",
                 {in(part2_), in(tot_[k]), in(lambda_), in(T_[k]), out(T_[k + 1]), out(L_[k]), out(dxi_[k])}, push(k),
                 {Bu, 1, 1}, spec_, {B * (n_ * n_ * n_ / 3.0 + 200), part2_.bytes() * 1.0, lbl});
    rec.dispatch("ba_update",
                 {in(pix_k), in(d_[k]), in(d_[0]), in(tot_[k]), in(lambda_), in(dxi_[k]), out(d_[k + 1])}, push(k),
                 {G_, Bu, 1}, spec_, {pix * 2.0 * (n_ + 6), pix_k.bytes() + 12.0 * pix, lbl});
  }
  // The final state's cost and count, for diagnostics (cost(iterations)): no J, h, e, w.
  accumulate(rec, d_[opts.iterations], T_[opts.iterations], pix_[0], tot_[opts.iterations], 0, true);
  copy(rec, d_[opts.iterations], d_out);
  copy(rec, T_[opts.iterations], T_out);
}

std::vector<float> BALevelOp::cost(int k) const {
  auto t = tot_.at(k).download();
  std::vector<float> r(B);
  for (int b = 0; b < B; ++b) r[b] = t[static_cast<size_t>(b) * K1_ + 27 * S + C + 2];
  return r;
}
std::vector<float> BALevelOp::count(int k) const {
  auto t = tot_.at(k).download();
  std::vector<float> r(B);
  for (int b = 0; b < B; ++b) r[b] = t[static_cast<size_t>(b) * K1_ + 27 * S + C];
  return r;
}

uint64_t BALevelOp::state_bytes() const {
  uint64_t s = fg_.bytes() + part_.bytes() + part2_.bytes() + lambda_.bytes();
  for (auto* v : {&d_, &T_, &L_, &dxi_, &tot_})
    for (const Tensor& t : *v) s += t.bytes();
  for (size_t k = 0; k < pix_.size(); ++k)  // the shared scratch counted once
    if (k == 0 || pix_[k].buf != pix_[k - 1].buf) s += pix_[k].bytes();
  return s;
}

void BALevelOp::backward(Recorder& rec, const Tensor& gd_out, const Tensor& gT_out, const Tensor& g_ft,
                         const Tensor& g_fs, const Tensor& g_d_init, const Tensor& g_T_init, const Tensor& g_mlp,
                         Arena* scratch) {
  VKDBA_CHECK(fg_.defined(), "BA level: backward before forward");
  const int64_t N = static_cast<int64_t>(H) * W;
  const std::string sz = std::to_string(H) + "x" + std::to_string(W);
  expect_numel("grad_depth_out", gd_out, B * N, "[" + std::to_string(B) + ",1," + sz + "]");
  expect_numel("grad_pose_out", gT_out, B * S * 16, "[" + std::to_string(B) + "," + std::to_string(S) + ",4,4]");
  expect_numel("grad_feat_t", g_ft, ft_.numel(), shape_text(ft_.shape));
  expect_numel("grad_feat_s", g_fs, fs_.numel(), shape_text(fs_.shape));
  expect_numel("grad_depth", g_d_init, B * N, "[" + std::to_string(B) + ",1," + sz + "]");
  expect_numel("grad_pose", g_T_init, B * S * 16, "[" + std::to_string(B) + "," + std::to_string(S) + ",4,4]");
  expect_numel("grad_mlp", g_mlp, mlp_.numel(), shape_text(mlp_.shape));
  const std::string lbl = shape_label(B, S, C, H, W);
  const uint32_t Bu = static_cast<uint32_t>(B), KP = 12 * S;
  const double pix = static_cast<double>(B) * N, cp = pix * S * C;
  // Scratch for the backward; gd0, gfg and cnt are accumulated into from zero.
  auto tmp = [&](const Shape& s, const char* name, bool zero = false) { return temp(rec, scratch, s, name, zero); };
  Tensor gd[2] = {tmp({B, N}, "ba.gd0"), tmp({B, N}, "ba.gd1")};
  Tensor gT[2] = {tmp({B, S, 16}, "ba.gT0"), tmp({B, S, 16}, "ba.gT1")};
  Tensor gd0 = tmp({B, N}, "ba.gdstart", true), gdd = tmp({B, N}, "ba.gdd");
  Tensor gpix = tmp({B, N, 2 + n_}, "ba.gpix");
  Tensor part3 = tmp({B, G_, KP}, "ba.part3");
  Tensor y = tmp({B, n_}, "ba.y"), gM = tmp({B, n_, n_}, "ba.gM");
  Tensor glamH = tmp({B}, "ba.glamH"), gm = tmp({B, C}, "ba.gm");
  Tensor ghbar = tmp({B}, "ba.ghbar");
  Tensor gfg = tmp({B, S, C, N, 3}, "ba.gfg", true);
  // The per-step gather of the sampled maps' gradients: per-pixel gradients, sample cells and
  // bilinear weights, cell counts (kept at 0 between steps by ba_bwd_scan), list offsets, lists.
  Tensor gv = tmp({B, S, C, N, 4}, "ba.gv"), cnt = tmp({B, S, N}, "ba.cnt", true);
  Tensor info = tmp({B, S, N, 4}, "ba.info"), offs = tmp({B, S, N + 1, 4}, "ba.offs");
  Tensor ent = tmp({B, S, N, 4}, "ba.ent");
  const int64_t per = static_cast<int64_t>(S) * C * N;
  const auto chunks = batch_chunks(dev_, opts, B, per * 16);
  copy(rec, gd_out, gd[0]);
  copy(rec, gT_out, gT[0]);
  int cur = 0;
  for (int k = opts.iterations - 1; k >= 0; --k) {
    const int nx = 1 - cur;
    if (!opts.differentiated(k)) {
      // The step is a constant: d passes through, dL/dT_k = Re^T dL/dT_{k+1}.
      rec.dispatch("ba_bwd_solve",
                   {in(part3), in(dxi_[k]), in(L_[k]), in(T_[k]), in(gT[cur]), in(tot_[k]), in(lambda_),
                    out(gT[nx]), out(y), out(gM), out(glamH)},
                   push(k), {Bu, 1, 1}, {static_cast<uint32_t>(S), 1u}, {B * 300.0, 0, lbl});
      copy(rec, gd[cur], gd[nx]);
      cur = nx;
      continue;
    }
    const Tensor& pix_k = pix_[k];  // h, e, w stored by the forward
    rec.dispatch("ba_bwd_step",
                 {in(pix_k), in(d_[k]), in(d_[0]), in(tot_[k]), in(lambda_), in(dxi_[k]), in(gd[cur]), out(gd[nx]),
                  out(gdd), out(part3)},
                 push(k), {G_, Bu, 1}, spec_, {pix * 4.0 * n_, pix_k.bytes() + 16.0 * pix, lbl});
    rec.dispatch("ba_bwd_solve",
                 {in(part3), in(dxi_[k]), in(L_[k]), in(T_[k]), in(gT[cur]), in(tot_[k]), in(lambda_), out(gT[nx]),
                  out(y), out(gM), out(glamH)},
                 push(k), {Bu, 1, 1}, {static_cast<uint32_t>(S), 0u}, {B * (2.0 * n_ * n_ + 600), part3.bytes() * 1.0, lbl});
    rec.dispatch("ba_bwd_schur",
                 {in(pix_k), in(d_[k]), in(d_[0]), in(tot_[k]), in(lambda_), in(dxi_[k]), in(y), in(gM), in(gdd),
                  inout(gd[nx]), inout(gd0), out(gpix), out(part3)},
                 push(k), {G_, Bu, 1}, spec_, {pix * (2.0 * n_ * n_ + 10 * n_), 2.0 * pix_k.bytes() + 16.0 * pix, lbl});
    rec.dispatch("ba_bwd_mlp",
                 {in(part3), in(glamH), in(tot_[k]), in(mlp_), inout(g_mlp), out(gm), out(ghbar)}, push(k), {1, 1, 1},
                 spec_, {B * 6.0 * (128.0 * C + 128 * 128), 3.0 * mlp_.bytes() * B, lbl});
    for (auto [b0, nb] : chunks) {
      Push pu = push(k);
      pu.b0 = b0;
      rec.dispatch("ba_bwd_accum",
                   {texel4(fg_.view(4 * b0 * per, {4 * nb * per})), texel(ft_), in(K_), in(d_[k]), in(T_[k]), in(gpix),
                    in(y), in(gM), in(lambda_), in(gm), in(ghbar), inout(gd[nx]), inout(g_ft),
                    out(gv.view(4 * b0 * per, {4 * nb * per})), out(part3), inout(cnt), out(info)},
                   pu, {G_, static_cast<uint32_t>(nb), 1}, spec_, {cp * 250 * nb / B, (cp * 40 + gpix.bytes()) * nb / B, lbl});
    }
    {
      struct { uint32_t N; } ps{static_cast<uint32_t>(N)};
      rec.dispatch("ba_bwd_scan", {inout(cnt), out(offs)}, ps, {static_cast<uint32_t>(B * S), 1, 1}, {},
                   {pix * S, pix * S * 12.0, lbl});
      struct { uint32_t n, N; } pf{static_cast<uint32_t>(B * S * N), static_cast<uint32_t>(N)};
      rec.dispatch("ba_bwd_fill", {texel4(info), texel4(offs), out(ent)}, pf, groups_1d(dev_, B * S * N, 64), {},
                   {pix * S, pix * S * 36.0, lbl});
    }
    for (auto [b0, nb] : chunks) {
      const uint32_t cg = ceil_div(C, 8);  // the shader's channels per invocation
      struct { uint32_t H, W, C, S, b0, CG; } pg{static_cast<uint32_t>(H), static_cast<uint32_t>(W),
                                                 static_cast<uint32_t>(C), static_cast<uint32_t>(S),
                                                 static_cast<uint32_t>(b0), cg};
      rec.dispatch("ba_bwd_gather",
                   {texel4(offs), texel4(ent), texel4(gv.view(4 * b0 * per, {4 * nb * per})),
                    inout(gfg.view(3 * b0 * per, {3 * nb * per}))},
                   pg, {ceil_div(W, 32), ceil_div(H, 2), static_cast<uint32_t>(nb * S) * cg}, {}, {cp * 24.0 * nb / B, cp * 56.0 * nb / B, lbl});
    }
    rec.dispatch("ba_bwd_pose", {in(part3), inout(gT[nx])}, push(k), {Bu, 1, 1}, spec_,
                 {B * 12.0 * S * G_, part3.bytes() * 1.0, lbl});
    cur = nx;
  }
  axpby(rec, 1.0f, gd[cur], 1.0f, g_d_init, g_d_init);
  axpby(rec, 1.0f, gd0, 1.0f, g_d_init, g_d_init);
  axpby(rec, 1.0f, gT[cur], 1.0f, g_T_init, g_T_init);
  for (auto [b0, nb] : chunks) {
    struct { uint32_t n, H, W; } pp{static_cast<uint32_t>(nb * per), static_cast<uint32_t>(H), static_cast<uint32_t>(W)};
    rec.dispatch("ba_bwd_fg", {in(gfg.view(3 * b0 * per, {3 * nb * per})), inout(g_fs.view(b0 * per, {nb * per}))}, pp,
                 groups_1d(dev_, nb * per, 256), {}, {8.0 * nb * per, 28.0 * nb * per, lbl});
  }
}

// ---- the multi-level driver

void BALayer::forward(Recorder& rec, const std::vector<Tensor>& ft, const std::vector<Tensor>& fs, const Tensor& D,
                      const Tensor& T0, const Tensor& K, const std::vector<Tensor>& mlp, const Tensor& D_hat,
                      const Tensor& T_hat, Arena* scratch) {
  const int L = opts_.levels;
  VKDBA_CHECK(L >= 1, "BA layer: levels must be >= 1, got ", L);
  if (static_cast<int>(ft.size()) < L || static_cast<int>(fs.size()) < L || static_cast<int>(mlp.size()) < L)
    fail("BA layer: ", L, " levels, but ", ft.size(), " target feature maps, ", fs.size(), " source feature maps and ",
         mlp.size(), " MLPs were given");
  VKDBA_CHECK(D.rank() == 4 && D.dim(1) == 1, "BA layer: depth tensor ", D.describe(), " should be [B,1,H,W]");
  B_ = static_cast<int>(D.dim(0)), H_ = static_cast<int>(D.dim(2)), W_ = static_cast<int>(D.dim(3));
  VKDBA_CHECK(T0.rank() == 4 && T0.dim(0) == B_ && T0.dim(2) == 4 && T0.dim(3) == 4, "BA layer: pose tensor ",
              T0.describe(), " should be [", B_, ",S,4,4]");
  S_ = static_cast<int>(T0.dim(1));
  D_ = D;
  if (static_cast<int>(levels_.size()) != L) {
    levels_.clear();
    for (int l = 0; l < L; ++l) {
      const Tensor& f = ft[l];
      VKDBA_CHECK(f.rank() == 4 && f.dim(0) == B_, "BA layer: feats_t[", l, "] ", f.describe(), " should be [", B_,
                  ",C,H,W]");
      VKDBA_CHECK(fs[l].rank() == 5 && fs[l].dim(0) == B_ && fs[l].dim(1) == S_ && fs[l].dim(2) == f.dim(1) &&
                      fs[l].dim(3) == f.dim(2) && fs[l].dim(4) == f.dim(3),
                  "BA layer: feats_s[", l, "] ", fs[l].describe(), " should be [", B_, ",", S_, ",", f.dim(1), ",",
                  f.dim(2), ",", f.dim(3), "]");
      levels_.push_back(std::make_unique<BALevelOp>(dev_, B_, S_, static_cast<int>(f.dim(1)),
                                                    static_cast<int>(f.dim(2)), static_cast<int>(f.dim(3)), opts_));
    }
    down_.clear(), start_.clear(), out_.clear(), Tmid_.clear();
    for (int l = 0; l < L; ++l) {
      const int h = levels_[l]->H, w = levels_[l]->W;
      down_.push_back(make_tensor(dev_, {B_, 1, h, w}, "ba.down" + std::to_string(l)));
      start_.push_back(make_tensor(dev_, {B_, 1, h, w}, "ba.start" + std::to_string(l)));
      out_.push_back(make_tensor(dev_, {B_, 1, h, w}, "ba.out" + std::to_string(l)));
      Tmid_.push_back(make_tensor(dev_, {B_, S_, 4, 4}, "ba.Tout" + std::to_string(l)));
    }
  }
  Tensor T = T0;
  for (int l = L - 1; l >= 0; --l) {
    BALevelOp& lv = *levels_[l];
    resample_forward(rec, Resample::Area, D, down_[l]);
    if (l == L - 1) {
      copy(rec, down_[l], start_[l]);
    } else {
      // start = down_l(D) + up(delta_{l+1}), delta = d_out - down_{l+1}(D).
      Tensor delta = temp(rec, scratch, out_[l + 1].shape, "ba.delta");
      axpby(rec, 1.0f, out_[l + 1], -1.0f, down_[l + 1], delta);
      resample_forward(rec, Resample::Bilinear, delta, start_[l]);
      axpby(rec, 1.0f, down_[l], 1.0f, start_[l], start_[l]);
    }
    lv.forward(rec, ft[l], fs[l], start_[l], T, K, static_cast<float>(lv.W) / W_, static_cast<float>(lv.H) / H_,
               mlp[l], out_[l], Tmid_[l]);
    T = Tmid_[l];
  }
  Tensor delta = temp(rec, scratch, out_[0].shape, "ba.delta");
  axpby(rec, 1.0f, out_[0], -1.0f, down_[0], delta);
  resample_forward(rec, Resample::Bilinear, delta, D_hat);
  axpby(rec, 1.0f, D, 1.0f, D_hat, D_hat);
  copy(rec, Tmid_[0], T_hat);
}

void BALayer::backward(Recorder& rec, const Tensor& gD_hat, const Tensor& gT_hat, const std::vector<Tensor>& g_ft,
                       const std::vector<Tensor>& g_fs, const Tensor& g_D, const Tensor& g_T0,
                       const std::vector<Tensor>& g_mlp, Arena* scratch) {
  const int L = opts_.levels;
  VKDBA_CHECK(static_cast<int>(levels_.size()) == L, "BA layer: backward before forward");
  if (static_cast<int>(g_ft.size()) < L || static_cast<int>(g_fs.size()) < L || static_cast<int>(g_mlp.size()) < L)
    fail("BA layer backward: ", L, " levels need as many feature and MLP gradients");
  expect_numel("grad_D_hat", gD_hat, D_.numel(), shape_text(D_.shape));
  expect_numel("grad_D", g_D, D_.numel(), shape_text(D_.shape));
  axpby(rec, 1.0f, gD_hat, 1.0f, g_D, g_D);
  // g_delta after the finest level = up^T(gD_hat).
  Tensor gdelta = temp(rec, scratch, out_[0].shape, "ba.gdelta", true);
  resample_backward(rec, Resample::Bilinear, gD_hat, gdelta);
  Tensor gT = temp(rec, scratch, {B_, S_, 4, 4}, "ba.gT");
  copy(rec, gT_hat, gT);
  for (int l = 0; l < L; ++l) {
    BALevelOp& lv = *levels_[l];
    // delta = d_out - down_l(D): D gets -down^T(g_delta).
    Tensor neg = temp(rec, scratch, gdelta.shape, "ba.neg");
    scale_shift(rec, gdelta, -1.0f, 0.0f, neg);
    resample_backward(rec, Resample::Area, neg, g_D);
    Tensor gstart = temp(rec, scratch, gdelta.shape, "ba.gstart", true);
    Tensor gTin = temp(rec, scratch, {B_, S_, 4, 4}, "ba.gTin", true);
    lv.backward(rec, gdelta, gT, g_ft[l], g_fs[l], gstart, gTin, g_mlp[l], scratch);
    gT = gTin;
    // start = down_l(D) + up(delta_{l+1}).
    resample_backward(rec, Resample::Area, gstart, g_D);
    if (l + 1 < L) {
      gdelta = temp(rec, scratch, out_[l + 1].shape, "ba.gdelta", true);
      resample_backward(rec, Resample::Bilinear, gstart, gdelta);
    }
  }
  axpby(rec, 1.0f, gT, 1.0f, g_T0, g_T0);
}

uint64_t BALayer::state_bytes() const {
  uint64_t s = 0;
  for (const auto& l : levels_) s += l->state_bytes();
  return s;
}

}  // namespace vkdba::ops
