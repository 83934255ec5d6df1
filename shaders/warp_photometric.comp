#version 450
#extension GL_GOOGLE_include_directive : require
#include "atomic_float.glsl"
// Inverse warping fused with the L1+SSIM photometric map: the warped image never goes to memory.
// Same warp as warp.comp (x0 = min(floor(x), W-2), border/zeros padding, validity mask) and the
// same map as photometric.comp (3x3 windows with reflection padding, C1 = 0.01^2, C2 = 0.03^2).
// Forward: one invocation per run of RUN target pixels along a row. It warps the 3 x (RUN+2)
//   neighbourhood (reflected at the borders) into registers, keeps per-column window sums
//   and slides them along the run, so each warped value is computed 3 (RUN+2)/RUN times
//   instead of going through memory; no shared memory (which does not pay on lavapipe).
//   texel src [B,C,H,W], texel depth [B,1,H,W], pose [B,S,4,4], K [B,3,3], texel target
//   [B,C,H,W] -> map [B,1,H,W], mask [B,1,H,W] and, when WRITE_COEF, the SSIM coefficients
//   (P, Q, R) of photometric.comp's coef pass without the dL/dmap factor, [3,B,C,H,W]:
//   dL/dy_q = sum_{p: q in window(p)} n(p,q)/9 gmap_p (P_p + Q_p y_q + R_p x_q).
// Backward (variant bwd): one invocation per target pixel q: recomputes its own warp, gathers
//   dL/dwarped_q from the 3x3 coefficients and gmap (+ the L1 part), then backpropagates it
//   through the bilinear sample and the projection as warp.comp's backward: gdepth (+=), gsrc
//   (+=, compare-and-swap float adds), pose partials [B, groups, 12] for warp_pose_reduce.
//! variant bwd -DBACKWARD=1
//! variant bwd_fatomic -DBACKWARD=1 -DFLOAT_ATOMICS=1
#extension GL_KHR_shader_subgroup_arithmetic : enable
#extension GL_KHR_shader_subgroup_basic : enable
#include "common.glsl"
layout(local_size_x_id = 0) in;
layout(constant_id = 1) const uint PADDING = 0;  // 0 border, 1 zeros
layout(constant_id = 2) const uint CH = 3;       // channels, 1..4
layout(constant_id = 3) const uint RUN = 4;      // forward: pixels per invocation
layout(constant_id = 4) const uint WRITE_COEF = 1;
layout(constant_id = 5) const uint WANT_SRC = 0;
layout(constant_id = 6) const uint WANT_DEPTH = 1;
layout(constant_id = 7) const uint WANT_POSE = 1;
layout(binding = 0) uniform samplerBuffer src;
layout(binding = 1) uniform samplerBuffer depth;
layout(std430, binding = 2) readonly buffer Pose { float pose[]; };
layout(std430, binding = 3) readonly buffer Kb { float Kmat[]; };
layout(binding = 4) uniform samplerBuffer target;
#ifndef BACKWARD
layout(std430, binding = 5) writeonly buffer M { float map[]; };
layout(std430, binding = 6) writeonly buffer Mask { float mask[]; };
layout(std430, binding = 7) writeonly buffer Cf { float coef[]; };
#else
layout(binding = 5) uniform samplerBuffer gmap;
layout(binding = 6) uniform samplerBuffer coef;
layout(std430, binding = 7) buffer GD { float gdepth[]; };
layout(std430, binding = 8) buffer GS { ATOMIC_FLOAT_T gsrc[]; };  // see atomic_float.glsl
layout(std430, binding = 9) writeonly buffer GP { float gpose_part[]; };
shared float red[12 * 64];
#endif
layout(push_constant) uniform P { uint B, H, W, S, s, nrun; float z_min, alpha; } p;

const float C1 = 0.0001, C2 = 0.0009;

float fx, fy, cx, cy;
mat3 R;
vec3 t;

void load_camera(uint b) {
  fx = Kmat[b * 9 + 0];
  cx = Kmat[b * 9 + 2];
  fy = Kmat[b * 9 + 4];
  cy = Kmat[b * 9 + 5];
  const uint m = (b * p.S + p.s) * 16;
  for (int r = 0; r < 3; ++r)
    for (int k = 0; k < 3; ++k) R[k][r] = pose[m + r * 4 + k];
  t = vec3(pose[m + 3], pose[m + 7], pose[m + 11]);
}

