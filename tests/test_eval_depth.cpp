// vkdba-test: cpu-only
// Depth metrics of the Eigen protocol against values computed by hand on small arrays.
#include <gtest/gtest.h>

#include <cmath>

#include "host/common/error.h"
#include "host/eval/depth_metrics.h"

using namespace vkdba::eval;

namespace {

DepthEvalOptions plain() {
  DepthEvalOptions o;
  o.garg_crop = false;
  o.median_scaling = false;
  return o;
}

cv::Mat row(std::initializer_list<float> v) {
  cv::Mat m(1, static_cast<int>(v.size()), CV_32F);
  int i = 0;
  for (float x : v) m.at<float>(0, i++) = x;
  return m;
}

}  // namespace

TEST(EvalDepth, SevenMetricsByHand) {
  // gt {1,2,4}, pred {1,1,6}: differences 0, 1, -2; ratios 1, 2, 1.5.
  DepthMetrics m = compute_errors({1, 2, 4}, {1, 1, 6});
  EXPECT_NEAR(m.abs_rel, (0 + 0.5 + 0.5) / 3, 1e-12);
  EXPECT_NEAR(m.sq_rel, (0 + 0.5 + 1.0) / 3, 1e-12);
  EXPECT_NEAR(m.rmse, std::sqrt(5.0 / 3), 1e-12);
  EXPECT_NEAR(m.rmse_log, std::sqrt((std::pow(std::log(2.0), 2) + std::pow(std::log(1.5), 2)) / 3), 1e-12);
  EXPECT_NEAR(m.a1, 1.0 / 3, 1e-12);  // 1.5 and 2 fail 1.25
  EXPECT_NEAR(m.a2, 2.0 / 3, 1e-12);  // 1.5 < 1.5625, 2 fails
  EXPECT_NEAR(m.a3, 2.0 / 3, 1e-12);  // 2 > 1.953125 still fails
}

TEST(EvalDepth, ThresholdsAreStrict) {
  // Ratio exactly 1.25 is not counted in a1 (thresh < 1.25), but counts in a2.
  DepthMetrics m = compute_errors({4, 4}, {5, 4});
  EXPECT_DOUBLE_EQ(m.a1, 0.5);
  EXPECT_DOUBLE_EQ(m.a2, 1.0);
}

TEST(EvalDepth, GargCropArithmetic) {
  cv::Rect r = garg_crop_rect(375, 1242);  // the protocol's example: rows 153..370, cols 44..1196
  EXPECT_EQ(r.y, 153);
  EXPECT_EQ(r.y + r.height - 1, 370);
  EXPECT_EQ(r.x, 44);
  EXPECT_EQ(r.x + r.width - 1, 1196);
  // 0.99189189 * 370 = 366.9999993: truncation gives 366, not 367.
  r = garg_crop_rect(370, 1226);
  EXPECT_EQ(r.y, 151);
  EXPECT_EQ(r.y + r.height, 366);
  EXPECT_EQ(r.x, 44);
  EXPECT_EQ(r.x + r.width, 1181);
  r = garg_crop_rect(376, 1241);
  EXPECT_EQ(r.y, 153);
  EXPECT_EQ(r.y + r.height, 372);
  EXPECT_EQ(r.x + r.width, 1196);
  r = garg_crop_rect(7, 9);  // 2.857 -> 2, 6.943 -> 6, 0.32 -> 0, 8.676 -> 8
  EXPECT_EQ(r, cv::Rect(0, 2, 8, 4));
}

TEST(EvalDepth, GargCropSelectsPixels) {
  const int h = 375, w = 1242;
  cv::Mat gt(h, w, CV_32F, cv::Scalar(10.f)), pred(h, w, CV_32F, cv::Scalar(10.f));
  // Wrong just outside the crop on every side: must not count.
  pred.row(152).setTo(40.f);
  pred.row(371).setTo(40.f);
  pred.col(43).setTo(40.f);
  pred.col(1197).setTo(40.f);
  DepthEvalOptions o;
  o.median_scaling = false;
  DepthMetrics m = compute_depth_metrics(gt, pred, o);
  EXPECT_EQ(m.abs_rel, 0.0);
  EXPECT_EQ(m.a1, 1.0);
  // Wrong on the last row and column inside: counts as one pixel of 218 x 1153.
  pred.at<float>(370, 1196) = 15.f;
  m = compute_depth_metrics(gt, pred, o);
  EXPECT_NEAR(m.abs_rel, 0.5 / (218.0 * 1153.0), 1e-12);
  EXPECT_NEAR(m.rmse, std::sqrt(25.0 / (218.0 * 1153.0)), 1e-12);
  // Without the crop every pixel counts.
  o.garg_crop = false;
  m = compute_depth_metrics(gt, pred, o);
  double n = double(h) * w, wrong = 2.0 * w + 2.0 * h - 4;  // four lines, corners shared
  EXPECT_NEAR(m.abs_rel, (wrong * 3.0 + 0.5) / n, 1e-9);
}

