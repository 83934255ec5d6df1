#pragma once
// The training graph: the model is written as a list of nodes, each with inputs, outputs of
// shapes known when the graph is built, a function that records its forward dispatches and one
// that records its backward dispatches (which ACCUMULATE into the gradients of its inputs and
// parameters). The Executor schedules forward then backward of every node into one Recorder,
// plans the memory of every activation and gradient over that whole schedule (each one lives
// from its first writer to its last reader, then its bytes are reused; see planner.h), zeroes
// each gradient just before its first writer and seeds the loss gradient with 1.
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "host/graph/params.h"
#include "host/graph/planner.h"
#include "host/runtime/runtime.h"

namespace vkdba::graph {

struct Value {
  int id = -1;
  bool valid() const { return id >= 0; }
  bool operator==(const Value&) const = default;
};

enum class ValueKind { Input, Param, Activation };

struct ValueDesc {
  std::string name;
  Shape shape;
  ValueKind kind = ValueKind::Activation;
  bool requires_grad = false;
  int producer = -1;         // node index (activations)
  int param = -1;            // ParamStore index (parameters)
  bool keep = false;         // read by the host after the step: lives to the end
  std::vector<int> readers;  // nodes that take it as an input
};

class Executor;

// What a node's record functions see.
class Ctx {
 public:
  Ctx(Recorder& r, Arena& a, const Executor& e) : rec(r), scratch(a), ex_(e) {}
  Recorder& rec;
  Arena& scratch;  // per-step temporaries, reset at the start of each step
  Tensor t(Value v) const;
  // The gradient of v, or an undefined tensor when v needs none (inputs, frozen parameters).
  Tensor g(Value v) const;
  bool has_grad(Value v) const;

 private:
  const Executor& ex_;
};

using RecordFn = std::function<void(const Ctx&)>;

struct NodeSpec {
  std::string name;  // unique, e.g. "encoder.layer1.0.conv1"
  std::string op;    // op family, e.g. "conv2d"
  std::vector<Value> ins, outs;
  RecordFn fwd, bwd;  // bwd may be empty for nodes nothing differentiates through
  // Values backward reads; by default every input and output. Naming fewer frees memory sooner.
  std::optional<std::vector<Value>> saved;
};

class Graph {
 public:
  explicit Graph(ParamStore& params) : params_(params) {}

  Value input(const std::string& name, const Shape& shape);
  // Registers the parameter in the store (or finds it there: graphs of one model share them).
  Value param(const std::string& name, const Shape& shape, std::vector<float> init, bool trainable = true);
  // A new activation without a producer yet; a node must name it as an output.
  Value value(const std::string& name, const Shape& shape);
  void add(NodeSpec node);
  // Convenience: creates the outputs, adds the node and returns the outputs.
  std::vector<Value> add(const std::string& name, const std::string& op, std::vector<Value> ins,
                         const std::vector<std::pair<std::string, Shape>>& outs, RecordFn fwd, RecordFn bwd,
                         std::optional<std::vector<Value>> saved = std::nullopt);

  void keep(Value v);         // the host reads it after the step
  void set_loss(Value v);     // the scalar that backward differentiates (kept)
  Value loss() const { return loss_; }

  const ValueDesc& desc(Value v) const { return values_.at(v.id); }
  const Shape& shape(Value v) const { return desc(v).shape; }
  const std::vector<ValueDesc>& values() const { return values_; }
  const std::vector<NodeSpec>& nodes() const { return nodes_; }
  ParamStore& params() const { return params_; }
  std::string unique_name(const std::string& base);

 private:
  friend class Executor;
  ParamStore& params_;
  std::vector<ValueDesc> values_;
  std::vector<NodeSpec> nodes_;
  std::map<std::string, int> name_count_;
  Value loss_;
};

struct ExecutorOptions {
  bool backward = true;
  uint64_t scratch_block_bytes = 16ull << 20;
  uint64_t arena_chunk_bytes = 0;  // 0: the device's single-allocation limit
};

struct CheckResult {
  bool ok = true;
  std::string node, op, phase, tensor;  // the first node whose output is not finite
  std::string message() const;
};

class Executor {
 public:
  Executor(Device& dev, Graph& graph, ExecutorOptions opts = {});

  // The whole step (forward, and backward when planned with it) into rec; run it after.
  void record(Recorder& rec);
  // Only the forward half (evaluation of a training graph, e.g. a validation loss).
  void record_forward(Recorder& rec);
  // Runs node by node, checking after each that its outputs (forward) and the gradients it
  // wrote (backward) are finite; stops at the first that is not. Slow: for diagnosis only.
  CheckResult run_checked(Recorder& rec);
  // The schedule's steps: forward of node t for t < N, then backward of node 2N-1-t (2N steps
  // with backward). record() is record_steps(rec, 0, steps() - 1); pieces in order make the same.
  int steps() const;
  void record_steps(Recorder& rec, int first, int last) { record_range(rec, first, last, nullptr); }
  bool runs_backward(int node) const { return opts_.backward && bwd_runs_[node]; }

  Tensor tensor(Value v) const;  // inputs and parameters at any time; activations while live
  Tensor grad(Value v) const;    // undefined when v has none
  bool has_grad(Value v) const;

  const MemoryPlan& plan() const { return plan_; }
  const std::vector<LiveRange>& ranges() const { return ranges_; }
  uint64_t peak_bytes() const { return plan_.peak; }
  uint64_t unplanned_bytes() const { return plan_.total; }  // every activation and gradient of its own
  uint64_t input_bytes() const;
  uint64_t scratch_peak() const { return scratch_.peak(); }
  const Graph& graph() const { return g_; }
  std::string memory_summary() const;

 private:
  void record_range(Recorder& rec, int first_step, int last_step, CheckResult* check);

  Device& dev_;
  Graph& g_;
  ExecutorOptions opts_;
  std::vector<bool> bwd_runs_;
  std::vector<int> value_range_, grad_range_;  // index into ranges_ (-1: none)
  std::vector<LiveRange> ranges_;
  MemoryPlan plan_;
  std::vector<std::shared_ptr<Buffer>> arenas_;  // the plan's chunks
  Tensor planned(int range, const Shape& shape, const std::string& name) const;
  std::vector<Tensor> inputs_;                 // by value id (inputs only)
  std::vector<std::vector<int>> zero_at_;      // gradient ranges to zero before step t
  Arena scratch_;
};

}  // namespace vkdba::graph
