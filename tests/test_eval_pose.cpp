// vkdba-test: cpu-only
// 5-frame ATE against constructed trajectories, trajectory composition and the KITTI / TUM
// writers.
#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <unistd.h>

#include "host/common/error.h"
#include "host/eval/pose_eval.h"

using namespace vkdba::eval;
namespace fs = std::filesystem;

namespace {

Pose make_pose(double rx, double ry, double rz, const Eigen::Vector3d& t) {
  Pose p = Pose::Identity();
  p.block<3, 3>(0, 0) = (Eigen::AngleAxisd(rz, Eigen::Vector3d::UnitZ()) *
                         Eigen::AngleAxisd(ry, Eigen::Vector3d::UnitY()) *
                         Eigen::AngleAxisd(rx, Eigen::Vector3d::UnitX()))
                            .toRotationMatrix();
  p.block<3, 1>(0, 3) = t;
  return p;
}

// A curving drive: camera-to-world poses with yaw and some pitch/roll wobble.
PoseList drive(int n, double offset = 0) {
  PoseList p;
  for (int i = 0; i < n; ++i) {
    double s = i + offset;
    p.push_back(make_pose(0.01 * std::sin(s), 0.05 * s, 0.02 * std::cos(s),
                          Eigen::Vector3d(3 * std::sin(0.05 * s), 0.1 * std::sin(s), 1.2 * s)));
  }
  return p;
}

PoseList translate_only(const std::vector<Eigen::Vector3d>& t) {
  PoseList p;
  for (const auto& v : t) p.push_back(make_pose(0, 0, 0, v));
  return p;
}

}  // namespace

TEST(EvalPose, IdenticalUpToScaleAndFrameIsZero) {
  PoseList gt = drive(5, 10);
  // Same motion, translations scaled by 0.3 (monocular scale) and expressed in another world
  // frame (left-multiplied by a rigid transform): the ATE must vanish.
  Pose world = make_pose(0.3, -1.0, 0.5, Eigen::Vector3d(7, -2, 4));
  PoseList pred;
  for (auto p : gt) {
    p.block<3, 1>(0, 3) *= 0.3;
    pred.push_back(world * p);
  }
  EXPECT_NEAR(snippet_ate(gt, pred), 0.0, 1e-12);
  EXPECT_NEAR(snippet_ate(gt, gt), 0.0, 1e-12);
}

TEST(EvalPose, KnownOffsetGivesKnownAte) {
  // gt positions (i, 0, 0); pred adds 1 m sideways after the first frame.
  std::vector<Eigen::Vector3d> g, p;
  for (int i = 0; i < 5; ++i) {
    g.emplace_back(i, 0, 0);
    p.emplace_back(i, i > 0 ? 1.0 : 0.0, 0);
  }
  // scale = 30 / 34; errors ((s-1) i, s, 0): sum = 30 (s-1)^2 + 4 s^2 = 1020 / 289.
  double expect = std::sqrt(1020.0) / 17.0 / 5.0;
  EXPECT_NEAR(snippet_ate_positions(g, p), expect, 1e-12);
  EXPECT_NEAR(snippet_ate(translate_only(g), translate_only(p)), expect, 1e-12);
  // The root of the sum divided by n (not a mean inside the root).
  EXPECT_GT(std::abs(expect - std::sqrt(1020.0 / 289.0 / 5.0)), 0.1);
  // First positions are aligned: a constant shift of the whole prediction changes nothing.
  for (auto& v : p) v += Eigen::Vector3d(5, 5, 5);
  EXPECT_NEAR(snippet_ate_positions(g, p), expect, 1e-12);
}

TEST(EvalPose, StandingStillPrediction) {
  std::vector<Eigen::Vector3d> g, p(5, Eigen::Vector3d::Zero());
  for (int i = 0; i < 5; ++i) g.emplace_back(0, 0, 2.0 * i);
  // No predicted motion: scale 0, error is the gt path itself: sqrt(4 * 30) / 5.
  EXPECT_NEAR(snippet_ate_positions(g, p), std::sqrt(120.0) / 5, 1e-12);
}

