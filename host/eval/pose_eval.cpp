#include "host/eval/pose_eval.h"

#include <Eigen/Geometry>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

#include "host/common/error.h"

namespace vkdba::eval {

double snippet_ate_positions(const std::vector<Eigen::Vector3d>& gt,
                             const std::vector<Eigen::Vector3d>& pred_in) {
  VKDBA_CHECK(!gt.empty() && gt.size() == pred_in.size(), "snippet ATE: ", gt.size(),
              " ground-truth positions but ", pred_in.size(), " predicted");
  const Eigen::Vector3d offset = gt[0] - pred_in[0];
  double num = 0, den = 0;
  std::vector<Eigen::Vector3d> pred(pred_in.size());
  for (size_t i = 0; i < pred.size(); ++i) {
    pred[i] = pred_in[i] + offset;
    num += gt[i].dot(pred[i]);
    den += pred[i].squaredNorm();
  }
  // A prediction with no motion at all has no defined scale; it then scores as unscaled zero.
  double scale = den > 0 ? num / den : 0.0;
  double sum = 0;
  for (size_t i = 0; i < pred.size(); ++i) sum += (scale * pred[i] - gt[i]).squaredNorm();
  return std::sqrt(sum) / static_cast<double>(gt.size());
}

PoseList relative_to_first(const PoseList& poses) {
  PoseList out;
  if (poses.empty()) return out;
  Pose inv0 = poses[0].inverse();
  for (const auto& p : poses) out.push_back(inv0 * p);
  // Exactly the identity (not inv(T0) T0 with rounding): a prediction without motion then has
  // exactly zero positions, rather than a 1e-16 direction the ATE scale would blow up.
  out[0] = Pose::Identity();
  return out;
}

static std::vector<Eigen::Vector3d> positions(const PoseList& poses) {
  std::vector<Eigen::Vector3d> t;
  for (const auto& p : poses) t.push_back(p.block<3, 1>(0, 3));
  return t;
}

double snippet_ate(const PoseList& gt, const PoseList& pred) {
  VKDBA_CHECK(!gt.empty() && gt.size() == pred.size(), "snippet ATE: ", gt.size(),
              " ground-truth poses but ", pred.size(), " predicted");
  return snippet_ate_positions(positions(relative_to_first(gt)), positions(relative_to_first(pred)));
}

AteResult evaluate_pose_sequence(const PoseList& gt_poses, const std::vector<PoseList>& preds,
                                 const std::vector<int>& start, int len) {
  VKDBA_CHECK(len >= 2, "pose eval: snippet length ", len, " < 2");
  VKDBA_CHECK(!preds.empty(), "pose eval: no predicted snippets");
  VKDBA_CHECK(start.empty() || start.size() == preds.size(), "pose eval: ", preds.size(),
              " snippets but ", start.size(), " start indices");
  AteResult r;
  r.snippet_length = len;
  for (size_t k = 0; k < preds.size(); ++k) {
    int s = start.empty() ? static_cast<int>(k) : start[k];
    VKDBA_CHECK(s >= 0 && s + len <= static_cast<int>(gt_poses.size()), "pose eval: snippet ", k,
                " covers frames ", s, "..", s + len - 1, " but the sequence has ", gt_poses.size(),
                " ground-truth poses");
    VKDBA_CHECK(static_cast<int>(preds[k].size()) == len, "pose eval: snippet ", k, " has ",
                preds[k].size(), " poses, expected ", len);
    PoseList gt(gt_poses.begin() + s, gt_poses.begin() + s + len);
    r.ate.push_back(snippet_ate(gt, preds[k]));
    r.start.push_back(s);
  }
  double n = static_cast<double>(r.ate.size()), sum = 0, var = 0;
  for (double a : r.ate) sum += a;
  r.mean = sum / n;
  for (double a : r.ate) var += (a - r.mean) * (a - r.mean);
  r.std = std::sqrt(var / n);
  return r;
}

nlohmann::json to_json(const AteResult& r, bool per_snippet) {
  nlohmann::json j = {{"ate_mean", r.mean},
                      {"ate_std", r.std},
                      {"num_snippets", r.ate.size()},
                      {"snippet_length", r.snippet_length}};
  if (per_snippet) {
    j["ate"] = r.ate;
    j["start"] = r.start;
  }
  return j;
}

std::string format_ate(const AteResult& r) {
  char buf[160];
  std::snprintf(buf, sizeof buf, "ATE %.4f +- %.4f (%zu snippets of %d frames)", r.mean, r.std,
                r.ate.size(), r.snippet_length);
  return buf;
}

PoseList compose_trajectory(const PoseList& relative, const Pose& first) {
  PoseList t{first};
  for (const auto& r : relative) t.push_back(t.back() * r);
  return t;
}

PoseList relative_motions(const PoseList& traj) {
  PoseList r;
  for (size_t i = 0; i + 1 < traj.size(); ++i) r.push_back(traj[i].inverse() * traj[i + 1]);
  return r;
}

PoseList trajectory_from_snippets(const std::vector<PoseList>& snippets) {
  VKDBA_CHECK(!snippets.empty(), "trajectory from snippets: no snippets");
  PoseList rel;
  for (size_t k = 0; k < snippets.size(); ++k) {
    VKDBA_CHECK(snippets[k].size() >= 2, "trajectory from snippets: snippet ", k, " has ",
                snippets[k].size(), " poses");
    rel.push_back(snippets[k][0].inverse() * snippets[k][1]);
  }
  const PoseList& last = snippets.back();
  for (size_t i = 1; i + 1 < last.size(); ++i) rel.push_back(last[i].inverse() * last[i + 1]);
  return compose_trajectory(rel);
}

double alignment_scale(const PoseList& gt, const PoseList& pred) {
  VKDBA_CHECK(gt.size() == pred.size() && !gt.empty(), "alignment scale: ", gt.size(),
              " ground-truth poses but ", pred.size(), " predicted");
  auto g = positions(relative_to_first(gt)), p = positions(relative_to_first(pred));
  double num = 0, den = 0;
  for (size_t i = 0; i < g.size(); ++i) num += g[i].dot(p[i]), den += p[i].squaredNorm();
  return den > 0 ? num / den : 1.0;
}

void write_kitti_trajectory(const std::string& path, const PoseList& poses) {
  std::ofstream f(path);
  VKDBA_CHECK(f, "cannot write trajectory file ", path);
  char buf[32];
  for (const auto& p : poses) {
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 4; ++c) {
        std::snprintf(buf, sizeof buf, "%.9e", p(r, c));
        f << buf << (r == 2 && c == 3 ? '\n' : ' ');
      }
  }
  VKDBA_CHECK(f.good(), "error writing trajectory file ", path);
}