TEST(EvalDepth, ValidRangeIsStrictAndMaxDepthIsAnOption) {
  // gt 0, 1e-3, 80 are invalid; 50 and 79.9 are valid. Predictions are off by +1 m.
  cv::Mat gt = row({0.f, 1e-3f, 80.f, 50.f, 79.5f}), pred = row({1.f, 1.f, 81.f, 51.f, 80.5f});
  DepthMetrics m = compute_depth_metrics(gt, pred, plain());
  // 80.5 is clamped to 80 (max_depth), so the last error is 0.5.
  EXPECT_NEAR(m.abs_rel, (1.0 / 50 + 0.5 / 79.5) / 2, 1e-6);
  DepthEvalOptions o = plain();
  o.max_depth = 50;  // now 50 itself is excluded as well
  m = compute_depth_metrics(row({10.f, 50.f, 60.f}), row({12.f, 1.f, 1.f}), o);
  EXPECT_NEAR(m.abs_rel, 0.2, 1e-6);
}

TEST(EvalDepth, ClampToRange) {
  DepthMetrics m = compute_depth_metrics(row({60.f, 2.f}), row({100.f, -3.f}), plain());
  // 100 -> 80 and -3 -> 1e-3.
  EXPECT_NEAR(m.abs_rel, (20.0 / 60 + (2 - 1e-3) / 2) / 2, 1e-9);
}

TEST(EvalDepth, MedianScaling) {
  DepthEvalOptions o = plain();
  o.median_scaling = true;
  double s = 0;
  // pred = gt / 2 everywhere: scale 2, perfect after scaling.
  DepthMetrics m = compute_depth_metrics(row({2.f, 4.f, 8.f}), row({1.f, 2.f, 4.f}), o, &s);
  EXPECT_DOUBLE_EQ(s, 2.0);
  EXPECT_NEAR(m.abs_rel, 0.0, 1e-12);
  EXPECT_DOUBLE_EQ(m.a1, 1.0);
  // Even count: median(gt) = 2.5, median(pred) = 1 -> scale 2.5; pred becomes 2.5,2.5,2.5,12.5.
  m = compute_depth_metrics(row({1.f, 2.f, 3.f, 4.f}), row({1.f, 1.f, 1.f, 5.f}), o, &s);
  EXPECT_DOUBLE_EQ(s, 2.5);
  EXPECT_NEAR(m.abs_rel, (1.5 / 1 + 0.5 / 2 + 0.5 / 3 + 8.5 / 4) / 4, 1e-12);
  EXPECT_NEAR(m.sq_rel, (2.25 / 1 + 0.25 / 2 + 0.25 / 3 + 72.25 / 4) / 4, 1e-12);
  // The medians are taken over valid pixels only (the 0 and the 100 m gt are ignored).
  m = compute_depth_metrics(row({0.f, 2.f, 4.f, 100.f}), row({9.f, 1.f, 2.f, 9.f}), o, &s);
  EXPECT_DOUBLE_EQ(s, 2.0);
  // With median scaling off, fixed_scale applies.
  o.median_scaling = false;
  o.fixed_scale = 2.0;
  m = compute_depth_metrics(row({2.f, 4.f}), row({1.f, 2.f}), o, &s);
  EXPECT_DOUBLE_EQ(s, 2.0);
  EXPECT_NEAR(m.rmse, 0.0, 1e-12);
}

