#include "kernels/batchnorm_ref.h"

#include <cmath>
#include <cstddef>

namespace vkdba::ref {

BatchNormResult batchnorm_forward(int N, int C, int HW, const std::vector<double>& x, const std::vector<double>& gamma,
                                  const std::vector<double>& beta, const std::vector<double>& running_mean,
                                  const std::vector<double>& running_var, bool training, double eps, double momentum) {
  BatchNormResult r;
  r.y.resize(x.size());
  r.mean.resize(C);
  r.invstd.resize(C);
  r.running_mean = running_mean;
  r.running_var = running_var;
  const double M = double(N) * HW;
  for (int c = 0; c < C; ++c) {
    double mean = running_mean[c], var = running_var[c];
    if (training) {
      double s = 0, q = 0;
      for (int n = 0; n < N; ++n)
        for (int i = 0; i < HW; ++i) s += x[(std::size_t(n) * C + c) * HW + i];
      mean = s / M;
      for (int n = 0; n < N; ++n)
        for (int i = 0; i < HW; ++i) q += std::pow(x[(std::size_t(n) * C + c) * HW + i] - mean, 2);
      var = q / M;
      r.running_mean[c] = (1 - momentum) * running_mean[c] + momentum * mean;
      r.running_var[c] = (1 - momentum) * running_var[c] + momentum * (M > 1 ? var * M / (M - 1) : var);
    }
    r.mean[c] = mean;
    r.invstd[c] = 1 / std::sqrt(var + eps);
    for (int n = 0; n < N; ++n)
      for (int i = 0; i < HW; ++i) {
        std::size_t k = (std::size_t(n) * C + c) * HW + i;
        r.y[k] = gamma[c] * (x[k] - mean) * r.invstd[c] + beta[c];
      }
  }
  return r;
}

BatchNormGrads batchnorm_backward(int N, int C, int HW, const std::vector<double>& x, const std::vector<double>& gamma,
                                  const std::vector<double>& mean, const std::vector<double>& invstd,
                                  const std::vector<double>& dy, bool training) {
  BatchNormGrads g;
  g.dx.resize(x.size());
  g.dgamma.assign(C, 0);
  g.dbeta.assign(C, 0);
  const double M = double(N) * HW;
  for (int c = 0; c < C; ++c) {
    double s = 0, sx = 0;
    for (int n = 0; n < N; ++n)
      for (int i = 0; i < HW; ++i) {
        std::size_t k = (std::size_t(n) * C + c) * HW + i;
        s += dy[k];
        sx += dy[k] * (x[k] - mean[c]) * invstd[c];
      }
    g.dgamma[c] = sx;
    g.dbeta[c] = s;
    for (int n = 0; n < N; ++n)
      for (int i = 0; i < HW; ++i) {
        std::size_t k = (std::size_t(n) * C + c) * HW + i;
        double xhat = (x[k] - mean[c]) * invstd[c];
        g.dx[k] = gamma[c] * invstd[c] * (training ? dy[k] - s / M - xhat * sx / M : dy[k]);
      }
  }
  return g;
}

}  // namespace vkdba::ref
