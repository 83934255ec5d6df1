#pragma once
// CPU reference (double) for the pointwise activations (0 ReLU, 1 ELU, 2 sigmoid).
#include <vector>

namespace vkdba::ref {

std::vector<double> activation_forward(int op, const std::vector<double>& x);
// dL/dx from x and dy.
std::vector<double> activation_backward(int op, const std::vector<double>& x, const std::vector<double>& dy);

}  // namespace vkdba::ref
