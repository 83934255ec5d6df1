#version 450
#extension GL_GOOGLE_include_directive : require
// Per-pixel photometric error between a prediction y and a target x, both [B,C,H,W]:
//   map = alpha * mean_c clamp((1 - SSIM_c)/2, 0, 1) + (1 - alpha) * mean_c |y_c - x_c|
// SSIM over 3x3 windows with reflection padding (mu, sigma by 3x3 averages; C1 = 0.01^2,
// C2 = 0.03^2), as Monodepth2 writes it. map is [B,1,H,W].
// Backward, in two passes (variants):
//   coef: per pixel p and channel, the SSIM gradient as coefficients (P, Q, R) so that
//         dL/dy_q = sum_{p: q in window(p)} n(p,q)/9 (P_p + Q_p y_q + R_p x_q), n the number
//         of times the reflected window of p reads q. coef is [3,B,C,H,W].
//   bwd:  the gather above plus the L1 part; gy += (one invocation per element of y).
//! variant coef -DPASS=1
//! variant bwd -DPASS=2
#include "common.glsl"
#ifndef PASS
#define PASS 0
#endif
layout(local_size_x = 256) in;
layout(binding = 0) uniform samplerBuffer yv;  // prediction
layout(binding = 1) uniform samplerBuffer xv;  // target
#if PASS == 0
layout(std430, binding = 2) writeonly buffer M { float map[]; };
#elif PASS == 1
layout(binding = 2) uniform samplerBuffer gmap;
layout(std430, binding = 3) writeonly buffer Cf { float coef[]; };
#else
layout(binding = 2) uniform samplerBuffer gmap;
layout(binding = 3) uniform samplerBuffer coef;
layout(std430, binding = 4) buffer GY { float gy[]; };
#endif
layout(push_constant) uniform P { uint B, C, H, W; float alpha; } p;

const float C1 = 0.0001, C2 = 0.0009;

int refl(int i, int n) { return i < 0 ? -i : (i >= n ? 2 * n - 2 - i : i); }

// Window statistics of channel plane `plane` around (x, y).
void stats(int plane, int x, int y, out float mx, out float my, out float sx, out float sy, out float sxy) {
  int W = int(p.W), H = int(p.H);
  float ax = 0, ay = 0, axx = 0, ayy = 0, axy = 0;
  for (int dy = -1; dy <= 1; ++dy) {
    int row = plane + refl(y + dy, H) * W;
    for (int dx = -1; dx <= 1; ++dx) {
      int i = row + refl(x + dx, W);
      float a = texelFetch(xv, i).r, b = texelFetch(yv, i).r;
      ax += a;
      ay += b;
      axx += a * a;
      ayy += b * b;
      axy += a * b;
    }
  }
  mx = ax / 9.0;
  my = ay / 9.0;
  sx = axx / 9.0 - mx * mx;
  sy = ayy / 9.0 - my * my;
  sxy = axy / 9.0 - mx * my;
}

void main() {
  const uint HW = p.H * p.W;
  uint id = linear_id();
#if PASS == 0
  if (id >= p.B * HW) return;
  uint b = id / HW, pix = id % HW;
  int x = int(pix % p.W), y = int(pix / p.W);
  float ssim = 0.0, l1 = 0.0;
  for (uint c = 0; c < p.C; ++c) {
    int plane = int((b * p.C + c) * HW);
    float mx, my, sx, sy, sxy;
    stats(plane, x, y, mx, my, sx, sy, sxy);
    float n = (2.0 * mx * my + C1) * (2.0 * sxy + C2);
    float d = (mx * mx + my * my + C1) * (sx + sy + C2);
    ssim += clamp((1.0 - n / d) * 0.5, 0.0, 1.0);
    l1 += abs(texelFetch(yv, plane + int(pix)).r - texelFetch(xv, plane + int(pix)).r);
  }
  map[id] = (p.alpha * ssim + (1.0 - p.alpha) * l1) / float(p.C);
#elif PASS == 1
  if (id >= p.B * p.C * HW) return;
  uint bc = id / HW, pix = id % HW, b = bc / p.C;
  int x = int(pix % p.W), y = int(pix / p.W);
  float mx, my, sx, sy, sxy;
  stats(int(bc * HW), x, y, mx, my, sx, sy, sxy);
  float N1 = 2.0 * mx * my + C1, N2 = 2.0 * sxy + C2, D1 = mx * mx + my * my + C1, D2 = sx + sy + C2;
  float S = (N1 * N2) / (D1 * D2), v = (1.0 - S) * 0.5;
  // dL/dS through the clamp (which passes gradient on its closed interval, like torch.clamp).
  float g = (v >= 0.0 && v <= 1.0) ? -0.5 * p.alpha / float(p.C) * texelFetch(gmap, int(b * HW + pix)).r : 0.0;
  float A = g * (2.0 * mx * N2 / (D1 * D2) - S * 2.0 * my / D1);
  float Bs = g * (-S / D2);
  float Cs = g * (2.0 * N1 / (D1 * D2));
  uint n = p.B * p.C * HW;
  coef[id] = A - 2.0 * Bs * my - Cs * mx;
  coef[n + id] = 2.0 * Bs;
  coef[2 * n + id] = Cs;
#else
  if (id >= p.B * p.C * HW) return;
  uint bc = id / HW, pix = id % HW, b = bc / p.C;
  int x = int(pix % p.W), y = int(pix / p.W), W = int(p.W), H = int(p.H);
  uint n = p.B * p.C * HW;
  float yq = texelFetch(yv, int(id)).r, xq = texelFetch(xv, int(id)).r;
  float acc = 0.0;
  // Windows that read q: centres within one pixel, counting reflected reads twice.
  for (int py = max(y - 1, 0); py <= min(y + 1, H - 1); ++py) {
    int ny = 0;
    for (int d = -1; d <= 1; ++d) ny += refl(py + d, H) == y ? 1 : 0;
    for (int px = max(x - 1, 0); px <= min(x + 1, W - 1); ++px) {
      int nx = 0;
      for (int d = -1; d <= 1; ++d) nx += refl(px + d, W) == x ? 1 : 0;
      int i = int(bc * HW) + py * W + px;
      float P_ = texelFetch(coef, i).r, Q_ = texelFetch(coef, int(n) + i).r, R_ = texelFetch(coef, int(2 * n) + i).r;
      acc += float(nx * ny) * (P_ + Q_ * yq + R_ * xq);
    }
  }
  float diff = yq - xq;
  float l1g = (1.0 - p.alpha) / float(p.C) * texelFetch(gmap, int(b * HW + pix)).r * (diff > 0.0 ? 1.0 : (diff < 0.0 ? -1.0 : 0.0));
  gy[id] += acc / 9.0 + l1g;
#endif
}
