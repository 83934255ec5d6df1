#pragma once
// Pose evaluation: the 5-frame snippet ATE of SfMLearner-style tables on KITTI odometry, and
// whole trajectories in the KITTI (3x4 row-major per line) and TUM formats.
//
// Pose convention: a pose is a 4x4 camera-to-world matrix (as in KITTI's poses/XX.txt); a
// snippet's poses are camera-to-first-camera (pose 0 = identity), so their translations are the
// camera positions in the first camera's frame.
#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include <string>
#include <vector>

namespace vkdba::eval {

using Pose = Eigen::Matrix4d;
// C++17 aligned new makes a plain std::vector of fixed-size Eigen matrices safe.
using PoseList = std::vector<Pose>;

// The field's ATE of one snippet. Both are re-expressed relative to their first pose (so both
// start at the origin), the first positions are aligned, scale = sum(gt.pred) / sum(pred.pred),
// ate = sqrt(sum ||scale*pred - gt||^2) / n.
double snippet_ate(const PoseList& gt, const PoseList& pred);
// The same on positions only (already origin-aligned or not: the first positions are aligned).
double snippet_ate_positions(const std::vector<Eigen::Vector3d>& gt,
                             const std::vector<Eigen::Vector3d>& pred);

struct AteResult {
  std::vector<double> ate;  // one per snippet
  std::vector<int> start;   // first frame of each snippet in the sequence
  double mean = 0;
  double std = 0;           // population standard deviation
  int snippet_length = 5;
};

// gt_poses: the whole sequence (camera-to-world). pred_snippets[k]: snippet_length poses of
// frames start[k] .. start[k]+snippet_length-1; when start is empty, snippet k starts at frame k.
AteResult evaluate_pose_sequence(const PoseList& gt_poses, const std::vector<PoseList>& pred_snippets,
                                 const std::vector<int>& start = {}, int snippet_length = 5);
nlohmann::json to_json(const AteResult& r, bool per_snippet = false);
// "ATE 0.0123 +- 0.0045 (1587 snippets of 5 frames)"
std::string format_ate(const AteResult& r);

// Relative motions -> trajectory. relative[i] maps camera i+1 into camera i (the pose of frame
// i+1 seen from frame i); the trajectory starts at the identity: T[i+1] = T[i] * relative[i].
PoseList compose_trajectory(const PoseList& relative, const Pose& first = Pose::Identity());
// The inverse: relative[i] = T[i]^-1 T[i+1].
PoseList relative_motions(const PoseList& trajectory);
// Chains the first step of each snippet (snippet k starting at frame k, stride 1) and then the
// remaining steps of the last snippet into one trajectory of snippets.size() + length - 1 poses.
PoseList trajectory_from_snippets(const std::vector<PoseList>& pred_snippets);
// Re-expresses poses relative to the first: out[i] = poses[0]^-1 poses[i].
PoseList relative_to_first(const PoseList& poses);
// Least-squares scale on origin-aligned positions (the snippet ATE's scale over a whole
// trajectory), so a monocular trajectory can be drawn next to the ground truth.
double alignment_scale(const PoseList& gt, const PoseList& pred);

// KITTI: one line per pose, 12 numbers, the top 3x4 of the matrix row-major.
void write_kitti_trajectory(const std::string& path, const PoseList& poses);
PoseList read_kitti_trajectory(const std::string& path);
// TUM: "timestamp tx ty tz qx qy qz qw" per line (Hamilton quaternion, qw last). timestamps
// may be empty (the frame index is written instead).
void write_tum_trajectory(const std::string& path, const PoseList& poses,
                          const std::vector<double>& timestamps = {});
PoseList read_tum_trajectory(const std::string& path, std::vector<double>* timestamps = nullptr);

}  // namespace vkdba::eval