TEST(EvalDepth, PredictionEqualToTruthScoresZero) {
  // Sparse lidar-like gt; the prediction is the true dense depth at half resolution, constant
  // on 2x2 blocks only where bilinear resizing is exact, so use a constant field per image.
  cv::Mat gt(375, 1242, CV_32F, cv::Scalar(0.f));
  cv::RNG rng(7);
  for (int i = 0; i < 5000; ++i) gt.at<float>(rng.uniform(0, 375), rng.uniform(0, 1242)) = 17.5f;
  cv::Mat pred(192, 640, CV_32F, cv::Scalar(17.5f));  // resized to 375x1242 bilinearly
  DepthEvalOptions o;
  double s = 0;
  DepthMetrics m = compute_depth_metrics(gt, pred, o, &s);
  EXPECT_NEAR(s, 1.0, 1e-12);
  for (int k = 0; k < 4; ++k) EXPECT_NEAR(m.get(k), 0.0, 1e-9) << DepthMetrics::name(k);
  EXPECT_EQ(m.a1, 1.0);
  // Same size, varying depth, no scaling: exactly zero as well.
  cv::Mat dense(40, 60, CV_32F);
  for (int y = 0; y < 40; ++y)
    for (int x = 0; x < 60; ++x) dense.at<float>(y, x) = 1.f + 0.5f * y + 0.1f * x;
  m = compute_depth_metrics(dense, dense, plain());
  EXPECT_EQ(m.abs_rel, 0.0);
  EXPECT_EQ(m.rmse_log, 0.0);
}

TEST(EvalDepth, BilinearResizeOfThePrediction) {
  // A 1x2 prediction {2, 4} resized to 1x4 (half-pixel centres): 2, 2.5, 3.5, 4.
  cv::Mat gt = row({2.f, 2.5f, 3.5f, 4.f});
  DepthMetrics m = compute_depth_metrics(gt, row({2.f, 4.f}), plain());
  EXPECT_NEAR(m.abs_rel, 0.0, 1e-7);
}

TEST(EvalDepth, DisparityPrediction) {
  DepthEvalOptions o = plain();
  o.pred_is_disparity = true;
  DepthMetrics m = compute_depth_metrics(row({2.f, 4.f, 10.f}), row({0.5f, 0.25f, 0.1f}), o);
  EXPECT_NEAR(m.abs_rel, 0.0, 1e-7);
}

TEST(EvalDepth, AverageOverImagesAndScaleStatistics) {
  DepthEvalOptions o = plain();
  o.median_scaling = true;
  // Image 1: perfect after scale 2. Image 2: scale 4, one pixel off.
  std::vector<cv::Mat> gts = {row({2.f, 4.f, 6.f}), row({4.f, 8.f, 12.f})};
  std::vector<cv::Mat> preds = {row({1.f, 2.f, 3.f}), row({1.f, 2.f, 4.f})};
  DepthEvalResult r = evaluate_depth(gts, preds, o);
  ASSERT_EQ(r.per_image.size(), 2u);
  EXPECT_DOUBLE_EQ(r.scales[0], 2.0);
  EXPECT_DOUBLE_EQ(r.scales[1], 4.0);
  // Image 2: pred 4, 8, 16 vs 4, 8, 12 -> abs_rel (4/12)/3.
  EXPECT_NEAR(r.per_image[1].abs_rel, 1.0 / 9, 1e-12);
  EXPECT_NEAR(r.mean.abs_rel, 1.0 / 18, 1e-12);
  EXPECT_NEAR(r.mean.a1, (1.0 + 2.0 / 3) / 2, 1e-12);
  EXPECT_DOUBLE_EQ(r.scale_median, 3.0);
  EXPECT_NEAR(r.scale_std, 1.0, 1e-12);          // population std of {2, 4}
  EXPECT_NEAR(r.scale_std_rel, 1.0 / 3, 1e-12);  // of {2/3, 4/3}
}

