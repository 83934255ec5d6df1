// The varied world's ground (a height field and its ray marcher) and the scene's cross-street
// and square lookups.
#include <cmath>

#include "host/data/gen/scene.h"

namespace vkdba::data::gen {

namespace {

constexpr double kPi = 3.14159265358979323846;

// sin(x) by a Taylor polynomial after reduction to [-pi/2, pi/2] (error < 3e-12): the ray
// marcher evaluates the ground thousands of times per image, and this is both faster than
// libm's and the same on every library.
inline double wave(double x) {
  constexpr double two_pi = 2 * kPi;
  double r = x - two_pi * std::floor(x * (1 / two_pi) + 0.5);  // [-pi, pi]
  if (r > kPi / 2) r = kPi - r;
  else if (r < -kPi / 2) r = -kPi - r;
  const double r2 = r * r;
  return r * (1 + r2 * (-1 / 6.0 + r2 * (1 / 120.0 + r2 * (-1 / 5040.0 + r2 * (1 / 362880.0 + r2 * (-1 / 39916800.0 +
             r2 * (1 / 6227020800.0 + r2 * (-1 / 1307674368000.0))))))));
}

}  // namespace

double Terrain::height(const Eigen::Vector2d& p) const {
  if (level()) return 0;
  double h = 0;
  for (int i = 0; i < 3; ++i) h += amp[i] * wave(freq[i] * dir[i].dot(p) + phase[i]);
  return h;
}

Eigen::Vector2d Terrain::gradient(const Eigen::Vector2d& p) const {
  Eigen::Vector2d g = Eigen::Vector2d::Zero();
  if (level()) return g;
  for (int i = 0; i < 3; ++i) g += amp[i] * freq[i] * wave(freq[i] * dir[i].dot(p) + phase[i] + kPi / 2) * dir[i];
  return g;
}

Eigen::Vector3d Terrain::normal(const Eigen::Vector2d& p) const {
  if (level()) return Eigen::Vector3d::UnitZ();
  const Eigen::Vector2d g = gradient(p);
  return Eigen::Vector3d(-g.x(), -g.y(), 1.0).normalized();
}

bool Terrain::intersect(const Eigen::Vector3d& O, const Eigen::Vector3d& D, double tmax, double& t_out) const {
  if (level()) {
    if (!(D.z() < 0)) return false;
    const double t = -O.z() / D.z();
    if (!(t > 0 && t < tmax)) return false;
    t_out = t;
    return true;
  }
  // The height above the ground f(t) changes by at most L per unit of t, so a step of f / L
  // cannot cross the ground (sphere tracing), and approaches it only geometrically. Twice that
  // step, and at least 0.5% of the distance, can cross, but the ground's waves are 60 m and
  // longer, so a crossing shows as a change of sign; regula falsi (Illinois) then pins it
  // between the last two points.
  // Along the ray the ground is sum_i amp_i sin(w_i t + b_i), whose slope is at most
  // sum_i amp_i |w_i|.
  double w[3], b0[3], L = std::abs(D.z());
  for (int i = 0; i < 3; ++i) {
    w[i] = freq[i] * dir[i].dot(D.head<2>());
    b0[i] = freq[i] * dir[i].dot(O.head<2>()) + phase[i];
    L += amp[i] * std::abs(w[i]);
  }
  auto f = [&](double t) {
    return O.z() + t * D.z() - (amp[0] * wave(w[0] * t + b0[0]) + amp[1] * wave(w[1] * t + b0[1]) + amp[2] * wave(w[2] * t + b0[2]));
  };
  double a = 0, fa = f(0);
  if (fa <= 0) return false;
  double b = 0, fb = fa;
  for (int it = 0;; ++it) {
    if (it == 3000 || (D.z() >= 0 && O.z() + a * D.z() > max_abs)) return false;  // above every hill, rising
    b = std::min(a + std::max(2 * fa / L, 0.005 * a + 0.01), tmax);
    fb = f(b);
    if (fb <= 0) break;
    if (b >= tmax) return false;
    a = b;
    fa = fb;
  }
  int kept = 0;  // Illinois: halve the value of an end kept twice in a row
  for (int it = 0; it < 40 && b - a > 1e-7 * b; ++it) {
    const double c = (a * fb - b * fa) / (fb - fa), fc = f(c);
    if (fc > 0) {
      a = c;
      fa = fc;
      if (kept == -1) fb *= 0.5;
      kept = -1;
    } else {
      b = c;
      fb = fc;
      if (kept == 1) fa *= 0.5;
      kept = 1;
    }
    if (fc == 0) break;
  }
  const double t = fb == 0 ? b : (a * fb - b * fa) / (fb - fa);
  if (!(t > 0 && t < tmax)) return false;
  t_out = t;
  return true;
}

const CrossStreet* Scene::cross_street_at(const Eigen::Vector2d& p, bool with_sidewalk) const {
  for (const CrossStreet& c : cross_streets) {
    const Eigen::Vector2d q = p - c.p;
    const double a = q.dot(c.dir), b = std::abs(q.dot(c.along));
    if (a > 0 && a < c.length && b < c.half_width + (with_sidewalk ? c.sidewalk : 0.0)) return &c;
  }
  return nullptr;
}

const Square* Scene::square_at(double s, double d) const {
  for (const Square& q : squares)
    if (s >= q.s0 && s <= q.s1 && d * q.side > sidewalk_outer()) return &q;
  return nullptr;
}


}  // namespace vkdba::data::gen
