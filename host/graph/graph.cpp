#include "host/graph/graph.h"

#include <cmath>
#include <sstream>

#include "kernels/basic.h"

namespace vkdba::graph {

// ---- Graph ----

std::string Graph::unique_name(const std::string& base) {
  int n = name_count_[base]++;
  return n == 0 ? base : base + "_" + std::to_string(n);
}

Value Graph::input(const std::string& name, const Shape& shape) {
  ValueDesc d;
  d.name = name;
  d.shape = shape;
  d.kind = ValueKind::Input;
  values_.push_back(std::move(d));
  return {static_cast<int>(values_.size() - 1)};
}

Value Graph::param(const std::string& name, const Shape& shape, std::vector<float> init, bool trainable) {
  ValueDesc d;
  d.name = name;
  d.shape = shape;
  d.kind = ValueKind::Param;
  d.param = params_.add(name, shape, std::move(init), trainable);
  d.requires_grad = trainable;
  values_.push_back(std::move(d));
  return {static_cast<int>(values_.size() - 1)};
}

Value Graph::value(const std::string& name, const Shape& shape) {
  for (auto s : shape)
    if (s <= 0) fail("graph value '", name, "' has an empty shape ", shape_text(shape));
  ValueDesc d;
  d.name = name;
  d.shape = shape;
  values_.push_back(std::move(d));
  return {static_cast<int>(values_.size() - 1)};
}

void Graph::add(NodeSpec node) {
  const int idx = static_cast<int>(nodes_.size());
  bool any_grad = false;
  for (Value v : node.ins) {
    if (!v.valid() || v.id >= static_cast<int>(values_.size())) fail("node '", node.name, "' reads an invalid value");
    ValueDesc& d = values_[v.id];
    if (d.kind == ValueKind::Activation && d.producer < 0)
      fail("node '", node.name, "' reads '", d.name, "' before any node produces it");
    d.readers.push_back(idx);
    any_grad = any_grad || d.requires_grad;
  }
  for (Value v : node.outs) {
    ValueDesc& d = values_.at(v.id);
    if (d.kind != ValueKind::Activation) fail("node '", node.name, "' writes '", d.name, "', which is not an activation");
    if (d.producer >= 0) fail("node '", node.name, "' writes '", d.name, "', already produced by node '", nodes_[d.producer].name, "'");
    d.producer = idx;
    d.requires_grad = any_grad && static_cast<bool>(node.bwd);
  }
  if (node.saved)
    for (Value v : *node.saved) {
      bool found = false;
      for (Value u : node.ins) found = found || u == v;
      for (Value u : node.outs) found = found || u == v;
      if (!found) fail("node '", node.name, "' saves '", values_.at(v.id).name, "', which is neither an input nor an output");
    }
  nodes_.push_back(std::move(node));
}

std::vector<Value> Graph::add(const std::string& name, const std::string& op, std::vector<Value> ins,
                              const std::vector<std::pair<std::string, Shape>>& outs, RecordFn fwd, RecordFn bwd,
                              std::optional<std::vector<Value>> saved) {
  NodeSpec n;
  n.name = name;
  n.op = op;
  n.ins = std::move(ins);
  for (auto& [oname, shape] : outs) n.outs.push_back(value(name + "." + oname, shape));
  n.fwd = std::move(fwd);
  n.bwd = std::move(bwd);
  n.saved = std::move(saved);
  std::vector<Value> result = n.outs;
  add(std::move(n));
  return result;
}

void Graph::keep(Value v) { values_.at(v.id).keep = true; }

void Graph::set_loss(Value v) {
  if (shape_numel(desc(v).shape) != 1) fail("the loss '", desc(v).name, "' must be a scalar, not ", shape_text(desc(v).shape));
  loss_ = v;
  keep(v);
}

// ---- Ctx ----

Tensor Ctx::t(Value v) const { return ex_.tensor(v); }
Tensor Ctx::g(Value v) const { return ex_.grad(v); }
bool Ctx::has_grad(Value v) const { return ex_.has_grad(v); }

std::string CheckResult::message() const {
  if (ok) return "all finite";
  return "the " + phase + " of node '" + node + "' (op " + op + ") produced a non-finite value in '" + tensor + "'";
}

// ---- Executor ----

Executor::Executor(Device& dev, Graph& g, ExecutorOptions opts)
    : dev_(dev), g_(g), opts_(opts), scratch_(dev, opts.scratch_block_bytes, "graph.scratch") {
  const int N = static_cast<int>(g.nodes_.size());
  const auto& vals = g.values_;
  const int end = opts.backward ? 2 * N : N;  // one past the last step
  if (opts.backward && !g.loss_.valid()) fail("a graph planned with backward needs a loss (Graph::set_loss)");
  if (!g.params_.allocated()) g.params_.allocate(dev);

  bwd_runs_.assign(N, false);
  for (int i = 0; i < N; ++i) {
    const auto& n = g.nodes_[i];
    bool any = false;
    for (Value v : n.ins) any = any || vals[v.id].requires_grad;
    bwd_runs_[i] = any && static_cast<bool>(n.bwd);
  }
  auto bwd_step = [&](int node) { return 2 * N - 1 - node; };

  value_range_.assign(vals.size(), -1);
  grad_range_.assign(vals.size(), -1);
  inputs_.resize(vals.size());
  for (size_t id = 0; id < vals.size(); ++id) {
    const ValueDesc& d = vals[id];
    if (d.kind == ValueKind::Input) {
      inputs_[id] = make_tensor(dev, d.shape, d.name);
      continue;
    }
    if (d.kind == ValueKind::Param) continue;
    if (d.producer < 0) fail("graph value '", d.name, "' is never produced by any node");
    LiveRange r{d.name, static_cast<uint64_t>(shape_numel(d.shape)) * 4, d.producer, d.producer};
    for (int rd : d.readers) r.last = std::max(r.last, rd);
    if (opts.backward) {
      // Backward of a node that saves it reads it again.
      auto saves = [&](int node) {
        const auto& n = g.nodes_[node];
        if (!n.saved) return true;
        for (Value v : *n.saved)
          if (v.id == static_cast<int>(id)) return true;
        return false;
      };
      std::vector<int> users = d.readers;
      users.push_back(d.producer);
      for (int u : users)
        if (runs_backward(u) && saves(u)) r.last = std::max(r.last, bwd_step(u));
    }
    if (d.keep) r.last = end - 1;
    value_range_[id] = static_cast<int>(ranges_.size());
    ranges_.push_back(r);

    if (opts.backward && d.requires_grad) {
      // Written by the backward of each reader, read by the backward of the producer.
      LiveRange gr{d.name + ".grad", r.bytes, bwd_step(d.producer), bwd_step(d.producer)};
      for (int rd : d.readers)
        if (runs_backward(rd)) gr.first = std::min(gr.first, bwd_step(rd));
      if (static_cast<int>(id) == g.loss_.id) gr.first = N;
      grad_range_[id] = static_cast<int>(ranges_.size());
      ranges_.push_back(gr);
    }
  }
  if (opts.backward && !vals[g.loss_.id].requires_grad)
    fail("the loss '", vals[g.loss_.id].name, "' does not depend on any trainable parameter");

  const uint64_t chunk = opts.arena_chunk_bytes ? opts.arena_chunk_bytes : dev.info().max_alloc / 256 * 256;
  plan_ = plan_memory(ranges_, 256, chunk);
  verify_plan(ranges_, plan_);
  for (size_t k = 0; k < plan_.chunks(); ++k)
    arenas_.push_back(std::make_shared<Buffer>(dev, std::max<uint64_t>(plan_.chunk_bytes(k), 256),
                                               "graph.activations" + (k ? "." + std::to_string(k) : std::string())));

  zero_at_.assign(end, {});
  for (size_t id = 0; id < vals.size(); ++id)
    if (grad_range_[id] >= 0) zero_at_[ranges_[grad_range_[id]].first].push_back(static_cast<int>(id));
}

Tensor Executor::tensor(Value v) const {
  const ValueDesc& d = g_.values_.at(v.id);
  if (d.kind == ValueKind::Input) return inputs_[v.id];
  if (d.kind == ValueKind::Param) return g_.params_.value(d.param);
  return planned(value_range_[v.id], d.shape, d.name);
}

Tensor Executor::planned(int r, const Shape& shape, const std::string& name) const {
  const uint64_t off = plan_.offsets[r];
  if (!plan_.chunk) return Tensor{arenas_[0], off, shape, name};
  return Tensor{arenas_[off / plan_.chunk], off % plan_.chunk, shape, name};
}

bool Executor::has_grad(Value v) const {
  const ValueDesc& d = g_.values_.at(v.id);
  if (d.kind == ValueKind::Param) return opts_.backward && d.requires_grad;
  return grad_range_[v.id] >= 0;
}

Tensor Executor::grad(Value v) const {
  const ValueDesc& d = g_.values_.at(v.id);
  if (!has_grad(v)) return {};
  if (d.kind == ValueKind::Param) return g_.params_.grad(d.param);
  return planned(grad_range_[v.id], d.shape, d.name + ".grad");
}

uint64_t Executor::input_bytes() const {
  uint64_t b = 0;
  for (auto& t : inputs_)
    if (t.defined()) b += t.bytes();
  return b;
}

static bool all_finite(const Tensor& t) {
  for (float f : t.download())
    if (!std::isfinite(f)) return false;
  return true;
}

void Executor::record_range(Recorder& rec, int first_step, int last_step, CheckResult* check) {
  const int N = static_cast<int>(g_.nodes_.size());
  Ctx ctx(rec, scratch_, *this);
  for (int t = first_step; t <= last_step; ++t) {
    if (t == 0) scratch_.reset();
    if (opts_.backward && t == N) rec.fill_zero(g_.params_.grads());
    if (opts_.backward && t < static_cast<int>(zero_at_.size()))
      for (int id : zero_at_[t]) {
        Tensor gt = grad(Value{id});
        if (id == g_.loss_.id) ops::fill(rec, gt, 1.0f);
        else rec.fill_zero(gt);
      }
    const bool fwd = t < N;
    const int i = fwd ? t : 2 * N - 1 - t;
    const NodeSpec& n = g_.nodes_[i];
    if (fwd) {
      n.fwd(ctx);
    } else if (runs_backward(i)) {
      n.bwd(ctx);
    } else {
      continue;
    }
    if (check) {
      rec.run();
      std::vector<Value> written;
      if (fwd) written = n.outs;
      else
        for (Value v : n.ins)
          if (has_grad(v)) written.push_back(v);
      for (Value v : written) {
        Tensor x = fwd ? tensor(v) : grad(v);
        if (!all_finite(x)) {
          *check = {false, n.name, n.op, fwd ? "forward" : "backward", x.name};
          return;
        }
      }
    }
  }
}

int Executor::steps() const {
  const int N = static_cast<int>(g_.nodes_.size());
  return opts_.backward ? 2 * N : N;
}

void Executor::record(Recorder& rec) {
  const int N = static_cast<int>(g_.nodes_.size());
  record_range(rec, 0, (opts_.backward ? 2 * N : N) - 1, nullptr);
}

void Executor::record_forward(Recorder& rec) {
  record_range(rec, 0, static_cast<int>(g_.nodes_.size()) - 1, nullptr);
}

CheckResult Executor::run_checked(Recorder& rec) {
  const int N = static_cast<int>(g_.nodes_.size());
  CheckResult res;
  record_range(rec, 0, (opts_.backward ? 2 * N : N) - 1, &res);
  rec.run();
  return res;
}

std::string Executor::memory_summary() const {
  std::ostringstream os;
  auto mib = [](uint64_t b) { return static_cast<double>(b) / (1 << 20); };
  os.setf(std::ios::fixed);
  os.precision(1);
  os << "activations+gradients: peak " << mib(plan_.peak) << " MiB (" << ranges_.size() << " tensors, "
     << mib(plan_.total) << " MiB without reuse" << (plan_.chunks() > 1 ? ", in " + std::to_string(plan_.chunks()) + " buffers" : "")
     << "); parameters " << mib(g_.params_.values().bytes()) << " MiB x"
     << (opts_.backward ? 4 : 1) << "; inputs " << mib(input_bytes()) << " MiB; scratch peak " << mib(scratch_.peak())
     << " MiB";
  return os.str();
}

}  // namespace vkdba::graph
