#pragma once
// CPU reference (double) for batch norm 2-D, PyTorch semantics.
#include <vector>

namespace vkdba::ref {

struct BatchNormResult {
  std::vector<double> y, mean, invstd, running_mean, running_var;
};
// running_mean / running_var are the values before the call; the result holds the updated ones.
BatchNormResult batchnorm_forward(int N, int C, int HW, const std::vector<double>& x, const std::vector<double>& gamma,
                                  const std::vector<double>& beta, const std::vector<double>& running_mean,
                                  const std::vector<double>& running_var, bool training, double eps = 1e-5,
                                  double momentum = 0.1);
struct BatchNormGrads {
  std::vector<double> dx, dgamma, dbeta;
};
BatchNormGrads batchnorm_backward(int N, int C, int HW, const std::vector<double>& x, const std::vector<double>& gamma,
                                  const std::vector<double>& mean, const std::vector<double>& invstd,
                                  const std::vector<double>& dy, bool training);

}  // namespace vkdba::ref
