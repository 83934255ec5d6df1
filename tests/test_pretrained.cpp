// Pretrained weights: torchvision's ResNet-18 (converted to safetensors) loaded into both of the
// model's encoders gives torchvision's features (tests/data/pretrained_golden.safetensors from
// tools/gen_pretrained_golden.py); bad files and narrow models are refused naming the tensor,
// file or widths; the input normalisation is a config choice carried in the checkpoint's
// metadata, with the default unchanged.
#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdint>

#include "host/graph/graph.h"
#include "host/model/pretrained.h"
#include "kernels/ba.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::graph;
using namespace vkdba::model;
using namespace vkdba::testing;

namespace {

// The generator's values (tools/gen_pretrained_golden.py weight_values): FNV-1a of the name,
// splitmix64 of the index, scaled per kind of tensor.
uint64_t fnv1a64(const std::string& s) {
  uint64_t h = 0xCBF29CE484222325ull;
  for (unsigned char c : s) h = (h ^ c) * 0x100000001B3ull;
  return h;
}

std::vector<float> weight_values(const std::string& name, const Shape& shape) {
  const int64_t n = shape_numel(shape);
  std::vector<float> v(static_cast<size_t>(n), 0.0f);
  auto ends = [&](const std::string& s) { return name.size() >= s.size() && name.compare(name.size() - s.size(), s.size(), s) == 0; };
  if (ends("num_batches_tracked")) return v;
  const uint64_t h = fnv1a64(name);
  for (int64_t i = 0; i < n; ++i) {
    uint64_t z = h + static_cast<uint64_t>(i + 1) * 0x9E3779B97F4A7C15ull;
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    z ^= z >> 31;
    const double u = static_cast<double>(z >> 40) / 16777216.0 * 2 - 1;
    double x;
    if (shape.size() == 4) x = std::sqrt(6.0 / static_cast<double>(shape[1] * shape[2] * shape[3])) * u;
    else if (ends("running_var")) x = 1 + 0.5 * u;
    else if (ends("running_mean")) x = 0.1 * u;
    else if (name.rfind("fc.", 0) == 0) x = 0.01 * u;
    else if (ends("weight")) x = 1 + 0.2 * u;
    else x = 0.1 * u;
    v[static_cast<size_t>(i)] = static_cast<float>(x);
  }
  return v;
}

// torchvision's state dict under the names and shapes the golden file lists.
TensorFile torchvision_state(const TensorFile& golden) {
  TensorFile f;
  for (auto& e : nlohmann::json::parse(golden.metadata.at("state_dict"))) {
    const std::string name = e[0].get<std::string>();
    const Shape shape = e[1].get<Shape>();
    f.tensors[name] = {shape, weight_values(name, shape)};
  }
  return f;
}

ModelConfig resnet18_config() {
  ModelConfig cfg = preset_config("paper");
  cfg.input_norm = InputNorm::ImageNet;
  return cfg;
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "(no error)";
}

}  // namespace

class PretrainedTest : public VkTest {};

