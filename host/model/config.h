#pragma once
// The model's configuration: every choice of the networks, the BA layer and the loss, the
// presets that own their defaults, and the checkpoint metadata that pins them.
#include <array>
#include <map>
#include <string>

#include "host/model/networks.h"
#include "kernels/ba_options.h"
#include "kernels/photometric.h"

namespace vkdba::model {

// Each option's names in its enum's order (the command line offers these).
enum class BAMode { Off, On, Prior };
inline constexpr std::array<const char*, 3> kBAModeNames = {"off", "on", "prior"};

// How the depth CNN's depth is normalised before BA and view synthesis (translations then live
// in those units): DepthMean divides depth by its per-image mean (the BA layer's documented reading, docs/ba-layer.md);
// DispMean divides the disparity (1 / depth) by its per-image mean (DDVO's code); None uses the
// depth as it is (Monodepth2).
enum class DepthNorm { DepthMean, DispMean, None };
inline constexpr std::array<const char*, 3> kDepthNormNames = {"depth", "disp", "none"};
const char* depth_norm_name(DepthNorm n);
DepthNorm parse_depth_norm(const std::string& s);  // "depth" | "disp" | "none"
// With BA, the depth of the scale-0 view synthesis: the BA-refined depth (docs/ba-layer.md), the depth
// CNN's own (the refined poses either way), or both, as two terms.
enum class SynthesisDepth { Refined, Network, Both };
inline constexpr std::array<const char*, 3> kSynthesisDepthNames = {"refined", "network", "both"};
const char* synthesis_depth_name(SynthesisDepth s);
SynthesisDepth parse_synthesis_depth(const std::string& s);  // "refined" | "network" | "both"
const char* ba_mode_name(BAMode m);
BAMode parse_ba_mode(const std::string& s);  // "off" | "on" | "prior"
// The networks' input normalisation, (x - mean_c) / std_c: Monodepth2's 0.45 / 0.225 on every
// channel, or ImageNet's per-channel statistics, which torchvision's ResNet-18 weights were
// trained with (host/model/pretrained.h).
enum class InputNorm { Monodepth2, ImageNet };
inline constexpr std::array<const char*, 2> kInputNormNames = {"monodepth2", "imagenet"};
const char* input_norm_name(InputNorm n);
InputNorm parse_input_norm(const std::string& s);  // "monodepth2" | "imagenet"
struct ImageNorm {
  std::array<float, 3> mean, std;
};
// InputNorm::Monodepth2's statistics: (x - 0.45) / 0.225.
constexpr float kImageMean = 0.45f, kImageStd = 0.225f;
ImageNorm image_norm(InputNorm n);
// src, dst: n images [3, H, W] (hw = H * W); dst may be src.
void normalise_images(const float* src, float* dst, size_t n, size_t hw, InputNorm norm);

// Monodepth2's choice: per-pixel minimum over sources with auto-masking of static pixels.
inline ops::PhotometricLossOptions default_photometric() {
  ops::PhotometricLossOptions o;
  o.reduce = ops::SourceReduce::Min;
  o.automask = true;
  o.identity_noise = 1e-5f;
  return o;
}

struct ModelConfig {
  std::string preset = "cpu";
  int height = 64, width = 192, batch = 4;
  int sources = 2;  // source frames per snippet (3-frame snippets: the target's neighbours)
  EncoderConfig encoder{16, {32, 64, 128, 256}};
  DecoderConfig decoder{{8, 16, 32, 64, 128}, false};
  EncoderConfig pose_encoder{16, {32, 64, 128, 256}};
  int pose_channels = 64;
  int feature_channels = 16;  // FPN channels: the BA layer's C
  // BA on with the layer's depth prior at mu = 10: the per-pixel refinement otherwise fits the
  // photometric loss itself and takes up the signal the depth CNN should learn from. Over full
  // runs mu 1 and 10 beat the paper's mu 0 on every seed (docs/results.md, "Ablations").
  BAMode ba = BAMode::Prior;
  BAOptions ba_options;       // levels, iterations, ...; depth_prior is set by BAMode::Prior
  double prior_weight = 10;   // mu of the depth prior in BAMode::Prior
  // Whether the loss's gradient reaches the depth CNN through the BA layer. Off, the layer
  // reads the CNN's depth as a constant: the refined poses and depth still train the pose
  // network and the features, and the CNN learns only from the terms that use its own depth
  // (synthesis Network or Both). An ablation of the unrolled LM's depth gradient.
  bool ba_depth_gradient = true;
  float min_depth = 0.1f, max_depth = 100.0f;
  // The depth the disparity heads start at (their bias; see decoder_config). Monodepth2's
  // random bias starts the sigmoid near 0.5: depth ~0.2, within 2x of min_depth, so a scene
  // whose near ground must be 3-4x nearer than its middle has to push everything else far
  // first. kInitDepthGeometric starts at sqrt(min_depth * max_depth), with room both ways;
  // 0 keeps Monodepth2's random bias.
  static constexpr float kInitDepthGeometric = -1.0f;
  float init_depth = kInitDepthGeometric;
  // With BA, which depth the scale-0 view synthesis uses. The refined depth is free per pixel:
  // on one batch it reaches a lower photometric error than the exact geometry while its abs_rel
  // grows (vkdba_overfit), so the CNN learns from a target that is not the scene.
  SynthesisDepth synthesis = SynthesisDepth::Refined;
  float translation_scale = 0.01f;  // t = translation_scale * v
  DepthNorm depth_norm = DepthNorm::DepthMean;  // what BA and the warp see (see DepthNorm)
  InputNorm input_norm = InputNorm::Monodepth2;
  int scales = 4;
  // Where the photometric term of scales 1-3 is computed: at the input size from the upsampled
  // disparity (Monodepth2), or at the scale's own size on area-downsampled images and scaled K
  // (Monodepth, SfMLearner), whose wider basin reaches flows of several input pixels.
  bool loss_at_scale_resolution = false;
  float smoothness_weight = 1e-3f;
  // 1: Monodepth2's first differences; 2: second differences, which leave a ground plane's
  // disparity (linear in the row) unpenalised, as SfMLearner and GeoNet do.
  int smoothness_order = 1;
  ops::PhotometricLossOptions photometric = default_photometric();
  uint64_t seed = 0;
  // Diagnostics only: the poses come from StepInputs::pose instead of the pose network (BA off),
  // e.g. the generator's exact ones, to see how fast depth alone learns.
  bool given_pose = false;

  // The depth decoder's config with the heads' bias from init_depth.
  DecoderConfig decoder_config() const;
  // Every field as text, for checkpoint metadata; a checkpoint of another config is refused.
  std::map<std::string, std::string> to_metadata() const;
};

ModelConfig preset_config(const std::string& name);  // "cpu" | "paper" | "tiny" (tests)

}  // namespace vkdba::model
