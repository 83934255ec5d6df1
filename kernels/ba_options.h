#pragma once
// Options of the feature-metric bundle-adjustment layer (see docs/ba-layer.md). Shared by the
// Vulkan layer (kernels/ba.h) and the double-precision reference (kernels/ba_ref.h).
#include <cmath>
#include <cstdint>

namespace vkdba {

struct BAOptions {
  int iterations = 6;        // Levenberg-Marquardt steps per level (a fixed count, no early exit)
  int levels = 3;            // pyramid levels, coarse to fine
  double eps = 1e-4;         // added to every diagonal entry after damping: keeps M and h~ positive
  double tau = 0.5;          // step bound dd <- tau d tanh(dd / (tau d)); 0 or infinity: the plain step
  double lambda_min = 0.01;  // added to the damping MLP's ReLU output
  double depth_prior = 0.0;  // mu: weight of the prior pulling depth towards the level's start depth
  int truncate = 0;          // backward through only the last k steps of each level (0: all steps)
  bool stop_grad_jacobian = false;  // backward treats J (and the gradient maps) as constants
  double z_min = 1e-3;       // a projected point must have Z > z_min to be valid
  // Device layer only: a cap on the bytes of one batch chunk's interleaved feature texture
  // (0: the device's binding limit). Lets tests run the batch split on small inputs.
  int64_t max_binding_bytes = 0;

  bool bounded() const { return std::isfinite(tau) && tau > 0; }
  // Whether step k (0-based, of `iterations`) is differentiated through.
  bool differentiated(int k) const { return truncate <= 0 || k >= iterations - truncate; }
};

// The damping MLP: FC(C,128) ReLU FC(128,128) ReLU FC(128,1) ReLU, + lambda_min. Its parameters
// live in one flat vector in this order: mlp.0.weight [128,C], mlp.0.bias [128], mlp.1.weight
// [128,128], mlp.1.bias [128], mlp.2.weight [1,128], mlp.2.bias [1].
constexpr int kBAHidden = 128;
struct BAMlpLayout {
  int64_t C, w0, b0, w1, b1, w2, b2, total;
  explicit BAMlpLayout(int64_t c)
      : C(c), w0(0), b0(kBAHidden * c), w1(b0 + kBAHidden), b1(w1 + kBAHidden * kBAHidden), w2(b1 + kBAHidden),
        b2(w2 + kBAHidden), total(b2 + 1) {}
};

}  // namespace vkdba
