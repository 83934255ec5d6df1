// Forward-only graphs for evaluation: the trained networks through build_networks, batch norm
// in evaluation mode.
#include <algorithm>

#include "host/model/builder.h"
#include "host/model/model.h"
#include "host/model/nodes.h"

namespace vkdba::model {

// RGB images [3, H, W] in [0, 1] at the config's size -> one normalised input of `slots` images
// (the slots after the images stay zero).
static std::vector<float> normalised_input(const std::vector<const std::vector<float>*>& images, size_t slots,
                                           const ModelConfig& cfg, const char* what) {
  const size_t plane = static_cast<size_t>(3) * cfg.height * cfg.width;
  std::vector<float> x(plane * slots, 0.0f);
  for (size_t i = 0; i < images.size(); ++i) {
    if (images[i]->size() != plane)
      fail(what, ": image ", i, " has ", images[i]->size(), " values, not 3x", cfg.height, "x", cfg.width, " = ", plane);
    normalise_images(images[i]->data(), x.data() + i * plane, 1, plane / 3, cfg.input_norm);
  }
  return x;
}

InferenceGraph::InferenceGraph(Device& dev, graph::ParamStore& params, const ModelConfig& cfg, int batch)
    : dev_(dev), cfg_(cfg), batch_(batch) {
  if (!params.allocated()) register_parameters(params, cfg);
  graph_ = std::make_unique<Graph>(params);
}

void InferenceGraph::make_executor() {
  graph::ExecutorOptions eo;
  eo.backward = false;
  exec_ = std::make_unique<graph::Executor>(dev_, *graph_, eo);
}

void InferenceGraph::run_graph() {
  Recorder rec(dev_);
  exec_->record(rec);
  rec.run();
}

DepthInference::DepthInference(Device& dev, graph::ParamStore& params, const ModelConfig& cfg, int batch, int head)
    : InferenceGraph(dev, params, cfg, batch) {
  if (head < 0 || head >= cfg.scales) fail("depth head ", head, " does not exist: the model has heads 0 to ", cfg.scales - 1);
  Layers L(*graph_, cfg.seed, false);
  in_ = graph_->input("image", {batch, 3, cfg.height, cfg.width});
  NetworkInputs ni;
  ni.B = batch, ni.frames = in_;
  const Networks net = build_networks(L, cfg, ni);
  Value d = head == 0 ? net.disps[0]
                      : L.resize("depth_head.up", net.disps[head], ops::Resample::Bilinear, cfg.height, cfg.width);
  depth_ = disp_to_depth(*graph_, "depth_0.from_disp", d, cfg.min_depth, cfg.max_depth);
  graph_->keep(depth_);
  make_executor();
}

std::vector<std::vector<float>> DepthInference::run(const std::vector<std::vector<float>>& images) {
  if (images.empty() || static_cast<int>(images.size()) > batch_)
    fail("depth inference takes 1 to ", batch_, " images, got ", images.size());
  std::vector<const std::vector<float>*> ims;
  for (const auto& im : images) ims.push_back(&im);
  exec_->tensor(in_).upload(normalised_input(ims, batch_, cfg_, "depth inference"));
  run_graph();
  auto d = exec_->tensor(depth_).download();
  const size_t hw = static_cast<size_t>(cfg_.height) * cfg_.width;
  std::vector<std::vector<float>> out;
  for (size_t i = 0; i < images.size(); ++i) out.emplace_back(d.begin() + i * hw, d.begin() + (i + 1) * hw);
  return out;
}

PoseInference::PoseInference(Device& dev, graph::ParamStore& params, const ModelConfig& cfg, int batch)
    : InferenceGraph(dev, params, cfg, batch) {
  Layers L(*graph_, cfg.seed, false);
  NetworkInputs ni;
  ni.B = batch, ni.S = 1;
  in_ = ni.pairs = graph_->input("pairs", {batch, 6, cfg.height, cfg.width});
  if (cfg.ba != BAMode::Off) {
    // The model's pose is the BA layer's: the first frame of each pair is its target (pairs
    // are in time order, so its pose needs no inversion), the second its one source.
    frames_ = ni.frames = graph_->input("frames", {batch * 2, 3, cfg.height, cfg.width});
    K_ = ni.K = graph_->input("K", {batch, 3, 3});
    ni.depth_scales = 1;
  }
  pose_ = build_networks(L, cfg, ni).T;
  graph_->keep(pose_);
  make_executor();
}

std::vector<std::array<float, 16>> PoseInference::run(
    const std::vector<std::pair<std::vector<float>, std::vector<float>>>& pairs, const std::vector<float>& K) {
  if (pairs.empty() || static_cast<int>(pairs.size()) > batch_)
    fail("pose inference takes 1 to ", batch_, " pairs, got ", pairs.size());
  if (frames_.valid() && K.size() != 9 * pairs.size())
    fail("pose inference with the BA layer needs one 3x3 K per pair: got ", K.size(), " values for ", pairs.size(), " pairs");
  // Pair i is images 2i and 2i+1: the pose network's [earlier; later] channels, and BA's frames.
  std::vector<const std::vector<float>*> ims;
  for (const auto& p : pairs) ims.push_back(&p.first), ims.push_back(&p.second);
  const std::vector<float> x = normalised_input(ims, 2 * batch_, cfg_, "pose inference");
  exec_->tensor(in_).upload(x);
  if (frames_.valid()) {
    exec_->tensor(frames_).upload(x);
    // Unused batch slots (zero images) repeat the last K, so they stay well-posed.
    std::vector<float> k(K);
    while (k.size() < static_cast<size_t>(9 * batch_)) k.insert(k.end(), K.end() - 9, K.end());
    exec_->tensor(K_).upload(k);
  }
  run_graph();
  auto T = exec_->tensor(pose_).download();
  std::vector<std::array<float, 16>> out(pairs.size());
  for (size_t i = 0; i < pairs.size(); ++i) std::copy(T.begin() + i * 16, T.begin() + (i + 1) * 16, out[i].begin());
  return out;
}

}  // namespace vkdba::model
