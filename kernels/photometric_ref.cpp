#include "kernels/photometric_ref.h"

#include <algorithm>
#include <cmath>

namespace vkdba::ref {

namespace {

constexpr double kC1 = 0.01 * 0.01, kC2 = 0.03 * 0.03;

int refl(int i, int n) { return i < 0 ? -i : (i >= n ? 2 * n - 2 - i : i); }

struct Window {
  size_t idx[9];
  double mx, my, sx, sy, sxy;
};

Window window(const ImageDims& d, const std::vector<double>& y, const std::vector<double>& x, size_t plane, int i, int j) {
  Window w;
  double ax = 0, ay = 0, axx = 0, ayy = 0, axy = 0;
  int k = 0;
  for (int dy = -1; dy <= 1; ++dy)
    for (int dx = -1; dx <= 1; ++dx) {
      size_t q = plane + size_t(refl(i + dy, d.H)) * d.W + refl(j + dx, d.W);
      w.idx[k++] = q;
      ax += x[q];
      ay += y[q];
      axx += x[q] * x[q];
      ayy += y[q] * y[q];
      axy += x[q] * y[q];
    }
  w.mx = ax / 9;
  w.my = ay / 9;
  w.sx = axx / 9 - w.mx * w.mx;
  w.sy = ayy / 9 - w.my * w.my;
  w.sxy = axy / 9 - w.mx * w.my;
  return w;
}

}  // namespace

std::vector<double> photometric_map(const ImageDims& d, const std::vector<double>& pred,
                                    const std::vector<double>& target, double alpha) {
  const size_t HW = size_t(d.H) * d.W;
  std::vector<double> map(size_t(d.B) * HW, 0);
  for (int b = 0; b < d.B; ++b)
    for (int c = 0; c < d.C; ++c) {
      size_t plane = (size_t(b) * d.C + c) * HW;
      for (int i = 0; i < d.H; ++i)
        for (int j = 0; j < d.W; ++j) {
          Window w = window(d, pred, target, plane, i, j);
          double n = (2 * w.mx * w.my + kC1) * (2 * w.sxy + kC2);
          double den = (w.mx * w.mx + w.my * w.my + kC1) * (w.sx + w.sy + kC2);
          double ssim = std::clamp((1 - n / den) / 2, 0.0, 1.0);
          size_t q = plane + size_t(i) * d.W + j;
          map[b * HW + size_t(i) * d.W + j] += (alpha * ssim + (1 - alpha) * std::abs(pred[q] - target[q])) / d.C;
        }
    }
  return map;
}

void photometric_map_backward(const ImageDims& d, const std::vector<double>& pred, const std::vector<double>& target,
                              const std::vector<double>& gmap, double alpha, std::vector<double>& gpred) {
  const size_t HW = size_t(d.H) * d.W;
  for (int b = 0; b < d.B; ++b)
    for (int c = 0; c < d.C; ++c) {
      size_t plane = (size_t(b) * d.C + c) * HW;
      for (int i = 0; i < d.H; ++i)
        for (int j = 0; j < d.W; ++j) {
          size_t q = plane + size_t(i) * d.W + j;
          double g = gmap[b * HW + size_t(i) * d.W + j] / d.C;
          double diff = pred[q] - target[q];
          gpred[q] += (1 - alpha) * g * (diff > 0 ? 1 : diff < 0 ? -1 : 0);
          Window w = window(d, pred, target, plane, i, j);
          double N1 = 2 * w.mx * w.my + kC1, N2 = 2 * w.sxy + kC2;
          double D1 = w.mx * w.mx + w.my * w.my + kC1, D2 = w.sx + w.sy + kC2;
          double S = N1 * N2 / (D1 * D2), v = (1 - S) / 2;
          if (v < 0 || v > 1) continue;
          double gS = -0.5 * alpha * g;
          double dmy = 2 * w.mx * N2 / (D1 * D2) - S * 2 * w.my / D1, dsy = -S / D2, dsxy = 2 * N1 / (D1 * D2);
          // Each window read contributes 1/9 to the mean and to the second moments.
          for (size_t k = 0; k < 9; ++k) {
            size_t r = w.idx[k];
            gpred[r] += gS * (dmy / 9 + dsy * (2 * pred[r] - 2 * w.my) / 9 + dsxy * (target[r] - w.mx) / 9);
          }
        }
    }
}

double loss_noise01(uint32_t v) {
  uint32_t state = v * 747796405u + 2891336453u;
  uint32_t word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
  return double(float((word >> 22u) ^ word) * (1.0f / 4294967296.0f));
}

double photometric_loss(const std::vector<std::vector<double>>& reproj, const std::vector<std::vector<double>>& identity,
                        const std::vector<std::vector<double>>& masks, const LossOptions& o,
                        std::vector<std::vector<double>>* gmaps) {
  const size_t S = reproj.size(), n = reproj[0].size();
  auto ident = [&](size_t s, size_t i) {
    return identity[s][i] + double(float(o.noise) * float(loss_noise01(uint32_t(i * S + s) ^ o.seed)));
  };
  auto valid = [&](size_t s, size_t i) { return !o.use_mask || masks[s][i] >= 0.5; };
  if (o.sum) {
    double L = 0;
    for (size_t s = 0; s < S; ++s) {
      double num = 0, den = 0;
      std::vector<double> m(n);
      for (size_t i = 0; i < n; ++i) {
        m[i] = valid(s, i) && (!o.automask || reproj[s][i] < ident(s, i)) ? 1 : 0;
        num += m[i] * reproj[s][i];
        den += m[i];
      }
      L += num / std::max(den, 1.0);
      if (gmaps)
        for (size_t i = 0; i < n; ++i) (*gmaps)[s][i] += o.weight * m[i] / std::max(den, 1.0);
    }
    return o.weight * L;
  }
  double num = 0, den = 0;
  std::vector<int> win(n, -1);
  for (size_t i = 0; i < n; ++i) {
    double best = 1e300;
    bool any = false;
    if (o.automask)
      for (size_t s = 0; s < S; ++s) {
        best = std::min(best, ident(s, i));
        any = true;
      }
    for (size_t s = 0; s < S; ++s)
      if (valid(s, i) && (reproj[s][i] < best || !any)) {
        best = reproj[s][i];
        win[i] = int(s);
        any = true;
      } else if (valid(s, i)) {
        any = true;
      }
    if (any) {
      num += best;
      den += 1;
    }
  }
  if (gmaps)
    for (size_t i = 0; i < n; ++i)
      if (win[i] >= 0) (*gmaps)[win[i]][i] += o.weight / std::max(den, 1.0);
  return o.weight * num / std::max(den, 1.0);
}

}  // namespace vkdba::ref
