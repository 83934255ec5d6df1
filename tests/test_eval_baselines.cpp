// vkdba-test: cpu-only
// The baselines a depth network must beat: the per-pixel mean of depth maps on cases whose answer
// is known, and its score through the same split driver as the network (a test set equal to the
// mean scores 0; the flat map's scale is the ground truth's median over 10 m).
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>

#include "host/common/error.h"
#include "host/data/gen/dataset.h"
#include "host/data/image_io.h"
#include "host/data/kitti_raw.h"
#include "host/data/split.h"
#include "host/eval/baselines.h"

using namespace vkdba;
using namespace vkdba::eval;
namespace fs = std::filesystem;

namespace {

cv::Mat filled(int h, int w, float v) { return cv::Mat(h, w, CV_32F, cv::Scalar(v)); }

double max_abs_diff(const cv::Mat& a, const cv::Mat& b) {
  cv::Mat d;
  cv::absdiff(a, b, d);
  double m = 0;
  cv::minMaxLoc(d, nullptr, &m);
  return m;
}

SplitEvalOptions quiet() {
  SplitEvalOptions o;
  o.progress = false;
  return o;
}

}  // namespace

TEST(MeanDepth, IdenticalMapsGiveTheMap) {
  cv::Mat a(6, 9, CV_32F);
  cv::randu(a, 1.0, 60.0);
  const cv::Mat m = mean_depth_map({a, a.clone(), a.clone()});
  EXPECT_LT(max_abs_diff(m, a), 1e-5);
}

TEST(MeanDepth, SkipsMissingValuesAndCaps) {
  cv::Mat a = (cv::Mat_<float>(1, 4) << 2, 0, 100, 5);
  cv::Mat b = (cv::Mat_<float>(1, 4) << 4, 0, 6, 0);
  const cv::Mat m = mean_depth_map({a, b}, 80.0);
  EXPECT_FLOAT_EQ(m.at<float>(0, 0), 3.0f);   // (2 + 4) / 2
  EXPECT_FLOAT_EQ(m.at<float>(0, 1), 80.0f);  // never measured: the cap
  EXPECT_FLOAT_EQ(m.at<float>(0, 2), 43.0f);  // (min(100, 80) + 6) / 2
  EXPECT_FLOAT_EQ(m.at<float>(0, 3), 5.0f);   // one value
}

TEST(MeanDepth, BadInputNamesTheMap) {
  MeanDepthAccumulator acc;
  EXPECT_THROW(acc.mean(), Error);
  acc.add(filled(4, 6, 3));
  try {
    acc.add(filled(5, 6, 3));
    FAIL() << "no error for a map of another size";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("depth map 2 is 6x5, the first was 6x4"), std::string::npos) << e.what();
  }
  cv::Mat dbl(4, 6, CV_64F, cv::Scalar(1.0));
  EXPECT_THROW(acc.add(dbl), Error);
}

class BaselineOnDataset : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = new fs::path(fs::temp_directory_path() / ("vkdba_test_baselines_" + std::to_string(getpid())));
    fs::remove_all(*root_);
    data::GenerateConfig c;
    c.out = root_->string();
    c.seed = 5;
    c.height = 32;
    c.width = 96;
    c.drives = 1;
    c.frames = 5;
    c.test_drives = 1;
    c.test_frames = 5;
    c.test_list_per_drive = 2;
    c.odometry_sequences = {};
    c.lidar_fov_deg = 120;
    c.lidar_noise_m = 0;
    c.progress = false;
    c.threads = 2;
    ds_ = new data::GeneratedDataset(data::generate_dataset(c));
  }
  static void TearDownTestSuite() {
    fs::remove_all(*root_);
    delete root_;
    delete ds_;
  }
  static std::string one_entry_split(const data::SplitEntry& e, const std::string& name) {
    const std::string p = (*root_ / name).string();
    data::write_split(p, {e});
    return p;
  }
  static fs::path* root_;
  static data::GeneratedDataset* ds_;
};
fs::path* BaselineOnDataset::root_ = nullptr;
data::GeneratedDataset* BaselineOnDataset::ds_ = nullptr;

