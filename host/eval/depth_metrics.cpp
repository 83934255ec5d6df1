#include "host/eval/depth_metrics.h"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "host/common/error.h"

namespace vkdba::eval {

const char* DepthMetrics::name(int i) {
  static const char* names[kCount] = {"abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"};
  VKDBA_CHECK(i >= 0 && i < kCount, "depth metric index ", i, " out of range");
  return names[i];
}

double& DepthMetrics::get(int i) {
  switch (i) {
    case 0: return abs_rel;
    case 1: return sq_rel;
    case 2: return rmse;
    case 3: return rmse_log;
    case 4: return a1;
    case 5: return a2;
    case 6: return a3;
  }
  fail("depth metric index ", i, " out of range");
}

double DepthMetrics::get(int i) const { return const_cast<DepthMetrics*>(this)->get(i); }

cv::Mat flip_post_process(const cv::Mat& depth, const cv::Mat& depth_of_flipped) {
  if (depth.type() != CV_32F || depth_of_flipped.type() != CV_32F || depth.size() != depth_of_flipped.size())
    fail("flip post-processing needs two CV_32F depth maps of the same size, got ", depth.rows, "x", depth.cols, " and ",
         depth_of_flipped.rows, "x", depth_of_flipped.cols);
  const int h = depth.rows, w = depth.cols;
  cv::Mat out(h, w, CV_32F);
  for (int y = 0; y < h; ++y) {
    const float* a = depth.ptr<float>(y);
    const float* b = depth_of_flipped.ptr<float>(y);
    float* o = out.ptr<float>(y);
    for (int x = 0; x < w; ++x) {
      const float da = a[x], db = b[w - 1 - x];
      if (!(da > 0) || !(db > 0)) fail("flip post-processing: depth at row ", y, ", column ", x, " is not positive");
      // u in [0, 1] across the image; left(u) is 1 at the left border, 0 from 5% + 5% on.
      const double u = w > 1 ? static_cast<double>(x) / (w - 1) : 0.5;
      const double left = 1.0 - std::clamp(20.0 * (u - 0.05), 0.0, 1.0);
      const double right = 1.0 - std::clamp(20.0 * ((1.0 - u) - 0.05), 0.0, 1.0);
      // At the left border the image's own prediction saw nothing to its left, the mirrored one did.
      const double disp = left / db + right / da + (1.0 - left - right) * 0.5 * (1.0 / da + 1.0 / db);
      o[x] = static_cast<float>(1.0 / disp);
    }
  }
  return out;
}

cv::Rect garg_crop_rect(int height, int width) {
  // Products in double, truncated like numpy's astype(int32) on positive values.
  int r0 = static_cast<int>(0.40810811 * height), r1 = static_cast<int>(0.99189189 * height);
  int c0 = static_cast<int>(0.03594771 * width), c1 = static_cast<int>(0.96405229 * width);
  return cv::Rect(c0, r0, c1 - c0, r1 - r0);
}

double median_of(std::vector<double>& v) {
  VKDBA_CHECK(!v.empty(), "median of an empty set");
  size_t n = v.size(), mid = n / 2;
  std::nth_element(v.begin(), v.begin() + mid, v.end());
  double hi = v[mid];
  if (n % 2 == 1) return hi;
  double lo = *std::max_element(v.begin(), v.begin() + mid);
  return 0.5 * (lo + hi);
}

DepthMetrics compute_errors(const std::vector<double>& gt, const std::vector<double>& pred) {
  VKDBA_CHECK(gt.size() == pred.size(), "compute_errors: ", gt.size(), " ground-truth values but ",
              pred.size(), " predictions");
  VKDBA_CHECK(!gt.empty(), "compute_errors: no values");
  double abs_rel = 0, sq_rel = 0, sq = 0, sq_log = 0;
  size_t a1 = 0, a2 = 0, a3 = 0;
  for (size_t i = 0; i < gt.size(); ++i) {
    double g = gt[i], p = pred[i];
    double thresh = std::max(g / p, p / g);
    a1 += thresh < 1.25;
    a2 += thresh < 1.25 * 1.25;
    a3 += thresh < 1.25 * 1.25 * 1.25;
    double d = g - p, dl = std::log(g) - std::log(p);
    sq += d * d;
    sq_log += dl * dl;
    abs_rel += std::abs(d) / g;
    sq_rel += d * d / g;
  }
  double n = static_cast<double>(gt.size());
  DepthMetrics m;
  m.abs_rel = abs_rel / n;
  m.sq_rel = sq_rel / n;
  m.rmse = std::sqrt(sq / n);
  m.rmse_log = std::sqrt(sq_log / n);
  m.a1 = a1 / n;
  m.a2 = a2 / n;
  m.a3 = a3 / n;
  return m;
}

static cv::Mat as_float(const cv::Mat& m, const char* what) {
  VKDBA_CHECK(!m.empty(), "depth eval: ", what, " is empty");
  VKDBA_CHECK(m.channels() == 1, "depth eval: ", what, " has ", m.channels(),
              " channels, expected 1");
  VKDBA_CHECK(m.depth() == CV_32F || m.depth() == CV_64F, "depth eval: ", what,
              " must be CV_32F or CV_64F (got type ", m.type(), ")");
  cv::Mat f;
  m.convertTo(f, CV_32F);
  return f;
}

DepthMetrics compute_depth_metrics(const cv::Mat& gt_in, const cv::Mat& pred_in,
                                   const DepthEvalOptions& o, double* scale_out) {
  VKDBA_CHECK(o.min_depth > 0 && o.max_depth > o.min_depth, "depth eval: bad depth range (",
              o.min_depth, ", ", o.max_depth, ")");
  cv::Mat gt = as_float(gt_in, "ground truth"), pred = as_float(pred_in, "prediction");
  const int h = gt.rows, w = gt.cols;
  if (pred.size() != gt.size()) {
    cv::Mat r;
    cv::resize(pred, r, cv::Size(w, h), 0, 0, cv::INTER_LINEAR);
    pred = r;
  }
  cv::Rect roi = o.garg_crop ? garg_crop_rect(h, w) : cv::Rect(0, 0, w, h);

  // The validity test is done in float, as the reference code compares float32 depth arrays
  // with these bounds (so a stored 1e-3f is not > 1e-3).
  const float lo = static_cast<float>(o.min_depth), hi = static_cast<float>(o.max_depth);
  std::vector<double> g, p;
  g.reserve(static_cast<size_t>(roi.area()));
  p.reserve(static_cast<size_t>(roi.area()));
  for (int y = roi.y; y < roi.y + roi.height; ++y) {
    const float* gr = gt.ptr<float>(y);
    const float* pr = pred.ptr<float>(y);
    for (int x = roi.x; x < roi.x + roi.width; ++x) {
      if (!(gr[x] > lo && gr[x] < hi)) continue;  // also drops NaN ground truth
      double gv = gr[x];
      double pv = pr[x];
      if (o.pred_is_disparity) pv = 1.0 / pv;
      VKDBA_CHECK(!std::isnan(pv), "depth eval: prediction is NaN at row ", y, " column ", x);
      g.push_back(gv);
      p.push_back(pv);
    }
  }
  VKDBA_CHECK(!g.empty(), "depth eval: no valid ground-truth pixel (", o.min_depth, " < gt < ",
              o.max_depth, ") in the ", o.garg_crop ? "Garg crop of the " : "", h, "x", w,
              " image");

  double scale = o.fixed_scale;
  if (o.median_scaling) {
    std::vector<double> gs = g, ps = p;
    double mg = median_of(gs), mp = median_of(ps);
    VKDBA_CHECK(mp > 0 && std::isfinite(mp), "depth eval: median of the prediction is ", mp,
                ", cannot median-scale");
    scale = mg / mp;
  }
  for (double& v : p) v = std::clamp(v * scale, o.min_depth, o.max_depth);
  if (scale_out) *scale_out = scale;
  return compute_errors(g, p);
}

DepthEvalResult summarize_depth(std::vector<DepthMetrics> per_image, std::vector<double> scales,
                                const DepthEvalOptions& opts) {
  VKDBA_CHECK(!per_image.empty(), "depth eval: no images to summarize");
  VKDBA_CHECK(per_image.size() == scales.size(), "depth eval: ", per_image.size(), " images but ",
              scales.size(), " scales");
  DepthEvalResult r;
  r.options = opts;
  for (const auto& m : per_image)
    for (int k = 0; k < DepthMetrics::kCount; ++k) r.mean.get(k) += m.get(k);
  for (int k = 0; k < DepthMetrics::kCount; ++k) r.mean.get(k) /= per_image.size();
  std::vector<double> s = scales;
  r.scale_median = median_of(s);
  double mean = 0, mean_rel = 0;
  for (double v : scales) mean += v, mean_rel += v / r.scale_median;
  mean /= scales.size();
  mean_rel /= scales.size();
  double var = 0, var_rel = 0;
  for (double v : scales) {
    var += (v - mean) * (v - mean);
    double q = v / r.scale_median - mean_rel;
    var_rel += q * q;
  }
  r.scale_std = std::sqrt(var / scales.size());
  r.scale_std_rel = std::sqrt(var_rel / scales.size());
  r.per_image = std::move(per_image);
  r.scales = std::move(scales);
  return r;
}

DepthEvalResult evaluate_depth(const std::vector<cv::Mat>& gts, const std::vector<cv::Mat>& preds,
                               const DepthEvalOptions& opts) {
  VKDBA_CHECK(gts.size() == preds.size(), "depth eval: ", gts.size(), " ground truths but ",
              preds.size(), " predictions");
  std::vector<DepthMetrics> per;
  std::vector<double> scales;
  for (size_t i = 0; i < gts.size(); ++i) {
    double s = 1;
    try {
      per.push_back(compute_depth_metrics(gts[i], preds[i], opts, &s));
    } catch (const Error& e) {
      fail("image ", i, ": ", e.what());
    }
    scales.push_back(s);
  }
  return summarize_depth(std::move(per), std::move(scales), opts);
}

static std::string fmt(const char* f, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, f, v);
  return buf;
}

