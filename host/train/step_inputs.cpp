#include "host/train/step_inputs.h"

#include <cstring>

namespace vkdba::train {

using model::BAMode;
using model::ModelConfig;
using model::StepInputs;

StepInputs make_step_inputs(const data::Batch& b, const ModelConfig& cfg) {
  const int B = b.B, F = b.S, H = b.H, W = b.W, S = cfg.sources;
  if (B != cfg.batch || H != cfg.height || W != cfg.width || F != S + 1)
    fail("batch of ", B, "x", F, " frames at ", H, "x", W, " does not fit the model (batch ", cfg.batch, ", ", S + 1,
         " frames at ", cfg.height, "x", cfg.width, ")");
  const size_t plane = static_cast<size_t>(3) * H * W;
  const int mid = F / 2;
  // Frame order per snippet: the target, then the sources in time order.
  std::vector<int> order = {mid};
  for (int f = 0; f < F; ++f)
    if (f != mid) order.push_back(f);
  StepInputs in;
  const bool all_frames = cfg.ba != BAMode::Off;
  const int nf = all_frames ? F : 1;
  in.frames.resize(static_cast<size_t>(B) * nf * plane);
  in.pairs.resize(static_cast<size_t>(B) * S * 2 * plane);
  in.target.resize(static_cast<size_t>(B) * plane);
  in.sources.assign(S, std::vector<float>(static_cast<size_t>(B) * plane));
  const size_t hw = static_cast<size_t>(H) * W;
  for (int bi = 0; bi < B; ++bi) {
    auto frame = [&](const std::vector<float>& v, int f) { return v.data() + (static_cast<size_t>(bi) * F + f) * plane; };
    for (int k = 0; k < nf; ++k) {
      const float* src = frame(b.images_aug, order[k]);
      model::normalise_images(src, in.frames.data() + (static_cast<size_t>(bi) * nf + k) * plane, 1, hw, cfg.input_norm);
    }
    std::memcpy(in.target.data() + bi * plane, frame(b.images, mid), plane * 4);
    for (int s = 0; s < S; ++s) {
      std::memcpy(in.sources[s].data() + bi * plane, frame(b.images, order[s + 1]), plane * 4);
      // Each pair in time order, earlier frame first (Monodepth2's choice): the network then
      // always sees forward motion; the graph inverts its pose for sources before the target.
      // Fed (target, source) instead, it must tell the previous frame from the next one by
      // content before the two can disagree, and early on it predicts the same motion for both
      // (seen: +z for both while the next frame's is -z), so one source is always mis-warped.
      float* dst = in.pairs.data() + (static_cast<size_t>(bi) * S + s) * 2 * plane;
      const bool earlier = order[s + 1] < mid;
      const float* t = frame(b.images_aug, earlier ? order[s + 1] : mid);
      const float* u = frame(b.images_aug, earlier ? mid : order[s + 1]);
      model::normalise_images(t, dst, 1, hw, cfg.input_norm);
      model::normalise_images(u, dst + plane, 1, hw, cfg.input_norm);
    }
  }
  in.K = b.K;
  return in;
}

}  // namespace vkdba::train
