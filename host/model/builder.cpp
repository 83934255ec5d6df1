#include "host/model/builder.h"

#include "host/model/nodes.h"

namespace vkdba::model {

// The depth CNN's disparity -> the depth BA and the warp see.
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

Networks build_networks(Layers& L, const ModelConfig& cfg, const NetworkInputs& in) {
  Graph& g = L.graph();
  const int B = in.B, S = in.S, H = cfg.height, W = cfg.width;
  const bool pose = in.pairs.valid() || in.given_pose.valid();
  Networks n;
  n.ba = cfg.ba != BAMode::Off && pose && in.frames.valid();
  if (in.given_pose.valid() && n.ba) fail("given poses (a diagnostic) need the BA layer off");
  const int F = n.ba ? S + 1 : 1;
  if (n.ba && !in.K.valid()) fail("the BA layer needs the intrinsics K as an input");

  if (in.frames.valid()) {
    if (g.shape(in.frames)[0] != int64_t(B) * F)
      fail("the networks' frames ", shape_text(g.shape(in.frames)), " are not ", B, "x", F, " images");
    // The shared encoder over the target (and, with BA, every source frame); D0 = depth(I_t).
    n.enc = resnet18_encoder(L, "encoder", in.frames, cfg.encoder);
    std::vector<Value> tfeat = n.enc;
    if (n.ba)
      for (int i = 0; i < 5; ++i) tfeat[i] = L.frames("encoder.target_" + std::to_string(i), n.enc[i], F, 0, 1);
    n.disps = depth_decoder(L, "depth", tfeat, H, W, cfg.decoder_config());
  }
  // T0 = pose(I_t, I_s), one pair per source.
  if (in.given_pose.valid()) {
    n.T0 = in.given_pose;
  } else if (in.pairs.valid()) {
    std::vector<Value> penc = resnet18_encoder(L, "pose_encoder", in.pairs, cfg.pose_encoder);
    n.T0 = pose_vec(g, "pose_vec", pose_decoder(L, "pose", penc[4], cfg.pose_channels, cfg.translation_scale / 0.01f), B, S);
    n.T0 = target_to_source_poses(L, "pose_order", n.T0, in.earlier);
  }

  const bool at_scale = cfg.loss_at_scale_resolution;
  for (int s = 0; s < in.depth_scales; ++s) {
    const std::string name = "depth_" + std::to_string(s);
    Value d = s == 0 || at_scale ? n.disps.at(s) : L.resize(name + ".up", n.disps.at(s), ops::Resample::Bilinear, H, W);
    n.depth.push_back(normalised_depth(g, name, d, cfg));
  }
  n.T = n.T0;
  if (n.ba) {
    if (n.depth.empty()) fail("the BA layer needs the normalised depth of scale 0 (depth_scales >= 1)");
    Value D0 = cfg.ba_depth_gradient ? n.depth[0] : stop_gradient(g, "ba.depth_in", n.depth[0]);
    BAOut r = ba_stage(g, L, cfg, n.enc, F, S, D0, n.T0, in.K);
    n.D = r.D;
    n.T = r.T;
  }
  return n;
}

}  // namespace vkdba::model