PoseList read_kitti_trajectory(const std::string& path) {
  std::ifstream f(path);
  VKDBA_CHECK(f, "cannot open trajectory file ", path);
  PoseList out;
  std::string line;
  int ln = 0;
  while (std::getline(f, line)) {
    ++ln;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    std::istringstream is(line);
    Pose p = Pose::Identity();
    for (int k = 0; k < 12; ++k)
      VKDBA_CHECK(is >> p(k / 4, k % 4), path, ":", ln, ": expected 12 numbers (3x4 row-major)");
    double extra;
    VKDBA_CHECK(!(is >> extra), path, ":", ln, ": more than 12 numbers");
    out.push_back(p);
  }
  return out;
}

void write_tum_trajectory(const std::string& path, const PoseList& poses,
                          const std::vector<double>& ts) {
  VKDBA_CHECK(ts.empty() || ts.size() == poses.size(), "TUM trajectory ", path, ": ", poses.size(),
              " poses but ", ts.size(), " timestamps");
  std::ofstream f(path);
  VKDBA_CHECK(f, "cannot write trajectory file ", path);
  char buf[256];
  for (size_t i = 0; i < poses.size(); ++i) {
    Eigen::Matrix3d R = poses[i].block<3, 3>(0, 0);
    Eigen::Quaterniond q(R);
    q.normalize();
    if (q.w() < 0) q.coeffs() = -q.coeffs();  // one sign, so files diff cleanly
    Eigen::Vector3d t = poses[i].block<3, 1>(0, 3);
    std::snprintf(buf, sizeof buf, "%.9f %.9e %.9e %.9e %.12f %.12f %.12f %.12f\n",
                  ts.empty() ? static_cast<double>(i) : ts[i], t.x(), t.y(), t.z(), q.x(), q.y(),
                  q.z(), q.w());
    f << buf;
  }
  VKDBA_CHECK(f.good(), "error writing trajectory file ", path);
}

PoseList read_tum_trajectory(const std::string& path, std::vector<double>* ts) {
  std::ifstream f(path);
  VKDBA_CHECK(f, "cannot open trajectory file ", path);
  PoseList out;
  if (ts) ts->clear();
  std::string line;
  int ln = 0;
  while (std::getline(f, line)) {
    ++ln;
    size_t b = line.find_first_not_of(" \t\r");
    if (b == std::string::npos || line[b] == '#') continue;
    std::istringstream is(line);
    double v[8];
    for (double& x : v) VKDBA_CHECK(is >> x, path, ":", ln, ": expected 8 numbers (t tx ty tz qx qy qz qw)");
    Eigen::Quaterniond q(v[7], v[4], v[5], v[6]);
    VKDBA_CHECK(q.norm() > 1e-9, path, ":", ln, ": zero quaternion");
    Pose p = Pose::Identity();
    p.block<3, 3>(0, 0) = q.normalized().toRotationMatrix();
    p.block<3, 1>(0, 3) = Eigen::Vector3d(v[1], v[2], v[3]);
    out.push_back(p);
    if (ts) ts->push_back(v[0]);
  }
  return out;
}

}  // namespace vkdba::eval