TEST(EvalPose, SequenceMeanAndPopulationStd) {
  PoseList gt = drive(7);
  std::vector<PoseList> snips;
  for (int s = 0; s < 3; ++s) snips.push_back(relative_to_first(PoseList(gt.begin() + s, gt.begin() + s + 5)));
  // Spoil snippet 1 with a known offset: the last frame 1 m off along its camera's x axis
  // (positions are expressed in the first camera's frame, so shift in that frame).
  PoseList bad = snips[1];
  bad[4](0, 3) += 1.0;
  std::vector<Eigen::Vector3d> g, p;
  for (int i = 0; i < 5; ++i) {
    g.push_back(snips[1][i].block<3, 1>(0, 3));
    p.push_back(bad[i].block<3, 1>(0, 3));
  }
  double a = snippet_ate_positions(g, p);
  ASSERT_GT(a, 1e-3);
  snips[1] = bad;
  AteResult r = evaluate_pose_sequence(gt, snips);
  ASSERT_EQ(r.ate.size(), 3u);
  EXPECT_NEAR(r.ate[0], 0.0, 1e-12);
  EXPECT_NEAR(r.ate[1], a, 1e-12);
  EXPECT_NEAR(r.mean, a / 3, 1e-12);
  EXPECT_NEAR(r.std, std::sqrt((std::pow(a - a / 3, 2) + 2 * std::pow(a / 3, 2)) / 3), 1e-12);
  EXPECT_EQ(r.start, (std::vector<int>{0, 1, 2}));
  // Explicit start indices; out-of-range snippets are refused with the frame numbers.
  r = evaluate_pose_sequence(gt, {snips[2]}, {2});
  EXPECT_NEAR(r.ate[0], 0.0, 1e-12);
  try {
    evaluate_pose_sequence(gt, {snips[0]}, {3});
    FAIL();
  } catch (const vkdba::Error& e) {
    EXPECT_NE(std::string(e.what()).find("3..7"), std::string::npos) << e.what();
  }
  nlohmann::json j = to_json(r);
  EXPECT_EQ(j["num_snippets"], 1);
  EXPECT_NE(format_ate(r).find("ATE"), std::string::npos);
}

TEST(EvalPose, ComposeAndSnippetsRebuildTheTrajectory) {
  PoseList gt = relative_to_first(drive(9, 3));
  PoseList rel = relative_motions(gt);
  ASSERT_EQ(rel.size(), 8u);
  PoseList back = compose_trajectory(rel);
  ASSERT_EQ(back.size(), gt.size());
  for (size_t i = 0; i < gt.size(); ++i) EXPECT_LT((back[i] - gt[i]).norm(), 1e-10) << i;
  // Snippets of 5 starting at every frame (5 of them over 9 frames) chain back to 9 poses.
  std::vector<PoseList> snips;
  for (int s = 0; s + 5 <= 9; ++s) snips.push_back(relative_to_first(PoseList(gt.begin() + s, gt.begin() + s + 5)));
  PoseList t = trajectory_from_snippets(snips);
  ASSERT_EQ(t.size(), 9u);
  for (size_t i = 0; i < gt.size(); ++i) EXPECT_LT((t[i] - gt[i]).norm(), 1e-10) << i;
  // Alignment scale of a half-size trajectory is 2.
  PoseList half = gt;
  for (auto& p : half) p.block<3, 1>(0, 3) *= 0.5;
  EXPECT_NEAR(alignment_scale(gt, half), 2.0, 1e-12);
}

TEST(EvalPose, KittiAndTumRoundTrip) {
  fs::path dir = fs::temp_directory_path() / ("vkdba_eval_pose_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  PoseList poses = drive(6, 1.5);
  std::string kp = (dir / "traj_kitti.txt").string(), tp = (dir / "traj_tum.txt").string();
  write_kitti_trajectory(kp, poses);
  PoseList k = read_kitti_trajectory(kp);
  ASSERT_EQ(k.size(), poses.size());
  for (size_t i = 0; i < poses.size(); ++i) EXPECT_LT((k[i] - poses[i]).cwiseAbs().maxCoeff(), 1e-8);
  std::ifstream f(kp);
  std::string line;
  std::getline(f, line);
  std::istringstream is(line);
  int count = 0;
  for (double v; is >> v;) ++count;
  EXPECT_EQ(count, 12);  // 3x4, row-major, no bottom row
  std::vector<double> ts = {0.0, 0.1036, 0.2072, 0.3108, 0.4144, 0.518};
  write_tum_trajectory(tp, poses, ts);
  std::vector<double> ts2;
  PoseList t = read_tum_trajectory(tp, &ts2);
  ASSERT_EQ(t.size(), poses.size());
  for (size_t i = 0; i < poses.size(); ++i) {
    EXPECT_LT((t[i] - poses[i]).cwiseAbs().maxCoeff(), 1e-8) << i;
    EXPECT_NEAR(ts2[i], ts[i], 1e-9);
  }
  EXPECT_THROW(write_tum_trajectory(tp, poses, {1.0}), vkdba::Error);
  {
    std::ofstream bad(kp);
    bad << "1 0 0 0 0 1 0 0 0 0 1\n";
  }
  EXPECT_THROW(read_kitti_trajectory(kp), vkdba::Error);
  fs::remove_all(dir);
}
