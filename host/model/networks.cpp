#include "host/model/networks.h"

namespace vkdba::model {

using ops::Activation;
using ops::Resample;

static Value basic_block(Layers& L, const std::string& name, Value x, int out, int stride) {
  const int in = static_cast<int>(L.shape(x)[1]);
  Value y = L.conv(name + ".conv1", x, out, 3, stride, false, false, Init::KaimingFanOut);
  y = L.act(name + ".relu1", L.batchnorm(name + ".bn1", y), Activation::ReLU);
  y = L.batchnorm(name + ".bn2", L.conv(name + ".conv2", y, out, 3, 1, false, false, Init::KaimingFanOut));
  Value skip = x;
  if (stride != 1 || in != out)
    skip = L.batchnorm(name + ".downsample.1", L.conv(name + ".downsample.0", x, out, 1, stride, false, false, Init::KaimingFanOut));
  return L.act(name + ".relu2", L.add(name + ".add", y, skip), Activation::ReLU);
}

std::vector<Value> resnet18_encoder(Layers& L, const std::string& prefix, Value x, const EncoderConfig& cfg) {
  const std::string p = prefix + ".";
  Value c1 = L.conv(p + "conv1", x, cfg.stem, 7, 2, false, false, Init::KaimingFanOut);
  c1 = L.act(p + "relu", L.batchnorm(p + "bn1", c1), Activation::ReLU);
  std::vector<Value> out = {c1};
  Value y = L.maxpool(p + "maxpool", c1);
  for (int s = 0; s < 4; ++s) {
    const std::string layer = p + "layer" + std::to_string(s + 1);
    y = basic_block(L, layer + ".0", y, cfg.stages[s], s == 0 ? 1 : 2);
    y = basic_block(L, layer + ".1", y, cfg.stages[s], 1);
    out.push_back(y);
  }
  return out;
}

static Value conv_block(Layers& L, const std::string& name, Value x, int out, bool bn) {
  Value y = L.conv(name + ".conv", x, out, 3, 1, true, true);
  if (bn) y = L.batchnorm(name + ".bn", y);
  return L.act(name + ".elu", y, Activation::ELU);
}

std::vector<Value> depth_decoder(Layers& L, const std::string& prefix, const std::vector<Value>& feats, int64_t H,
                                 int64_t W, const DecoderConfig& cfg) {
  const std::string p = prefix + ".";
  std::vector<Value> disps(4);
  Value x = feats.at(4), coarse_logit;
  for (int i = 4; i >= 0; --i) {
    const std::string up = p + "upconv_" + std::to_string(i);
    x = conv_block(L, up + "_0", x, cfg.ch[i], cfg.batchnorm);
    // Upsample to the skip's exact size (any input size works, not only multiples of 32).
    const int64_t th = i > 0 ? L.shape(feats[i - 1])[2] : H, tw = i > 0 ? L.shape(feats[i - 1])[3] : W;
    x = L.resize(up + "_up", x, Resample::Nearest, th, tw);
    if (i > 0) x = L.concat(up + "_cat", {x, feats[i - 1]});
    x = conv_block(L, up + "_1", x, cfg.ch[i], cfg.batchnorm);
    if (i < 4) {
      const std::string d = p + "dispconv_" + std::to_string(i);
      const bool residual = cfg.residual_heads && i < 3;
      // A residual head starts at zero bias: the sum starts where the coarsest head does.
      Value logit = L.conv(d, x, 1, 3, 1, true, true, Init::TorchDefault, residual ? std::optional<float>(0.0f) : cfg.head_bias);
      if (residual) {
        const Shape ls = L.shape(logit);  // a copy: adding values to the graph moves its shapes
        logit = L.add(d + ".residual", logit, L.resize(d + ".coarse", coarse_logit, Resample::Bilinear, ls[2], ls[3]));
      }
      coarse_logit = logit;
      disps[i] = L.act(d + ".sigmoid", logit, Activation::Sigmoid);
    }
  }
  return disps;
}

std::vector<Value> feature_pyramid(Layers& L, const std::string& prefix, const std::vector<Value>& c, int ch) {
  if (c.size() != 4) fail("feature_pyramid '", prefix, "' takes 4 maps, got ", c.size());
  const std::string p = prefix + ".";
  std::vector<Value> f(3);
  Value top = c[3];
  for (int j = 2; j >= 0; --j) {
    const std::string n = p + "merge_" + std::to_string(j + 1);
    Value up = L.resize(n + "_up", top, Resample::Bilinear, L.shape(c[j])[2], L.shape(c[j])[3]);
    f[j] = L.conv(n, L.concat(n + "_cat", {up, c[j]}), ch, 3, 1, true);
    top = f[j];
  }
  return f;
}

Value pose_decoder(Layers& L, const std::string& prefix, Value feat, int ch, float translation_gain) {
  const std::string p = prefix + ".";
  Value y = L.act(p + "squeeze_relu", L.conv(p + "squeeze", feat, ch, 1, 1, true), Activation::ReLU);
  y = L.act(p + "pose_0_relu", L.conv(p + "pose_0", y, ch, 3, 1, true), Activation::ReLU);
  y = L.act(p + "pose_1_relu", L.conv(p + "pose_1", y, ch, 3, 1, true), Activation::ReLU);
  y = L.conv(p + "pose_2", y, 6, 1, 1, true);
  y = L.global_avgpool(p + "mean", y);
  if (translation_gain != 1.0f) {
    Value t = L.scale(p + "translation_gain", L.channels(p + "translation", y, 0, 3), translation_gain);
    y = L.concat(p + "gained", {t, L.channels(p + "rotation", y, 3, 3)});
  }
  return L.reshape(p + "vec", y, {L.shape(y)[0], 6});
}

}  // namespace vkdba::model
