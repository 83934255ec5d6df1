#pragma once
// Parameters in one flat tensor with a table of named views (llm.c style): their gradients and
// the two Adam moments are flat tensors of the same layout, so one dispatch updates them all
// and one fill zeroes every gradient. Trainable parameters come first; non-trainable state
// (batch-norm running statistics) follows, outside the gradient and moment tensors. Names are
// PyTorch's (`encoder.layer1.0.conv1.weight`), so the weights load into the same network there.
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "host/common/safetensors.h"
#include "host/runtime/runtime.h"

namespace vkdba::graph {

struct ParamEntry {
  std::string name;
  Shape shape;
  bool trainable = true;
  int64_t offset = 0;       // elements into the flat tensor (a multiple of 64: 256-byte aligned views)
  std::vector<float> init;  // host values until allocate()
};

class ParamStore {
 public:
  // Registers a parameter with its initial values, or returns the one of that name (which
  // must have the same shape and kind). Fails after allocate() for a new name.
  int add(const std::string& name, const Shape& shape, std::vector<float> init, bool trainable = true);
  int find(const std::string& name) const;  // -1 when absent
  const ParamEntry& entry(int i) const { return entries_.at(i); }
  const std::vector<ParamEntry>& entries() const { return entries_; }
  size_t size() const { return entries_.size(); }

  void allocate(Device& dev);
  bool allocated() const { return values_.defined(); }

  Tensor value(int i) const;
  Tensor grad(int i) const;  // fails for non-trainable entries
  Tensor value(const std::string& name) const { return value(index(name)); }
  Tensor grad(const std::string& name) const { return grad(index(name)); }

  // Flat tensors. values() covers everything; grads/m/v the trainable prefix (trainable_elems()).
  const Tensor& values() const { return values_; }
  const Tensor& grads() const { return grads_; }
  const Tensor& adam_m() const { return m_; }
  const Tensor& adam_v() const { return v_; }
  int64_t trainable_elems() const { return n_train_; }
  // The non-trainable part of values() (running statistics); undefined when there is none.
  Tensor buffers() const;
  int64_t trainable_count() const;  // parameters proper, without padding

  // An exponential moving average of values() (all of it: the running statistics too), for
  // evaluation; the trainer updates it after each Adam step. enable_ema() starts it at the
  // current values; undefined until then.
  void enable_ema();
  const Tensor& ema() const { return ema_; }

  // Named host copies of the values (PyTorch names), of the Adam moments under
  // "optimizer.exp_avg.<name>" / "optimizer.exp_avg_sq.<name>", and of the average under
  // "ema.<name>" when it is enabled.
  void save_to(TensorFile& f, bool with_optimizer) const;
  // Loads every entry; fails naming the missing or misshapen tensor. Optimizer moments (and
  // the average, when enabled) are loaded when with_optimizer, and then required. prefix
  // "ema." loads the average's copies as the values (evaluation of the averaged weights).
  void load_from(const TensorFile& f, bool with_optimizer, const std::string& prefix = "");

 private:
  int index(const std::string& name) const;
  std::vector<ParamEntry> entries_;
  std::map<std::string, int> by_name_;
  Tensor values_, grads_, m_, v_, ema_;
  int64_t n_train_ = 0, n_total_ = 0;
};

}  // namespace vkdba::graph
