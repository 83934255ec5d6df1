#include "host/data/augment.h"

#include <algorithm>
#include <cmath>

#include "host/data/rng.h"

namespace vkdba::data {

AugmentParams draw_augmentation(uint64_t key, const AugmentRanges& r) {
  Rng rng(key);
  AugmentParams p;
  p.flip = rng.chance(r.flip_prob);
  p.gamma = static_cast<float>(rng.uniform(r.gamma_lo, r.gamma_hi));
  p.brightness = static_cast<float>(rng.uniform(r.brightness_lo, r.brightness_hi));
  for (float& c : p.color) c = static_cast<float>(rng.uniform(r.color_lo, r.color_hi));
  return p;
}

void apply_photometric(const float* in, float* out, size_t plane, const AugmentParams& p) {
  // x^gamma from a table on [0, 1] with linear interpolation (error < 1e-5 for gamma in
  // [0.8, 1.2] away from 0; the first interval, where the curve is steep, is computed exactly).
  constexpr int N = 2048;
  float lut[N + 1];
  const bool identity = p.gamma == 1.0f;
  if (!identity)
    for (int i = 0; i <= N; ++i) lut[i] = std::pow(static_cast<float>(i) / N, p.gamma);
  for (int c = 0; c < 3; ++c) {
    const float gain = p.brightness * p.color[c];
    const float* s = in + c * plane;
    float* d = out + c * plane;
    if (identity) {
      for (size_t i = 0; i < plane; ++i) d[i] = std::clamp(s[i] * gain, 0.0f, 1.0f);
      continue;
    }
    for (size_t i = 0; i < plane; ++i) {
      const float x = std::clamp(s[i], 0.0f, 1.0f);
      float y;
      if (x < 1.0f / N) {
        y = std::pow(x, p.gamma);
      } else {
        const float f = x * N;
        const int k = std::min(static_cast<int>(f), N - 1);
        y = lut[k] + (lut[k + 1] - lut[k]) * (f - static_cast<float>(k));
      }
      d[i] = std::clamp(y * gain, 0.0f, 1.0f);
    }
  }
}

}  // namespace vkdba::data
