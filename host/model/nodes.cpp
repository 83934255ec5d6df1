#include "host/model/nodes.h"

#include <memory>

#include "kernels/ba.h"
#include "kernels/basic.h"
#include "kernels/depth_map.h"
#include "kernels/se3.h"
#include "kernels/smoothness.h"
#include "kernels/warp.h"
#include "kernels/warp_photometric.h"

namespace vkdba::model {

using graph::Ctx;
using graph::NodeSpec;

Value disp_to_depth(Graph& g, const std::string& name, Value disp, float lo, float hi) {
  Value d = g.value(name + ".out", g.shape(disp));
  NodeSpec n{name, "disp_to_depth", {disp}, {d},
             [=](const Ctx& c) { ops::disp_to_depth_forward(c.rec, c.t(disp), c.t(d), lo, hi); },
             [=](const Ctx& c) { ops::disp_to_depth_backward(c.rec, c.t(d), c.g(d), c.g(disp), lo, hi); },
             std::vector<Value>{d}};
  g.add(std::move(n));
  return d;
}

Value mean_norm(Graph& g, const std::string& name, Value x) {
  Value y = g.value(name + ".out", g.shape(x)), m = g.value(name + ".mean", {g.shape(x)[0]});
  NodeSpec n{name, "mean_norm", {x}, {y, m},
             [=](const Ctx& c) { ops::mean_norm_forward(c.rec, c.t(x), c.t(y), c.t(m)); },
             [=](const Ctx& c) { ops::mean_norm_backward(c.rec, c.t(y), c.t(m), c.g(y), c.g(x)); },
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
             [=](const Ctx& c) { ops::reciprocal_forward(c.rec, c.t(x), c.t(y)); },
             [=](const Ctx& c) { ops::reciprocal_backward(c.rec, c.t(y), c.g(y), c.g(x)); },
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
    const std::vector<double> init = ops::ba_mlp_init(C, seed + 17 * l);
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
                                 tensors(c, mlp, false), c.t(D), c.t(T), &c.scratch);
             },
             [=](const Ctx& c) {
               h->layer->backward(c.rec, c.g(D), c.g(T), tensors(c, ft, true), tensors(c, fs, true, true), c.g(D0), c.g(T0),
                                  tensors(c, mlp, true), &c.scratch);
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

}  // namespace vkdba::model
