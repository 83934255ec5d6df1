#include "kernels/basic_ref.h"

#include <algorithm>

namespace vkdba::ref {

std::vector<double> axpby(double a, const std::vector<double>& x, double b, const std::vector<double>& y) {
  std::vector<double> z(x.size());
  for (size_t i = 0; i < x.size(); ++i) z[i] = a * x[i] + b * y[i];
  return z;
}

std::vector<double> mul(const std::vector<double>& x, const std::vector<double>& y) {
  std::vector<double> z(x.size());
  for (size_t i = 0; i < x.size(); ++i) z[i] = x[i] * y[i];
  return z;
}

double sum(const std::vector<double>& x) {
  double s = 0;
  for (double v : x) s += v;
  return s;
}

double max(const std::vector<double>& x) { return *std::max_element(x.begin(), x.end()); }

}  // namespace vkdba::ref