int refl(int i, int n) { return i < 0 ? -i : (i >= n ? 2 * n - 2 - i : i); }

// One axis of the bilinear footprint, exactly as warp.comp.
void axis(float u, int n, out int i0, out float f, out bool live) {
  if (PADDING == 0) {
    float uc = clamp(u, 0.0, float(n - 1));
    live = uc == u;
    i0 = min(int(floor(uc)), n - 2);
    f = uc - float(i0);
  } else {
    live = true;
    float uc = clamp(u, -2.0, float(n + 1));
    i0 = int(floor(uc));
    if (uc >= 0.0 && uc <= float(n - 1)) i0 = min(i0, n - 2);
    f = uc - float(i0);
  }
}

float tap(uint plane, int x, int y, int W, int H) {
  if (x < 0 || y < 0 || x >= W || y >= H) return 0.0;
  return texelFetch(src, int(plane) + y * W + x).r;
}

// The projection of target pixel (x, y): the sample point and its footprint.
struct Sample {
  vec3 q, X;
  float iz;
  bool zok, valid, lx, ly;
  int x0, y0;
  float ax, ay;
};

Sample project(uint b, int x, int y) {
  const int W = int(p.W), H = int(p.H);
  Sample sm;
  sm.q = vec3((float(x) - cx) / fx, (float(y) - cy) / fy, 1.0);
  const float d = texelFetch(depth, int(b * p.H * p.W) + y * W + x).r;
  const vec3 P = d * sm.q;
  sm.X = R * P + t;
  sm.zok = sm.X.z > p.z_min;
  sm.iz = sm.zok ? 1.0 / sm.X.z : 0.0;
  const float u = fx * sm.X.x * sm.iz + cx, v = fy * sm.X.y * sm.iz + cy;
  axis(sm.zok ? u : 0.0, W, sm.x0, sm.ax, sm.lx);
  axis(sm.zok ? v : 0.0, H, sm.y0, sm.ay, sm.ly);
  sm.valid = sm.zok && u >= 0.0 && u <= float(W - 1) && v >= 0.0 && v <= float(H - 1);
  return sm;
}

#ifndef BACKWARD

// The warped channels at target pixel (x, y) (components >= CH are 0).
vec4 warp_px(uint b, int x, int y, out bool valid) {
  const int W = int(p.W), H = int(p.H);
  const uint HW = p.H * p.W;
  Sample sm = project(b, x, y);
  valid = sm.valid;
  vec4 val = vec4(0.0);
  if (sm.zok)
    for (uint c = 0; c < CH; ++c) {
      uint plane = (b * CH + c) * HW;
      float i00 = tap(plane, sm.x0, sm.y0, W, H), i01 = tap(plane, sm.x0 + 1, sm.y0, W, H);
      float i10 = tap(plane, sm.x0, sm.y0 + 1, W, H), i11 = tap(plane, sm.x0 + 1, sm.y0 + 1, W, H);
      val[c] = mix(mix(i00, i01, sm.ax), mix(i10, i11, sm.ax), sm.ay);
    }
  return val;
}

vec4 target_px(uint b, int x, int y) {
  const uint HW = p.H * p.W;
  vec4 val = vec4(0.0);
  for (uint c = 0; c < CH; ++c) val[c] = texelFetch(target, int((b * CH + c) * HW) + y * int(p.W) + x).r;
  return val;
}

// Window sums of one column of the 3x3 window: target x, prediction y.
struct Col {
  vec4 x, y, xx, yy, xy;
};

