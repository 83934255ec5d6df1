#pragma once
// CPU references (double) for kernels/basic.
#include <vector>

namespace vkdba::ref {

std::vector<double> axpby(double a, const std::vector<double>& x, double b, const std::vector<double>& y);
std::vector<double> mul(const std::vector<double>& x, const std::vector<double>& y);
double sum(const std::vector<double>& x);
double max(const std::vector<double>& x);

}  // namespace vkdba::ref