// A test set whose only frame is the training set: its lidar mean is its ground truth.
TEST_F(BaselineOnDataset, TestSetEqualToTheMeanScoresZero) {
  const auto test = data::read_split(ds_->test_split);
  const std::string split = one_entry_split(test.front(), "one.txt");
  const MeanDepthBaseline b = mean_depth_baseline(ds_->root, split, split, DepthSource::Lidar, quiet());
  EXPECT_EQ(b.mean.source, DepthSource::Lidar);
  EXPECT_EQ(b.mean.frames, 1);
  ASSERT_EQ(b.result.per_image.size(), 1u);
  EXPECT_EQ(b.result.mean.abs_rel, 0.0);
  EXPECT_EQ(b.result.mean.rmse, 0.0);
  EXPECT_EQ(b.result.mean.a1, 1.0);
  EXPECT_EQ(b.result.scales.front(), 1.0);
  // The renderer's depth of the same frame is the same surface a pixel and 0.27 m away (the
  // evaluation convention's shift and the lidar's offset): close, not equal.
  const MeanDepthBaseline ex = mean_depth_baseline(ds_->root, split, split, DepthSource::Auto, quiet());
  EXPECT_EQ(ex.mean.source, DepthSource::Exact);
  EXPECT_GT(ex.result.mean.abs_rel, 0.0);
  EXPECT_LT(ex.result.mean.abs_rel, 0.3);  // edges at 32x96 move by the one-pixel shift
}

// The mean over the training split is the mean of the exact depth PNGs of its entries (both
// sides), sky and fog (0 in the PNG) counted as the cap.
TEST_F(BaselineOnDataset, MeanOfTheTrainingSplitsExactDepth) {
  const auto train = data::read_split(ds_->train_split);
  const MeanDepthMap m = split_mean_depth(ds_->root, ds_->train_split, DepthSource::Exact, 80.0);
  EXPECT_EQ(m.frames, static_cast<int64_t>(train.size()));
  cv::Mat sum = cv::Mat::zeros(32, 96, CV_64F);
  for (const auto& e : train) {
    cv::Mat d = data::load_depth_png((fs::path(ds_->root) / e.folder / "exact" / ("depth_0" + std::to_string(e.cam())) /
                                      (data::frame_name(e.frame) + ".png")).string());
    for (int y = 0; y < d.rows; ++y)
      for (int x = 0; x < d.cols; ++x) {
        const float v = d.at<float>(y, x);
        sum.at<double>(y, x) += v == 0 ? 80.0 : std::min(80.0, static_cast<double>(v));
      }
  }
  cv::Mat want;
  sum.convertTo(want, CV_32F, 1.0 / static_cast<double>(train.size()));
  EXPECT_LT(max_abs_diff(m.map, want), 1e-4);
  // Something was far (sky) and something near (road): a real map, not a constant.
  double lo = 0, hi = 0;
  cv::minMaxLoc(m.map, &lo, &hi);
  EXPECT_LT(lo, 10.0);
  EXPECT_EQ(hi, 80.0);
}

// The flat map's median scaling makes each image's scale median(gt) / 10.
TEST_F(BaselineOnDataset, FlatMapScaleIsTheMedianOverTen) {
  const auto test = data::read_split(ds_->test_split);
  const DepthEvalResult r = flat_depth_baseline(ds_->root, ds_->test_split, 16, 48, quiet());
  ASSERT_EQ(r.scales.size(), test.size());
  for (size_t i = 0; i < test.size(); ++i) {
    const cv::Mat gt = split_entry_depth(ds_->root, test[i], DepthSource::Lidar);
    const cv::Rect roi = garg_crop_rect(gt.rows, gt.cols);
    std::vector<double> v;
    for (int y = roi.y; y < roi.y + roi.height; ++y)
      for (int x = roi.x; x < roi.x + roi.width; ++x) {
        const float g = gt.at<float>(y, x);
        if (g > 1e-3f && g < 80.0f) v.push_back(g);
      }
    EXPECT_NEAR(r.scales[i], median_of(v) / 10.0, 1e-9) << i;
  }
  EXPECT_GT(r.mean.abs_rel, 0.05);  // a flat map is not the scene
}

TEST_F(BaselineOnDataset, MissingDepthNamesTheFile) {
  data::SplitEntry e = data::read_split(ds_->test_split).front();
  e.frame = 999;
  const std::string split = one_entry_split(e, "missing.txt");
  try {
    split_mean_depth(ds_->root, split, DepthSource::Exact);
    FAIL() << "no error for a missing exact depth file";
  } catch (const Error& err) {
    const std::string w = err.what();
    EXPECT_NE(w.find("missing.txt: entry 1"), std::string::npos) << w;
    EXPECT_NE(w.find("depth_02/0000000999.png"), std::string::npos) << w;
  }
  EXPECT_THROW(split_mean_depth(ds_->root, split, DepthSource::Lidar), Error);
}
