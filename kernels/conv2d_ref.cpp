#include "kernels/conv2d_ref.h"

#include <cstddef>

namespace vkdba::ref {

namespace {
// The input index read at padded position (iy, ix), or -1 where zero padding reads a zero.
long source(const Conv2dShape& s, int iy, int ix) {
  if (s.reflect) {
    iy = iy < 0 ? -iy : (iy >= s.H ? 2 * s.H - 2 - iy : iy);
    ix = ix < 0 ? -ix : (ix >= s.W ? 2 * s.W - 2 - ix : ix);
  } else if (iy < 0 || iy >= s.H || ix < 0 || ix >= s.W) {
    return -1;
  }
  return long(iy) * s.W + ix;
}
}  // namespace

std::vector<double> conv2d_forward(const Conv2dShape& s, const std::vector<double>& x, const std::vector<double>& w,
                                   const std::vector<double>& bias) {
  const int OH = s.OH(), OW = s.OW();
  std::vector<double> y(std::size_t(s.N) * s.K * OH * OW);
  for (int n = 0; n < s.N; ++n)
    for (int k = 0; k < s.K; ++k)
      for (int oy = 0; oy < OH; ++oy)
        for (int ox = 0; ox < OW; ++ox) {
          double acc = bias.empty() ? 0.0 : bias[k];
          for (int c = 0; c < s.C; ++c)
            for (int ky = 0; ky < s.KH; ++ky)
              for (int kx = 0; kx < s.KW; ++kx) {
                long src = source(s, oy * s.stride - s.pad + ky, ox * s.stride - s.pad + kx);
                if (src < 0) continue;
                acc += w[((std::size_t(k) * s.C + c) * s.KH + ky) * s.KW + kx] * x[(std::size_t(n) * s.C + c) * s.H * s.W + src];
              }
          y[((std::size_t(n) * s.K + k) * OH + oy) * OW + ox] = acc;
        }
  return y;
}

Conv2dGrads conv2d_backward(const Conv2dShape& s, const std::vector<double>& x, const std::vector<double>& w,
                            const std::vector<double>& dy) {
  const int OH = s.OH(), OW = s.OW();
  Conv2dGrads g;
  g.dx.assign(x.size(), 0.0);
  g.dw.assign(w.size(), 0.0);
  g.db.assign(s.K, 0.0);
  for (int n = 0; n < s.N; ++n)
    for (int k = 0; k < s.K; ++k)
      for (int oy = 0; oy < OH; ++oy)
        for (int ox = 0; ox < OW; ++ox) {
          double d = dy[((std::size_t(n) * s.K + k) * OH + oy) * OW + ox];
          g.db[k] += d;
          for (int c = 0; c < s.C; ++c)
            for (int ky = 0; ky < s.KH; ++ky)
              for (int kx = 0; kx < s.KW; ++kx) {
                long src = source(s, oy * s.stride - s.pad + ky, ox * s.stride - s.pad + kx);
                if (src < 0) continue;
                std::size_t wi = ((std::size_t(k) * s.C + c) * s.KH + ky) * s.KW + kx;
                std::size_t xi = (std::size_t(n) * s.C + c) * s.H * s.W + src;
                g.dw[wi] += d * x[xi];
                g.dx[xi] += d * w[wi];
              }
        }
  return g;
}

}  // namespace vkdba::ref
