#pragma once
// Double reference for kernels/smoothness. disp [B,1,h,w], img [B,C,h,w].
#include <vector>

namespace vkdba::ref {

double smoothness(const std::vector<double>& disp, const std::vector<double>& img, int B, int C, int h, int w,
                  double weight, int order = 1);
// gdisp += dL/ddisp.
void smoothness_backward(const std::vector<double>& disp, const std::vector<double>& img, int B, int C, int h, int w,
                         double weight, std::vector<double>& gdisp, int order = 1);

}  // namespace vkdba::ref
