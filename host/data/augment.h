#pragma once
// The paper's augmentation (as Monodepth's): horizontal flip with probability 0.5, then
// x <- clip((x ^ gamma) * brightness * colour[c], 0, 1) with gamma ~ U[0.8, 1.2],
// brightness ~ U[0.5, 2.0], colour[c] ~ U[0.8, 1.2]. One draw per snippet.
#include <cstddef>
#include <cstdint>

namespace vkdba::data {

struct AugmentRanges {
  double flip_prob = 0.5;
  double gamma_lo = 0.8, gamma_hi = 1.2;
  double brightness_lo = 0.5, brightness_hi = 2.0;
  double color_lo = 0.8, color_hi = 1.2;
};

struct AugmentParams {
  bool flip = false;
  float gamma = 1, brightness = 1;
  float color[3] = {1, 1, 1};
};

// A draw from a 64-bit key (the loader uses hash_key(seed, epoch, sample)).
AugmentParams draw_augmentation(uint64_t key, const AugmentRanges& r = {});
// The photometric part on one planar RGB image [3, plane]; in == out is allowed.
void apply_photometric(const float* in, float* out, size_t plane, const AugmentParams& p);

}  // namespace vkdba::data
