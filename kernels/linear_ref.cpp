#include "kernels/linear_ref.h"

#include <cstddef>

namespace vkdba::ref {

std::vector<double> linear_forward(int B, int I, int O, const std::vector<double>& x, const std::vector<double>& w,
                                   const std::vector<double>& bias) {
  std::vector<double> y(std::size_t(B) * O);
  for (int b = 0; b < B; ++b)
    for (int o = 0; o < O; ++o) {
      double s = bias.empty() ? 0.0 : bias[o];
      for (int i = 0; i < I; ++i) s += x[std::size_t(b) * I + i] * w[std::size_t(o) * I + i];
      y[std::size_t(b) * O + o] = s;
    }
  return y;
}

LinearGrads linear_backward(int B, int I, int O, const std::vector<double>& x, const std::vector<double>& w,
                            const std::vector<double>& dy) {
  LinearGrads g{std::vector<double>(x.size(), 0.0), std::vector<double>(w.size(), 0.0), std::vector<double>(O, 0.0)};
  for (int b = 0; b < B; ++b)
    for (int o = 0; o < O; ++o) {
      double d = dy[std::size_t(b) * O + o];
      g.db[o] += d;
      for (int i = 0; i < I; ++i) {
        g.dx[std::size_t(b) * I + i] += d * w[std::size_t(o) * I + i];
        g.dw[std::size_t(o) * I + i] += d * x[std::size_t(b) * I + i];
      }
    }
  return g;
}

}  // namespace vkdba::ref
