#include "host/model/pretrained.h"

#include <set>

namespace vkdba::model {

namespace {

const EncoderConfig kResNet18{64, {64, 128, 256, 512}};

bool is_resnet18(const EncoderConfig& e) { return e.stem == kResNet18.stem && e.stages == kResNet18.stages; }

std::string widths(const EncoderConfig& e) {
  std::string s = "stem " + std::to_string(e.stem) + ", stages ";
  for (size_t i = 0; i < e.stages.size(); ++i) s += (i ? "," : "") + std::to_string(e.stages[i]);
  return s;
}

void add_batchnorm(std::vector<std::pair<std::string, Shape>>& out, const std::string& name, int64_t c) {
  for (const char* p : {"weight", "bias", "running_mean", "running_var"}) out.push_back({name + "." + p, {c}});
}

// Tensors torchvision's resnet18 holds that the encoder has no use for.
bool ignored(const std::string& name) {
  const std::string counter = "num_batches_tracked";
  return name.rfind("fc.", 0) == 0 ||
         (name.size() >= counter.size() && name.compare(name.size() - counter.size(), counter.size(), counter) == 0);
}

}  // namespace

std::vector<std::pair<std::string, Shape>> resnet18_tensor_shapes(int in_channels) {
  std::vector<std::pair<std::string, Shape>> out;
  out.push_back({"conv1.weight", {kResNet18.stem, in_channels, 7, 7}});
  add_batchnorm(out, "bn1", kResNet18.stem);
  int64_t cin = kResNet18.stem;
  for (int s = 0; s < 4; ++s) {
    const int64_t c = kResNet18.stages[s];
    for (int b = 0; b < 2; ++b) {
      const std::string blk = "layer" + std::to_string(s + 1) + "." + std::to_string(b);
      const int64_t in = b == 0 ? cin : c;
      out.push_back({blk + ".conv1.weight", {c, in, 3, 3}});
      add_batchnorm(out, blk + ".bn1", c);
      out.push_back({blk + ".conv2.weight", {c, c, 3, 3}});
      add_batchnorm(out, blk + ".bn2", c);
      if (b == 0 && s > 0) {
        out.push_back({blk + ".downsample.0.weight", {c, in, 1, 1}});
        add_batchnorm(out, blk + ".downsample.1", c);
      }
    }
    cin = c;
  }
  return out;
}

int load_pretrained_resnet18(graph::ParamStore& params, const ModelConfig& cfg, const std::string& path) {
  return load_pretrained_resnet18(params, cfg, read_safetensors(path));
}

int load_pretrained_resnet18(graph::ParamStore& params, const ModelConfig& cfg, const TensorFile& file) {
  const std::string src = file.source.empty() ? "memory" : file.source;
  const bool pose = !cfg.given_pose;  // given poses replace the pose network
  if (!is_resnet18(cfg.encoder) || (pose && !is_resnet18(cfg.pose_encoder)))
    fail("the ResNet-18 weights in ", src, " need encoders of ResNet-18's widths (", widths(kResNet18), "); the '",
         cfg.preset, "' preset's depth encoder has ", widths(cfg.encoder), " and its pose encoder ", widths(cfg.pose_encoder),
         " (the paper preset has ResNet-18's)");
  if (!params.allocated()) fail("load the weights of ", src, " after the model's parameters are allocated");

  // Every tensor must be one of ResNet-18's, of its shape, and every one of those present.
  const auto shapes = resnet18_tensor_shapes(3);
  std::set<std::string> known;
  for (auto& [name, shape] : shapes) known.insert(name);
  for (auto& [name, t] : file.tensors)
    if (!known.count(name) && !ignored(name))
      fail("tensor '", name, "' in ", src, " is not one of torchvision's ResNet-18 (fc.* and *.num_batches_tracked are ignored)");
  for (auto& [name, shape] : shapes) file.get(name, shape);

  std::vector<std::string> prefixes = {"encoder"};
  if (pose) prefixes.push_back("pose_encoder");
  int written = 0;
  for (const std::string& prefix : prefixes) {
    for (auto& [name, shape] : shapes) {
      const std::string pname = prefix + "." + name;
      const int i = params.find(pname);
      if (i < 0) fail("the model has no parameter '", pname, "' for tensor '", name, "' of ", src);
      std::vector<float> v = file.get(name).data;
      Shape want = shape;
      if (name == "conv1.weight" && prefix == "pose_encoder") {
        want[1] = 6;
        // [64, 3, 7, 7] -> [64, 6, 7, 7]: each frame's channels get half the image's filter.
        const size_t k = 3 * 7 * 7;
        std::vector<float> w(2 * v.size());
        for (size_t o = 0; o < v.size() / k; ++o)
          for (size_t f = 0; f < 2; ++f)
            for (size_t j = 0; j < k; ++j) w[(2 * o + f) * k + j] = v[o * k + j] / 2;
        v = std::move(w);
      }
      const graph::ParamEntry& e = params.entry(i);
      if (e.shape != want)
        fail("parameter '", pname, "' is ", shape_text(e.shape), ", not ", shape_text(want), " as tensor '", name, "' of ",
             src, " needs");
      params.value(i).upload(v);
      if (params.ema().defined()) params.ema().view(e.offset, e.shape).upload(v);
      ++written;
    }
  }
  return written;
}

}  // namespace vkdba::model
