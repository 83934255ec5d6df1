#pragma once
// Evaluation drivers: the dataset readers (vkdba::data) glued to a predictor callback, so any
// network (or a baseline) plugs in without this code knowing about it.
#include <Eigen/Core>
#include <opencv2/core.hpp>

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "host/eval/depth_metrics.h"
#include "host/eval/infer_io.h"
#include "host/eval/pose_eval.h"

namespace vkdba::eval {

// 5 consecutive frames (CV_32FC3 RGB in [0,1]) -> 5 camera-to-first-camera poses (the first is
// the identity; it is re-based on the first anyway).
using PosePredictor = std::function<std::vector<Eigen::Matrix4d>(const std::vector<cv::Mat>& frames)>;

struct SplitEvalOptions {
  DepthEvalOptions depth;
  int64_t max_images = -1;  // evaluate only the first n entries (-1: all)
  bool progress = true;
  // Where the lidar ground truth of each entry is kept (dataset_eval.h); "": computed each time.
  std::string gt_cache_dir;
  // Called for every image after scoring (index in the split, input, lidar depth, prediction),
  // e.g. to keep a few frames for the report's picture grid.
  std::function<void(int64_t, const cv::Mat& rgb, const cv::Mat& gt, const cv::Mat& pred)> on_frame;
};

// KITTI raw root + a split list ("date/drive frame side" lines, e.g. the Eigen test split):
// loads each image, predicts, builds the lidar ground truth of that camera (the evaluation
// convention of docs/evaluation.md) and scores with the Eigen protocol.
DepthEvalResult evaluate_depth_split(const std::string& root, const std::string& split_file,
                                     const DepthPredictor& predict, const SplitEvalOptions& opts = {});

struct PoseEvalOptions {
  int snippet_length = 5;
  int cam = 2;
  bool progress = true;
};

struct OdometryEvalResult {
  std::string sequence;
  AteResult ate;
  PoseList gt_trajectory;    // ground truth re-based on the first frame
  PoseList pred_trajectory;  // chained from the snippets (trajectory_from_snippets)
  std::vector<double> times; // times.txt of the sequence (empty when absent)
};

// KITTI odometry root (sequences/XX/image_2, poses/XX.txt): every window of snippet_length
// consecutive frames (stride 1, N - 4 snippets for 5 frames) is predicted and scored.
OdometryEvalResult evaluate_pose_odometry(const std::string& root, const std::string& sequence,
                                          const PosePredictor& predict, const PoseEvalOptions& opts = {});
nlohmann::json to_json(const OdometryEvalResult& r);

// Writes <out_dir>/<seq>_pred_kitti.txt, <seq>_pred_tum.txt and <seq>_gt_kitti.txt; returns them.
std::vector<std::string> write_odometry_trajectories(const OdometryEvalResult& r, const std::string& out_dir);

}  // namespace vkdba::eval