void main() {
  const uint b = gl_WorkGroupID.y, HW = p.H * p.W;
  const uint id = gl_WorkGroupID.x * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
  if (id >= p.H * p.nrun) return;
  load_camera(b);
  const int W = int(p.W), H = int(p.H);
  const int y = int(id / p.nrun), xs = int(id % p.nrun) * int(RUN);
  const int rows[3] = int[3](refl(y - 1, H), y, refl(y + 1, H));
  const int kmax = min(int(RUN), W - xs) + 1;
  const Col zero = Col(vec4(0.0), vec4(0.0), vec4(0.0), vec4(0.0), vec4(0.0));
  Col c0 = zero, c1 = zero, c2 = zero;
  vec4 yprev = vec4(0.0), xprev = vec4(0.0), ycur = vec4(0.0), xcur = vec4(0.0);
  bool vprev = false, vcur = false;
  const uint n = p.B * CH * HW;
  for (int k = 0; k <= kmax; ++k) {
    c0 = c1;
    c1 = c2;
    yprev = ycur;
    xprev = xcur;
    vprev = vcur;
    const int col = refl(xs - 1 + k, W);
    Col c = zero;
    for (int r = 0; r < 3; ++r) {
      bool valid;
      vec4 yv = warp_px(b, col, rows[r], valid), xv = target_px(b, col, rows[r]);
      c.x += xv;
      c.y += yv;
      c.xx += xv * xv;
      c.yy += yv * yv;
      c.xy += xv * yv;
      if (r == 1) {
        ycur = yv;
        xcur = xv;
        vcur = valid;
      }
    }
    c2 = c;
    if (k < 2) continue;
    // Pixel x = xs + k - 2: its window is columns c0, c1, c2; its own values are the previous column's.
    const uint pix = uint(y * W + xs + k - 2);
    const vec4 mx = (c0.x + c1.x + c2.x) / 9.0, my = (c0.y + c1.y + c2.y) / 9.0;
    const vec4 sx = (c0.xx + c1.xx + c2.xx) / 9.0 - mx * mx, sy = (c0.yy + c1.yy + c2.yy) / 9.0 - my * my;
    const vec4 sxy = (c0.xy + c1.xy + c2.xy) / 9.0 - mx * my;
    const vec4 N1 = 2.0 * mx * my + C1, N2 = 2.0 * sxy + C2, D1 = mx * mx + my * my + C1, D2 = sx + sy + C2;
    const vec4 Sv = (N1 * N2) / (D1 * D2), v = (1.0 - Sv) * 0.5;
    float ssim = 0.0, l1 = 0.0;
    for (uint ch = 0; ch < CH; ++ch) {
      ssim += clamp(v[ch], 0.0, 1.0);
      l1 += abs(yprev[ch] - xprev[ch]);
    }
    map[b * HW + pix] = (p.alpha * ssim + (1.0 - p.alpha) * l1) / float(CH);
    mask[b * HW + pix] = vprev ? 1.0 : 0.0;
    if (WRITE_COEF != 0) {
      for (uint ch = 0; ch < CH; ++ch) {
        // dL/dS through the clamp (closed interval, like torch.clamp), per unit of gmap.
        const float g = (v[ch] >= 0.0 && v[ch] <= 1.0) ? -0.5 * p.alpha / float(CH) : 0.0;
        const float D = D1[ch] * D2[ch];
        const float A = g * (2.0 * mx[ch] * N2[ch] / D - Sv[ch] * 2.0 * my[ch] / D1[ch]);
        const float Bs = g * (-Sv[ch] / D2[ch]);
        const float Cs = g * (2.0 * N1[ch] / D);
        const uint i = (b * CH + ch) * HW + pix;
        coef[i] = A - 2.0 * Bs * my[ch] - Cs * mx[ch];
        coef[n + i] = 2.0 * Bs;
        coef[2 * n + i] = Cs;
      }
    }
  }
}

#else