std::string format_depth_table(const DepthEvalResult& r) {
  std::ostringstream head, row, out;
  head << ' ';
  for (int k = 0; k < DepthMetrics::kCount; ++k) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%9s |", DepthMetrics::name(k));
    head << buf;
    row << '&' << fmt("%8.3f", r.mean.get(k)) << "  ";
  }
  row << "\\\\";
  if (r.options.median_scaling)
    out << " Scaling ratios | med: " << fmt("%.3f", r.scale_median)
        << " | std: " << fmt("%.3f", r.scale_std_rel) << '\n';
  out << head.str() << '\n' << row.str() << '\n';
  return out.str();
}

std::string format_depth_markdown(const DepthEvalResult& r) {
  std::ostringstream head, sep, row, out;
  head << '|';
  sep << '|';
  row << '|';
  for (int k = 0; k < DepthMetrics::kCount; ++k) {
    head << ' ' << DepthMetrics::name(k) << " |";
    sep << "---:|";
    row << ' ' << fmt("%.3f", r.mean.get(k)) << " |";
  }
  out << head.str() << '\n' << sep.str() << '\n' << row.str() << "\n\n"
      << r.per_image.size() << " images, depth range (" << fmt("%g", r.options.min_depth) << ", "
      << fmt("%g", r.options.max_depth) << ") m" << (r.options.garg_crop ? ", Garg crop" : "");
  if (r.options.median_scaling)
    out << ", median scaling (ratio median " << fmt("%.3f", r.scale_median) << ", std "
        << fmt("%.3f", r.scale_std) << ", relative std " << fmt("%.3f", r.scale_std_rel) << ")";
  out << '\n';
  return out.str();
}

