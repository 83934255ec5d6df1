#include "host/eval/colormap.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "host/common/error.h"

namespace vkdba::eval {
namespace {

constexpr double kPi = 3.14159265358979323846;
// D65 white in XYZ.
constexpr double kXn = 0.95047, kYn = 1.0, kZn = 1.08883;

double lab_finv(double f) { return f > 6.0 / 29 ? f * f * f : 3 * (6.0 / 29) * (6.0 / 29) * (f - 4.0 / 29); }
double lab_f(double t) {
  return t > std::pow(6.0 / 29, 3) ? std::cbrt(t) : t / (3 * (6.0 / 29) * (6.0 / 29)) + 4.0 / 29;
}
double to_linear(double c) { return c <= 0.04045 ? c / 12.92 : std::pow((c + 0.055) / 1.055, 2.4); }
double to_gamma(double c) { return c <= 0.0031308 ? 12.92 * c : 1.055 * std::pow(c, 1 / 2.4) - 0.055; }

// Linear sRGB of an LCh(ab) colour.
cv::Vec3d lch_to_linear_rgb(double L, double C, double h_deg) {
  double h = h_deg * kPi / 180, a = C * std::cos(h), b = C * std::sin(h);
  double fy = (L + 16) / 116, fx = fy + a / 500, fz = fy - b / 200;
  double X = kXn * lab_finv(fx), Y = kYn * lab_finv(fy), Z = kZn * lab_finv(fz);
  return {3.2404542 * X - 1.5371385 * Y - 0.4985314 * Z,
          -0.9692660 * X + 1.8760108 * Y + 0.0415560 * Z,
          0.0556434 * X - 0.2040259 * Y + 1.0572252 * Z};
}

bool in_gamut(const cv::Vec3d& c) {
  const double e = 1e-9;
  return c[0] >= -e && c[0] <= 1 + e && c[1] >= -e && c[1] <= 1 + e && c[2] >= -e && c[2] <= 1 + e;
}

}  // namespace

cv::Vec3d magma_rgb(double t) {
  t = std::clamp(std::isfinite(t) ? t : 0.0, 0.0, 1.0);
  const double L = 1.0 + 96.0 * t;                 // near black -> pale yellow, linear
  const double h = 295.0 + 165.0 * std::pow(t, 1.4);  // purple -> magenta -> red -> orange -> yellow
  const double bell = std::pow(4 * t * (1 - t), 0.6);
  const double C = 68.0 * bell + 40.0 * std::pow(t, 4);  // saturated middle, tinted light end
  // Largest chroma <= C that stays inside sRGB at this lightness and hue (bisection).
  double lo = 0, hi = C;
  if (!in_gamut(lch_to_linear_rgb(L, hi, h))) {
    for (int it = 0; it < 40; ++it) {
      double mid = 0.5 * (lo + hi);
      (in_gamut(lch_to_linear_rgb(L, mid, h)) ? lo : hi) = mid;
    }
    hi = lo;
  }
  cv::Vec3d lin = lch_to_linear_rgb(L, hi, h);
  cv::Vec3d out;
  for (int k = 0; k < 3; ++k) out[k] = to_gamma(std::clamp(lin[k], 0.0, 1.0));
  return out;
}

const std::array<cv::Vec3b, 256>& magma_lut_bgr() {
  static const std::array<cv::Vec3b, 256> lut = [] {
    std::array<cv::Vec3b, 256> l{};
    for (int i = 0; i < 256; ++i) {
      cv::Vec3d c = magma_rgb(i / 255.0);
      for (int k = 0; k < 3; ++k) l[i][2 - k] = cv::saturate_cast<uchar>(std::lround(255 * c[k]));
    }
    return l;
  }();
  return lut;
}

double srgb_lightness(const cv::Vec3d& rgb) {
  double r = to_linear(rgb[0]), g = to_linear(rgb[1]), b = to_linear(rgb[2]);
  double Y = 0.2126729 * r + 0.7151522 * g + 0.0721750 * b;
  return 116 * lab_f(Y / kYn) - 16;
}

cv::Mat apply_colormap(const cv::Mat& values, double vmin, double vmax) {
  VKDBA_CHECK(!values.empty() && values.channels() == 1, "colormap: expected a non-empty "
              "single-channel image, got ", values.channels(), " channels");
  cv::Mat v;
  values.convertTo(v, CV_64F);
  const auto& lut = magma_lut_bgr();
  const double span = vmax > vmin ? vmax - vmin : 1.0;
  cv::Mat out(v.size(), CV_8UC3);
  for (int y = 0; y < v.rows; ++y) {
    const double* s = v.ptr<double>(y);
    auto* d = out.ptr<cv::Vec3b>(y);
    for (int x = 0; x < v.cols; ++x) {
      if (!std::isfinite(s[x])) {
        d[x] = cv::Vec3b(0, 0, 0);
        continue;
      }
      double t = std::clamp((s[x] - vmin) / span, 0.0, 1.0);
      d[x] = lut[static_cast<int>(std::lround(255 * t))];
    }
  }
  return out;
}

cv::Mat colorize_disparity(const cv::Mat& disp, double pct) {
  VKDBA_CHECK(!disp.empty() && disp.channels() == 1, "colorize_disparity: expected a non-empty "
              "single-channel image");
  VKDBA_CHECK(pct > 0 && pct <= 100, "colorize_disparity: percentile ", pct, " not in (0, 100]");
  cv::Mat v;
  disp.convertTo(v, CV_64F);
  std::vector<double> vals;
  vals.reserve(v.total());
  for (int y = 0; y < v.rows; ++y)
    for (int x = 0; x < v.cols; ++x)
      if (std::isfinite(v.at<double>(y, x))) vals.push_back(v.at<double>(y, x));
  if (vals.empty()) return cv::Mat(v.size(), CV_8UC3, cv::Scalar(0, 0, 0));
  double vmin = *std::min_element(vals.begin(), vals.end());
  // Percentile with linear interpolation between order statistics (numpy's default).
  std::sort(vals.begin(), vals.end());
  double pos = pct / 100.0 * (vals.size() - 1);
  size_t i0 = static_cast<size_t>(pos);
  size_t i1 = std::min(i0 + 1, vals.size() - 1);
  double vmax = vals[i0] + (pos - i0) * (vals[i1] - vals[i0]);
  return apply_colormap(v, vmin, vmax);
}

cv::Mat colorize_depth(const cv::Mat& depth, double pct) {
  VKDBA_CHECK(!depth.empty() && depth.channels() == 1, "colorize_depth: expected a non-empty "
              "single-channel image");
  cv::Mat d, disp;
  depth.convertTo(d, CV_64F);
  disp = cv::Mat::zeros(d.size(), CV_64F);
  for (int y = 0; y < d.rows; ++y)
    for (int x = 0; x < d.cols; ++x) {
      double z = d.at<double>(y, x);
      if (z > 0 && std::isfinite(z)) disp.at<double>(y, x) = 1.0 / z;
    }
  return colorize_disparity(disp, pct);
}

}  // namespace vkdba::eval
