#include "host/model/layers.h"

#include <cmath>
#include <functional>
#include <random>

#include "kernels/avgpool.h"
#include "kernels/basic.h"
#include "kernels/batchnorm.h"
#include "kernels/concat.h"
#include "kernels/conv2d.h"
#include "kernels/linear.h"
#include "kernels/maxpool.h"

namespace vkdba::model {

using graph::Ctx;
using graph::NodeSpec;

std::vector<float> Layers::random(const std::string& name, int64_t n, bool normal, double scale) const {
  // Seeded by (model seed, name): adding a layer never changes another layer's initial values.
  std::mt19937_64 rng(seed_ * 0x9E3779B97F4A7C15ull ^ std::hash<std::string>{}(name));
  std::vector<float> v(static_cast<size_t>(n));
  if (normal) {
    std::normal_distribution<double> d(0.0, scale);
    for (auto& x : v) x = static_cast<float>(d(rng));
  } else {
    std::uniform_real_distribution<double> d(-scale, scale);
    for (auto& x : v) x = static_cast<float>(d(rng));
  }
  return v;
}

Value Layers::param_normal(const std::string& name, const Shape& shape, double stddev) {
  return g_.param(name, shape, random(name, shape_numel(shape), true, stddev));
}
Value Layers::param_uniform(const std::string& name, const Shape& shape, double bound) {
  return g_.param(name, shape, random(name, shape_numel(shape), false, bound));
}
Value Layers::param_const(const std::string& name, const Shape& shape, float v, bool trainable) {
  return g_.param(name, shape, std::vector<float>(static_cast<size_t>(shape_numel(shape)), v), trainable);
}

Value Layers::conv(const std::string& name, Value x, int out_ch, int k, int stride, bool bias, bool reflect, Init init,
                   std::optional<float> bias_init) {
  const Shape xs = shape(x);  // a copy: adding the weights to the graph moves its shapes
  if (xs.size() != 4) fail("conv '", name, "': input '", g_.desc(x).name, "' is ", shape_text(xs), ", not NCHW");
  const int64_t cin = xs[1];
  const Shape ws = {out_ch, cin, k, k};
  Value w, b;
  if (init == Init::KaimingFanOut) w = param_normal(name + ".weight", ws, std::sqrt(2.0 / (out_ch * k * k)));
  else w = param_uniform(name + ".weight", ws, 1.0 / std::sqrt(static_cast<double>(cin * k * k)));
  if (bias && bias_init) b = param_const(name + ".bias", {out_ch}, *bias_init);
  else if (bias) b = param_uniform(name + ".bias", {out_ch}, 1.0 / std::sqrt(static_cast<double>(cin * k * k)));
  ops::Conv2dParams p;
  p.stride = stride;
  p.pad = k / 2;
  p.reflect = reflect;
  std::vector<Value> ins = {x, w};
  if (bias) ins.push_back(b);
  Value y = g_.value(name + ".out", ops::conv2d_output_shape(xs, ws, p));
  NodeSpec n{name, "conv2d", ins, {y},
             [=](const Ctx& c) { ops::conv2d_forward(c.rec, c.t(x), c.t(w), bias ? c.t(b) : Tensor{}, c.t(y), p); },
             [=](const Ctx& c) {
               ops::conv2d_backward(c.rec, c.t(x), c.t(w), c.g(y), c.g(x), c.g(w), bias ? c.g(b) : Tensor{}, p,
                                    &c.scratch);
             },
             std::vector<Value>{x, w}};
  g_.add(std::move(n));
  return y;
}

Value Layers::batchnorm(const std::string& name, Value x) {
  const int64_t C = shape(x).at(1);
  Value gamma = param_const(name + ".weight", {C}, 1.0f), beta = param_const(name + ".bias", {C}, 0.0f);
  Value rm = param_const(name + ".running_mean", {C}, 0.0f, false);
  Value rv = param_const(name + ".running_var", {C}, 1.0f, false);
  Value y = g_.value(name + ".out", shape(x)), save = g_.value(name + ".save", {2, C});
  ops::BatchNormParams p;
  p.training = training_;
  const bool tr = training_;
  NodeSpec n{name, "batchnorm", {x, gamma, beta, rm, rv}, {y, save},
             [=](const Ctx& c) {
               ops::batchnorm_forward(c.rec, c.t(x), c.t(gamma), c.t(beta), c.t(rm), c.t(rv), c.t(y), c.t(save), p);
             },
             [=](const Ctx& c) {
               ops::batchnorm_backward(c.rec, c.t(x), c.t(gamma), c.t(save), c.g(y), c.g(x), c.g(gamma), c.g(beta), tr);
             },
             std::vector<Value>{x, gamma, save}};
  g_.add(std::move(n));
  return y;
}

Value Layers::act(const std::string& name, Value x, ops::Activation a) {
  Value y = g_.value(name + ".out", shape(x));
  static const char* kNames[] = {"relu", "elu", "sigmoid"};
  NodeSpec n{name, kNames[static_cast<int>(a)], {x}, {y},
             [=](const Ctx& c) { ops::activation_forward(c.rec, a, c.t(x), c.t(y)); },
             [=](const Ctx& c) { ops::activation_backward(c.rec, a, c.t(y), c.g(y), c.g(x)); },
             std::vector<Value>{y}};
  g_.add(std::move(n));
  return y;
}

Value Layers::maxpool(const std::string& name, Value x) {
  ops::MaxPoolParams p;
  const Shape os = ops::maxpool_output_shape(shape(x), p);
  Value y = g_.value(name + ".out", os), arg = g_.value(name + ".argmax", os);
  NodeSpec n{name, "maxpool", {x}, {y, arg},
             [=](const Ctx& c) { ops::maxpool_forward(c.rec, c.t(x), c.t(y), c.t(arg), p); },
             [=](const Ctx& c) { ops::maxpool_backward(c.rec, c.g(y), c.t(arg), c.g(x), p); },
             std::vector<Value>{arg}};
  g_.add(std::move(n));
  return y;
}

Value Layers::add(const std::string& name, Value a, Value b) {
  if (shape(a) != shape(b)) fail("add '", name, "': ", shape_text(shape(a)), " and ", shape_text(shape(b)), " differ");
  Value y = g_.value(name + ".out", shape(a));
  NodeSpec n{name, "add", {a, b}, {y},
             [=](const Ctx& c) { ops::axpby(c.rec, 1.0f, c.t(a), 1.0f, c.t(b), c.t(y)); },
             [=](const Ctx& c) {
               if (c.has_grad(a)) ops::axpby(c.rec, 1.0f, c.g(y), 1.0f, c.g(a), c.g(a));
               if (c.has_grad(b)) ops::axpby(c.rec, 1.0f, c.g(y), 1.0f, c.g(b), c.g(b));
             },
             std::vector<Value>{}};
  g_.add(std::move(n));
  return y;
}

Value Layers::scale(const std::string& name, Value x, float a, float b) {
  Value y = g_.value(name + ".out", shape(x));
  NodeSpec n{name, "scale", {x}, {y},
             [=](const Ctx& c) { ops::scale_shift(c.rec, c.t(x), a, b, c.t(y)); },
             [=](const Ctx& c) { ops::axpby(c.rec, a, c.g(y), 1.0f, c.g(x), c.g(x)); },
             std::vector<Value>{}};
  g_.add(std::move(n));
  return y;
}

Value Layers::mul(const std::string& name, Value a, Value b) {
  if (shape_numel(shape(a)) != shape_numel(shape(b)))
    fail("mul '", name, "': ", shape_text(shape(a)), " and ", shape_text(shape(b)), " differ");
  Value y = g_.value(name + ".out", shape(a));
  NodeSpec n{name, "mul", {a, b}, {y},
             [=](const Ctx& c) { ops::mul(c.rec, c.t(a), c.t(b), c.t(y)); },
             [=](const Ctx& c) {
               Tensor tmp = c.scratch.alloc(c.t(a).shape, name + ".tmp");
               if (c.has_grad(a)) {
                 ops::mul(c.rec, c.g(y), c.t(b), tmp);
                 ops::axpby(c.rec, 1.0f, tmp, 1.0f, c.g(a), c.g(a));
               }
               if (c.has_grad(b)) {
                 Tensor tmp2 = c.scratch.alloc(c.t(a).shape, name + ".tmp2");
                 ops::mul(c.rec, c.g(y), c.t(a), tmp2);
                 ops::axpby(c.rec, 1.0f, tmp2, 1.0f, c.g(b), c.g(b));
               }
             }};
  g_.add(std::move(n));
  return y;
}

Value Layers::resize(const std::string& name, Value x, ops::Resample mode, int64_t H, int64_t W) {
  Shape os = shape(x);
  os[2] = H;
  os[3] = W;
  Value y = g_.value(name + ".out", os);
  static const char* kNames[] = {"resample_nearest", "resample_bilinear", "resample_area"};
  NodeSpec n{name, kNames[static_cast<int>(mode)], {x}, {y},
             [=](const Ctx& c) { ops::resample_forward(c.rec, mode, c.t(x), c.t(y)); },
             [=](const Ctx& c) { ops::resample_backward(c.rec, mode, c.g(y), c.g(x)); },
             std::vector<Value>{}};
  g_.add(std::move(n));
  return y;
}

Value Layers::concat(const std::string& name, const std::vector<Value>& xs) {
  Shape os = shape(xs.at(0));
  os[1] = 0;
  for (Value v : xs) {
    const Shape s = shape(v);
    if (s.size() != 4 || s[0] != os[0] || s[2] != os[2] || s[3] != os[3])
      fail("concat '", name, "': input '", g_.desc(v).name, "' ", shape_text(s), " does not match ", shape_text(shape(xs[0])));
    os[1] += s[1];
  }
  Value y = g_.value(name + ".out", os);
  NodeSpec n{name, "concat", xs, {y},
             [=](const Ctx& c) {
               std::vector<Tensor> ts;
               for (Value v : xs) ts.push_back(c.t(v));
               ops::concat_forward(c.rec, ts, c.t(y));
             },
             [=](const Ctx& c) {
               int c0 = 0;
               for (Value v : xs) {
                 const int cn = static_cast<int>(c.t(v).dim(1));
                 if (c.has_grad(v)) ops::copy_channels(c.rec, c.g(y), c0, c.g(v), 0, cn, true);
                 c0 += cn;
               }
             },
             std::vector<Value>{}};
  g_.add(std::move(n));
  return y;
}

Value Layers::channels(const std::string& name, Value x, int c0, int count) {
  Shape os = shape(x);
  if (c0 < 0 || c0 + count > os.at(1)) fail("channels '", name, "': [", c0, ", ", c0 + count, ") outside ", shape_text(os));
  os[1] = count;
  Value y = g_.value(name + ".out", os);
  NodeSpec n{name, "slice", {x}, {y},
             [=](const Ctx& c) { ops::copy_channels(c.rec, c.t(x), c0, c.t(y), 0, count, false); },
             [=](const Ctx& c) { ops::copy_channels(c.rec, c.g(y), 0, c.g(x), c0, count, true); },
             std::vector<Value>{}};
  g_.add(std::move(n));
  return y;
}

Value Layers::frames(const std::string& name, Value x, int F, int f0, int count) {
  const Shape s = shape(x);
  if (s.size() != 4 || s[0] % F != 0 || f0 < 0 || f0 + count > F)
    fail("frames '", name, "': cannot take frames [", f0, ", ", f0 + count, ") of ", F, " per group from ", shape_text(s));
  const int64_t N = s[0] / F, C = s[1];
  const Shape grouped = {N, F * C, s[2], s[3]};
  Value y = g_.value(name + ".out", {N, count * C, s[2], s[3]});
  const int c0 = static_cast<int>(f0 * C), cn = static_cast<int>(count * C);
  NodeSpec n{name, "slice", {x}, {y},
             [=](const Ctx& c) { ops::copy_channels(c.rec, c.t(x).reshape(grouped), c0, c.t(y), 0, cn, false); },
             [=](const Ctx& c) { ops::copy_channels(c.rec, c.g(y), 0, c.g(x).reshape(grouped), c0, cn, true); },
             std::vector<Value>{}};
  g_.add(std::move(n));
  return y;
}

Value Layers::reshape(const std::string& name, Value x, const Shape& s) {
  if (shape_numel(s) != shape_numel(shape(x))) fail("reshape '", name, "': ", shape_text(shape(x)), " to ", shape_text(s));
  Value y = g_.value(name + ".out", s);
  NodeSpec n{name, "reshape", {x}, {y},
             [=](const Ctx& c) { ops::copy(c.rec, c.t(x), c.t(y)); },
             [=](const Ctx& c) {
               Tensor gx = c.g(x);
               ops::axpby(c.rec, 1.0f, c.g(y).reshape(gx.shape), 1.0f, gx, gx);
             },
             std::vector<Value>{}};
  g_.add(std::move(n));
  return y;
}

Value Layers::global_avgpool(const std::string& name, Value x) {
  const Shape s = shape(x);
  Value y = g_.value(name + ".out", {s[0], s[1], 1, 1});
  NodeSpec n{name, "global_avgpool", {x}, {y},
             [=](const Ctx& c) { ops::global_avgpool_forward(c.rec, c.t(x), c.t(y)); },
             [=](const Ctx& c) { ops::global_avgpool_backward(c.rec, c.g(y), c.g(x)); },
             std::vector<Value>{}};
  g_.add(std::move(n));
  return y;
}

Value Layers::linear(const std::string& name, Value x, int out, bool bias) {
  const Shape s = shape(x);
  const int64_t in = s.at(1);
  const double bound = 1.0 / std::sqrt(static_cast<double>(in));
  Value w = param_uniform(name + ".weight", {out, in}, bound);
  Value b;
  if (bias) b = param_uniform(name + ".bias", {out}, bound);
  std::vector<Value> ins = {x, w};
  if (bias) ins.push_back(b);
  Value y = g_.value(name + ".out", {s[0], out});
  NodeSpec n{name, "linear", ins, {y},
             [=](const Ctx& c) { ops::linear_forward(c.rec, c.t(x), c.t(w), bias ? c.t(b) : Tensor{}, c.t(y)); },
             [=](const Ctx& c) {
               ops::linear_backward(c.rec, c.t(x), c.t(w), c.g(y), c.g(x), c.g(w), bias ? c.g(b) : Tensor{});
             },
             std::vector<Value>{x, w}};
  g_.add(std::move(n));
  return y;
}

}  // namespace vkdba::model
