// Shared pieces of the BA-layer kernels: level intrinsics, the projection of a pixel through a
// pose, bilinear sampling of the interleaved (F, Gx, Gy) maps, and the workgroup reduction of
// per-thread partial sums. kernels/ba_ref.cpp is the same math in double.
#ifndef VKDBA_BA_COMMON_GLSL
#define VKDBA_BA_COMMON_GLSL

// Level intrinsics from K (row-major 3x3 at input size) and the level's scale: (fx, fy, cx, cy).
vec4 ba_level_K(float k0, float k2, float k4, float k5, float sx, float sy) {
  return vec4(sx * k0, sy * k4, sx * (k2 + 0.5) - 0.5, sy * (k5 + 0.5) - 0.5);
}

// Row-major 4x4 pose rows -> R (GLSL column-major) and t.
void ba_pose(vec4 r0, vec4 r1, vec4 r2, out mat3 R, out vec3 t) {
  R = mat3(r0.x, r1.x, r2.x, r0.y, r1.y, r2.y, r0.z, r1.z, r2.z);
  t = vec3(r0.w, r1.w, r2.w);
}

struct BAGeo {
  bool valid;
  vec3 q, a, X, P0, P1;
  float u, v;
  int i0, j0;
  float ax, ay;
};

// Pixel (i, j) at depth d through (R, t). Invalid samples get safe, finite stand-ins (sample
// at the origin, Z = 1) so that callers can multiply by 0 instead of branching, which keeps the
// subgroup operations in uniform control flow.
BAGeo ba_geometry(vec4 Kl, mat3 R, vec3 t, float d, int i, int j, int H, int W, float z_min) {
  BAGeo g;
  g.q = vec3((float(j) - Kl.z) / Kl.x, (float(i) - Kl.w) / Kl.y, 1.0);
  g.a = R * g.q;
  g.X = d * g.a + t;
  float Z = g.X.z;
  bool front = Z > z_min;
  float Zs = front ? Z : 1.0;
  g.u = Kl.x * g.X.x / Zs + Kl.z;
  g.v = Kl.y * g.X.y / Zs + Kl.w;
  g.valid = front && g.u >= 0.0 && g.u <= float(W - 1) && g.v >= 0.0 && g.v <= float(H - 1);
  if (!g.valid) {
    g.u = 0.0;
    g.v = 0.0;
    Zs = 1.0;
    g.X = vec3(0.0, 0.0, 1.0);
  }
  g.P0 = vec3(Kl.x / Zs, 0.0, -Kl.x * g.X.x / (Zs * Zs));
  g.P1 = vec3(0.0, Kl.y / Zs, -Kl.y * g.X.y / (Zs * Zs));
  // x0 = min(floor(x), W - 2): an integer sample takes the right-hand derivative.
  g.j0 = min(int(floor(g.u)), W - 2);
  g.i0 = min(int(floor(g.v)), H - 2);
  g.ax = g.u - float(g.j0);
  g.ay = g.v - float(g.i0);
  return g;
}

// (F, Gx, Gy) at the sample and their derivatives along u and v; base = the plane's first texel.
void ba_sample(samplerBuffer fg, int base, int W, BAGeo g, out vec3 val, out vec3 du, out vec3 dv) {
  int o = base + g.i0 * W + g.j0;
  vec3 v00 = texelFetch(fg, o).xyz, v01 = texelFetch(fg, o + 1).xyz;
  vec3 v10 = texelFetch(fg, o + W).xyz, v11 = texelFetch(fg, o + W + 1).xyz;
  vec3 top = mix(v00, v01, g.ax), bot = mix(v10, v11, g.ax);
  val = mix(top, bot, g.ay);
  du = (1.0 - g.ay) * (v01 - v00) + g.ay * (v11 - v10);
  dv = (1.0 - g.ax) * (v10 - v00) + g.ax * (v11 - v01);
}

#endif
