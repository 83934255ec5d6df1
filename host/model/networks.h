#pragma once
// The networks, written as graph builders over Layers:
//  - resnet18_encoder: 7x7/2 stem + BN + ReLU, 3x3/2 max pool, 4 stages of 2 basic blocks;
//    returns the five feature maps (stem at 1/2, stages at 1/4 .. 1/32), as Monodepth2 does.
//  - depth_decoder: Monodepth2's decoder (reflection-padded 3x3 convs, ELU, nearest upsampling
//    to the skip's exact size, skip concatenation, sigmoid disparity heads at 4 scales).
//  - feature_pyramid: top-down from stage outputs, bilinear x2 to the finer map's exact size,
//    concat, 3x3 conv: features at 1/2, 1/4 and 1/8 of the input for the BA layer.
//  - pose_decoder: Monodepth2's pose decoder to one 6-vector per frame pair.
#include <array>
#include <optional>
#include <string>
#include <vector>

#include "host/model/layers.h"

namespace vkdba::model {

struct EncoderConfig {
  int stem = 64;
  std::array<int, 4> stages = {64, 128, 256, 512};
};

// x [N, C, H, W] (already normalised). Returns {stem, layer1, layer2, layer3, layer4}.
std::vector<Value> resnet18_encoder(Layers& L, const std::string& prefix, Value x, const EncoderConfig& cfg);

struct DecoderConfig {
  std::array<int, 5> ch = {16, 32, 64, 128, 256};
  bool batchnorm = false;  // BN after each decoder conv but the disparity heads
  // The disparity heads' initial bias (the sigmoid's logit); unset: PyTorch's random init.
  std::optional<float> head_bias;
  // Residual heads: each finer head's logit adds to the bilinear upsampling of the next coarser
  // one's, so the finest disparity (the one evaluated) inherits what the coarse heads learn
  // first, and its own head only corrects. Off: Monodepth2's independent heads.
  bool residual_heads = false;
};

// feats: the encoder's five maps; H, W: the input size. Returns the sigmoid disparities at
// scales 0..3 (scale s at the decoder's level s: the input size for s = 0).
std::vector<Value> depth_decoder(Layers& L, const std::string& prefix, const std::vector<Value>& feats, int64_t H,
                                 int64_t W, const DecoderConfig& cfg);

// c: {C1 (1/2), C2 (1/4), C3 (1/8), C4 (1/16)}. Returns {F1 (1/2), F2 (1/4), F3 (1/8)}, `ch`
// channels each.
std::vector<Value> feature_pyramid(Layers& L, const std::string& prefix, const std::vector<Value>& c, int ch);

// The last encoder map [N, C, h, w] -> [N, 6] pose vectors (tx, ty, tz, rx, ry, rz), before
// the 0.01 scale that ops::pose_vec_forward applies.
Value pose_decoder(Layers& L, const std::string& prefix, Value feat, int ch = 256, float translation_gain = 1.0f);

}  // namespace vkdba::model
