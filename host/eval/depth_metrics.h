#pragma once
// Depth evaluation with the Eigen protocol as the field's reference evaluations compute it:
// prediction resized to the ground-truth size (bilinear), Garg crop, valid 1e-3 < gt < max_depth,
// per-image median scaling for monocular models, clamp, seven metrics per image, mean over images.
#include <opencv2/core.hpp>
#include <nlohmann/json.hpp>

#include <string>
#include <vector>

namespace vkdba::eval {

struct DepthEvalOptions {
  double min_depth = 1e-3;  // valid: min_depth < gt (strict); also the lower clamp of pred
  double max_depth = 80.0;  // valid: gt < max_depth (strict); also the upper clamp (50 in some tables)
  bool garg_crop = true;
  bool median_scaling = true;  // monocular: scale = median(gt) / median(pred) per image
  double fixed_scale = 1.0;    // applied instead when median_scaling is off (e.g. a stereo baseline)
  // The prediction is a disparity (or inverse depth): resize it, then take 1/x. The
  // reference code resizes the network's disparity before inverting it.
  bool pred_is_disparity = false;
};

// The seven numbers, in the order the field reports them.
struct DepthMetrics {
  double abs_rel = 0, sq_rel = 0, rmse = 0, rmse_log = 0, a1 = 0, a2 = 0, a3 = 0;
  static constexpr int kCount = 7;
  static const char* name(int i);  // "abs_rel", ..., "a3"
  double get(int i) const;
  double& get(int i);
};

// The Garg crop rectangle for an h x w image: rows [int(0.40810811 h), int(0.99189189 h)),
// columns [int(0.03594771 w), int(0.96405229 w)), products in double, truncated.
cv::Rect garg_crop_rect(int height, int width);

// Seven metrics on already selected, already scaled and clamped values (both > 0).
DepthMetrics compute_errors(const std::vector<double>& gt, const std::vector<double>& pred);

// Flip post-processing (Monodepth's): depth is the prediction for the image, depth_of_flipped
// the prediction for the mirrored image, not mirrored back. Returns the depth whose disparity is
// the mean of the two, except near the side borders, where each prediction's own border is
// unreliable (the network never saw past it): the outer 5% of columns take the other
// prediction alone, and the next 5% ramp linearly to the mean. Both CV_32F, same size, positive.
cv::Mat flip_post_process(const cv::Mat& depth, const cv::Mat& depth_of_flipped);

// Median of the values (mean of the two middle ones for an even count); values is reordered.
double median_of(std::vector<double>& values);

// One image. gt: CV_32F h x w (0 = no measurement); pred: CV_32F of any size (depth, or
// disparity with opts.pred_is_disparity). *scale_out receives the scale applied to pred.
// Fails naming the problem when the image has no valid pixel.
DepthMetrics compute_depth_metrics(const cv::Mat& gt, const cv::Mat& pred,
                                   const DepthEvalOptions& opts, double* scale_out = nullptr);

struct DepthEvalResult {
  std::vector<DepthMetrics> per_image;
  std::vector<double> scales;  // per image (the median ratio, or fixed_scale)
  DepthMetrics mean;
  double scale_median = 0;     // median of the per-image scales
  double scale_std = 0;        // population std of the per-image scales
  double scale_std_rel = 0;    // population std of scales / scale_median (what Monodepth2 prints)
  DepthEvalOptions options;
};

// Scores each pair (same order) and averages the metrics over images.
DepthEvalResult evaluate_depth(const std::vector<cv::Mat>& gts, const std::vector<cv::Mat>& preds,
                               const DepthEvalOptions& opts);
// Averages already computed per-image results (used by the streaming split driver).
DepthEvalResult summarize_depth(std::vector<DepthMetrics> per_image, std::vector<double> scales,
                                const DepthEvalOptions& opts);

// The table as the papers print it: a header row of the seven names and one row of values
// "&  0.115  &  0.903 ... \\" ready to paste into LaTeX, plus the scale statistics line.
std::string format_depth_table(const DepthEvalResult& r);
// The same numbers as a Markdown table.
std::string format_depth_markdown(const DepthEvalResult& r);

nlohmann::json to_json(const DepthMetrics& m);
nlohmann::json to_json(const DepthEvalOptions& o);
// {"metrics": {...}, "num_images": n, "scale": {"median", "std", "std_rel"}, "options": {...},
//  "per_image": [...] (only with per_image = true)}
nlohmann::json to_json(const DepthEvalResult& r, bool per_image = false);
DepthMetrics depth_metrics_from_json(const nlohmann::json& j);

}  // namespace vkdba::eval
