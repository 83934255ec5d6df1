#pragma once
// What evaluating on a dataset on disk adds to the drivers: lidar ground truth cached outside
// the dataset (the dataset may be read-only, and projecting a scan is most of a frame's cost),
// and the per-sequence trajectory files and plots of a pose evaluation.
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "host/data/kitti_calib.h"
#include "host/data/split.h"
#include "host/eval/drivers.h"

namespace vkdba::eval {

// The evaluation convention's ground truth of one split entry (gt_depth_from_points on its
// velodyne scan). With cache_dir, kept there as the map's nonzero pixels (exact floats), keyed
// by the scan's path, size and time and the calibration's projection, and read back next time.
cv::Mat lidar_ground_truth(const std::string& root, const data::SplitEntry& e, const data::KittiCalib& calib,
                           const std::string& cache_dir);

// Per sequence: <seq>_pred_kitti.txt, <seq>_pred_tum.txt, <seq>_gt_kitti.txt and
// trajectory_<seq>.png (top view, the prediction scaled onto the ground truth). Returns the files.
std::vector<std::string> write_sequence_outputs(const std::vector<OdometryEvalResult>& results,
                                                const std::string& out_dir);

}  // namespace vkdba::eval
