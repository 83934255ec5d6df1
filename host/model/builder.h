#pragma once
// The model's networks wired together, the one place that says how (the training graph and
// both inference graphs are built through it):
//   D0 = depth(encoder(I_t)),  T0 = pose(pose_encoder(I_a, I_b)),
//   D, T = ba(fpn(encoder(I_t, I_s)), D0, T0, K)
#include <vector>

#include "host/model/config.h"
#include "host/model/layers.h"

namespace vkdba::model {

// The graph inputs the networks read. A part whose input is left invalid is not built.
struct NetworkInputs {
  int B = 0, S = 0;  // snippets, and sources per snippet
  // [B*F, 3, H, W] normalised: per snippet the target, then, when BA is built, its S sources
  // (F = S + 1; else F = 1). Invalid: no depth network.
  Value frames;
  Value pairs;       // [B*S, 6, H, W] normalised pose-network pairs, in time order
  Value given_pose;  // [B, S, 4, 4] target-to-source poses in place of the pose network (no BA)
  Value K;           // [B, 3, 3], which BA reads
  int earlier = 0;   // the first `earlier` sources precede the target: their pair's pose is inverted
  // How many scales get the normalised depth BA and the warp see (the loss's scales in training;
  // 1 where only BA reads it; 0 for none).
  int depth_scales = 0;
};

struct Networks {
  bool ba = false;           // whether the BA layer was built (the config asks, and poses and frames are there)
  std::vector<Value> enc;    // the shared encoder's five maps over every frame
  std::vector<Value> disps;  // sigmoid disparities at scales 0..3 (scale 0 at the input size)
  // Normalised depth per scale: at the input size from the upsampled disparity, or at the
  // scale's own size (ModelConfig::loss_at_scale_resolution).
  std::vector<Value> depth;
  Value T0;    // [B, S, 4, 4] target-to-source poses of the pose network (or the given ones)
  Value D, T;  // BA's refined depth and poses; without BA, D is invalid and T is T0
};

Networks build_networks(Layers& L, const ModelConfig& cfg, const NetworkInputs& in);

}  // namespace vkdba::model