TEST_F(PretrainedTest, EncodersMatchTorchvision) {
  const TensorFile golden = read_safetensors(test_data("pretrained_golden.safetensors"));
  const HostTensor& image = golden.get("input.image");
  const int64_t B = image.shape[0], H = image.shape[2], W = image.shape[3];
  TempDir tmp("pretrained");
  const std::string path = tmp / "resnet18.safetensors";
  write_safetensors(path, torchvision_state(golden));

  const ModelConfig cfg = resnet18_config();
  ParamStore ps;
  Graph g(ps);
  Layers L(g, 0, false);
  Value img = g.input("image", {B, 3, H, W}), pair = g.input("pair", {1, 6, H, W});
  auto enc = resnet18_encoder(L, "encoder", img, cfg.encoder);
  auto penc = resnet18_encoder(L, "pose_encoder", pair, cfg.pose_encoder);
  for (int i = 0; i < 5; ++i) g.keep(enc[i]), g.keep(penc[i]);
  ExecutorOptions eo;
  eo.backward = false;
  Executor ex(dev, g, eo);
  EXPECT_EQ(load_pretrained_resnet18(ps, cfg, path), 2 * static_cast<int>(resnet18_tensor_shapes().size()));

  // The model's own normalisation of [0,1] images; the pair is (image 0, image 1).
  std::vector<float> x(image.data.size());
  const size_t plane = static_cast<size_t>(3 * H * W);
  normalise_images(image.data.data(), x.data(), B, H * W, cfg.input_norm);
  ex.tensor(img).upload(x);
  ex.tensor(pair).upload(std::vector<float>(x.begin(), x.begin() + 2 * plane));
  Recorder rec(dev);
  ex.record(rec);
  rec.run();
  for (int i = 0; i < 5; ++i) {
    const std::string k = std::to_string(i);
    EXPECT_CLOSE(ex.tensor(enc[i]).download(), to_double(golden.get("out.encoder." + k, g.shape(enc[i])).data), 1e-4)
        << "depth encoder map " << i;
    EXPECT_CLOSE(ex.tensor(penc[i]).download(), to_double(golden.get("out.pose_encoder." + k, g.shape(penc[i])).data), 1e-4)
        << "pose encoder map " << i;
  }
}

// The weights land in the model's parameters (and its weight average) under vkdba's names.
TEST_F(PretrainedTest, FillsTheModelAndItsAverage) {
  const TensorFile golden = read_safetensors(test_data("pretrained_golden.safetensors"));
  TensorFile f = torchvision_state(golden);
  const ModelConfig cfg = resnet18_config();
  ParamStore ps;
  register_parameters(ps, cfg);
  ps.allocate(dev);
  ps.enable_ema();
  load_pretrained_resnet18(ps, cfg, f);
  const int i = ps.find("encoder.layer3.0.downsample.1.running_var");
  ASSERT_GE(i, 0);
  const auto& want = f.get("layer3.0.downsample.1.running_var").data;
  EXPECT_EQ(ps.value(i).download(), want);
  const auto& e = ps.entry(i);
  EXPECT_EQ(ps.ema().view(e.offset, e.shape).download(), want);
  // The pose stem: the image's filter over each frame, halved.
  const auto w3 = f.get("conv1.weight").data, w6 = ps.value("pose_encoder.conv1.weight").download();
  ASSERT_EQ(w6.size(), 2 * w3.size());
  EXPECT_EQ(w6[0], w3[0] / 2);
  EXPECT_EQ(w6[147 + 5], w3[5] / 2);             // output 0, frame 1, channel 0
  EXPECT_EQ(w6[294 + 147 + 50], w3[147 + 50] / 2);  // output 1, frame 1, channel 1
  // Untouched: the decoder keeps its initialisation.
  EXPECT_GE(ps.find("depth.dispconv_0.weight"), 0);
}