nlohmann::json to_json(const DepthMetrics& m) {
  nlohmann::json j = nlohmann::json::object();
  for (int k = 0; k < DepthMetrics::kCount; ++k) j[DepthMetrics::name(k)] = m.get(k);
  return j;
}

nlohmann::json to_json(const DepthEvalOptions& o) {
  return {{"min_depth", o.min_depth},           {"max_depth", o.max_depth},
          {"garg_crop", o.garg_crop},           {"median_scaling", o.median_scaling},
          {"fixed_scale", o.fixed_scale},       {"pred_is_disparity", o.pred_is_disparity}};
}

nlohmann::json to_json(const DepthEvalResult& r, bool per_image) {
  nlohmann::json j = {{"metrics", to_json(r.mean)},
                      {"num_images", r.per_image.size()},
                      {"scale", {{"median", r.scale_median}, {"std", r.scale_std},
                                 {"std_rel", r.scale_std_rel}}},
                      {"options", to_json(r.options)}};
  if (per_image) {
    nlohmann::json a = nlohmann::json::array();
    for (size_t i = 0; i < r.per_image.size(); ++i) {
      nlohmann::json e = to_json(r.per_image[i]);
      e["scale"] = r.scales[i];
      a.push_back(e);
    }
    j["per_image"] = a;
  }
  return j;
}

DepthMetrics depth_metrics_from_json(const nlohmann::json& j) {
  DepthMetrics m;
  for (int k = 0; k < DepthMetrics::kCount; ++k) {
    const char* n = DepthMetrics::name(k);
    VKDBA_CHECK(j.contains(n) && j[n].is_number(), "depth metrics JSON lacks number '", n, "'");
    m.get(k) = j[n].get<double>();
  }
  return m;
}

}  // namespace vkdba::eval
