#pragma once
// The model-level graph nodes (builder.cpp and model.cpp build the step from them; tests use
// them alone).
#include <string>
#include <vector>

#include "host/model/layers.h"
#include "kernels/ba_options.h"
#include "kernels/photometric.h"

namespace vkdba::model {

Value disp_to_depth(Graph& g, const std::string& name, Value disp, float lo, float hi);
Value mean_norm(Graph& g, const std::string& name, Value x);
Value reciprocal(Graph& g, const std::string& name, Value x);
// [B*S, 6] pose-network vectors -> [B, S, 4, 4] poses.
Value pose_vec(Graph& g, const std::string& name, Value p, int B, int S);
// T^-1 per [..., 4, 4] pose.
Value pose_inverse(Graph& g, const std::string& name, Value T);
// [B, S, 4, 4] poses of time-ordered pairs -> target-to-source poses (the first `earlier`
// sources precede the target: their poses are inverted).
Value target_to_source_poses(Layers& L, const std::string& name, Value T, int earlier);
struct Warped {
  Value image, mask;
};
Warped warp(Graph& g, const std::string& name, Value src, Value depth, Value pose, int s, Value K);
// Terminal loss terms: their backward takes dTotal/dterm = 1 and applies their own weight.
Value photometric_loss(Graph& g, const std::string& name, Value target, const std::vector<Warped>& warped,
                       const std::vector<Value>& sources, const ops::PhotometricLossOptions& opts);
// The same term with each source's warp fused into its photometric map
// (kernels/warp_photometric.h): the warped images are never written. Sources warp with pose
// entry j of pose [B,S,4,4].
Value warp_photometric_loss(Graph& g, const std::string& name, Value target, const std::vector<Value>& sources,
                            Value depth, Value pose, Value K, const ops::PhotometricLossOptions& opts);
Value smoothness(Graph& g, const std::string& name, Value disp, Value img, float weight, int order = 1);
struct BAOut {
  Value D, T;
};
BAOut ba_layer(Graph& g, Layers& L, const std::string& name, const std::vector<Value>& ft, const std::vector<Value>& fs,
               Value D0, Value T0, Value K, const BAOptions& opts, uint64_t seed);
// y = x, with no gradient back to x (the BA layer's depth input when ba_depth_gradient is off).
Value stop_gradient(Graph& g, const std::string& name, Value x);
// The sum of terminal terms; set as the graph's loss.
Value total_loss(Graph& g, const std::vector<Value>& terms);

}  // namespace vkdba::model
