#include "host/model/config.h"

#include <cmath>
#include <sstream>

#include "host/common/error.h"

namespace vkdba::model {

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
    // Auto-masking drops a quarter of the pixels even at the exact geometry of the generated
    // drives; without it the default run's rmse, a1 and pose are better on every seed, and BA
    // off learns at all (docs/results.md, "Auto-masking").
    c.photometric.automask = false;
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

}  // namespace vkdba::model
