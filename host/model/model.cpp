#include "host/model/model.h"

#include <array>
#include <cmath>
#include <cstring>
#include <sstream>

#include "host/data/intrinsics.h"
#include "host/model/depth_ops.h"
#include "host/model/nodes.h"
#include "kernels/ba.h"
#include "kernels/ba_ref.h"
#include "kernels/basic.h"
#include "kernels/smoothness.h"
#include "kernels/se3.h"
#include "kernels/warp.h"
#include "kernels/warp_photometric.h"

namespace vkdba::model {

using graph::Ctx;
using graph::NodeSpec;

// The index of s among names, or an error naming what it is and the choices.
template <class Names>
static size_t index_of(const char* what, const std::string& s, const Names& names) {
  for (size_t i = 0; i < names.size(); ++i)
    if (s == names[i]) return i;
  std::string list;
  for (size_t k = 0; k < names.size(); ++k) list += std::string(k == 0 ? "" : k + 1 == names.size() ? " or " : ", ") + names[k];
  fail("unknown ", what, " '", s, "' (", list, ")");
}

const char* ba_mode_name(BAMode m) { return kBAModeNames[static_cast<size_t>(m)]; }
BAMode parse_ba_mode(const std::string& s) { return static_cast<BAMode>(index_of("BA mode", s, kBAModeNames)); }

const char* synthesis_depth_name(SynthesisDepth s) { return kSynthesisDepthNames[static_cast<size_t>(s)]; }
SynthesisDepth parse_synthesis_depth(const std::string& s) {
  return static_cast<SynthesisDepth>(index_of("synthesis depth", s, kSynthesisDepthNames));
}

const char* depth_norm_name(DepthNorm n) { return kDepthNormNames[static_cast<size_t>(n)]; }
DepthNorm parse_depth_norm(const std::string& s) {
  return static_cast<DepthNorm>(index_of("depth normalisation", s, kDepthNormNames));
}

const char* input_norm_name(InputNorm n) { return kInputNormNames[static_cast<size_t>(n)]; }
InputNorm parse_input_norm(const std::string& s) {
  return static_cast<InputNorm>(index_of("input normalisation", s, kInputNormNames));
}

ImageNorm image_norm(InputNorm n) {
  if (n == InputNorm::ImageNet) return {{0.485f, 0.456f, 0.406f}, {0.229f, 0.224f, 0.225f}};
  return {{kImageMean, kImageMean, kImageMean}, {kImageStd, kImageStd, kImageStd}};
}

void normalise_images(const float* src, float* dst, size_t n, size_t hw, InputNorm norm) {
  const ImageNorm s = image_norm(norm);
  for (size_t i = 0; i < n; ++i)
    for (size_t c = 0; c < 3; ++c) {
      const size_t o = (i * 3 + c) * hw;
      for (size_t k = 0; k < hw; ++k) dst[o + k] = (src[o + k] - s.mean[c]) / s.std[c];
    }
}

ModelConfig preset_config(const std::string& name) {
  ModelConfig c;
  c.preset = name;
  if (name == "cpu") {
    c.ba_options.levels = 3;
    c.ba_options.iterations = 2;
  } else if (name == "paper") {
    c.height = 192;
    c.width = 640;
    c.encoder = {64, {64, 128, 256, 512}};
    c.decoder = {{16, 32, 64, 128, 256}, false};
    c.pose_encoder = {64, {64, 128, 256, 512}};
    c.pose_channels = 256;
    c.feature_channels = 128;
    c.ba_options.levels = 3;
    c.ba_options.iterations = 6;
  } else if (name == "tiny") {
    // For tests: every piece of the model at a size finite differences can afford.
    c.height = 40;  // the smallest with a 2x2 map at 1/32, which reflection padding needs
    c.width = 48;
    c.batch = 2;
    c.encoder = {4, {4, 8, 8, 8}};
    c.decoder = {{4, 4, 4, 8, 8}, false};
    c.pose_encoder = {4, {4, 8, 8, 8}};
    c.pose_channels = 8;
    c.feature_channels = 4;
    c.ba_options.levels = 3;
    c.ba_options.iterations = 1;
  } else {
    fail("unknown preset '", name, "' (cpu, paper or tiny)");
  }
  return c;
}

DecoderConfig ModelConfig::decoder_config() const {
  DecoderConfig d = decoder;
  if (init_depth == 0) return d;
  const double d0 = init_depth > 0 ? init_depth : std::sqrt(double(min_depth) * max_depth);
  if (d0 <= min_depth || d0 >= max_depth)
    fail("the initial depth ", d0, " must lie inside the depth range (", min_depth, ", ", max_depth, ")");
  // disp_to_depth: 1/depth = 1/max + (1/min - 1/max) * sigmoid(logit)
  const double s = (1.0 / d0 - 1.0 / max_depth) / (1.0 / min_depth - 1.0 / max_depth);
  d.head_bias = static_cast<float>(std::log(s / (1.0 - s)));
  return d;
}

std::map<std::string, std::string> ModelConfig::to_metadata() const {
  std::map<std::string, std::string> m;
  auto arr = [](const auto& a) {
    std::string s;
    for (auto v : a) s += (s.empty() ? "" : ",") + std::to_string(v);
    return s;
  };
  auto num = [](double v) {
    std::ostringstream os;
    os.precision(9);
    os << v;
    return os.str();
  };
  m["model.preset"] = preset;
  m["model.height"] = std::to_string(height);
  m["model.width"] = std::to_string(width);
  m["model.batch"] = std::to_string(batch);
  m["model.sources"] = std::to_string(sources);
  // The input normalisation travels with the encoder's entry, so a checkpoint of either kind
  // refuses the other and checkpoints from before the option still load.
  m["model.encoder"] = std::to_string(encoder.stem) + ";" + arr(encoder.stages) +
                       (input_norm == InputNorm::Monodepth2 ? "" : std::string(";") + input_norm_name(input_norm) + "-input");
  m["model.decoder"] = arr(decoder.ch) + (decoder.batchnorm ? ";bn" : "") + (decoder.residual_heads ? ";residual" : "");
  m["model.pose_encoder"] = std::to_string(pose_encoder.stem) + ";" + arr(pose_encoder.stages);
  m["model.pose_channels"] = std::to_string(pose_channels);
  m["model.feature_channels"] = std::to_string(feature_channels);
  // Only a non-default value is written, so checkpoints from before the option still load.
  m["model.ba"] = std::string(ba_mode_name(ba)) + (ba_depth_gradient ? "" : ";no-depth-gradient");
  m["model.ba.levels"] = std::to_string(ba_options.levels);
  m["model.ba.iterations"] = std::to_string(ba_options.iterations);
  m["model.ba.prior_weight"] = num(prior_weight);
  m["model.depth_range"] = num(min_depth) + "," + num(max_depth);
  m["model.init_depth"] = num(init_depth);
  m["model.synthesis_depth"] = synthesis_depth_name(synthesis);
  m["model.scales"] = std::to_string(scales) + (loss_at_scale_resolution ? ";loss-at-scale" : "");
  m["model.translation_scale"] = num(translation_scale);
  m["model.depth_norm"] = depth_norm_name(depth_norm);
  m["model.smoothness_weight"] = num(smoothness_weight);
  m["model.smoothness_order"] = std::to_string(smoothness_order);
  m["model.photometric"] = std::string(photometric.reduce == ops::SourceReduce::Min ? "min" : "sum") +
                           (photometric.automask ? ";automask" : "") + ";alpha=" + num(photometric.alpha);
  return m;
}

StepInputs make_step_inputs(const data::Batch& b, const ModelConfig& cfg) {
  const int B = b.B, F = b.S, H = b.H, W = b.W, S = cfg.sources;
  if (B != cfg.batch || H != cfg.height || W != cfg.width || F != S + 1)
    fail("batch of ", B, "x", F, " frames at ", H, "x", W, " does not fit the model (batch ", cfg.batch, ", ", S + 1,
         " frames at ", cfg.height, "x", cfg.width, ")");
  const size_t plane = static_cast<size_t>(3) * H * W;
  const int mid = F / 2;
  // Frame order per snippet: the target, then the sources in time order.
  std::vector<int> order = {mid};
  for (int f = 0; f < F; ++f)
    if (f != mid) order.push_back(f);
  StepInputs in;
  const bool all_frames = cfg.ba != BAMode::Off;
  const int nf = all_frames ? F : 1;
  in.frames.resize(static_cast<size_t>(B) * nf * plane);
  in.pairs.resize(static_cast<size_t>(B) * S * 2 * plane);
  in.target.resize(static_cast<size_t>(B) * plane);
  in.sources.assign(S, std::vector<float>(static_cast<size_t>(B) * plane));
  const size_t hw = static_cast<size_t>(H) * W;
  for (int bi = 0; bi < B; ++bi) {
    auto frame = [&](const std::vector<float>& v, int f) { return v.data() + (static_cast<size_t>(bi) * F + f) * plane; };
    for (int k = 0; k < nf; ++k) {
      const float* src = frame(b.images_aug, order[k]);
      normalise_images(src, in.frames.data() + (static_cast<size_t>(bi) * nf + k) * plane, 1, hw, cfg.input_norm);
    }
    std::memcpy(in.target.data() + bi * plane, frame(b.images, mid), plane * 4);
    for (int s = 0; s < S; ++s) {
      std::memcpy(in.sources[s].data() + bi * plane, frame(b.images, order[s + 1]), plane * 4);
      // Each pair in time order, earlier frame first (Monodepth2's choice): the network then
      // always sees forward motion; the graph inverts its pose for sources before the target.
      // Fed (target, source) instead, it must tell the previous frame from the next one by
      // content before the two can disagree, and early on it predicts the same motion for both
      // (seen: +z for both while the next frame's is -z), so one source is always mis-warped.
      float* dst = in.pairs.data() + (static_cast<size_t>(bi) * S + s) * 2 * plane;
      const bool earlier = order[s + 1] < mid;
      const float* t = frame(b.images_aug, earlier ? order[s + 1] : mid);
      const float* u = frame(b.images_aug, earlier ? mid : order[s + 1]);
      normalise_images(t, dst, 1, hw, cfg.input_norm);
      normalise_images(u, dst + plane, 1, hw, cfg.input_norm);
    }
  }
  in.K = b.K;
  return in;
}

// ---- model-level nodes ----

Value disp_to_depth(Graph& g, const std::string& name, Value disp, float lo, float hi) {
  Value d = g.value(name + ".out", g.shape(disp));
  NodeSpec n{name, "disp_to_depth", {disp}, {d},
             [=](const Ctx& c) { disp_to_depth_forward(c.rec, c.t(disp), c.t(d), lo, hi); },
             [=](const Ctx& c) { disp_to_depth_backward(c.rec, c.t(d), c.g(d), c.g(disp), lo, hi); },
             std::vector<Value>{d}};
  g.add(std::move(n));
  return d;
}

Value mean_norm(Graph& g, const std::string& name, Value x) {
  Value y = g.value(name + ".out", g.shape(x)), m = g.value(name + ".mean", {g.shape(x)[0]});
  NodeSpec n{name, "mean_norm", {x}, {y, m},
             [=](const Ctx& c) { mean_norm_forward(c.rec, c.t(x), c.t(y), c.t(m)); },
             [=](const Ctx& c) { mean_norm_backward(c.rec, c.t(y), c.t(m), c.g(y), c.g(x)); },
             std::vector<Value>{y, m}};
  g.add(std::move(n));
  return y;
}

// [B*S, 6] pose-network vectors -> [B, S, 4, 4] poses (spec: t = 0.01 v, R = Rx Ry Rz of 0.01 w).
Value pose_vec(Graph& g, const std::string& name, Value p, int B, int S) {
  Value T = g.value(name + ".out", {B, S, 4, 4});
  const Shape ps = {B, S, 6};
  NodeSpec n{name, "pose_vec", {p}, {T},
             [=](const Ctx& c) { ops::pose_vec_forward(c.rec, c.t(p).reshape(ps), c.t(T)); },
             [=](const Ctx& c) { ops::pose_vec_backward(c.rec, c.t(p).reshape(ps), c.g(T), c.g(p).reshape(ps)); },
             std::vector<Value>{p}};
  g.add(std::move(n));
  return T;
}

Value pose_inverse(Graph& g, const std::string& name, Value T) {
  Value y = g.value(name + ".out", g.shape(T));
  NodeSpec n{name, "se3_inverse", {T}, {y},
             [=](const Ctx& c) { ops::se3_inverse_forward(c.rec, c.t(T), c.t(y)); },
             [=](const Ctx& c) { ops::se3_inverse_backward(c.rec, c.t(T), c.g(y), c.g(T)); },
             std::vector<Value>{T}};
  g.add(std::move(n));
  return y;
}

// The pose network's poses for pairs in time order -> poses mapping the target to each source:
// the first `earlier` sources precede the target, so their pair was (source, target) and their
// pose is inverted.
Value target_to_source_poses(Layers& L, const std::string& name, Value T, int earlier) {
  const Shape s = L.shape(T);
  const int B = static_cast<int>(s[0]), S = static_cast<int>(s[1]);
  if (earlier <= 0) return T;
  Value flat = L.reshape(name + ".flat", T, {B, S * 16, 1, 1});
  Value inv = L.reshape(name + ".inv_flat", pose_inverse(L.graph(), name + ".inverse", T), {B, S * 16, 1, 1});
  std::vector<Value> parts = {L.channels(name + ".earlier", inv, 0, earlier * 16)};
  if (earlier < S) parts.push_back(L.channels(name + ".later", flat, earlier * 16, (S - earlier) * 16));
  Value all = parts.size() == 1 ? parts[0] : L.concat(name + ".cat", parts);
  return L.reshape(name + ".out", all, {B, S, 4, 4});
}

Warped warp(Graph& g, const std::string& name, Value src, Value depth, Value pose, int s, Value K) {
  Shape ws = g.shape(src), ms = g.shape(depth);
  Value w = g.value(name + ".out", ws), m = g.value(name + ".mask", ms);
  NodeSpec n{name, "warp", {src, depth, pose, K}, {w, m},
             [=](const Ctx& c) { ops::warp_forward(c.rec, c.t(src), c.t(depth), c.t(pose), s, c.t(K), c.t(w), c.t(m)); },
             [=](const Ctx& c) {
               ops::warp_backward(c.rec, c.t(src), c.t(depth), c.t(pose), s, c.t(K), c.g(w), c.g(src), c.g(depth),
                                  c.g(pose), {}, &c.scratch);
             },
             std::vector<Value>{src, depth, pose, K}};
  g.add(std::move(n));
  return {w, m};
}

Value photometric_loss(Graph& g, const std::string& name, Value target, const std::vector<Warped>& warped,
                              const std::vector<Value>& sources, const ops::PhotometricLossOptions& opts) {
  Value l = g.value(name + ".out", {1});
  auto state = std::make_shared<ops::PhotometricLossState>();
  std::vector<Value> ins = {target}, saved = {target};
  for (auto& w : warped) ins.push_back(w.image), saved.push_back(w.image);
  // The masks too: the op's state may keep a view of them (not a copy) for its backward.
  for (auto& w : warped) ins.push_back(w.mask), saved.push_back(w.mask);
  for (Value s : sources) ins.push_back(s);
  auto gather = [](const Ctx& c, const std::vector<Value>& vs) {
    std::vector<Tensor> t;
    for (Value v : vs) t.push_back(c.t(v));
    return t;
  };
  std::vector<Value> wv, mv;
  for (auto& w : warped) wv.push_back(w.image), mv.push_back(w.mask);
  NodeSpec n{name, "photometric_loss", ins, {l},
             [=](const Ctx& c) {
               ops::photometric_loss_forward(c.rec, c.t(target), gather(c, wv), gather(c, mv), gather(c, sources), opts,
                                             c.t(l), *state);
             },
             [=](const Ctx& c) {
               std::vector<Tensor> gw;
               for (Value v : wv) gw.push_back(c.g(v));
               // Terminal: the op's backward takes dTotal/dterm = 1, with its weight.
               ops::photometric_loss_backward(c.rec, c.t(target), gather(c, wv), opts, *state, gw, &c.scratch);
             },
             saved};
  g.add(std::move(n));
  return l;
}

Value warp_photometric_loss(Graph& g, const std::string& name, Value target, const std::vector<Value>& sources,
                            Value depth, Value pose, Value K, const ops::PhotometricLossOptions& opts) {
  Value l = g.value(name + ".out", {1});
  auto state = std::make_shared<ops::WarpPhotometricLossState>();
  std::vector<Value> ins = {target, depth, pose, K};
  for (Value s : sources) ins.push_back(s);
  auto gather = [](const Ctx& c, const std::vector<Value>& vs) {
    std::vector<Tensor> t;
    for (Value v : vs) t.push_back(c.t(v));
    return t;
  };
  NodeSpec n{name, "warp_photometric_loss", ins, {l},
             [=](const Ctx& c) {
               ops::warp_photometric_loss_forward(c.rec, c.t(target), gather(c, sources), c.t(depth), c.t(pose), c.t(K),
                                                  {}, opts, c.t(l), *state);
             },
             [=](const Ctx& c) {
               std::vector<Tensor> gs;
               bool any = false;
               for (Value s : sources) gs.push_back(c.g(s)), any = any || gs.back().defined();
               if (!any) gs.clear();
               // Terminal, as photometric_loss.
               ops::warp_photometric_loss_backward(c.rec, c.t(target), gather(c, sources), c.t(depth), c.t(pose),
                                                   c.t(K), {}, opts, *state, gs, c.g(depth), c.g(pose), &c.scratch);
             },
             ins};
  g.add(std::move(n));
  return l;
}

Value reciprocal(Graph& g, const std::string& name, Value x) {
  Value y = g.value(name + ".out", g.shape(x));
  NodeSpec n{name, "reciprocal", {x}, {y},
             [=](const Ctx& c) { reciprocal_forward(c.rec, c.t(x), c.t(y)); },
             [=](const Ctx& c) { reciprocal_backward(c.rec, c.t(y), c.g(y), c.g(x)); },
             std::vector<Value>{y}};
  g.add(std::move(n));
  return y;
}

Value smoothness(Graph& g, const std::string& name, Value disp, Value img, float weight, int order) {
  Value l = g.value(name + ".out", {1});
  auto state = std::make_shared<ops::SmoothnessState>();
  NodeSpec n{name, "smoothness", {disp, img}, {l},
             [=](const Ctx& c) { ops::smoothness_forward(c.rec, c.t(disp), c.t(img), weight, c.t(l), false, *state, order); },
             // Terminal like the photometric term.
             [=](const Ctx& c) {
               ops::smoothness_backward(c.rec, c.t(disp), c.t(img), weight, *state, c.g(disp), &c.scratch, order);
             },
             std::vector<Value>{disp, img}};
  g.add(std::move(n));
  return l;
}

// D, T = ba(features, D0, T0): the multi-level layer; its object keeps the per-step state
// between the forward and the backward of one step.
BAOut ba_layer(Graph& g, Layers& L, const std::string& name, const std::vector<Value>& ft,
                      const std::vector<Value>& fs, Value D0, Value T0, Value K, const BAOptions& opts, uint64_t seed) {
  const size_t nl = ft.size();
  std::vector<Value> mlp;
  for (size_t l = 0; l < nl; ++l) {
    const int C = static_cast<int>(g.shape(ft[l])[1]);
    const ref::Vec init = ref::ba_mlp_init(C, seed + 17 * l);
    const std::string pname = name + ".level" + std::to_string(l + 1) + ".mlp";
    mlp.push_back(g.param(pname, {BAMlpLayout(C).total}, std::vector<float>(init.begin(), init.end())));
  }
  (void)L;
  Value D = g.value(name + ".depth", g.shape(D0)), T = g.value(name + ".pose", g.shape(T0));
  std::vector<Value> ins = ft;
  ins.insert(ins.end(), fs.begin(), fs.end());
  ins.insert(ins.end(), mlp.begin(), mlp.end());
  ins.push_back(D0);
  ins.push_back(T0);
  ins.push_back(K);
  struct Holder {
    std::unique_ptr<ops::BALayer> layer;
  };
  auto h = std::make_shared<Holder>();
  const int S = static_cast<int>(g.shape(T0)[1]);
  auto tensors = [S](const Ctx& c, const std::vector<Value>& vs, bool grad, bool five_d = false) {
    std::vector<Tensor> t;
    for (Value v : vs) {
      Tensor x = grad ? c.g(v) : c.t(v);
      if (five_d) x = x.reshape({x.dim(0), S, x.dim(1) / S, x.dim(2), x.dim(3)});
      t.push_back(x);
    }
    return t;
  };
  NodeSpec n{name, "ba", ins, {D, T},
             [=](const Ctx& c) {
               if (!h->layer) h->layer = std::make_unique<ops::BALayer>(c.rec.device(), opts);
               h->layer->forward(c.rec, tensors(c, ft, false), tensors(c, fs, false, true), c.t(D0), c.t(T0), c.t(K),
                                 tensors(c, mlp, false), c.t(D), c.t(T));
             },
             [=](const Ctx& c) {
               h->layer->backward(c.rec, c.g(D), c.g(T), tensors(c, ft, true), tensors(c, fs, true, true), c.g(D0), c.g(T0),
                                  tensors(c, mlp, true));
             },
             ins};
  g.add(std::move(n));
  return {D, T};
}

// y = x forward; its backward passes nothing on, so what reads y trains nothing before it.
// The backward is a real (empty) function: y then has a gradient buffer its readers can write.
Value stop_gradient(Graph& g, const std::string& name, Value x) {
  Value y = g.value(name + ".out", g.shape(x));
  NodeSpec n{name, "stop_gradient", {x}, {y}, [=](const Ctx& c) { ops::copy(c.rec, c.t(x), c.t(y)); },
             [](const Ctx&) {}, std::vector<Value>{}};
  g.add(std::move(n));
  return y;
}

// The total of the loss terms. Every term is terminal (its backward assumes dTotal/dterm = 1
// and applies its own weight), so this node's backward records nothing.
Value total_loss(Graph& g, const std::vector<Value>& terms) {
  Value l = g.value("loss", {1});
  NodeSpec n{"loss", "sum", terms, {l},
             [=](const Ctx& c) {
               ops::copy(c.rec, c.t(terms[0]), c.t(l));
               for (size_t i = 1; i < terms.size(); ++i) ops::axpby(c.rec, 1.0f, c.t(terms[i]), 1.0f, c.t(l), c.t(l));
             },
             [](const Ctx&) {}, std::vector<Value>{}};
  g.add(std::move(n));
  g.set_loss(l);
  return l;
}

// The depth CNN's disparity at the input size -> the depth BA and the warp see.
static Value normalised_depth(Graph& g, const std::string& n, Value disp, const ModelConfig& cfg) {
  Value depth = disp_to_depth(g, n + ".from_disp", disp, cfg.min_depth, cfg.max_depth);
  if (cfg.depth_norm == DepthNorm::DepthMean) return mean_norm(g, n + ".norm", depth);
  if (cfg.depth_norm == DepthNorm::DispMean)
    return reciprocal(g, n + ".depth", mean_norm(g, n + ".norm", reciprocal(g, n + ".disp", depth)));
  return depth;
}

// features = fpn(encoder(I)) for every frame (enc: the shared encoder's maps of F frames per
// snippet, the target first); the BA layer takes the target's and the sources' maps per level,
// finest first.
static BAOut ba_stage(Graph& g, Layers& L, const ModelConfig& cfg, const std::vector<Value>& enc, int F, int S, Value D0,
                      Value T0, Value K) {
  std::vector<Value> pyr = feature_pyramid(L, "fpn", {enc[0], enc[1], enc[2], enc[3]}, cfg.feature_channels);
  const int nl = cfg.ba_options.levels;
  if (nl < 1 || nl > 3) fail("the BA layer takes 1 to 3 pyramid levels, not ", nl);
  std::vector<Value> ft, fs;
  for (int l = 0; l < nl; ++l) {
    ft.push_back(L.frames("fpn.target_" + std::to_string(l + 1), pyr[l], F, 0, 1));
    // [B, S*C, h, w]: the [B, S, C, h, w] layout the BA layer reads.
    fs.push_back(L.frames("fpn.sources_" + std::to_string(l + 1), pyr[l], F, 1, S));
  }
  BAOptions bo = cfg.ba_options;
  bo.depth_prior = cfg.ba == BAMode::Prior ? cfg.prior_weight : 0.0;
  return ba_layer(g, L, "ba", ft, fs, D0, T0, K, bo, cfg.seed);
}

// ---- the training graph ----

struct TrainHandles {
  Value frames, pairs, target, K, pose;
  std::vector<Value> sources;
  std::vector<ScaledK> K_scaled;
  std::vector<std::pair<std::string, Value>> terms;
  Value disp0, depth_out, warped0, pose_init, pose_out;
};

static TrainHandles build_train_graph(Graph& g, const ModelConfig& cfg) {
  Layers L(g, cfg.seed, true);
  const int B = cfg.batch, S = cfg.sources, H = cfg.height, W = cfg.width;
  const bool ba = cfg.ba != BAMode::Off;
  const int F = ba ? S + 1 : 1;
  TrainHandles h;
  h.frames = g.input("frames", {B * F, 3, H, W});
  // Given poses replace the pose network, so its image pairs are not an input then.
  if (!cfg.given_pose) h.pairs = g.input("pairs", {B * S, 6, H, W});
  h.target = g.input("target", {B, 3, H, W});
  for (int s = 0; s < S; ++s) h.sources.push_back(g.input("source_" + std::to_string(s), {B, 3, H, W}));
  h.K = g.input("K", {B, 3, 3});

  // Shared encoder over the target (and, with BA, every source frame).
  std::vector<Value> enc = resnet18_encoder(L, "encoder", h.frames, cfg.encoder);
  std::vector<Value> tfeat = enc;
  if (ba)
    for (int i = 0; i < 5; ++i) tfeat[i] = L.frames("encoder.target_" + std::to_string(i), enc[i], F, 0, 1);
  // D0 = depth(I_t)
  std::vector<Value> disps = depth_decoder(L, "depth", tfeat, H, W, cfg.decoder_config());
  // T0 = pose(I_t, I_s), one pair per source
  Value T0;
  if (cfg.given_pose) {
    if (ba) fail("given poses (a diagnostic) need the BA layer off");
    T0 = h.pose = g.input("pose_given", {B, S, 4, 4});
  } else {
    std::vector<Value> penc = resnet18_encoder(L, "pose_encoder", h.pairs, cfg.pose_encoder);
    T0 = pose_vec(g, "pose_vec", pose_decoder(L, "pose", penc[4], cfg.pose_channels, cfg.translation_scale / 0.01f), B, S);
    T0 = target_to_source_poses(L, "pose_order", T0, (S + 1) / 2);
  }

  std::vector<Value> depth(cfg.scales);
  const bool at_scale = cfg.loss_at_scale_resolution;
  for (int s = 0; s < cfg.scales; ++s) {
    const std::string n = "depth_" + std::to_string(s);
    Value d = s == 0 || at_scale ? disps[s] : L.resize(n + ".up", disps[s], ops::Resample::Bilinear, H, W);
    depth[s] = normalised_depth(g, n, d, cfg);
    if (s > 0 && at_scale)
      h.K_scaled.push_back({g.input("K_" + std::to_string(s), {B, 3, 3}), static_cast<int>(g.shape(d)[2]),
                            static_cast<int>(g.shape(d)[3])});
  }
  Value T = T0, D_hat = depth[0];
  if (ba) {
    Value D0 = cfg.ba_depth_gradient ? depth[0] : stop_gradient(g, "ba.depth_in", depth[0]);
    BAOut r = ba_stage(g, L, cfg, enc, F, S, D0, T0, h.K);
    if (cfg.synthesis != SynthesisDepth::Network) D_hat = r.D;
    T = r.T;
  }

  std::vector<Value> loss_terms;
  // The photometric and smoothness terms of one output scale, from depth D (normalised) and the
  // disparity whose smoothness is penalised.
  auto scale_terms = [&](int s, const std::string& tag, Value D, Value disp) {
    const Shape ds = g.shape(disps[s]);  // a copy: adding values to the graph moves its shapes
    Value img = s == 0 ? h.target : L.resize("target_" + std::to_string(s), h.target, ops::Resample::Area, ds[2], ds[3]);
    // The images and K the warp sees: the input's, or at this scale's size.
    const bool native = s > 0 && at_scale;
    Value Ks = native ? h.K_scaled[s - 1].K : h.K;
    std::vector<Value> src = h.sources;
    if (native)
      for (int k = 0; k < S; ++k)
        src[k] = L.resize("source_" + std::to_string(k) + "_" + tag, h.sources[k], ops::Resample::Area, ds[2], ds[3]);
    ops::PhotometricLossOptions po = cfg.photometric;
    po.weight = 1.0f / cfg.scales;
    const std::string name = "photometric_" + tag;
    // Each warp fused into its photometric map (0.62x the time of warp + map on lavapipe).
    Value l = warp_photometric_loss(g, name, native ? img : h.target, src, D, T, Ks, po);
    g.keep(l);
    h.terms.push_back({name, l});
    loss_terms.push_back(l);
    // The pictures' warped source: a forward-only warp (no backward: nothing reads it).
    if (tag == "0") {
      Value w0 = g.value("warp_0_0.out", g.shape(src[0])), m0 = g.value("warp_0_0.mask", g.shape(D));
      const Value s0 = src[0];
      g.add(NodeSpec{"warp_0_0", "warp", {s0, D, T, Ks}, {w0, m0},
                     [=](const Ctx& c) {
                       ops::warp_forward(c.rec, c.t(s0), c.t(D), c.t(T), 0, c.t(Ks), c.t(w0), c.t(m0));
                     },
                     {}, std::vector<Value>{}});
      h.warped0 = w0;
    }
    // Edge-aware smoothness of the disparity at this scale, against the image at that scale.
    // On the disparity divided by its per-image mean (Monodepth2's norm_disp): the photometric
    // term is blind to the depth's scale (the warp sees mean-normalised depth), so a smoothness
    // term on the raw disparity would be the only pull on that scale, towards disp -> 0, which
    // Adam follows at full step size however small the weight: the sigmoid saturates and the
    // depth goes flat (seen as disparity 0 everywhere after ~80 steps at lr 1e-3).
    disp = mean_norm(g, "smoothness_" + tag + ".norm", disp);
    const std::string sname = "smoothness_" + tag;
    Value sl = smoothness(g, sname, disp, img, cfg.smoothness_weight / static_cast<float>(1 << s) / cfg.scales,
                          cfg.smoothness_order);
    g.keep(sl);
    h.terms.push_back({sname, sl});
    loss_terms.push_back(sl);
  };
  for (int s = 0; s < cfg.scales; ++s) {
    const bool refined = s == 0 && ba && cfg.synthesis != SynthesisDepth::Network;
    // At scale 0 with BA: the refined depth and its disparity.
    scale_terms(s, std::to_string(s), s == 0 ? D_hat : depth[s], refined ? reciprocal(g, "ba.disparity", D_hat) : disps[s]);
    // Both: the CNN's own depth at scale 0 too, so it gets a full-resolution signal that does
    // not pass through the BA layer's per-pixel refinement.
    if (refined && cfg.synthesis == SynthesisDepth::Both) scale_terms(0, "0n", depth[0], disps[0]);
  }
  Value total = total_loss(g, loss_terms);
  h.terms.push_back({"loss", total});
  h.disp0 = disps[0];
  h.depth_out = D_hat;
  h.pose_init = T0;
  h.pose_out = T;
  for (Value v : {h.disp0, h.depth_out, h.warped0, h.pose_init, h.pose_out}) g.keep(v);
  return h;
}

void register_parameters(graph::ParamStore& params, const ModelConfig& cfg) {
  Graph g(params);
  build_train_graph(g, cfg);
}

TrainModel::TrainModel(Device& dev, graph::ParamStore& params, const ModelConfig& cfg) : cfg_(cfg) {
  graph_ = std::make_unique<Graph>(params);
  TrainHandles h = build_train_graph(*graph_, cfg);
  in_frames_ = h.frames;
  in_pairs_ = h.pairs;
  in_target_ = h.target;
  in_K_ = h.K;
  in_pose_ = h.pose;
  in_sources_ = h.sources;
  in_K_scaled_ = h.K_scaled;
  terms = h.terms;
  disp0 = h.disp0;
  depth_out = h.depth_out;
  warped0 = h.warped0;
  pose_init = h.pose_init;
  pose_out = h.pose_out;
  exec_ = std::make_unique<graph::Executor>(dev, *graph_);
}

void TrainModel::upload(const StepInputs& in) {
  exec_->tensor(in_frames_).upload(in.frames);
  if (in_pairs_.valid()) exec_->tensor(in_pairs_).upload(in.pairs);
  exec_->tensor(in_target_).upload(in.target);
  for (size_t s = 0; s < in_sources_.size(); ++s) exec_->tensor(in_sources_[s]).upload(in.sources.at(s));
  exec_->tensor(in_K_).upload(in.K);
  for (const ScaledK& sk : in_K_scaled_) {
    std::vector<float> k(in.K.size());
    for (size_t b = 0; b * 9 < in.K.size(); ++b) {
      Eigen::Matrix3d K;
      for (int r = 0; r < 9; ++r) K(r / 3, r % 3) = in.K[b * 9 + r];
      const Eigen::Matrix3d Ks = data::scale_intrinsics(K, double(sk.w) / cfg_.width, double(sk.h) / cfg_.height);
      for (int r = 0; r < 9; ++r) k[b * 9 + r] = static_cast<float>(Ks(r / 3, r % 3));
    }
    exec_->tensor(sk.K).upload(k);
  }
  if (in_pose_.valid()) exec_->tensor(in_pose_).upload(in.pose);
}

// ---- inference ----

DepthInference::DepthInference(Device& dev, graph::ParamStore& params, const ModelConfig& cfg, int batch, int head)
    : dev_(dev), cfg_(cfg), batch_(batch) {
  if (head < 0 || head >= cfg.scales) fail("depth head ", head, " does not exist: the model has heads 0 to ", cfg.scales - 1);
  if (!params.allocated()) register_parameters(params, cfg);
  graph_ = std::make_unique<Graph>(params);
  Layers L(*graph_, cfg.seed, false);
  in_ = graph_->input("image", {batch, 3, cfg.height, cfg.width});
  auto enc = resnet18_encoder(L, "encoder", in_, cfg.encoder);
  auto disps = depth_decoder(L, "depth", enc, cfg.height, cfg.width, cfg.decoder_config());
  Value d = head == 0 ? disps[0] : L.resize("depth_head.up", disps[head], ops::Resample::Bilinear, cfg.height, cfg.width);
  depth_ = disp_to_depth(*graph_, "depth_0.from_disp", d, cfg.min_depth, cfg.max_depth);
  graph_->keep(depth_);
  graph::ExecutorOptions eo;
  eo.backward = false;
  exec_ = std::make_unique<graph::Executor>(dev, *graph_, eo);
}

std::vector<std::vector<float>> DepthInference::run(const std::vector<std::vector<float>>& images) {
  if (images.empty() || static_cast<int>(images.size()) > batch_)
    fail("depth inference takes 1 to ", batch_, " images, got ", images.size());
  const size_t plane = static_cast<size_t>(3) * cfg_.height * cfg_.width;
  std::vector<float> x(plane * batch_, 0.0f);
  for (size_t i = 0; i < images.size(); ++i) {
    if (images[i].size() != plane) fail("depth inference: image ", i, " has ", images[i].size(), " values, expected ", plane);
    normalise_images(images[i].data(), x.data() + i * plane, 1, plane / 3, cfg_.input_norm);
  }
  exec_->tensor(in_).upload(x);
  Recorder rec(dev_);
  exec_->record(rec);
  rec.run();
  auto d = exec_->tensor(depth_).download();
  const size_t hw = static_cast<size_t>(cfg_.height) * cfg_.width;
  std::vector<std::vector<float>> out;
  for (size_t i = 0; i < images.size(); ++i) out.emplace_back(d.begin() + i * hw, d.begin() + (i + 1) * hw);
  return out;
}

PoseInference::PoseInference(Device& dev, graph::ParamStore& params, const ModelConfig& cfg, int batch)
    : dev_(dev), cfg_(cfg), batch_(batch) {
  if (!params.allocated()) register_parameters(params, cfg);
  graph_ = std::make_unique<Graph>(params);
  Layers L(*graph_, cfg.seed, false);
  in_ = graph_->input("pairs", {batch, 6, cfg.height, cfg.width});
  auto penc = resnet18_encoder(L, "pose_encoder", in_, cfg.pose_encoder);
  pose_ = pose_vec(*graph_, "pose_vec", pose_decoder(L, "pose", penc[4], cfg.pose_channels, cfg.translation_scale / 0.01f), batch, 1);
  if (cfg.ba != BAMode::Off) {
    // The model's pose is the BA layer's: the first frame of each pair is its target (pairs
    // are in time order, so its pose needs no inversion), the second its one source.
    const int H = cfg.height, W = cfg.width;
    frames_ = graph_->input("frames", {batch * 2, 3, H, W});
    K_ = graph_->input("K", {batch, 3, 3});
    auto enc = resnet18_encoder(L, "encoder", frames_, cfg.encoder);
    std::vector<Value> tfeat(5);
    for (int i = 0; i < 5; ++i) tfeat[i] = L.frames("encoder.target_" + std::to_string(i), enc[i], 2, 0, 1);
    auto disps = depth_decoder(L, "depth", tfeat, H, W, cfg.decoder_config());
    pose_ = ba_stage(*graph_, L, cfg, enc, 2, 1, normalised_depth(*graph_, "depth_0", disps[0], cfg), pose_, K_).T;
  }
  graph_->keep(pose_);
  graph::ExecutorOptions eo;
  eo.backward = false;
  exec_ = std::make_unique<graph::Executor>(dev, *graph_, eo);
}

std::vector<std::array<float, 16>> PoseInference::run(
    const std::vector<std::pair<std::vector<float>, std::vector<float>>>& pairs, const std::vector<float>& K) {
  if (pairs.empty() || static_cast<int>(pairs.size()) > batch_)
    fail("pose inference takes 1 to ", batch_, " pairs, got ", pairs.size());
  if (frames_.valid() && K.size() != 9 * pairs.size())
    fail("pose inference with the BA layer needs one 3x3 K per pair: got ", K.size(), " values for ", pairs.size(), " pairs");
  const size_t plane = static_cast<size_t>(3) * cfg_.height * cfg_.width;
  std::vector<float> x(2 * plane * batch_, 0.0f);
  for (size_t i = 0; i < pairs.size(); ++i) {
    if (pairs[i].first.size() != plane || pairs[i].second.size() != plane)
      fail("pose inference: pair ", i, " images are not 3x", cfg_.height, "x", cfg_.width);
    normalise_images(pairs[i].first.data(), x.data() + 2 * i * plane, 1, plane / 3, cfg_.input_norm);
    normalise_images(pairs[i].second.data(), x.data() + (2 * i + 1) * plane, 1, plane / 3, cfg_.input_norm);
  }
  exec_->tensor(in_).upload(x);
  if (frames_.valid()) {
    // The same normalised images, one frame per slot (the pair's [target; source] channels).
    exec_->tensor(frames_).upload(x);
    // Unused batch slots (zero images) repeat the last K, so they stay well-posed.
    std::vector<float> k(K);
    while (k.size() < static_cast<size_t>(9 * batch_)) k.insert(k.end(), K.end() - 9, K.end());
    exec_->tensor(K_).upload(k);
  }
  Recorder rec(dev_);
  exec_->record(rec);
  rec.run();
  auto T = exec_->tensor(pose_).download();
  std::vector<std::array<float, 16>> out(pairs.size());
  for (size_t i = 0; i < pairs.size(); ++i) std::copy(T.begin() + i * 16, T.begin() + (i + 1) * 16, out[i].begin());
  return out;
}

}  // namespace vkdba::model
