// The road's centre line: straights and arcs joined tangentially, and the queries the scene
// builder and the renderer make of it (pose at arc length, nearest point).
#include <algorithm>
#include <cmath>

#include "host/common/error.h"
#include "host/data/gen/scene.h"

namespace vkdba::data::gen {

namespace {
constexpr double kPi = 3.14159265358979323846;
}  // namespace

void RoadPath::start(const Eigen::Vector2d& p, double heading, double s0) {
  pieces_.clear();
  PathPiece q;
  q.p0 = p;
  q.h0 = heading;
  q.s0 = s0;
  pieces_.push_back(q);  // placeholder of length 0, replaced by the first add
  s_begin_ = s_end_ = s0;
}

void RoadPath::add(double len, double k) {
  VKDBA_CHECK(!pieces_.empty(), "RoadPath::add before start");
  PathPiece q;
  if (pieces_.size() == 1 && pieces_[0].len == 0) {
    q = pieces_[0];
    pieces_.clear();
  } else {
    const PathPose e = at(s_end_);
    q.p0 = e.p;
    q.h0 = e.heading;
    q.s0 = s_end_;
  }
  q.len = len;
  q.k = k;
  q.t0 = Eigen::Vector2d(std::cos(q.h0), std::sin(q.h0));
  q.l0 = Eigen::Vector2d(-q.t0.y(), q.t0.x());
  if (k != 0) {
    q.radius = 1.0 / std::abs(k);
    q.centre = q.p0 + q.l0 * (1.0 / k);
    q.a0 = std::atan2(q.p0.y() - q.centre.y(), q.p0.x() - q.centre.x());
  }
  pieces_.push_back(q);
  s_end_ = q.s0 + len;
  PathPiece& b = pieces_.back();
  const PathPose e = at(s_end_);
  b.pe = e.p;
  b.le = e.left();
  b.bounds = Eigen::Vector4d(1e300, 1e300, -1e300, -1e300);
  const int n = std::max(2, static_cast<int>(len / 2.0) + 1);
  for (int i = 0; i <= n; ++i) {
    Eigen::Vector2d p = at(q.s0 + len * i / n).p;
    b.bounds[0] = std::min(b.bounds[0], p.x());
    b.bounds[1] = std::min(b.bounds[1], p.y());
    b.bounds[2] = std::max(b.bounds[2], p.x());
    b.bounds[3] = std::max(b.bounds[3], p.y());
  }
  // A chord of an arc of at most 2 m bulges by < 2^2 / (8 r): widen the sampled bounds by that.
  const double bulge = k != 0 ? 0.5 * std::abs(k) + 1e-9 : 0.0;
  b.bounds += Eigen::Vector4d(-bulge, -bulge, bulge, bulge);
}

int RoadPath::piece_at(double s) const {
  int lo = 0, hi = static_cast<int>(pieces_.size()) - 1;
  while (lo < hi) {
    int mid = (lo + hi + 1) / 2;
    if (pieces_[static_cast<size_t>(mid)].s0 <= s) lo = mid;
    else hi = mid - 1;
  }
  return lo;
}

static PathPose piece_pose(const PathPiece& q, double u) {
  if (q.k == 0) return {q.p0 + u * Eigen::Vector2d(std::cos(q.h0), std::sin(q.h0)), q.h0};
  const double h = q.h0 + q.k * u;
  return {q.p0 + Eigen::Vector2d(std::sin(h) - std::sin(q.h0), -(std::cos(h) - std::cos(q.h0))) / q.k, h};
}

PathPose RoadPath::at(double s) const {
  if (s <= s_begin_) {
    const PathPiece& q = pieces_.front();
    return {q.p0 + (s - s_begin_) * Eigen::Vector2d(std::cos(q.h0), std::sin(q.h0)), q.h0};
  }
  if (s >= s_end_) {
    const PathPiece& q = pieces_.back();
    PathPose e = piece_pose(q, q.len);
    e.p += (s - s_end_) * e.tangent();
    return e;
  }
  const PathPiece& q = pieces_[static_cast<size_t>(piece_at(s))];
  return piece_pose(q, s - q.s0);
}

Eigen::Vector2d RoadPath::point(double s, double d) const {
  PathPose p = at(s);
  return p.p + d * p.left();
}

double RoadPath::curvature(double s) const {
  if (s < s_begin_ || s > s_end_) return 0;
  return pieces_[static_cast<size_t>(piece_at(s))].k;
}

double RoadPath::locate(const Eigen::Vector2d& qpt, double& s_out, double& d_out, const std::vector<int>* which) const {
  double best = 1e300;
  auto consider = [&](int i) {
    const PathPiece& q = pieces_[static_cast<size_t>(i)];
    // Skip pieces whose bounds are already farther than the best.
    const double bx = std::max({q.bounds[0] - qpt.x(), 0.0, qpt.x() - q.bounds[2]});
    const double by = std::max({q.bounds[1] - qpt.y(), 0.0, qpt.y() - q.bounds[3]});
    if (bx * bx + by * by >= best * best) return;
    double along, lat;
    if (q.k == 0) {
      const Eigen::Vector2d w = qpt - q.p0;
      along = w.dot(q.t0);
      lat = w.dot(q.l0);
    } else {
      const double sg = q.k > 0 ? 1.0 : -1.0;
      const Eigen::Vector2d w = qpt - q.centre;
      const double m = 0.5 * q.len / q.radius;
      double a = sg * (std::atan2(w.y(), w.x()) - q.a0) - m;
      while (a > kPi) a -= 2 * kPi;
      while (a < -kPi) a += 2 * kPi;
      along = (m + a) * q.radius;
      lat = sg * (q.radius - w.norm());
    }
    double dist, s, d;
    if (along >= 0 && along <= q.len) {
      dist = std::abs(lat);
      s = q.s0 + along;
      d = lat;
    } else {
      const bool at_start = along < 0;
      const Eigen::Vector2d w = qpt - (at_start ? q.p0 : q.pe);
      dist = w.norm();
      s = q.s0 + (at_start ? 0.0 : q.len);
      d = w.dot(at_start ? q.l0 : q.le) >= 0 ? dist : -dist;
    }
    if (dist < best) {
      best = dist;
      s_out = s;
      d_out = d;
    }
  };
  if (which) {
    for (int i : *which) consider(i);
  } else {
    for (int i = 0; i < static_cast<int>(pieces_.size()); ++i) consider(i);
  }
  return best;
}

std::vector<int> RoadPath::pieces_near(const Eigen::Vector2d& q, double r) const {
  std::vector<int> out;
  for (size_t i = 0; i < pieces_.size(); ++i) {
    const auto& b = pieces_[i].bounds;
    if (q.x() >= b[0] - r && q.x() <= b[2] + r && q.y() >= b[1] - r && q.y() <= b[3] + r)
      out.push_back(static_cast<int>(i));
  }
  return out;
}


}  // namespace vkdba::data::gen
