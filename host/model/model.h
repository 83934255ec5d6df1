#pragma once
// The model and its training step, written as the paper writes it:
//   features = fpn(encoder(I)), D0 = depth(I_t), T0 = pose(I_t, I_s),
//   D, T = ba(features, D0, T0),
//   L = photometric(warp(I_s, D, T, K), I_t) + smoothness(D, I_t)
// as one graph (host/graph) whose forward and backward the executor records into one recorder.
#include <array>
#include <memory>
#include <string>
#include <vector>

#include "host/graph/graph.h"
#include "host/model/config.h"

namespace vkdba::model {

// Registers every parameter of the model (all networks, the BA layer's MLPs) in the store by
// building the training graph without running it; inference graphs need them all allocated.
void register_parameters(graph::ParamStore& params, const ModelConfig& cfg);

// Images of one batch, laid out as the graph's inputs want them.
struct StepInputs {
  std::vector<float> frames;  // [B*(S+1), 3, H, W] augmented, normalised; per snippet target first
  std::vector<float> pairs;   // [B*S, 6, H, W] augmented, normalised (target, source s)
  std::vector<float> target;  // [B, 3, H, W] unaugmented, [0,1]
  std::vector<std::vector<float>> sources;  // S x [B, 3, H, W]
  std::vector<float> K;       // [B, 3, 3]
  std::vector<float> pose;    // [B, S, 4, 4] target to source, only with ModelConfig::given_pose
};

// A graph input for K at a coarser scale's size (h x w), filled from StepInputs::K.
struct ScaledK {
  graph::Value K;
  int h, w;
};

// The training graph's inputs, which TrainModel::upload fills from StepInputs.
struct TrainInputs {
  graph::Value frames, pairs, target, K, pose;  // pairs invalid with given poses, pose without
  std::vector<graph::Value> sources;
  std::vector<ScaledK> K_scaled;  // scales 1.. (loss_at_scale_resolution only)
};

// The training graph of the whole model.
class TrainModel {
 public:
  TrainModel(Device& dev, graph::ParamStore& params, const ModelConfig& cfg);
  void upload(const StepInputs& in);
  graph::Executor& executor() { return *exec_; }
  graph::Graph& graph() { return *graph_; }
  const ModelConfig& config() const { return cfg_; }

  // Named scalars the step logs: each loss term and "loss" (the total).
  std::vector<std::pair<std::string, graph::Value>> terms;
  graph::Value disp0;        // [B,1,H,W] finest sigmoid disparity
  graph::Value depth_out;    // [B,1,H,W] the depth the loss used at scale 0 (normalised)
  graph::Value warped0;      // [B,3,H,W] source 0 warped into the target at scale 0
  graph::Value pose_init, pose_out;  // [B,S,4,4]

 private:
  ModelConfig cfg_;
  std::unique_ptr<graph::Graph> graph_;
  std::unique_ptr<graph::Executor> exec_;
  TrainInputs in_;
};

// What the forward-only evaluation graphs share: the graph over the trained parameters (batch
// norm in evaluation mode), its executor, and one recorded run.
class InferenceGraph {
 protected:
  InferenceGraph(Device& dev, graph::ParamStore& params, const ModelConfig& cfg, int batch);
  void make_executor();  // once the graph is built
  void run_graph();
  Device& dev_;
  ModelConfig cfg_;
  int batch_;
  std::unique_ptr<graph::Graph> graph_;
  std::unique_ptr<graph::Executor> exec_;
};

class DepthInference : InferenceGraph {
 public:
  // head: which disparity head gives the depth (0, the finest, is the model's output; a coarser
  // one is upsampled bilinearly to the input size as in training: a diagnostic of which learns).
  DepthInference(Device& dev, graph::ParamStore& params, const ModelConfig& cfg, int batch, int head = 0);
  // images: n <= batch RGB [3,H,W] in [0,1] at the config's size -> depth maps [H*W] (metres up
  // to the monocular scale).
  std::vector<std::vector<float>> run(const std::vector<std::vector<float>>& images);

 private:
  graph::Value in_, depth_;
};

class PoseInference : InferenceGraph {
 public:
  PoseInference(Device& dev, graph::ParamStore& params, const ModelConfig& cfg, int batch);
  // pairs of RGB [3,H,W] in [0,1] (earlier frame, later frame) -> 4x4 row-major T mapping
  // points of the earlier camera to the later one. With BA in the config the pose is the BA
  // layer's refinement of the pose network's (the model's pose), which needs each pair's K
  // (row-major 3x3 at the config's size); without, K is not read.
  std::vector<std::array<float, 16>> run(const std::vector<std::pair<std::vector<float>, std::vector<float>>>& pairs,
                                         const std::vector<float>& K = {});

 private:
  graph::Value in_, pose_, frames_, K_;
};

}  // namespace vkdba::model