TEST(EvalDepth, ErrorsNameTheProblem) {
  DepthEvalOptions o = plain();
  try {
    evaluate_depth({row({1.f}), row({0.f, 90.f})}, {row({1.f}), row({1.f, 1.f})}, o);
    FAIL() << "expected an error";
  } catch (const vkdba::Error& e) {
    EXPECT_NE(std::string(e.what()).find("image 1"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("no valid"), std::string::npos) << e.what();
  }
  EXPECT_THROW(evaluate_depth({row({1.f})}, {}, o), vkdba::Error);
  EXPECT_THROW(compute_depth_metrics(cv::Mat(2, 2, CV_8U, cv::Scalar(1)), row({1.f}), o), vkdba::Error);
}

TEST(EvalDepth, TableAndJson) {
  DepthEvalOptions o = plain();
  o.median_scaling = true;
  DepthEvalResult r = evaluate_depth({row({1.f, 2.f, 4.f})}, {row({1.f, 1.f, 6.f})}, o);
  std::string t = format_depth_table(r);
  // Header in the field's order, then one LaTeX-ready row.
  size_t a = t.find("abs_rel"), b = t.find("sq_rel"), c = t.find("rmse_log"), d = t.find("a3");
  EXPECT_TRUE(a < b && b < c && c < d) << t;
  EXPECT_NE(t.find("\\\\"), std::string::npos) << t;
  EXPECT_NE(t.find("Scaling ratios"), std::string::npos) << t;
  nlohmann::json j = to_json(r, true);
  EXPECT_EQ(j["num_images"], 1);
  EXPECT_DOUBLE_EQ(j["metrics"]["abs_rel"].get<double>(), r.mean.abs_rel);
  EXPECT_DOUBLE_EQ(j["scale"]["median"].get<double>(), r.scale_median);
  EXPECT_EQ(j["per_image"].size(), 1u);
  DepthMetrics back = depth_metrics_from_json(j["metrics"]);
  for (int k = 0; k < DepthMetrics::kCount; ++k) EXPECT_DOUBLE_EQ(back.get(k), r.mean.get(k));
  std::string md = format_depth_markdown(r);
  EXPECT_NE(md.find("| abs_rel |"), std::string::npos) << md;
}

// Flip post-processing: the mean disparity in the middle, the mirrored image's prediction alone
// at the left border, the image's own at the right, a linear ramp between (21 columns: u = x/20).
TEST(EvalDepth, FlipPostProcessing) {
  const int w = 21;
  cv::Mat own(2, w, CV_32F, cv::Scalar(2.0f)), mirrored(2, w, CV_32F, cv::Scalar(8.0f));
  cv::Mat pp = flip_post_process(own, mirrored);
  ASSERT_EQ(pp.size(), own.size());
  EXPECT_NEAR(pp.at<float>(1, 0), 8.0f, 1e-5);       // u = 0: the mirrored prediction
  EXPECT_NEAR(pp.at<float>(1, 1), 8.0f, 1e-5);       // u = 0.05: still all of it
  EXPECT_NEAR(pp.at<float>(0, w - 1), 2.0f, 1e-5);   // u = 1: the image's own
  EXPECT_NEAR(pp.at<float>(0, 10), 1.0 / (0.5 / 2 + 0.5 / 8), 1e-5);  // the mean disparity
  // u = 0.075: half way along the ramp, weight 0.5 on the mirrored one, 0.25 + 0.25 mean.
  const double u = 0.075, left = 1.0 - 20.0 * (u - 0.05);
  cv::Mat ramp(1, 41, CV_32F, cv::Scalar(2.0f)), ramp_m(1, 41, CV_32F, cv::Scalar(8.0f));
  const double expect = 1.0 / (left / 8 + (1 - left) * 0.5 * (1.0 / 2 + 1.0 / 8));
  EXPECT_NEAR(flip_post_process(ramp, ramp_m).at<float>(0, 3), expect, 1e-5);
  // A mirror-consistent prediction (the mirrored image's is the mirror of the image's) is unchanged.
  cv::Mat d(3, 16, CV_32F), dm;
  for (int y = 0; y < 3; ++y)
    for (int x = 0; x < 16; ++x) d.at<float>(y, x) = 1.0f + 0.5f * x + y;
  cv::flip(d, dm, 1);
  cv::Mat same = flip_post_process(d, dm);
  for (int y = 0; y < 3; ++y)
    for (int x = 0; x < 16; ++x) EXPECT_NEAR(same.at<float>(y, x), d.at<float>(y, x), 1e-5) << y << "," << x;
  EXPECT_THROW(flip_post_process(own, cv::Mat(2, w - 1, CV_32F, cv::Scalar(1.0f))), vkdba::Error);
  mirrored.at<float>(1, 3) = 0;
  try {
    flip_post_process(own, mirrored);
    FAIL() << "expected an error";
  } catch (const vkdba::Error& e) {
    EXPECT_NE(std::string(e.what()).find("not positive"), std::string::npos) << e.what();
  }
}
