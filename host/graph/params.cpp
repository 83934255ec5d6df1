#include "host/graph/params.h"

#include "host/graph/planner.h"

namespace vkdba::graph {

int ParamStore::add(const std::string& name, const Shape& shape, std::vector<float> init, bool trainable) {
  auto it = by_name_.find(name);
  if (it != by_name_.end()) {
    const ParamEntry& e = entries_[it->second];
    if (e.shape != shape || e.trainable != trainable)
      fail("parameter '", name, "' registered again with shape ", shape_text(shape), " (it has ", shape_text(e.shape), ")");
    return it->second;
  }
  if (allocated()) fail("parameter '", name, "' added after the parameters were allocated");
  if (static_cast<int64_t>(init.size()) != shape_numel(shape))
    fail("parameter '", name, "' of shape ", shape_text(shape), " given ", init.size(), " initial values");
  entries_.push_back({name, shape, trainable, 0, std::move(init)});
  by_name_[name] = static_cast<int>(entries_.size() - 1);
  return static_cast<int>(entries_.size() - 1);
}

int ParamStore::find(const std::string& name) const {
  auto it = by_name_.find(name);
  return it == by_name_.end() ? -1 : it->second;
}

int ParamStore::index(const std::string& name) const {
  int i = find(name);
  if (i < 0) fail("no parameter named '", name, "'");
  return i;
}

void ParamStore::allocate(Device& dev) {
  if (allocated()) return;
  int64_t off = 0;
  for (int pass = 0; pass < 2; ++pass) {
    for (auto& e : entries_)
      if (e.trainable == (pass == 0)) {
        e.offset = off;
        off += static_cast<int64_t>(align_up(static_cast<uint64_t>(shape_numel(e.shape)), 64));
      }
    if (pass == 0) n_train_ = off;
  }
  n_total_ = std::max<int64_t>(off, 64);
  std::vector<float> host(static_cast<size_t>(n_total_), 0.0f);
  for (auto& e : entries_) {
    std::copy(e.init.begin(), e.init.end(), host.begin() + e.offset);
    e.init.clear();
    e.init.shrink_to_fit();
  }
  values_ = make_tensor(dev, {n_total_}, "params", host);
  const int64_t nt = std::max<int64_t>(n_train_, 64);
  grads_ = make_tensor(dev, {nt}, "params.grad");
  m_ = make_tensor(dev, {nt}, "adam.m");
  v_ = make_tensor(dev, {nt}, "adam.v");
}

void ParamStore::enable_ema() {
  if (!allocated()) fail("the weight average needs the parameters allocated first");
  if (!ema_.defined()) ema_ = make_tensor(values_.buf->device(), {n_total_}, "params.ema", values_.download());
}

Tensor ParamStore::value(int i) const {
  if (!allocated()) fail("parameter '", entries_.at(i).name, "' read before the parameters were allocated");
  const auto& e = entries_.at(i);
  return values_.view(e.offset, e.shape, e.name);
}

Tensor ParamStore::grad(int i) const {
  const auto& e = entries_.at(i);
  if (!e.trainable) fail("parameter '", e.name, "' is not trainable and has no gradient");
  if (!allocated()) fail("gradient of '", e.name, "' read before the parameters were allocated");
  return grads_.view(e.offset, e.shape, e.name + ".grad");
}

Tensor ParamStore::buffers() const {
  if (!allocated() || n_total_ <= n_train_) return {};
  return values_.view(n_train_, {n_total_ - n_train_}, "params.buffers");
}

int64_t ParamStore::trainable_count() const {
  int64_t n = 0;
  for (auto& e : entries_)
    if (e.trainable) n += shape_numel(e.shape);
  return n;
}

static HostTensor slice(const std::vector<float>& flat, const ParamEntry& e) {
  HostTensor t;
  t.shape = e.shape;
  t.data.assign(flat.begin() + e.offset, flat.begin() + e.offset + shape_numel(e.shape));
  return t;
}

void ParamStore::save_to(TensorFile& f, bool with_optimizer) const {
  if (!allocated()) fail("saving parameters that were never allocated");
  const auto vals = values_.download();
  std::vector<float> m, v, avg;
  if (with_optimizer) {
    m = m_.download();
    v = v_.download();
  }
  if (ema_.defined()) avg = ema_.download();
  for (auto& e : entries_) {
    f.tensors[e.name] = slice(vals, e);
    if (!avg.empty()) f.tensors["ema." + e.name] = slice(avg, e);
    if (with_optimizer && e.trainable) {
      f.tensors["optimizer.exp_avg." + e.name] = slice(m, e);
      f.tensors["optimizer.exp_avg_sq." + e.name] = slice(v, e);
    }
  }
}

void ParamStore::load_from(const TensorFile& f, bool with_optimizer, const std::string& prefix) {
  if (!allocated()) fail("loading parameters before they were allocated");
  auto vals = values_.download();
  std::vector<float> m, v, avg;
  if (with_optimizer) {
    m = m_.download();
    v = v_.download();
  }
  const bool with_ema = with_optimizer && ema_.defined();
  if (with_ema) avg = ema_.download();
  auto put = [&](std::vector<float>& flat, const std::string& name, const ParamEntry& e) {
    const HostTensor& t = f.get(name, e.shape);
    std::copy(t.data.begin(), t.data.end(), flat.begin() + e.offset);
  };
  for (auto& e : entries_) {
    put(vals, prefix + e.name, e);
    if (with_ema) put(avg, "ema." + e.name, e);
    if (with_optimizer && e.trainable) {
      put(m, "optimizer.exp_avg." + e.name, e);
      put(v, "optimizer.exp_avg_sq." + e.name, e);
    }
  }
  values_.upload(vals);
  if (with_optimizer) {
    m_.upload(m);
    v_.upload(v);
  }
  if (with_ema) ema_.upload(avg);
}

}  // namespace vkdba::graph
