#include "kernels/avgpool_ref.h"

#include <cstddef>

namespace vkdba::ref {

namespace {
// Adaptive window [floor(o*I/O), ceil((o+1)*I/O)).
int lo(int o, int I, int O) { return (o * I) / O; }
int hi(int o, int I, int O) { return ((o + 1) * I + O - 1) / O; }
}  // namespace

std::vector<double> avgpool_forward(int NC, int H, int W, int OH, int OW, const std::vector<double>& x) {
  std::vector<double> y(std::size_t(NC) * OH * OW);
  for (int c = 0; c < NC; ++c)
    for (int oy = 0; oy < OH; ++oy)
      for (int ox = 0; ox < OW; ++ox) {
        double s = 0;
        int y0 = lo(oy, H, OH), y1 = hi(oy, H, OH), x0 = lo(ox, W, OW), x1 = hi(ox, W, OW);
        for (int iy = y0; iy < y1; ++iy)
          for (int ix = x0; ix < x1; ++ix) s += x[std::size_t(c) * H * W + iy * W + ix];
        y[(std::size_t(c) * OH + oy) * OW + ox] = s / ((y1 - y0) * (x1 - x0));
      }
  return y;
}

std::vector<double> avgpool_backward(int NC, int H, int W, int OH, int OW, const std::vector<double>& dy) {
  std::vector<double> dx(std::size_t(NC) * H * W, 0.0);
  for (int c = 0; c < NC; ++c)
    for (int oy = 0; oy < OH; ++oy)
      for (int ox = 0; ox < OW; ++ox) {
        int y0 = lo(oy, H, OH), y1 = hi(oy, H, OH), x0 = lo(ox, W, OW), x1 = hi(ox, W, OW);
        double g = dy[(std::size_t(c) * OH + oy) * OW + ox] / ((y1 - y0) * (x1 - x0));
        for (int iy = y0; iy < y1; ++iy)
          for (int ix = x0; ix < x1; ++ix) dx[std::size_t(c) * H * W + iy * W + ix] += g;
      }
  return dx;
}

}  // namespace vkdba::ref
