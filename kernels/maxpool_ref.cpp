#include "kernels/maxpool_ref.h"

#include <cmath>
#include <cstddef>

namespace vkdba::ref {

MaxPoolResult maxpool_forward(int NC, int H, int W, const std::vector<double>& x, int k, int s, int pad) {
  const int OH = (H + 2 * pad - k) / s + 1, OW = (W + 2 * pad - k) / s + 1;
  MaxPoolResult r;
  r.y.resize(std::size_t(NC) * OH * OW);
  r.argmax.resize(r.y.size());
  for (int c = 0; c < NC; ++c)
    for (int oy = 0; oy < OH; ++oy)
      for (int ox = 0; ox < OW; ++ox) {
        double best = -INFINITY;
        int bi = -1;
        for (int ky = 0; ky < k; ++ky)
          for (int kx = 0; kx < k; ++kx) {
            int iy = oy * s - pad + ky, ix = ox * s - pad + kx;
            if (iy < 0 || iy >= H || ix < 0 || ix >= W) continue;
            double v = x[std::size_t(c) * H * W + iy * W + ix];
            if (bi < 0 || v > best) best = v, bi = iy * W + ix;
          }
        std::size_t o = (std::size_t(c) * OH + oy) * OW + ox;
        r.y[o] = best;
        r.argmax[o] = bi;
      }
  return r;
}

std::vector<double> maxpool_backward(int NC, int H, int W, const MaxPoolResult& f, const std::vector<double>& dy) {
  std::vector<double> dx(std::size_t(NC) * H * W, 0.0);
  const std::size_t per = f.y.size() / NC;
  for (std::size_t o = 0; o < f.y.size(); ++o) dx[(o / per) * H * W + f.argmax[o]] += dy[o];
  return dx;
}

}  // namespace vkdba::ref
