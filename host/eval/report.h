#pragma once
// Run reports: a Markdown page and an HTML page with loss curves, the evaluation tables, a grid
// of input / ground truth / prediction pictures and the trajectory seen from above.
//
// Run folder convention (what vkdba_report reads by default; the trainer may also call
// write_report directly with everything in memory):
//   log.jsonl          one JSON object per line (per step): {"step": 100, "loss": 0.21, ...}
//   eval.json          evaluation results (see eval_json below), optional
//   pictures/<name>_input.png, <name>_gt.(png|npy), <name>_pred.(png|npy)   optional
//   traj_gt.txt, traj_pred.txt (KITTI format) or <seq>_gt_kitti.txt, <seq>_pred_kitti.txt
#include <opencv2/core.hpp>
#include <nlohmann/json.hpp>

#include <string>
#include <vector>

#include "host/eval/depth_metrics.h"
#include "host/eval/drivers.h"
#include "host/eval/pose_eval.h"

namespace vkdba::eval {

struct ReportFrame {
  std::string name;
  cv::Mat input, gt, pred;  // any picture to_display() shows (float 1-channel = depth)
  // Used where the Mat is empty: .png/.jpg (a 16-bit PNG is depth * 256), or .npy depth.
  std::string input_path, gt_path, pred_path;
};

struct ReportInputs {
  std::string title = "vkdba run";
  std::string run_dir;                // shown on the page only
  std::vector<nlohmann::json> log;    // one object per step
  std::string log_path;               // JSON lines, read when log is empty
  nlohmann::json eval;                // null: none
  std::string eval_path;              // read when eval is null
  std::vector<ReportFrame> frames;
  PoseList gt_trajectory, pred_trajectory;
  std::string gt_trajectory_path, pred_trajectory_path;  // KITTI format, read when empty
  bool align_trajectory_scale = true;  // monocular: scale the prediction onto the ground truth
  int smooth = 0;                      // moving-average window of the curves; 0: n / 50
};

struct ReportOutputs {
  std::string markdown, html;
  std::vector<std::string> pictures;
};

// Writes report.md, report.html and the PNGs into out_dir (created), each atomically with every
// write checked: a full disk is an Error naming the file.
ReportOutputs write_report(const ReportInputs& in, const std::string& out_dir);

// JSON lines; blank lines skipped; a bad line is an error naming file and line.
std::vector<nlohmann::json> read_json_lines(const std::string& path);
// A picture file as to_display() expects it: 16-bit PNG -> CV_32F depth (/256), .npy -> CV_32F,
// other images -> BGR bytes.
cv::Mat load_picture(const std::string& path);
// {"depth": to_json(depth), "pose": {"09": to_json(odometry result), ...}} (parts omitted when
// absent): the eval.json layout the report understands.
nlohmann::json eval_json(const DepthEvalResult* depth, const std::vector<OdometryEvalResult>& pose);
// Writes it (indented) atomically with every write checked: a full disk is an Error naming the
// file, and the previous eval.json stays.
void write_eval_json(const std::string& path, const nlohmann::json& j);

}  // namespace vkdba::eval
