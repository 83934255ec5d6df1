#include "kernels/activation_ref.h"

#include <algorithm>
#include <cmath>
#include <cstddef>

namespace vkdba::ref {

std::vector<double> activation_forward(int op, const std::vector<double>& x) {
  std::vector<double> y(x.size());
  for (std::size_t i = 0; i < x.size(); ++i) {
    double v = x[i];
    y[i] = op == 0 ? std::max(v, 0.0) : op == 1 ? (v > 0 ? v : std::expm1(v)) : 1 / (1 + std::exp(-v));
  }
  return y;
}

std::vector<double> activation_backward(int op, const std::vector<double>& x, const std::vector<double>& dy) {
  std::vector<double> dx(x.size());
  for (std::size_t i = 0; i < x.size(); ++i) {
    double v = x[i], g;
    if (op == 0) g = v > 0 ? 1 : 0;
    else if (op == 1) g = v > 0 ? 1 : std::exp(v);
    else {
      double s = 1 / (1 + std::exp(-v));
      g = s * (1 - s);
    }
    dx[i] = dy[i] * g;
  }
  return dx;
}

}  // namespace vkdba::ref
