#pragma once
// Procedural noise for the generator's textures: value noise on an integer lattice (hashed, so
// any point can be evaluated independently), fractal sums that leave out the octaves finer
// than the pixel footprint (a cheap band limit against aliasing), and box-filtered patterns.
#include <algorithm>
#include <cmath>
#include <cstdint>

namespace vkdba::data::gen {

inline uint32_t hash3u(int32_t x, int32_t y, int32_t z, uint32_t seed) {
  uint32_t h = static_cast<uint32_t>(x) * 0x8da6b343u ^ static_cast<uint32_t>(y) * 0xd8163841u ^
               static_cast<uint32_t>(z) * 0xcb1ab31fu ^ seed * 0x9e3779b9u;
  h ^= h >> 13;
  h *= 0x5bd1e995u;
  h ^= h >> 15;
  h *= 0x27d4eb2du;
  h ^= h >> 16;
  return h;
}
inline float hashf(int32_t x, int32_t y, int32_t z, uint32_t seed) {
  return static_cast<float>(hash3u(x, y, z, seed) & 0xffffffu) * (1.0f / 16777216.0f);
}

inline float smooth01(float t) { return t * t * (3.0f - 2.0f * t); }
inline float clamp01(float x) { return x < 0 ? 0 : x > 1 ? 1 : x; }
inline float lerpf(float a, float b, float t) { return a + (b - a) * t; }
inline float smoothstepf(float e0, float e1, float x) { return smooth01(clamp01((x - e0) / (e1 - e0))); }

inline float vnoise2(float x, float y, uint32_t seed) {
  const float fx = std::floor(x), fy = std::floor(y);
  const int32_t ix = static_cast<int32_t>(fx), iy = static_cast<int32_t>(fy);
  const float tx = smooth01(x - fx), ty = smooth01(y - fy);
  const float a = hashf(ix, iy, 0, seed), b = hashf(ix + 1, iy, 0, seed);
  const float c = hashf(ix, iy + 1, 0, seed), d = hashf(ix + 1, iy + 1, 0, seed);
  return lerpf(lerpf(a, b, tx), lerpf(c, d, tx), ty);
}

inline float vnoise3(float x, float y, float z, uint32_t seed) {
  const float fx = std::floor(x), fy = std::floor(y), fz = std::floor(z);
  const int32_t ix = static_cast<int32_t>(fx), iy = static_cast<int32_t>(fy), iz = static_cast<int32_t>(fz);
  const float tx = smooth01(x - fx), ty = smooth01(y - fy), tz = smooth01(z - fz);
  float v[2];
  for (int k = 0; k < 2; ++k) {
    const float a = hashf(ix, iy, iz + k, seed), b = hashf(ix + 1, iy, iz + k, seed);
    const float c = hashf(ix, iy + 1, iz + k, seed), d = hashf(ix + 1, iy + 1, iz + k, seed);
    v[k] = lerpf(lerpf(a, b, tx), lerpf(c, d, tx), ty);
  }
  return lerpf(v[0], v[1], tz);
}

// Weight of an octave of frequency f (cycles per unit) at footprint fp (units per pixel):
// 1 well below the pixel's Nyquist limit, 0 above it.
inline float octave_weight(float f, float fp) { return clamp01(2.0f - 4.0f * f * fp); }

// Fractal sum in [0, 1] (mean 0.5): octaves of base frequency f0, doubling, amplitude halving.
inline float fbm2(float x, float y, uint32_t seed, int octaves, float f0, float fp) {
  float sum = 0, norm = 0, amp = 1, f = f0;
  for (int i = 0; i < octaves; ++i) {
    const float w = octave_weight(f, fp);
    const float n = w > 0 ? vnoise2(x * f, y * f, seed + 101u * static_cast<uint32_t>(i)) : 0.5f;
    sum += amp * (w * n + (1 - w) * 0.5f);
    norm += amp;
    amp *= 0.5f;
    f *= 2.0f;
  }
  return sum / norm;
}

inline float fbm3(float x, float y, float z, uint32_t seed, int octaves, float f0, float fp) {
  float sum = 0, norm = 0, amp = 1, f = f0;
  for (int i = 0; i < octaves; ++i) {
    const float w = octave_weight(f, fp);
    const float n = w > 0 ? vnoise3(x * f, y * f, z * f, seed + 101u * static_cast<uint32_t>(i)) : 0.5f;
    sum += amp * (w * n + (1 - w) * 0.5f);
    norm += amp;
    amp *= 0.5f;
    f *= 2.0f;
  }
  return sum / norm;
}

// Fraction of the box [x - fp/2, x + fp/2] inside [a, b]: the exact box filter of an interval.
inline float box_cover(float x, float a, float b, float fp) {
  const float h = std::max(fp, 1e-4f) * 0.5f;
  const float lo = std::max(x - h, a), hi = std::min(x + h, b);
  return hi > lo ? (hi - lo) / (2 * h) : 0.0f;
}

// Coverage of the interval [a, b] (0 <= a < b <= period) repeated with `period`, box-filtered
// with footprint fp; tends to the mean (b - a) / period when fp approaches the period.
inline float periodic_cover(float x, float a, float b, float period, float fp) {
  const float m = x - period * std::floor(x / period);
  float c = box_cover(m, a, b, fp) + box_cover(m + period, a, b, fp) + box_cover(m - period, a, b, fp);
  const float t = clamp01(fp / period);
  return lerpf(std::min(c, 1.0f), (b - a) / period, t);
}

}  // namespace vkdba::data::gen
