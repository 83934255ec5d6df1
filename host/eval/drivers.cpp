#include "host/eval/drivers.h"

#include <deque>
#include <filesystem>
#include <map>
#include <memory>

#include "host/common/error.h"
#include "host/common/progress.h"
#include "host/data/image_io.h"
#include "host/data/kitti_calib.h"
#include "host/data/kitti_raw.h"
#include "host/data/odometry.h"
#include "host/data/split.h"
#include "host/eval/dataset_eval.h"

namespace vkdba::eval {
namespace fs = std::filesystem;

DepthEvalResult evaluate_depth_split(const std::string& root, const std::string& split_file,
                                     const DepthPredictor& predict, const SplitEvalOptions& o) {
  VKDBA_CHECK(static_cast<bool>(predict), "evaluate_depth_split: no depth predictor");
  std::vector<data::SplitEntry> entries = data::read_split(split_file);
  int64_t n = static_cast<int64_t>(entries.size());
  if (o.max_images >= 0) n = std::min(n, o.max_images);
  VKDBA_CHECK(n > 0, "evaluate_depth_split: nothing to evaluate in ", split_file);
  std::map<std::string, data::KittiCalib> calibs;  // one read per date folder
  std::unique_ptr<Progress> bar;
  if (o.progress) bar = std::make_unique<Progress>("eval depth", n);
  std::vector<DepthMetrics> per;
  std::vector<double> scales;
  for (int64_t i = 0; i < n; ++i) {
    const data::SplitEntry& e = entries[i];
    const fs::path drive = fs::path(root) / e.folder;
    const std::string date = fs::path(e.folder).parent_path().string();
    VKDBA_CHECK(!date.empty(), split_file, ": entry ", i + 1, " '", e.id(),
                "' has no date folder (expected date/drive)");
    auto it = calibs.find(date);
    if (it == calibs.end())
      it = calibs.emplace(date, data::read_kitti_calib((fs::path(root) / date).string())).first;
    cv::Mat gt = lidar_ground_truth(root, e, it->second, o.gt_cache_dir);
    cv::Mat rgb = data::load_image(data::kitti_image_path(drive.string(), e.cam(), e.frame));
    cv::Mat pred = predict(rgb);
    double s = 1;
    try {
      per.push_back(compute_depth_metrics(gt, pred, o.depth, &s));
    } catch (const Error& err) {
      fail(split_file, ": entry ", i + 1, " '", e.id(), "': ", err.what());
    }
    scales.push_back(s);
    if (o.on_frame) o.on_frame(i, rgb, gt, pred);
    if (bar) bar->update(i + 1);
  }
  if (bar) bar->finish();
  return summarize_depth(std::move(per), std::move(scales), o.depth);
}

OdometryEvalResult evaluate_pose_odometry(const std::string& root, const std::string& seq,
                                          const PosePredictor& predict, const PoseEvalOptions& o) {
  VKDBA_CHECK(static_cast<bool>(predict), "evaluate_pose_odometry: no pose predictor");
  const int len = o.snippet_length;
  VKDBA_CHECK(len >= 2, "evaluate_pose_odometry: snippet length ", len, " < 2");
  std::vector<std::string> frames = data::list_odometry_frames(root, seq, o.cam);
  const std::string pose_file = (fs::path(root) / "poses" / (seq + ".txt")).string();
  PoseList gt = data::read_odometry_poses(pose_file);
  VKDBA_CHECK(gt.size() == frames.size(), pose_file, " has ", gt.size(), " poses but sequence ",
              seq, " has ", frames.size(), " images");
  VKDBA_CHECK(static_cast<int>(frames.size()) >= len, "sequence ", seq, " has ", frames.size(),
              " frames, fewer than one snippet of ", len);
  OdometryEvalResult r;
  r.sequence = seq;
  const fs::path times = fs::path(root) / "sequences" / seq / "times.txt";
  if (fs::exists(times)) r.times = data::read_odometry_times(times.string());

  const int64_t count = static_cast<int64_t>(frames.size()) - len + 1;
  std::unique_ptr<Progress> bar;
  if (o.progress) bar = std::make_unique<Progress>("eval pose " + seq, count);
  std::vector<PoseList> snippets;
  std::deque<cv::Mat> window;  // sliding window: each image is loaded once
  for (int64_t s = 0; s < count; ++s) {
    while (static_cast<int64_t>(window.size()) < len)
      window.push_back(data::load_image(frames[s + window.size()]));
    std::vector<cv::Mat> snip(window.begin(), window.end());
    PoseList p = predict(snip);
    VKDBA_CHECK(static_cast<int>(p.size()) == len, "pose predictor returned ", p.size(),
                " poses for the snippet at frame ", s, " of sequence ", seq, ", expected ", len);
    snippets.push_back(relative_to_first(p));
    window.pop_front();
    if (bar) bar->update(s + 1);
  }
  if (bar) bar->finish();
  r.ate = evaluate_pose_sequence(gt, snippets, {}, len);
  r.gt_trajectory = relative_to_first(gt);
  r.pred_trajectory = trajectory_from_snippets(snippets);
  return r;
}

nlohmann::json to_json(const OdometryEvalResult& r) {
  nlohmann::json j = to_json(r.ate);
  j["sequence"] = r.sequence;
  j["num_frames"] = r.gt_trajectory.size();
  return j;
}

std::vector<std::string> write_odometry_trajectories(const OdometryEvalResult& r,
                                                     const std::string& out_dir) {
  fs::create_directories(out_dir);
  const fs::path d(out_dir);
  std::vector<std::string> files = {(d / (r.sequence + "_pred_kitti.txt")).string(),
                                    (d / (r.sequence + "_pred_tum.txt")).string(),
                                    (d / (r.sequence + "_gt_kitti.txt")).string()};
  write_kitti_trajectory(files[0], r.pred_trajectory);
  std::vector<double> ts;
  if (r.times.size() == r.pred_trajectory.size()) ts = r.times;
  write_tum_trajectory(files[1], r.pred_trajectory, ts);
  write_kitti_trajectory(files[2], r.gt_trajectory);
  return files;
}

}  // namespace vkdba::eval
