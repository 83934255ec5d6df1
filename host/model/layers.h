#pragma once
// Graph-building helpers over the kernels: each adds one node whose forward and backward are
// the op's pair (backward accumulates), with PyTorch-style parameter names so the weights load
// into the same network written in PyTorch (tools/gen_model_golden.py).
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "host/graph/graph.h"
#include "kernels/activation.h"
#include "kernels/resample.h"

namespace vkdba::model {

using graph::Graph;
using graph::Value;

enum class Init {
  KaimingFanOut,  // torchvision ResNet convs: N(0, 2 / (out * k * k))
  TorchDefault,   // nn.Conv2d / nn.Linear default: U(+-1/sqrt(fan_in)) for weight and bias
};

class Layers {
 public:
  Layers(Graph& g, uint64_t seed, bool training) : g_(g), seed_(seed), training_(training) {}
  Graph& graph() { return g_; }
  bool training() const { return training_; }
  const Shape& shape(Value v) const { return g_.shape(v); }

  // bias_init: every bias starts at this value instead of the init's random one.
  Value conv(const std::string& name, Value x, int out_ch, int k, int stride, bool bias, bool reflect = false,
             Init init = Init::TorchDefault, std::optional<float> bias_init = std::nullopt);
  Value batchnorm(const std::string& name, Value x);
  Value act(const std::string& name, Value x, ops::Activation a);
  Value maxpool(const std::string& name, Value x);
  Value add(const std::string& name, Value a, Value b);                // a + b
  Value scale(const std::string& name, Value x, float a, float b = 0);  // a x + b
  Value mul(const std::string& name, Value a, Value b);
  Value resize(const std::string& name, Value x, ops::Resample mode, int64_t H, int64_t W);
  Value concat(const std::string& name, const std::vector<Value>& xs);
  // Channels [c0, c0 + count) of x (a copy; backward adds into that slice of x's gradient).
  Value channels(const std::string& name, Value x, int c0, int count);
  // x [N*F, C, h, w] holds F frames per group n; returns frames [f0, f0+count) of every group
  // as [N, count*C, h, w] (a [N, count, C, h, w] layout; a copy, backward adds into the slice).
  Value frames(const std::string& name, Value x, int F, int f0, int count);
  // x viewed with another shape of the same size (a copy node: activations are not aliased).
  Value reshape(const std::string& name, Value x, const Shape& shape);
  Value global_avgpool(const std::string& name, Value x);
  Value linear(const std::string& name, Value x, int out, bool bias = true);

  // Parameter with deterministic initial values (seeded by the model seed and its name).
  Value param_normal(const std::string& name, const Shape& shape, double stddev);
  Value param_uniform(const std::string& name, const Shape& shape, double bound);
  Value param_const(const std::string& name, const Shape& shape, float v, bool trainable = true);

 private:
  std::vector<float> random(const std::string& name, int64_t n, bool normal, double scale) const;
  Graph& g_;
  uint64_t seed_;
  bool training_;
};

}  // namespace vkdba::model
