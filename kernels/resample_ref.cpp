#include "kernels/resample_ref.h"

#include <algorithm>
#include <cstddef>

namespace vkdba::ref {

namespace {
struct Tap { int i0, i1; double l; };
// Per-axis taps: nearest reads floor(o*I/O) with weight 1; bilinear follows PyTorch's
// align_corners=False source (o+0.5)*I/O-0.5 clamped at 0.
Tap tap(bool bilinear, int o, int I, int O) {
  if (!bilinear) {
    int i = std::min((o * I) / O, I - 1);
    return {i, i, 0.0};
  }
  double src = std::max(0.0, (o + 0.5) * double(I) / O - 0.5);
  int i0 = std::min(int(src), I - 1);
  return {i0, std::min(i0 + 1, I - 1), src - i0};
}
}  // namespace

std::vector<double> resample_forward(bool bilinear, int NC, int H, int W, int OH, int OW, const std::vector<double>& x) {
  std::vector<double> y(std::size_t(NC) * OH * OW);
  for (int c = 0; c < NC; ++c)
    for (int oy = 0; oy < OH; ++oy) {
      Tap ty = tap(bilinear, oy, H, OH);
      for (int ox = 0; ox < OW; ++ox) {
        Tap tx = tap(bilinear, ox, W, OW);
        auto at = [&](int iy, int ix) { return x[std::size_t(c) * H * W + iy * W + ix]; };
        y[(std::size_t(c) * OH + oy) * OW + ox] =
            (1 - ty.l) * ((1 - tx.l) * at(ty.i0, tx.i0) + tx.l * at(ty.i0, tx.i1)) +
            ty.l * ((1 - tx.l) * at(ty.i1, tx.i0) + tx.l * at(ty.i1, tx.i1));
      }
    }
  return y;
}

std::vector<double> resample_backward(bool bilinear, int NC, int H, int W, int OH, int OW, const std::vector<double>& dy) {
  std::vector<double> dx(std::size_t(NC) * H * W, 0.0);
  for (int c = 0; c < NC; ++c)
    for (int oy = 0; oy < OH; ++oy) {
      Tap ty = tap(bilinear, oy, H, OH);
      for (int ox = 0; ox < OW; ++ox) {
        Tap tx = tap(bilinear, ox, W, OW);
        double g = dy[(std::size_t(c) * OH + oy) * OW + ox];
        auto add = [&](int iy, int ix, double w) { dx[std::size_t(c) * H * W + iy * W + ix] += w * g; };
        add(ty.i0, tx.i0, (1 - ty.l) * (1 - tx.l));
        add(ty.i0, tx.i1, (1 - ty.l) * tx.l);
        add(ty.i1, tx.i0, ty.l * (1 - tx.l));
        add(ty.i1, tx.i1, ty.l * tx.l);
      }
    }
  return dx;
}

}  // namespace vkdba::ref
