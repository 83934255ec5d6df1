#pragma once
// Double references for kernels/photometric: the per-pixel L1+SSIM map and the loss over
// source views. Layouts as on the device; backward functions ACCUMULATE.
#include <cstdint>
#include <vector>

namespace vkdba::ref {

struct ImageDims {
  int B, C, H, W;
};

std::vector<double> photometric_map(const ImageDims& d, const std::vector<double>& pred,
                                    const std::vector<double>& target, double alpha);
void photometric_map_backward(const ImageDims& d, const std::vector<double>& pred, const std::vector<double>& target,
                              const std::vector<double>& gmap, double alpha, std::vector<double>& gpred);

// The identity-loss noise of the device (shaders/photometric_combine.comp): a PCG hash to [0, 1).
double loss_noise01(uint32_t v);

struct LossOptions {
  bool sum = true;  // false: per-pixel minimum
  bool use_mask = true, automask = false;
  double noise = 0, weight = 1;
  uint32_t seed = 0;
};

// reproj, identity, masks: S vectors of n = B*H*W per-pixel values. Returns weight * L and, when
// gmaps is non-null, adds dL/dreproj_s to (*gmaps)[s].
double photometric_loss(const std::vector<std::vector<double>>& reproj, const std::vector<std::vector<double>>& identity,
                        const std::vector<std::vector<double>>& masks, const LossOptions& o,
                        std::vector<std::vector<double>>* gmaps = nullptr);

}  // namespace vkdba::ref
