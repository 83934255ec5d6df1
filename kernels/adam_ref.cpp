#include "kernels/adam_ref.h"

#include <cmath>
#include <cstddef>

namespace vkdba::ref {

void adam_step(AdamState& s, const std::vector<double>& grad, int64_t step, double lr, double beta1, double beta2,
               double eps, double weight_decay, bool decoupled, double grad_scale) {
  const double bc1 = 1 - std::pow(beta1, double(step)), bc2 = 1 - std::pow(beta2, double(step));
  for (std::size_t i = 0; i < s.param.size(); ++i) {
    double g = grad[i] * grad_scale;
    if (decoupled) s.param[i] *= 1 - lr * weight_decay;
    else g += weight_decay * s.param[i];
    s.m[i] = beta1 * s.m[i] + (1 - beta1) * g;
    s.v[i] = beta2 * s.v[i] + (1 - beta2) * g * g;
    s.param[i] -= lr * (s.m[i] / bc1) / (std::sqrt(s.v[i] / bc2) + eps);
  }
}

double grad_norm(const std::vector<double>& g) {
  double s = 0;
  for (double v : g) s += v * v;
  return std::sqrt(s);
}

}  // namespace vkdba::ref
