#pragma once
// Predictors that know nothing of the test image, scored by the same driver and protocol as the
// network (evaluate_depth_split: lidar ground truth, Garg crop, per-image median scaling, the
// depth caps). A network that does not beat them has not learned the scene.
//   flat map:        every pixel the same depth (median scaling makes the value irrelevant).
//   mean depth map:  the per-pixel mean of the training frames' depth maps, the best constant
//                    a predictor could memorise from the training set.
#include <opencv2/core.hpp>

#include <cstdint>
#include <string>
#include <vector>

#include "host/data/split.h"
#include "host/eval/depth_metrics.h"
#include "host/eval/drivers.h"

namespace vkdba::eval {

// Per-pixel mean of depth maps (CV_32F, 0 = no value). Values are capped at `cap` before
// averaging (the evaluation clamps predictions there too); a pixel no map covers gets `cap`.
class MeanDepthAccumulator {
 public:
  explicit MeanDepthAccumulator(double cap = 80.0);
  void add(const cv::Mat& depth);  // all maps of one size; the first sets it
  int64_t count() const { return count_; }
  cv::Mat mean() const;            // CV_32F; fails when nothing was added

 private:
  double cap_;
  int64_t count_ = 0;
  cv::Mat sum_, n_;  // CV_64F per-pixel sum and number of values
};

cv::Mat mean_depth_map(const std::vector<cv::Mat>& depths, double cap = 80.0);

// Where a training frame's depth comes from.
//   Exact: the generator's renderer depth, <drive>/exact/depth_0c/<frame>.png (dense; 0 there
//          means farther than the PNG holds, so it counts as `cap`).
//   Lidar: the frame's velodyne scan projected by the evaluation convention (what KITTI offers).
//   Auto:  Exact when the split's first frame has it, else Lidar.
enum class DepthSource { Exact, Lidar, Auto };
const char* depth_source_name(DepthSource s);  // "exact", "lidar", "auto"

// The depth map of one split entry (CV_32F metres, 0 = no value). Exact maps have their 0
// pixels set to `cap`. Fails naming the file when it is missing.
cv::Mat split_entry_depth(const std::string& root, const data::SplitEntry& e, DepthSource source, double cap = 80.0);

struct MeanDepthMap {
  cv::Mat map;           // CV_32F, the size of the split's depth maps
  DepthSource source = DepthSource::Exact;  // the one used (never Auto)
  int64_t frames = 0;    // maps averaged
};
// The mean over every entry of a split (both sides, as training uses them). max_entries < 0: all.
MeanDepthMap split_mean_depth(const std::string& root, const std::string& split_file, DepthSource source,
                              double cap = 80.0, int64_t max_entries = -1);

// Scores one fixed prediction (any size; resized to the ground truth as a network's) for every
// entry of the test split.
DepthEvalResult evaluate_constant_depth(const std::string& root, const std::string& test_split, const cv::Mat& pred,
                                        const SplitEvalOptions& opts = {});

// The flat map: height x width, every pixel 10 m.
DepthEvalResult flat_depth_baseline(const std::string& root, const std::string& test_split, int height, int width,
                                    const SplitEvalOptions& opts = {});

struct MeanDepthBaseline {
  MeanDepthMap mean;
  DepthEvalResult result;
};
// The training split's mean depth map (capped at opts.depth.max_depth) scored on the test split.
MeanDepthBaseline mean_depth_baseline(const std::string& root, const std::string& train_split,
                                      const std::string& test_split, DepthSource source = DepthSource::Auto,
                                      const SplitEvalOptions& opts = {});

}  // namespace vkdba::eval
