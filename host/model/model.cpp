#include "host/model/model.h"

#include <Eigen/Dense>

#include "host/data/intrinsics.h"
#include "host/model/builder.h"
#include "host/model/nodes.h"
#include "kernels/warp.h"

namespace vkdba::model {

using graph::Ctx;
using graph::NodeSpec;

// ---- the training graph ----

struct TrainHandles {
  TrainInputs in;
  std::vector<std::pair<std::string, Value>> terms;
  Value disp0, depth_out, warped0, pose_init, pose_out;
};

static TrainHandles build_train_graph(Graph& g, const ModelConfig& cfg) {
  Layers L(g, cfg.seed, true);
  const int B = cfg.batch, S = cfg.sources, H = cfg.height, W = cfg.width;
  const bool ba = cfg.ba != BAMode::Off;
  const int F = ba ? S + 1 : 1;
  TrainHandles h;
  h.in.frames = g.input("frames", {B * F, 3, H, W});
  // Given poses replace the pose network, so its image pairs are not an input then.
  if (!cfg.given_pose) h.in.pairs = g.input("pairs", {B * S, 6, H, W});
  h.in.target = g.input("target", {B, 3, H, W});
  for (int s = 0; s < S; ++s) h.in.sources.push_back(g.input("source_" + std::to_string(s), {B, 3, H, W}));
  h.in.K = g.input("K", {B, 3, 3});

  NetworkInputs ni;
  ni.B = B, ni.S = S, ni.frames = h.in.frames, ni.pairs = h.in.pairs, ni.K = h.in.K;
  if (cfg.given_pose) ni.given_pose = h.in.pose = g.input("pose_given", {B, S, 4, 4});
  ni.earlier = (S + 1) / 2;
  ni.depth_scales = cfg.scales;
  const Networks net = build_networks(L, cfg, ni);
  const std::vector<Value>& disps = net.disps;
  const std::vector<Value>& depth = net.depth;
  const bool at_scale = cfg.loss_at_scale_resolution;
  for (int s = 1; s < cfg.scales && at_scale; ++s) {
    const Shape ds = g.shape(disps[s]);
    h.in.K_scaled.push_back({g.input("K_" + std::to_string(s), {B, 3, 3}), static_cast<int>(ds[2]), static_cast<int>(ds[3])});
  }
  const Value T0 = net.T0, T = net.T;
  const Value D_hat = ba && cfg.synthesis != SynthesisDepth::Network ? net.D : depth[0];

  std::vector<Value> loss_terms;
  // The photometric and smoothness terms of one output scale, from depth D (normalised) and the
  // disparity whose smoothness is penalised.
  auto scale_terms = [&](int s, const std::string& tag, Value D, Value disp) {
    const Shape ds = g.shape(disps[s]);  // a copy: adding values to the graph moves its shapes
    Value img = s == 0 ? h.in.target : L.resize("target_" + std::to_string(s), h.in.target, ops::Resample::Area, ds[2], ds[3]);
    // The images and K the warp sees: the input's, or at this scale's size.
    const bool native = s > 0 && at_scale;
    Value Ks = native ? h.in.K_scaled[s - 1].K : h.in.K;
    std::vector<Value> src = h.in.sources;
    if (native)
      for (int k = 0; k < S; ++k)
        src[k] = L.resize("source_" + std::to_string(k) + "_" + tag, h.in.sources[k], ops::Resample::Area, ds[2], ds[3]);
    ops::PhotometricLossOptions po = cfg.photometric;
    po.weight = 1.0f / cfg.scales;
    const std::string name = "photometric_" + tag;
    // Each warp fused into its photometric map (0.62x the time of warp + map on lavapipe).
    Value l = warp_photometric_loss(g, name, native ? img : h.in.target, src, D, T, Ks, po);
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
  in_ = h.in;
  terms = h.terms;
  disp0 = h.disp0;
  depth_out = h.depth_out;
  warped0 = h.warped0;
  pose_init = h.pose_init;
  pose_out = h.pose_out;
  exec_ = std::make_unique<graph::Executor>(dev, *graph_);
}

void TrainModel::upload(const StepInputs& in) {
  exec_->tensor(in_.frames).upload(in.frames);
  if (in_.pairs.valid()) exec_->tensor(in_.pairs).upload(in.pairs);
  exec_->tensor(in_.target).upload(in.target);
  for (size_t s = 0; s < in_.sources.size(); ++s) exec_->tensor(in_.sources[s]).upload(in.sources.at(s));
  exec_->tensor(in_.K).upload(in.K);
  for (const ScaledK& sk : in_.K_scaled) {
    std::vector<float> k(in.K.size());
    for (size_t b = 0; b * 9 < in.K.size(); ++b) {
      Eigen::Matrix3d K;
      for (int r = 0; r < 9; ++r) K(r / 3, r % 3) = in.K[b * 9 + r];
      const Eigen::Matrix3d Ks = data::scale_intrinsics(K, double(sk.w) / cfg_.width, double(sk.h) / cfg_.height);
      for (int r = 0; r < 9; ++r) k[b * 9 + r] = static_cast<float>(Ks(r / 3, r % 3));
    }
    exec_->tensor(sk.K).upload(k);
  }
  if (in_.pose.valid()) exec_->tensor(in_.pose).upload(in.pose);
}

}  // namespace vkdba::model
