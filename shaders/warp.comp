#version 450
#extension GL_GOOGLE_include_directive : require
#include "atomic_float.glsl"
// Inverse warping: back-project each target pixel with its depth and K^-1, move it with T
// (target to source, X_s = R X_t + t), project with K and sample the source bilinearly.
// Pixel centres sit at integer coordinates; x0 = min(floor(x), W-2) inside the image, so an
// exact integer takes the derivative to its right. Padding (constant 1): 0 border (the
// coordinate is clamped into the image; no coordinate gradient where clamped), 1 zeros.
// A pixel is valid when Z > z_min and the sample lies inside [0,W-1]x[0,H-1]; where
// Z <= z_min the output is 0 and nothing flows back.
// Forward:  texel src [B,C,H,W], texel depth [B,1,H,W], pose [B,S,4,4], K [B,3,3]
//           -> warped [B,C,H,W], mask [B,1,H,W].
// Backward (variant bwd): + texel gwarped -> gdepth (+=), gsrc (+=, atomic), pose partials
//           [B, groups, 12] (the 3x4 top block, summed by warp_pose_reduce).
//! variant bwd -DBACKWARD=1
//! variant bwd_fatomic -DBACKWARD=1 -DFLOAT_ATOMICS=1
#extension GL_KHR_shader_subgroup_arithmetic : enable
#extension GL_KHR_shader_subgroup_basic : enable
#include "common.glsl"
layout(local_size_x_id = 0) in;
layout(constant_id = 1) const uint PADDING = 0;
layout(constant_id = 2) const uint WANT_SRC = 1;
layout(constant_id = 3) const uint WANT_DEPTH = 1;
layout(constant_id = 4) const uint WANT_POSE = 1;
layout(binding = 0) uniform samplerBuffer src;
layout(binding = 1) uniform samplerBuffer depth;
layout(std430, binding = 2) readonly buffer Pose { float pose[]; };
layout(std430, binding = 3) readonly buffer Kb { float Kmat[]; };
#ifndef BACKWARD
layout(std430, binding = 4) writeonly buffer Out { float warped[]; };
layout(std430, binding = 5) writeonly buffer Mask { float mask[]; };
#else
layout(binding = 4) uniform samplerBuffer gwarped;
layout(std430, binding = 5) buffer GD { float gdepth[]; };
layout(std430, binding = 6) buffer GS { ATOMIC_FLOAT_T gsrc[]; };  // see atomic_float.glsl
layout(std430, binding = 7) writeonly buffer GP { float gpose_part[]; };
shared float red[12 * 64];
#endif
layout(push_constant) uniform P { uint B, C, H, W, S, s; float z_min; } p;

// One axis of the bilinear footprint: first tap i0, fraction f, and whether the coordinate
// moves the sample (false where border padding clamped it).
void axis(float u, int n, out int i0, out float f, out bool live) {
  if (PADDING == 0) {
    float uc = clamp(u, 0.0, float(n - 1));
    live = uc == u;
    i0 = min(int(floor(uc)), n - 2);
    f = uc - float(i0);
  } else {
    live = true;
    float uc = clamp(u, -2.0, float(n + 1));  // beyond this every tap is outside anyway
    i0 = int(floor(uc));
    if (uc >= 0.0 && uc <= float(n - 1)) i0 = min(i0, n - 2);
    f = uc - float(i0);
  }
}

float tap(uint plane, int x, int y, int W, int H) {
  if (x < 0 || y < 0 || x >= W || y >= H) return 0.0;
  return texelFetch(src, int(plane) + y * W + x).r;
}

void main() {
  const uint b = gl_WorkGroupID.y, HW = p.H * p.W;
  const uint pix = gl_WorkGroupID.x * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
  const int W = int(p.W), H = int(p.H);
  vec3 gX = vec3(0.0), P = vec3(0.0);
  bool in_range = pix < HW;
  if (in_range) {
    const int y = int(pix / p.W), x = int(pix % p.W);
    const float fx = Kmat[b * 9 + 0], cx = Kmat[b * 9 + 2], fy = Kmat[b * 9 + 4], cy = Kmat[b * 9 + 5];
    const uint m = (b * p.S + p.s) * 16;
    mat3 R;
    for (int r = 0; r < 3; ++r)
      for (int k = 0; k < 3; ++k) R[k][r] = pose[m + r * 4 + k];
    const vec3 t = vec3(pose[m + 3], pose[m + 7], pose[m + 11]);
    const vec3 q = vec3((float(x) - cx) / fx, (float(y) - cy) / fy, 1.0);
    const float d = texelFetch(depth, int(b * HW + pix)).r;
    P = d * q;
    const vec3 X = R * P + t;
    const bool zok = X.z > p.z_min;
    const float iz = zok ? 1.0 / X.z : 0.0;
    const float u = fx * X.x * iz + cx, v = fy * X.y * iz + cy;
    int x0, y0;
    float ax, ay;
    bool lx, ly;
    axis(zok ? u : 0.0, W, x0, ax, lx);
    axis(zok ? v : 0.0, H, y0, ay, ly);
#ifndef BACKWARD
    mask[b * HW + pix] = (zok && u >= 0.0 && u <= float(W - 1) && v >= 0.0 && v <= float(H - 1)) ? 1.0 : 0.0;
    for (uint c = 0; c < p.C; ++c) {
      uint plane = (b * p.C + c) * HW;
      float val = 0.0;
      if (zok) {
        float i00 = tap(plane, x0, y0, W, H), i01 = tap(plane, x0 + 1, y0, W, H);
        float i10 = tap(plane, x0, y0 + 1, W, H), i11 = tap(plane, x0 + 1, y0 + 1, W, H);
        val = mix(mix(i00, i01, ax), mix(i10, i11, ax), ay);
      }
      warped[plane + pix] = val;
    }
#else
    if (zok) {
      float gu = 0.0, gv = 0.0;
      for (uint c = 0; c < p.C; ++c) {
        uint plane = (b * p.C + c) * HW;
        float go = texelFetch(gwarped, int(plane + pix)).r;
        float i00 = tap(plane, x0, y0, W, H), i01 = tap(plane, x0 + 1, y0, W, H);
        float i10 = tap(plane, x0, y0 + 1, W, H), i11 = tap(plane, x0 + 1, y0 + 1, W, H);
        gu += go * mix(i01 - i00, i11 - i10, ay);
        gv += go * mix(i10 - i00, i11 - i01, ax);
        if (WANT_SRC != 0 && go != 0.0) {
          for (int k = 0; k < 4; ++k) {
            int xx = x0 + (k & 1), yy = y0 + (k >> 1);
            if (xx < 0 || yy < 0 || xx >= W || yy >= H) continue;
            float wgt = ((k & 1) != 0 ? ax : 1.0 - ax) * ((k >> 1) != 0 ? ay : 1.0 - ay);
            uint idx = plane + uint(yy * W + xx);
            atomic_add_float(gsrc, idx, go * wgt);
          }
        }
      }
      if (!lx) gu = 0.0;
      if (!ly) gv = 0.0;
      gX = vec3(fx * iz * gu, fy * iz * gv, -(fx * X.x * gu + fy * X.y * gv) * iz * iz);
      if (WANT_DEPTH != 0) gdepth[b * HW + pix] += dot(gX, R * q);
    }
#endif
  }
#ifdef BACKWARD
  if (WANT_POSE != 0) {
    // dL/dR = gX P^T, dL/dt = gX, summed over the workgroup's pixels.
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
#endif
}
