#include "host/data/gen/intersect.h"

#include <algorithm>
#include <cmath>

namespace vkdba::data::gen {

using V3 = Eigen::Vector3d;

V3 to_local(const Object& o, const V3& v) {
  return {o.cos_yaw * v.x() + o.sin_yaw * v.y(), -o.sin_yaw * v.x() + o.cos_yaw * v.y(), v.z()};
}
V3 from_local(const Object& o, const V3& v) {
  return {o.cos_yaw * v.x() - o.sin_yaw * v.y(), o.sin_yaw * v.x() + o.cos_yaw * v.y(), v.z()};
}

// Box faces: 0 +x, 1 -x, 2 +y, 3 -y, 4 +z, 5 -z (local axes); cylinder: 0 side, 4 top.
// local: the hit point relative to the centre, in the object's axes.
bool intersect(const Object& o, const V3& O, const V3& D, double tmin, double tmax, double& t, int& face, V3& local) {
  const V3 q0 = O - o.c;
  switch (o.shape) {
    case Shape::Box: {
      const V3 q = to_local(o, q0), d = to_local(o, D);
      double t0 = tmin, t1 = tmax;
      int f = -1;
      for (int a = 0; a < 3; ++a) {
        if (std::abs(d[a]) < 1e-15) {
          if (std::abs(q[a]) > o.h[a]) return false;
          continue;
        }
        const double inv = 1.0 / d[a];
        double ta = (-o.h[a] - q[a]) * inv, tb = (o.h[a] - q[a]) * inv;
        int fa = 2 * a + 1, fb = 2 * a;
        if (ta > tb) {
          std::swap(ta, tb);
          std::swap(fa, fb);
        }
        if (ta > t0) {
          t0 = ta;
          f = fa;
        }
        if (tb < t1) t1 = tb;
        if (t0 > t1) return false;
      }
      if (f < 0) return false;  // starts inside
      t = t0;
      face = f;
      local = q + t0 * d;
      return true;
    }
    case Shape::Cylinder: {
      const double r = o.h.x(), hz = o.h.z();
      double best = tmax;
      int bf = -1;
      const double a = D.x() * D.x() + D.y() * D.y();
      if (a > 1e-18) {
        const double b = q0.x() * D.x() + q0.y() * D.y();
        const double c = q0.x() * q0.x() + q0.y() * q0.y() - r * r;
        const double disc = b * b - a * c;
        if (disc >= 0) {
          const double t1 = (-b - std::sqrt(disc)) / a;
          if (t1 > tmin && t1 < best && std::abs(q0.z() + t1 * D.z()) <= hz) {
            best = t1;
            bf = 0;
          }
        }
      }
      if (D.z() < 0 && q0.z() > hz) {
        const double tc = (hz - q0.z()) / D.z();
        if (tc > tmin && tc < best) {
          const double x = q0.x() + tc * D.x(), y = q0.y() + tc * D.y();
          if (x * x + y * y <= r * r) {
            best = tc;
            bf = 4;
          }
        }
      }
      if (bf < 0) return false;
      t = best;
      face = bf;
      local = q0 + best * D;
      return true;
    }
    case Shape::Ellipsoid: {
      const V3 q = q0.cwiseQuotient(o.h), d = D.cwiseQuotient(o.h);
      const double a = d.squaredNorm(), b = q.dot(d), c = q.squaredNorm() - 1;
      const double disc = b * b - a * c;
      if (disc < 0 || c < 0) return false;
      const double t1 = (-b - std::sqrt(disc)) / a;
      if (t1 <= tmin || t1 >= tmax) return false;
      t = t1;
      face = 0;
      local = q0 + t1 * D;
      return true;
    }
  }
  return false;
}

V3 normal_of(const Object& o, int face, const V3& local) {
  switch (o.shape) {
    case Shape::Box: {
      V3 n = V3::Zero();
      n[face / 2] = face % 2 ? -1 : 1;
      return from_local(o, n);
    }
    case Shape::Cylinder:
      if (face == 4) return V3::UnitZ();
      return V3(local.x(), local.y(), 0).normalized();
    case Shape::Ellipsoid:
      return local.cwiseQuotient(o.h.cwiseProduct(o.h)).normalized();
  }
  return V3::UnitZ();
}

// Corners of an object's hull: a box's own corners, else its axis-aligned bounds. Corner k has
// bit 0 = x, bit 1 = y, bit 2 = z, so edges join corners that differ in one bit.
void corners(const Object& o, V3 out[8]) {
  for (int k = 0; k < 8; ++k) {
    if (o.shape == Shape::Box) {
      const V3 l((k & 1) ? o.h.x() : -o.h.x(), (k & 2) ? o.h.y() : -o.h.y(), (k & 4) ? o.h.z() : -o.h.z());
      out[k] = o.c + from_local(o, l);
    } else {
      out[k] = V3((k & 1) ? o.hi.x() : o.lo.x(), (k & 2) ? o.hi.y() : o.lo.y(), (k & 4) ? o.hi.z() : o.lo.z());
    }
  }
}

}  // namespace vkdba::data::gen
