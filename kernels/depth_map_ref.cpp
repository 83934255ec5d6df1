#include "kernels/depth_map_ref.h"

namespace vkdba::ref {

std::vector<double> disp_to_depth(const std::vector<double>& disp, double min_depth, double max_depth) {
  const double a = 1 / max_depth, b = 1 / min_depth - 1 / max_depth;
  std::vector<double> d(disp.size());
  for (size_t i = 0; i < d.size(); ++i) d[i] = 1 / (a + b * disp[i]);
  return d;
}

std::vector<double> disp_to_depth_backward(const std::vector<double>& disp, const std::vector<double>& gdepth,
                                           double min_depth, double max_depth) {
  const double a = 1 / max_depth, b = 1 / min_depth - 1 / max_depth;
  std::vector<double> g(disp.size());
  for (size_t i = 0; i < g.size(); ++i) {
    const double q = a + b * disp[i];
    g[i] = -gdepth[i] * b / (q * q);
  }
  return g;
}

std::vector<double> reciprocal(const std::vector<double>& x) {
  std::vector<double> y(x.size());
  for (size_t i = 0; i < y.size(); ++i) y[i] = 1 / x[i];
  return y;
}

std::vector<double> reciprocal_backward(const std::vector<double>& x, const std::vector<double>& gy) {
  std::vector<double> g(x.size());
  for (size_t i = 0; i < g.size(); ++i) g[i] = -gy[i] / (x[i] * x[i]);
  return g;
}

std::vector<double> mean_norm(const std::vector<double>& x, int B) {
  const size_t n = x.size() / B;
  std::vector<double> y(x.size());
  for (int b = 0; b < B; ++b) {
    double s = 0;
    for (size_t i = 0; i < n; ++i) s += x[b * n + i];
    const double m = s / n + 1e-7;
    for (size_t i = 0; i < n; ++i) y[b * n + i] = x[b * n + i] / m;
  }
  return y;
}

// y_i = x_i / m, m = mean(x) + eps: dL/dx_j = (g_j - mean(g * y)) / m.
std::vector<double> mean_norm_backward(const std::vector<double>& x, const std::vector<double>& gy, int B) {
  const size_t n = x.size() / B;
  const std::vector<double> y = mean_norm(x, B);
  std::vector<double> g(x.size());
  for (int b = 0; b < B; ++b) {
    double s = 0, gy_y = 0;
    for (size_t i = 0; i < n; ++i) s += x[b * n + i], gy_y += gy[b * n + i] * y[b * n + i];
    const double m = s / n + 1e-7;
    for (size_t i = 0; i < n; ++i) g[b * n + i] = (gy[b * n + i] - gy_y / n) / m;
  }
  return g;
}

}  // namespace vkdba::ref
