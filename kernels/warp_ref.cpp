#include "kernels/warp_ref.h"

#include <algorithm>
#include <cmath>

namespace vkdba::ref {

namespace {

// One axis of the bilinear footprint (see shaders/warp.comp).
void axis(double u, int n, bool zeros, int& i0, double& f, bool& live) {
  if (!zeros) {
    double uc = std::clamp(u, 0.0, double(n - 1));
    live = uc == u;
    i0 = std::min(int(std::floor(uc)), n - 2);
    f = uc - i0;
  } else {
    live = true;
    double uc = std::clamp(u, -2.0, double(n + 1));
    i0 = int(std::floor(uc));
    if (uc >= 0 && uc <= n - 1) i0 = std::min(i0, n - 2);
    f = uc - i0;
  }
}

struct PixelGeom {
  double q[3], P[3], X[3], R[9], fx, fy, iz, u, v;
  bool zok;
  int x0, y0;
  double ax, ay;
  bool lx, ly;
};

PixelGeom geom(const WarpDims& d, const std::vector<double>& depth, const std::vector<double>& pose,
               const std::vector<double>& K, int b, int y, int x) {
  PixelGeom g;
  const double* k = &K[9 * b];
  g.fx = k[0];
  g.fy = k[4];
  const double cx = k[2], cy = k[5];
  const double* T = &pose[16 * (b * d.S + d.s)];
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) g.R[3 * r + c] = T[4 * r + c];
  g.q[0] = (x - cx) / g.fx;
  g.q[1] = (y - cy) / g.fy;
  g.q[2] = 1;
  double dp = depth[(size_t(b) * d.H + y) * d.W + x];
  for (int i = 0; i < 3; ++i) g.P[i] = dp * g.q[i];
  for (int r = 0; r < 3; ++r) g.X[r] = g.R[3 * r] * g.P[0] + g.R[3 * r + 1] * g.P[1] + g.R[3 * r + 2] * g.P[2] + T[4 * r + 3];
  g.zok = g.X[2] > d.z_min;
  g.iz = g.zok ? 1 / g.X[2] : 0;
  g.u = g.fx * g.X[0] * g.iz + cx;
  g.v = g.fy * g.X[1] * g.iz + cy;
  axis(g.zok ? g.u : 0, d.W, d.zeros_padding, g.x0, g.ax, g.lx);
  axis(g.zok ? g.v : 0, d.H, d.zeros_padding, g.y0, g.ay, g.ly);
  return g;
}

double tap(const std::vector<double>& src, size_t plane, int x, int y, int W, int H) {
  if (x < 0 || y < 0 || x >= W || y >= H) return 0;
  return src[plane + size_t(y) * W + x];
}

}  // namespace

void warp_forward(const WarpDims& d, const std::vector<double>& src, const std::vector<double>& depth,
                  const std::vector<double>& pose, const std::vector<double>& K, std::vector<double>& warped,
                  std::vector<double>& mask) {
  const size_t HW = size_t(d.H) * d.W;
  warped.assign(size_t(d.B) * d.C * HW, 0);
  mask.assign(size_t(d.B) * HW, 0);
  for (int b = 0; b < d.B; ++b)
    for (int y = 0; y < d.H; ++y)
      for (int x = 0; x < d.W; ++x) {
        PixelGeom g = geom(d, depth, pose, K, b, y, x);
        size_t pix = size_t(y) * d.W + x;
        mask[b * HW + pix] = (g.zok && g.u >= 0 && g.u <= d.W - 1 && g.v >= 0 && g.v <= d.H - 1) ? 1 : 0;
        if (!g.zok) continue;
        for (int c = 0; c < d.C; ++c) {
          size_t plane = (size_t(b) * d.C + c) * HW;
          double i00 = tap(src, plane, g.x0, g.y0, d.W, d.H), i01 = tap(src, plane, g.x0 + 1, g.y0, d.W, d.H);
          double i10 = tap(src, plane, g.x0, g.y0 + 1, d.W, d.H), i11 = tap(src, plane, g.x0 + 1, g.y0 + 1, d.W, d.H);
          warped[plane + pix] = (1 - g.ay) * ((1 - g.ax) * i00 + g.ax * i01) + g.ay * ((1 - g.ax) * i10 + g.ax * i11);
        }
      }
}

void warp_backward(const WarpDims& d, const std::vector<double>& src, const std::vector<double>& depth,
                   const std::vector<double>& pose, const std::vector<double>& K, const std::vector<double>& gwarped,
                   std::vector<double>& gsrc, std::vector<double>& gdepth, std::vector<double>& gpose) {
  const size_t HW = size_t(d.H) * d.W;
  for (int b = 0; b < d.B; ++b)
    for (int y = 0; y < d.H; ++y)
      for (int x = 0; x < d.W; ++x) {
        PixelGeom g = geom(d, depth, pose, K, b, y, x);
        if (!g.zok) continue;
        size_t pix = size_t(y) * d.W + x;
        double gu = 0, gv = 0;
        for (int c = 0; c < d.C; ++c) {
          size_t plane = (size_t(b) * d.C + c) * HW;
          double go = gwarped[plane + pix];
          double i00 = tap(src, plane, g.x0, g.y0, d.W, d.H), i01 = tap(src, plane, g.x0 + 1, g.y0, d.W, d.H);
          double i10 = tap(src, plane, g.x0, g.y0 + 1, d.W, d.H), i11 = tap(src, plane, g.x0 + 1, g.y0 + 1, d.W, d.H);
          gu += go * ((1 - g.ay) * (i01 - i00) + g.ay * (i11 - i10));
          gv += go * ((1 - g.ax) * (i10 - i00) + g.ax * (i11 - i01));
          if (!gsrc.empty())
            for (int k = 0; k < 4; ++k) {
              int xx = g.x0 + (k & 1), yy = g.y0 + (k >> 1);
              if (xx < 0 || yy < 0 || xx >= d.W || yy >= d.H) continue;
              double w = ((k & 1) ? g.ax : 1 - g.ax) * ((k >> 1) ? g.ay : 1 - g.ay);
              gsrc[plane + size_t(yy) * d.W + xx] += go * w;
            }
        }
        if (!g.lx) gu = 0;
        if (!g.ly) gv = 0;
        double gX[3] = {g.fx * g.iz * gu, g.fy * g.iz * gv, -(g.fx * g.X[0] * gu + g.fy * g.X[1] * gv) * g.iz * g.iz};
        if (!gdepth.empty()) {
          double s = 0;
          for (int r = 0; r < 3; ++r) s += gX[r] * (g.R[3 * r] * g.q[0] + g.R[3 * r + 1] * g.q[1] + g.R[3 * r + 2] * g.q[2]);
          gdepth[b * HW + pix] += s;
        }
        if (!gpose.empty()) {
          double* gT = &gpose[16 * (b * d.S + d.s)];
          for (int r = 0; r < 3; ++r) {
            for (int c = 0; c < 3; ++c) gT[4 * r + c] += gX[r] * g.P[c];
            gT[4 * r + 3] += gX[r];
          }
        }
      }
}

}  // namespace vkdba::ref
