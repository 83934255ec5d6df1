#pragma once
// CPU reference (double) for one Adam step (PyTorch semantics) and the global gradient norm.
#include <cstdint>
#include <vector>

namespace vkdba::ref {

struct AdamState {
  std::vector<double> param, m, v;
};
void adam_step(AdamState& s, const std::vector<double>& grad, int64_t step, double lr, double beta1, double beta2,
               double eps, double weight_decay, bool decoupled, double grad_scale = 1.0);
double grad_norm(const std::vector<double>& g);

}  // namespace vkdba::ref
