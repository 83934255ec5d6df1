#include "kernels/smoothness_ref.h"

#include <cmath>

namespace vkdba::ref {

namespace {

constexpr double kEps = 1e-7;

double edge(const std::vector<double>& img, int b, int C, int hw, int a, int c2) {
  double s = 0;
  for (int c = 0; c < C; ++c) s += std::abs(img[size_t(b * C + c) * hw + a] - img[size_t(b * C + c) * hw + c2]);
  return std::exp(-s / C);
}

// exp(-mean_c |I(q+st) - I(q-st)| / 2): the second-order term's edge weight at q.
double edge2(const std::vector<double>& img, int b, int C, int hw, int q, int st) {
  double s = 0;
  for (int c = 0; c < C; ++c) s += std::abs(img[size_t(b * C + c) * hw + q + st] - img[size_t(b * C + c) * hw + q - st]);
  return std::exp(-0.5 * s / C);
}

// Every term of one image: the difference of `order` over the pixels q, q + st, ... (coefficients
// 1, -1 or 1, -2, 1) along st = 1 (x) or w (y), its edge weight and the mean's 1/count.
// f(q, st, coefficients, edge weight, 1/count).
template <class F>
void for_each_term(const std::vector<double>& img, int b, int B, int C, int h, int w, int order, F&& f) {
  static const double c1[] = {1, -1}, c2[] = {1, -2, 1};
  const double* cf = order == 2 ? c2 : c1;
  const int hw = h * w;
  const double inv_x = 1 / (double(B) * h * (w - order)), inv_y = 1 / (double(B) * (h - order) * w);
  for (int i = 0; i < h; ++i)
    for (int j = 0; j < w; ++j) {
      const int q = i * w + j;
      if (j + order < w)
        f(q, 1, cf, order == 2 ? edge2(img, b, C, hw, q + 1, 1) : edge(img, b, C, hw, q, q + 1), inv_x);
      if (i + order < h)
        f(q, w, cf, order == 2 ? edge2(img, b, C, hw, q + w, w) : edge(img, b, C, hw, q, q + w), inv_y);
    }
}

}  // namespace

double smoothness(const std::vector<double>& disp, const std::vector<double>& img, int B, int C, int h, int w,
                  double weight, int order) {
  const int hw = h * w;
  double L = 0;
  for (int b = 0; b < B; ++b) {
    double m = 0;
    for (int i = 0; i < hw; ++i) m += disp[size_t(b) * hw + i];
    m /= hw;
    auto n = [&](int q) { return disp[size_t(b) * hw + q] / (m + kEps); };
    for_each_term(img, b, B, C, h, w, order, [&](int q, int st, const double* cf, double e, double inv_count) {
      double d = 0;
      for (int k = 0; k <= order; ++k) d += cf[k] * n(q + k * st);
      L += std::abs(d) * e * inv_count;
    });
  }
  return weight * L;
}

void smoothness_backward(const std::vector<double>& disp, const std::vector<double>& img, int B, int C, int h, int w,
                         double weight, std::vector<double>& gdisp, int order) {
  const int hw = h * w;
  auto sgn = [](double v) { return v > 0 ? 1.0 : v < 0 ? -1.0 : 0.0; };
  for (int b = 0; b < B; ++b) {
    double m = 0;
    for (int i = 0; i < hw; ++i) m += disp[size_t(b) * hw + i];
    m /= hw;
    const double inv = 1 / (m + kEps);
    auto n = [&](int q) { return disp[size_t(b) * hw + q] * inv; };
    // dL/dn by scattering each term's derivative to its pixels.
    std::vector<double> gn(hw, 0);
    for_each_term(img, b, B, C, h, w, order, [&](int q, int st, const double* cf, double e, double inv_count) {
      double d = 0;
      for (int k = 0; k <= order; ++k) d += cf[k] * n(q + k * st);
      const double g = weight * inv_count * e * sgn(d);
      for (int k = 0; k <= order; ++k) gn[q + k * st] += cf[k] * g;
    });
    // n_q = d_q / (m + eps), m = mean(d).
    double T = 0;
    for (int q = 0; q < hw; ++q) T += gn[q] * disp[size_t(b) * hw + q];
    for (int q = 0; q < hw; ++q) gdisp[size_t(b) * hw + q] += gn[q] * inv - T * inv * inv / hw;
  }
}

}  // namespace vkdba::ref