TEST_F(PretrainedTest, RefusesBadFilesAndNarrowModels) {
  const TensorFile golden = read_safetensors(test_data("pretrained_golden.safetensors"));
  const TensorFile good = torchvision_state(golden);
  const ModelConfig cfg = resnet18_config();
  ParamStore ps;
  register_parameters(ps, cfg);
  EXPECT_NE(error_of([&] { load_pretrained_resnet18(ps, cfg, good); }).find("after the model's parameters are allocated"),
            std::string::npos);
  ps.allocate(dev);

  TensorFile missing = good;
  missing.source = "r18.safetensors";
  missing.tensors.erase("layer3.1.bn2.running_var");
  EXPECT_EQ(error_of([&] { load_pretrained_resnet18(ps, cfg, missing); }),
            "tensor 'layer3.1.bn2.running_var' missing in r18.safetensors");
  TensorFile extra = good;
  extra.source = "r18.safetensors";
  extra.tensors["layer5.0.conv1.weight"] = {{1}, {0.0f}};
  EXPECT_EQ(error_of([&] { load_pretrained_resnet18(ps, cfg, extra); }),
            "tensor 'layer5.0.conv1.weight' in r18.safetensors is not one of torchvision's ResNet-18 (fc.* and "
            "*.num_batches_tracked are ignored)");
  TensorFile shaped = good;
  shaped.source = "r18.safetensors";
  shaped.tensors["layer2.0.downsample.0.weight"] = {{128, 64, 3, 3}, std::vector<float>(128 * 64 * 9)};
  EXPECT_EQ(error_of([&] { load_pretrained_resnet18(ps, cfg, shaped); }),
            "tensor 'layer2.0.downsample.0.weight' in r18.safetensors has shape [128,64,3,3], expected [128,64,1,1]");
  EXPECT_NE(error_of([&] { load_pretrained_resnet18(ps, cfg, test_data("no_such_file.safetensors")); }).find("cannot open"),
            std::string::npos);

  // The cpu preset's encoders are narrower than ResNet-18's: refused before anything is read.
  const ModelConfig cpu = preset_config("cpu");
  ParamStore small;
  TensorFile named = good;
  named.source = "r18.safetensors";
  EXPECT_EQ(error_of([&] { load_pretrained_resnet18(small, cpu, named); }),
            "the ResNet-18 weights in r18.safetensors need encoders of ResNet-18's widths (stem 64, stages "
            "64,128,256,512); the 'cpu' preset's depth encoder has stem 16, stages 32,64,128,256 and its pose encoder "
            "stem 16, stages 32,64,128,256 (the paper preset has ResNet-18's)");
}

// The normalisation is saved with the run: the default keeps the metadata and the numbers of
// runs from before the option; ImageNet's changes the encoder's entry, so neither checkpoint
// loads into the other's model.
TEST(InputNorm, DefaultUnchangedAndImageNetRecorded) {
  ModelConfig cfg = preset_config("cpu");
  EXPECT_EQ(cfg.input_norm, InputNorm::Monodepth2);
  EXPECT_EQ(cfg.to_metadata().at("model.encoder"), "16;32,64,128,256");
  cfg.input_norm = InputNorm::ImageNet;
  EXPECT_EQ(cfg.to_metadata().at("model.encoder"), "16;32,64,128,256;imagenet-input");
  EXPECT_EQ(parse_input_norm(input_norm_name(InputNorm::ImageNet)), InputNorm::ImageNet);
  EXPECT_EQ(error_of([] { parse_input_norm("torch"); }), "unknown input normalisation 'torch' (monodepth2 or imagenet)");

  const std::vector<float> img = random_floats(3 * 5 * 7, 3, 0.0f, 1.0f);
  std::vector<float> a(img.size()), b(img.size());
  normalise_images(img.data(), a.data(), 1, 35, InputNorm::Monodepth2);
  normalise_images(img.data(), b.data(), 1, 35, InputNorm::ImageNet);
  for (size_t i = 0; i < img.size(); ++i) {
    EXPECT_EQ(a[i], (img[i] - kImageMean) / kImageStd);  // bit for bit the former formula
    const float m[] = {0.485f, 0.456f, 0.406f}, s[] = {0.229f, 0.224f, 0.225f};
    EXPECT_EQ(b[i], (img[i] - m[i / 35]) / s[i / 35]);
  }
}

// The BA layer's MLP initialisation that tools/import_monodepth2.py writes for a model without
// one is the op's own, bit for bit.
TEST(PretrainedTools, BaMlpInitMatchesTheOp) {
  const TensorFile golden = read_safetensors(test_data("pretrained_golden.safetensors"));
  const std::vector<double> want = ops::ba_mlp_init(4, 17);
  const HostTensor& got = golden.get("ba_mlp_init.c4_seed17", {static_cast<int64_t>(want.size())});
  for (size_t i = 0; i < want.size(); ++i) ASSERT_EQ(got.data[i], static_cast<float>(want[i])) << "element " << i;
}
