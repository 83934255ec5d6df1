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

}  // namespace

double smoothness(const std::vector<double>& disp, const std::vector<double>& img, int B, int C, int h, int w,
                  double weight, int order) {
  const int hw = h * w;
  if (order == 2) {
    double sx = 0, sy = 0;
    for (int b = 0; b < B; ++b) {
      double m = 0;
      for (int i = 0; i < hw; ++i) m += disp[size_t(b) * hw + i];
      m /= hw;
      auto n = [&](int q) { return disp[size_t(b) * hw + q] / (m + kEps); };
      for (int i = 0; i < h; ++i)
        for (int j = 0; j < w; ++j) {
          int q = i * w + j;
          if (j >= 1 && j + 1 < w) sx += std::abs(n(q - 1) - 2 * n(q) + n(q + 1)) * edge2(img, b, C, hw, q, 1);
          if (i >= 1 && i + 1 < h) sy += std::abs(n(q - w) - 2 * n(q) + n(q + w)) * edge2(img, b, C, hw, q, w);
        }
    }
    return weight * (sx / (double(B) * h * (w - 2)) + sy / (double(B) * (h - 2) * w));
  }
  double sx = 0, sy = 0;
  for (int b = 0; b < B; ++b) {
    double m = 0;
    for (int i = 0; i < hw; ++i) m += disp[size_t(b) * hw + i];
    m /= hw;
    auto n = [&](int q) { return disp[size_t(b) * hw + q] / (m + kEps); };
    for (int i = 0; i < h; ++i)
      for (int j = 0; j < w; ++j) {
        int q = i * w + j;
        if (j + 1 < w) sx += std::abs(n(q) - n(q + 1)) * edge(img, b, C, hw, q, q + 1);
        if (i + 1 < h) sy += std::abs(n(q) - n(q + w)) * edge(img, b, C, hw, q, q + w);
      }
  }
  return weight * (sx / (double(B) * h * (w - 1)) + sy / (double(B) * (h - 1) * w));
}

void smoothness_backward(const std::vector<double>& disp, const std::vector<double>& img, int B, int C, int h, int w,
                         double weight, std::vector<double>& gdisp, int order) {
  const int hw = h * w;
  const double cx = weight / (double(B) * h * (w - order)), cy = weight / (double(B) * (h - order) * w);
  auto sgn = [](double v) { return v > 0 ? 1.0 : v < 0 ? -1.0 : 0.0; };
  for (int b = 0; b < B; ++b) {
    double m = 0;
    for (int i = 0; i < hw; ++i) m += disp[size_t(b) * hw + i];
    m /= hw;
    const double inv = 1 / (m + kEps);
    auto n = [&](int q) { return disp[size_t(b) * hw + q] * inv; };
    // dL/dn by scattering each term's derivative to its two pixels.
    std::vector<double> gn(hw, 0);
    for (int i = 0; i < h; ++i)
      for (int j = 0; j < w; ++j) {
        int q = i * w + j;
        if (order == 2) {
          if (j >= 1 && j + 1 < w) {
            double g = cx * edge2(img, b, C, hw, q, 1) * sgn(n(q - 1) - 2 * n(q) + n(q + 1));
            gn[q - 1] += g;
            gn[q] -= 2 * g;
            gn[q + 1] += g;
          }
          if (i >= 1 && i + 1 < h) {
            double g = cy * edge2(img, b, C, hw, q, w) * sgn(n(q - w) - 2 * n(q) + n(q + w));
            gn[q - w] += g;
            gn[q] -= 2 * g;
            gn[q + w] += g;
          }
          continue;
        }
        if (j + 1 < w) {
          double g = cx * edge(img, b, C, hw, q, q + 1) * sgn(n(q) - n(q + 1));
          gn[q] += g;
          gn[q + 1] -= g;
        }
        if (i + 1 < h) {
          double g = cy * edge(img, b, C, hw, q, q + w) * sgn(n(q) - n(q + w));
          gn[q] += g;
          gn[q + w] -= g;
        }
      }
    // n_q = d_q / (m + eps), m = mean(d).
    double T = 0;
    for (int q = 0; q < hw; ++q) T += gn[q] * disp[size_t(b) * hw + q];
    for (int q = 0; q < hw; ++q) gdisp[size_t(b) * hw + q] += gn[q] * inv - T * inv * inv / hw;
  }
}

}  // namespace vkdba::ref
