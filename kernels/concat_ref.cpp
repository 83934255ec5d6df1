#include "kernels/concat_ref.h"

#include <cstddef>
#include <numeric>

namespace vkdba::ref {

std::vector<double> concat_forward(int N, int HW, const std::vector<std::vector<double>>& inputs,
                                   const std::vector<int>& channels) {
  const int C = std::accumulate(channels.begin(), channels.end(), 0);
  std::vector<double> y(std::size_t(N) * C * HW);
  for (int n = 0; n < N; ++n) {
    int c0 = 0;
    for (std::size_t t = 0; t < inputs.size(); ++t) {
      for (int c = 0; c < channels[t]; ++c)
        for (int i = 0; i < HW; ++i)
          y[(std::size_t(n) * C + c0 + c) * HW + i] = inputs[t][(std::size_t(n) * channels[t] + c) * HW + i];
      c0 += channels[t];
    }
  }
  return y;
}

std::vector<std::vector<double>> concat_backward(int N, int HW, const std::vector<double>& dy,
                                                 const std::vector<int>& channels) {
  const int C = std::accumulate(channels.begin(), channels.end(), 0);
  std::vector<std::vector<double>> g(channels.size());
  for (std::size_t t = 0; t < channels.size(); ++t) g[t].resize(std::size_t(N) * channels[t] * HW);
  for (int n = 0; n < N; ++n) {
    int c0 = 0;
    for (std::size_t t = 0; t < channels.size(); ++t) {
      for (int c = 0; c < channels[t]; ++c)
        for (int i = 0; i < HW; ++i)
          g[t][(std::size_t(n) * channels[t] + c) * HW + i] = dy[(std::size_t(n) * C + c0 + c) * HW + i];
      c0 += channels[t];
    }
  }
  return g;
}

}  // namespace vkdba::ref