void main() {
  const uint b = gl_WorkGroupID.y, HW = p.H * p.W;
  const uint pix = gl_WorkGroupID.x * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
  const int W = int(p.W), H = int(p.H);
  const uint n = p.B * CH * HW;
  vec3 gX = vec3(0.0), P = vec3(0.0);
  if (pix < HW) {
    load_camera(b);
    const int y = int(pix / p.W), x = int(pix % p.W);
    Sample sm = project(b, x, y);
    P = texelFetch(depth, int(b * HW + pix)).r * sm.q;
    if (sm.zok) {
      const float gq = texelFetch(gmap, int(b * HW + pix)).r;
      // The windows that read q: centres within one pixel, reflected reads counted twice.
      int nx[3], ny[3];
      for (int d = 0; d < 3; ++d) {
        nx[d] = 0;
        ny[d] = 0;
        for (int e = -1; e <= 1; ++e) {
          nx[d] += refl(x + d - 1 + e, W) == x ? 1 : 0;
          ny[d] += refl(y + d - 1 + e, H) == y ? 1 : 0;
        }
      }
      // Own values and bilinear slopes per channel, then one pass over the 3x3 windows (gmap
      // read once per window, not per channel).
      vec4 yq = vec4(0.0), xq = vec4(0.0), du = vec4(0.0), dv = vec4(0.0), acc = vec4(0.0);
      for (uint c = 0; c < CH; ++c) {
        const uint plane = (b * CH + c) * HW;
        float i00 = tap(plane, sm.x0, sm.y0, W, H), i01 = tap(plane, sm.x0 + 1, sm.y0, W, H);
        float i10 = tap(plane, sm.x0, sm.y0 + 1, W, H), i11 = tap(plane, sm.x0 + 1, sm.y0 + 1, W, H);
        yq[c] = mix(mix(i00, i01, sm.ax), mix(i10, i11, sm.ax), sm.ay);
        du[c] = mix(i01 - i00, i11 - i10, sm.ay);
        dv[c] = mix(i10 - i00, i11 - i01, sm.ax);
        xq[c] = texelFetch(target, int(plane + pix)).r;
      }
      for (int dy = 0; dy < 3; ++dy) {
        const int py = y + dy - 1;
        if (py < 0 || py >= H) continue;
        for (int dx = 0; dx < 3; ++dx) {
          const int px = x + dx - 1;
          if (px < 0 || px >= W) continue;
          const float wgt = float(nx[dx] * ny[dy]) * texelFetch(gmap, int(b * HW) + py * W + px).r;
          for (uint c = 0; c < CH; ++c) {
            const int i = int((b * CH + c) * HW) + py * W + px;
            acc[c] += wgt * (texelFetch(coef, i).r + texelFetch(coef, int(n) + i).r * yq[c] +
                             texelFetch(coef, int(2 * n) + i).r * xq[c]);
          }
        }
      }
      float gu = 0.0, gv = 0.0;
      for (uint c = 0; c < CH; ++c) {
        const uint plane = (b * CH + c) * HW;
        const float diff = yq[c] - xq[c];
        const float go = acc[c] / 9.0 + (1.0 - p.alpha) / float(CH) * gq * (diff > 0.0 ? 1.0 : (diff < 0.0 ? -1.0 : 0.0));
        gu += go * du[c];
        gv += go * dv[c];
        if (WANT_SRC != 0 && go != 0.0) {
          for (int k = 0; k < 4; ++k) {
            int xx = sm.x0 + (k & 1), yy = sm.y0 + (k >> 1);
            if (xx < 0 || yy < 0 || xx >= W || yy >= H) continue;
            float wgt = ((k & 1) != 0 ? sm.ax : 1.0 - sm.ax) * ((k >> 1) != 0 ? sm.ay : 1.0 - sm.ay);
            uint idx = plane + uint(yy * W + xx);
            atomic_add_float(gsrc, idx, go * wgt);
          }
        }
      }
      if (!sm.lx) gu = 0.0;
      if (!sm.ly) gv = 0.0;
      const float iz = sm.iz;
      gX = vec3(fx * iz * gu, fy * iz * gv, -(fx * sm.X.x * gu + fy * sm.X.y * gv) * iz * iz);
      if (WANT_DEPTH != 0) gdepth[b * HW + pix] += dot(gX, R * sm.q);
    }
  }
  if (WANT_POSE != 0) {
    // dL/dR = gX P^T, dL/dt = gX, summed over the workgroup's pixels (as warp.comp).
    float g[12];
    for (int r = 0; r < 3; ++r) {
      for (int k = 0; k < 3; ++k) g[r * 4 + k] = subgroupAdd(gX[r] * P[k]);
      g[r * 4 + 3] = subgroupAdd(gX[r]);
    }
    if (subgroupElect())
      for (int k = 0; k < 12; ++k) red[gl_SubgroupID * 12 + k] = g[k];
    barrier();
    if (gl_LocalInvocationID.x < 12) {
      float acc = 0.0;
      for (uint sg = 0; sg < gl_NumSubgroups; ++sg) acc += red[sg * 12 + gl_LocalInvocationID.x];
      gpose_part[(b * gl_NumWorkGroups.x + gl_WorkGroupID.x) * 12 + gl_LocalInvocationID.x] = acc;
    }
  }
}

#endif
