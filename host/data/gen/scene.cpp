#include "host/data/gen/scene.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <opencv2/imgproc.hpp>

#include "host/common/error.h"
#include "host/data/gen/noise.h"
#include "host/data/image_io.h"
#include "host/data/rng.h"

namespace vkdba::data::gen {

namespace {

constexpr double kPi = 3.14159265358979323846;


Eigen::Vector3f rgb(double r, double g, double b) {
  // Colours are chosen in sRGB and shaded in linear light.
  auto lin = [](double c) { return static_cast<float>(std::pow(c, 2.2)); };
  return {lin(r), lin(g), lin(b)};
}

// Smooth 1D noise in [0, 1].
double noise1(double x, uint32_t seed) { return vnoise2(static_cast<float>(x), 0.5f, seed); }

}  // namespace

// ---------------------------------------------------------------- objects

void Object::finish() {
  cos_yaw = std::cos(yaw);
  sin_yaw = std::sin(yaw);
  Eigen::Vector3d e;
  if (shape == Shape::Box) {
    e = {std::abs(cos_yaw) * h.x() + std::abs(sin_yaw) * h.y(), std::abs(sin_yaw) * h.x() + std::abs(cos_yaw) * h.y(), h.z()};
  } else {
    e = h;  // cylinders and ellipsoids are axis-symmetric in xy (rx = ry)
  }
  lo = c - e;
  hi = c + e;
}

void car_objects(const Eigen::Vector2d& p, double heading, double length, double width, const Eigen::Vector3f& color,
                 uint32_t seed, int id, std::vector<Object>& out, double z0) {
  Object body;
  body.shape = Shape::Box;
  body.mat = Material::CarBody;
  body.c = {p.x(), p.y(), z0 + 0.6};
  body.z0 = static_cast<float>(z0);
  body.yaw = heading;
  body.h = {length / 2, width / 2, 0.45};
  body.color = color;
  body.seed = seed;
  body.id = id;
  body.finish();
  Object cabin = body;
  cabin.mat = Material::CarCabin;
  const Eigen::Vector2d back = -0.06 * length * Eigen::Vector2d(std::cos(heading), std::sin(heading));
  cabin.c = {p.x() + back.x(), p.y() + back.y(), z0 + 1.05 + 0.22};
  cabin.h = {0.29 * length, 0.45 * width, 0.22};
  cabin.id = id + 1;
  cabin.finish();
  out.push_back(body);
  out.push_back(cabin);
}

// ---------------------------------------------------------------- scene building

namespace {

struct Builder {
  const SceneParams& P;
  Scene& S;
  Rng rng;
  Rng wr;  // the varied world's draws: a stream of their own, so the classic world keeps its bytes
  int next_id = 1;

  Builder(const SceneParams& p, Scene& s, uint64_t seed) : P(p), S(s), rng(seed), wr(hash_key(seed, 0x3011dull)) {}

  double ground(const Eigen::Vector2d& p) const { return S.terrain.height(p); }

  double max_abs_curvature(double s0, double s1) const {
    double m = 0;
    for (double s = s0; s <= s1; s += 2.0) m = std::max(m, std::abs(S.path.curvature(s)));
    return std::max(m, std::abs(S.path.curvature(s1)));
  }

  // Every point of the footprint rectangle is at least `clear` from the path.
  bool footprint_clear(const Eigen::Vector2d& c, double heading, double hx, double hy, double clear) const {
    const Eigen::Vector2d t(std::cos(heading), std::sin(heading)), l(-t.y(), t.x());
    const auto near = S.path.pieces_near(c, std::hypot(hx, hy) + clear + 1);
    if (near.empty()) return true;
    const int nx = std::max(1, static_cast<int>(hx)), ny = std::max(1, static_cast<int>(hy));
    double s, d;
    for (int i = -nx; i <= nx; ++i)
      for (int j = -ny; j <= ny; ++j) {
        if (std::abs(i) != nx && std::abs(j) != ny) continue;  // the outline is enough
        const Eigen::Vector2d q = c + t * (hx * i / nx) + l * (hy * j / ny);
        if (S.path.locate(q, s, d, &near) < clear) return false;
      }
    return true;
  }

  void build_path(double length_needed) {
    const double h_init = rng.uniform(0, 2 * kPi);
    S.path.start(Eigen::Vector2d(0, 0) - 80.0 * Eigen::Vector2d(std::cos(h_init), std::sin(h_init)), h_init, -80.0);
    const double first = rng.uniform(P.straight_min, P.straight_max);
    // Varied: the drive may start just before a bend, not always down a long straight.
    S.path.add(80.0 + (P.varied ? wr.uniform(0, 40) : first), 0.0);
    double rel = 0;  // heading relative to the start
    while (S.path.end() < length_needed) {
      const bool sharp = rng.chance(P.turn_prob);
      const double radius = sharp ? rng.uniform(P.turn_radius_min, P.turn_radius_max)
                                  : rng.uniform(P.curve_radius_min, P.curve_radius_max);
      const double angle = sharp ? rng.uniform(60, 90) * kPi / 180 : rng.uniform(12, 40) * kPi / 180;
      double dir = rng.chance(0.5) ? 1 : -1;
      if (std::abs(rel + dir * angle) > kPi / 2 + 1e-9) dir = -dir;
      if (std::abs(rel + dir * angle) > kPi / 2 + 1e-9) continue;
      rel += dir * angle;
      S.path.add(radius * angle, dir / radius);
      S.path.add(rng.uniform(P.straight_min, P.straight_max), 0.0);
    }
  }

  Eigen::Vector3f pick(const std::vector<Eigen::Vector3f>& pal) { return pick(pal, rng); }
  static Eigen::Vector3f pick(const std::vector<Eigen::Vector3f>& pal, Rng& r) {
    Eigen::Vector3f c = pal[static_cast<size_t>(r.uniform_int(0, static_cast<int64_t>(pal.size()) - 1))];
    const float j = static_cast<float>(r.uniform(0.85, 1.1));
    return c * j;
  }

  // A building: a box of footprint w x depth (local x along w) and `height` above the ground at
  // its centre, reaching below the ground wherever the footprint is lower. Style draws from r.
  Object facade_box(Rng& r, const Eigen::Vector2d& c, double yaw, double w, double depth, double height) const {
    static const std::vector<Eigen::Vector3f> plaster = {
        rgb(0.86, 0.82, 0.70), rgb(0.90, 0.88, 0.80), rgb(0.75, 0.74, 0.72), rgb(0.85, 0.72, 0.66),
        rgb(0.68, 0.72, 0.76), rgb(0.93, 0.92, 0.90), rgb(0.80, 0.66, 0.42), rgb(0.62, 0.60, 0.56)};
    static const std::vector<Eigen::Vector3f> brick = {rgb(0.55, 0.28, 0.20), rgb(0.45, 0.22, 0.18),
                                                       rgb(0.66, 0.48, 0.32), rgb(0.50, 0.36, 0.30)};
    const double z0 = ground(c);
    double base = 0;
    if (!S.terrain.level()) {
      const Eigen::Vector2d t(std::cos(yaw), std::sin(yaw)), l(-t.y(), t.x());
      base = z0;
      for (int k = 0; k < 4; ++k) base = std::min(base, ground(c + t * ((k & 1) ? w / 2 : -w / 2) + l * ((k & 2) ? depth / 2 : -depth / 2)));
      base -= 0.3;
    }
    const double top = z0 + height;
    Object o;
    o.shape = Shape::Box;
    o.mat = Material::Facade;
    o.c = {c.x(), c.y(), (top + base) / 2};
    o.yaw = yaw;
    o.h = {w / 2, depth / 2, (top - base) / 2};
    o.z0 = static_cast<float>(z0);
    const bool is_brick = r.chance(P.brick_prob);
    o.style = is_brick ? 1 : 0;
    o.color = pick(is_brick ? brick : plaster, r);
    o.color2 = r.chance(0.6) ? rgb(0.92, 0.92, 0.90) : rgb(0.30, 0.24, 0.20);  // window frames
    o.seed = static_cast<uint32_t>(r.next());
    o.param[0] = static_cast<float>(r.uniform(2.9, 3.4));   // floor height
    o.param[1] = static_cast<float>(r.uniform(2.4, 3.6));   // window spacing
    o.param[2] = static_cast<float>(r.uniform(0.9, 1.5));   // window width
    o.param[3] = static_cast<float>(r.uniform(1.2, 1.7));   // window height
    if (!S.photos.empty() && r.chance(P.photo_texture_prob))
      o.photo = static_cast<int>(r.uniform_int(0, static_cast<int64_t>(S.photos.size()) - 1));
    return o;
  }

  // The cross street on this side whose corridor (carriageway and sidewalks) meets [s0, s1].
  const CrossStreet* junction_in(int side, double s0, double s1) const {
    for (const CrossStreet& c : S.cross_streets)
      if (c.side == side && s1 > c.s - c.half_width - c.sidewalk && s0 < c.s + c.half_width + c.sidewalk) return &c;
    return nullptr;
  }

  void add(Object o) {
    o.id = next_id++;
    o.finish();
    S.statics.push_back(o);
  }

  void buildings(int side) {
    const double outer = S.sidewalk_outer();
    double s = S.path.begin() + 5;
    double street_setback = rng.uniform(P.setback_min, P.setback_max);
    while (s < S.path.end() - 5) {
      const double w = rng.uniform(P.building_width_min, P.building_width_max);
      if (rng.chance(0.15)) street_setback = rng.uniform(P.setback_min, P.setback_max);
      double setback = std::clamp(street_setback + rng.uniform(-0.6, 0.6), P.setback_min, P.setback_max);
      const double depth = rng.uniform(P.building_depth_min, P.building_depth_max);
      const double height = rng.uniform(P.building_height_min, P.building_height_max);
      if (P.varied) {
        // A cross street leaves a gap: the next building starts past its far sidewalk.
        if (const CrossStreet* j = junction_in(side, s, s + w)) {
          s = j->s + j->half_width + j->sidewalk + wr.uniform(0.2, 1.5);
          continue;
        }
        if (const Square* q = S.square_at(s + w / 2, side * (outer + 1))) setback = q->setback + wr.uniform(-1.5, 1.5);
      }
      const double sm = s + w / 2;
      const PathPose pp = S.path.at(sm);
      const Eigen::Vector2d c = pp.p + side * (outer + setback + depth / 2) * pp.left();
      if (footprint_clear(c, pp.heading, w / 2, depth / 2, outer - 0.05)) {
        add(facade_box(rng, c, pp.heading, w, depth, height));
        // Bushes in the front yard.
        if (setback > 1.6 && rng.chance(P.bush_prob)) {
          const int n = static_cast<int>(rng.uniform_int(1, 3));
          for (int i = 0; i < n; ++i) {
            const double bs = s + rng.uniform(0.1, 0.9) * w;
            const double rz = rng.uniform(0.4, 0.8), rxy = std::min(rng.uniform(0.6, 1.2), setback / 2 - 0.1);
            const Eigen::Vector2d bp = S.path.point(bs, side * (outer + setback / 2));
            Object b;
            b.shape = Shape::Ellipsoid;
            b.mat = Material::Foliage;
            b.c = {bp.x(), bp.y(), ground(bp) + rz * 0.7};
            b.h = {rxy, rxy, rz};
            b.color = rgb(0.22, 0.38, 0.14) * static_cast<float>(rng.uniform(0.8, 1.2));
            b.color2 = rgb(0.10, 0.20, 0.07);
            b.seed = static_cast<uint32_t>(rng.next());
            if (footprint_clear(bp, 0, rxy, rxy, outer - 0.05)) add(b);
          }
        }
      }
      s += w + (rng.chance(P.building_gap_prob) ? rng.uniform(3, 14) : rng.uniform(0, 0.4));
    }
  }

  void trees_and_poles(int side) {
    const double hw = S.road_half_width(), outer = S.sidewalk_outer();
    // Trees on the outer part of the sidewalk.
    for (double s = S.path.begin() + rng.uniform(0, P.tree_spacing); s < S.path.end();
         s += P.tree_spacing * rng.uniform(0.75, 1.25)) {
      if (!rng.chance(P.tree_prob)) continue;
      const double d = side * (outer - 0.9);
      const Eigen::Vector2d p = S.path.point(s, d);
      double ss, dd;
      if (S.path.locate(p, ss, dd) < hw + 0.8) continue;
      const double rt = rng.uniform(0.12, 0.22), trunk = rng.uniform(2.5, 3.4);
      const double rxy = rng.uniform(1.6, 3.0), rz = rng.uniform(1.5, 2.6);
      Object t;
      t.shape = Shape::Cylinder;
      t.mat = Material::Bark;
      if (P.varied && S.cross_street_at(p, true)) continue;
      const double z0 = ground(p);
      t.c = {p.x(), p.y(), z0 + (trunk + 0.5 * rz) / 2};
      t.z0 = static_cast<float>(z0);
      t.h = {rt, rt, (trunk + 0.5 * rz) / 2};
      t.color = rgb(0.36, 0.28, 0.20);
      t.seed = static_cast<uint32_t>(rng.next());
      add(t);
      Object c;
      c.shape = Shape::Ellipsoid;
      c.mat = Material::Foliage;
      c.c = {p.x(), p.y(), z0 + trunk + 0.8 * rz};
      c.h = {rxy, rxy, rz};
      c.color = rgb(0.25, 0.42, 0.15) * static_cast<float>(rng.uniform(0.75, 1.2));
      c.color2 = rgb(0.10, 0.22, 0.06);
      c.seed = static_cast<uint32_t>(rng.next());
      add(c);
    }
    // Lamp posts near the curb, some with a sign.
    for (double s = S.path.begin() + rng.uniform(0, P.pole_spacing); s < S.path.end();
         s += P.pole_spacing * rng.uniform(0.8, 1.2)) {
      const PathPose pp = S.path.at(s);
      const Eigen::Vector2d p = pp.p + side * (hw + 0.45) * pp.left();
      double ss, dd;
      if (S.path.locate(p, ss, dd) < hw + 0.3) continue;
      const double r = rng.uniform(0.07, 0.11), height = rng.uniform(5, 8);
      if (P.varied && S.cross_street_at(p, false)) continue;
      const double z0 = ground(p);
      Object o;
      o.shape = Shape::Cylinder;
      o.mat = Material::Pole;
      o.c = {p.x(), p.y(), z0 + height / 2};
      o.h = {r, r, height / 2};
      o.color = rgb(0.45, 0.47, 0.48);
      o.seed = static_cast<uint32_t>(rng.next());
      add(o);
      // Lamp head: a thin box reaching over the road.
      Object lamp;
      lamp.shape = Shape::Box;
      lamp.mat = Material::Pole;
      const Eigen::Vector2d lp = p - side * 0.7 * pp.left();
      lamp.c = {lp.x(), lp.y(), z0 + height - 0.1};
      lamp.yaw = pp.heading;
      lamp.h = {0.15, 0.75, 0.08};
      lamp.color = rgb(0.30, 0.31, 0.32);
      lamp.seed = o.seed + 1;
      add(lamp);
      if (rng.chance(P.sign_prob)) {
        Object sg;
        sg.shape = Shape::Box;
        sg.mat = Material::Sign;
        const double z = rng.uniform(2.0, 2.7), half = rng.uniform(0.28, 0.36);
        const Eigen::Vector2d sp = p - side * 0.0 * pp.left() - side * 0.06 * pp.tangent();
        sg.c = {sp.x(), sp.y(), z0 + z};
        sg.yaw = pp.heading;
        sg.h = {0.02, half, half};
        sg.style = static_cast<int>(rng.uniform_int(0, 2));
        sg.param[0] = side < 0 ? -1.0f : 1.0f;  // the face (local x sign) that carries the sign
        sg.color = rgb(0.7, 0.7, 0.7);
        sg.seed = static_cast<uint32_t>(rng.next());
        add(sg);
      }
    }
  }

  void parked_cars(int side) {
    static const std::vector<Eigen::Vector3f> paint = {
        rgb(0.92, 0.92, 0.92), rgb(0.70, 0.71, 0.73), rgb(0.12, 0.12, 0.13), rgb(0.15, 0.20, 0.40),
        rgb(0.60, 0.10, 0.08), rgb(0.40, 0.42, 0.44), rgb(0.20, 0.30, 0.22), rgb(0.75, 0.65, 0.45)};
    const double d = side * (P.lane_width + P.parking_width / 2);
    if (P.varied && P.parking_width < 1.9) return;  // no parking strip on this street
    // Varied: the share of occupied slots changes every 40 m, from empty to full.
    std::vector<double> density;
    for (double s = S.path.begin(); P.varied && s < S.path.end() + 40; s += 40) density.push_back(wr.chance(0.2) ? 0.0 : wr.uniform(0.1, 0.95));
    for (double s = S.path.begin() + 3; s < S.path.end() - 3; s += 6.2) {
      const double prob = P.varied ? density[static_cast<size_t>((s - S.path.begin()) / 40)] : P.parked_prob;
      if (max_abs_curvature(s - 4, s + 4) > 1.0 / 50 || !rng.chance(prob)) continue;
      if (P.varied && junction_in(side, s - 3, s + 3)) continue;
      const PathPose pp = S.path.at(s);
      const Eigen::Vector2d p = pp.p + (d + rng.uniform(-0.15, 0.15)) * pp.left();
      const double heading = pp.heading + (side > 0 ? kPi : 0) + rng.uniform(-0.03, 0.03);
      const double len = rng.uniform(3.9, 4.9), wid = rng.uniform(1.7, 1.9);
      std::vector<Object> parts;
      car_objects(p, heading, len, wid, pick(paint), static_cast<uint32_t>(rng.next()), 0, parts, ground(p));
      for (auto& o : parts) add(o);
    }
  }

  // ---- the varied world

  // The drive's street class, terrain and camera mount, written into S before anything is built.
  void draw_world() {
    SceneParams& Q = S.params;
    const double u = wr.uniform();
    const int cls = P.street_class >= 0 ? P.street_class : u < 0.3 ? 0 : u < 0.7 ? 1 : 2;
    if (cls == 0) {  // an alley: narrow, facades close, often no parking
      Q.lane_width = wr.uniform(2.8, 3.2);
      Q.parking_width = wr.chance(0.5) ? 0.0 : wr.uniform(1.9, 2.1);
      Q.sidewalk_width = wr.uniform(1.4, 2.2);
      Q.setback_min = 0;
      Q.setback_max = 1.5;
      Q.building_height_min = 9;
      Q.building_height_max = 26;
      Q.tree_prob = 0.15;
    } else if (cls == 1) {  // a street like the classic one, wider setbacks
      Q.parking_width = wr.chance(0.85) ? 2.2 : 0.0;
      Q.sidewalk_width = wr.uniform(2.5, 3.5);
      Q.setback_min = 0;
      Q.setback_max = 9;
    } else {  // a boulevard: wide sidewalks, facades far back
      Q.lane_width = wr.uniform(3.4, 3.8);
      Q.parking_width = wr.uniform(2.2, 2.6);
      Q.sidewalk_width = wr.uniform(3.5, 6.0);
      Q.setback_min = 2;
      Q.setback_max = 16;
      Q.building_height_min = 10;
      Q.building_height_max = 30;
      Q.tree_prob = 0.8;
    }
    Q.straight_min = 20;
    Q.straight_max = 90;
    Q.ahead_per_100m = wr.uniform(0.0, 1.5);  // cars ahead in our lane, from none to a queue
    Q.oncoming_per_100m = wr.uniform(0.3, 2.0);
    Q.turn_prob = wr.uniform(0.3, 0.7);
    if (!wr.chance(Q.level_prob)) {
      Terrain& T = S.terrain;
      const double a = wr.uniform(0, 2 * kPi), b = a + wr.uniform(-0.6, 0.6);
      T.dir[0] = {std::cos(a), std::sin(a)};
      T.dir[1] = {std::cos(b), std::sin(b)};
      T.dir[2] = {-std::sin(a), std::cos(a)};
      // Long hills, shorter crests and dips (what the camera sees as the road bending up or
      // down ahead), a slope across.
      const double grade[3] = {wr.uniform(0.02, 0.06), wr.uniform(0.02, 0.05), wr.uniform(0.005, 0.02)};
      const double wavelength[3] = {wr.uniform(150, 400), wr.uniform(50, 120), wr.uniform(200, 400)};
      const double g_sum = grade[0] + grade[1] + grade[2], k = std::min(1.0, Q.grade_max / g_sum);
      for (int i = 0; i < 3; ++i) {
        T.freq[i] = 2 * kPi / wavelength[i];
        T.amp[i] = k * grade[i] / T.freq[i];
        T.phase[i] = wr.uniform(0, 2 * kPi);
        T.max_grade += T.amp[i] * T.freq[i];
        T.max_abs += T.amp[i];
      }
    }
    S.mount_height = 0.93 + wr.uniform(-Q.mount_height_range, Q.mount_height_range);
    S.mount_pitch = wr.uniform(-Q.mount_pitch_deg, Q.mount_pitch_deg) * kPi / 180;
  }

  // Cross streets on straight stretches, on one side or both (a T or a crossing), and squares.
  void junctions_and_squares() {
    double last = -1e300;
    const double step = 100.0 / std::max(P.cross_streets_per_100m, 1e-6);
    for (double s = S.path.begin() + 30 + wr.uniform(0, step); s < S.path.end() - 30; s += wr.uniform(0.5, 1.5) * step) {
      if (s - last < 35 || max_abs_curvature(s - 20, s + 20) > 0) continue;
      last = s;
      const PathPose pp = S.path.at(s);
      const int sides = wr.chance(0.4) ? 2 : 1, first = wr.chance(0.5) ? 1 : -1;
      for (int k = 0; k < sides; ++k) {
        CrossStreet c;
        c.s = s;
        c.side = k == 0 ? first : -first;
        c.p = pp.p;
        c.dir = c.side * pp.left();
        c.along = pp.tangent();
        c.half_width = wr.uniform(3.0, 5.0);
        c.sidewalk = wr.uniform(1.5, 3.0);
        c.length = wr.uniform(60, 120);
        S.cross_streets.push_back(c);
      }
    }
    const double sq_step = 100.0 / std::max(P.squares_per_100m, 1e-6);
    for (double s = S.path.begin() + 20 + wr.uniform(0, sq_step); s < S.path.end() - 20; s += wr.uniform(0.6, 1.4) * sq_step) {
      Square q;
      q.s0 = s;
      q.s1 = s + wr.uniform(30, 70);
      q.side = wr.chance(0.5) ? 1 : -1;
      q.setback = wr.uniform(16, 36);
      S.squares.push_back(q);
      s = q.s1;
    }
  }

  // Facades along both sides of each cross street, from our sidewalk out to its end.
  void cross_street_buildings() {
    const double outer = S.sidewalk_outer();
    for (const CrossStreet& c : S.cross_streets) {
      const double yaw = std::atan2(c.dir.y(), c.dir.x());
      for (int cs : {-1, 1}) {
        for (double u = outer + wr.uniform(0.5, 2.0); u < c.length;) {
          const double w = wr.uniform(P.building_width_min, P.building_width_max);
          const double depth = wr.uniform(P.building_depth_min, P.building_depth_max);
          const double height = wr.uniform(P.building_height_min, P.building_height_max);
          const double setback = wr.uniform(0, 3);
          const Eigen::Vector2d ctr = c.p + c.dir * (u + w / 2) + c.along * (cs * (c.half_width + c.sidewalk + setback + depth / 2));
          if (footprint_clear(ctr, yaw, w / 2, depth / 2, outer - 0.05)) add(facade_box(wr, ctr, yaw, w, depth, height));
          u += w + (wr.chance(0.15) ? wr.uniform(3, 10) : wr.uniform(0, 0.4));
        }
      }
    }
  }

  // Cars parked across the square in rows, at every distance from the street.
  void square_cars() {
    static const std::vector<Eigen::Vector3f> paint = {rgb(0.92, 0.92, 0.92), rgb(0.70, 0.71, 0.73), rgb(0.12, 0.12, 0.13),
                                                       rgb(0.15, 0.20, 0.40), rgb(0.60, 0.10, 0.08), rgb(0.40, 0.42, 0.44)};
    const double outer = S.sidewalk_outer();
    for (const Square& q : S.squares) {
      const double fill = wr.uniform(0.1, 0.6);
      for (double off = outer + 4; off < outer + q.setback - 4; off += 6.5)
        for (double s = q.s0 + 2; s < q.s1 - 2; s += 2.7) {
          if (!wr.chance(fill)) continue;
          const PathPose pp = S.path.at(s);
          const Eigen::Vector2d p = pp.p + q.side * off * pp.left();
          if (!footprint_clear(p, pp.heading, 1.2, 2.5, outer + 0.5) || S.cross_street_at(p, true)) continue;
          std::vector<Object> parts;
          car_objects(p, pp.heading + kPi / 2 + wr.uniform(-0.05, 0.05), wr.uniform(3.9, 4.9), wr.uniform(1.7, 1.9),
                      pick(paint, wr), static_cast<uint32_t>(wr.next()), 0, parts, ground(p));
          for (auto& o : parts) add(o);
        }
    }
  }

  void movers(double drive_len, double duration) {
    static const std::vector<Eigen::Vector3f> paint = {rgb(0.90, 0.90, 0.90), rgb(0.68, 0.69, 0.71),
                                                       rgb(0.10, 0.10, 0.11), rgb(0.55, 0.08, 0.07),
                                                       rgb(0.12, 0.18, 0.38), rgb(0.45, 0.46, 0.47)};
    const double len = S.path.end() - S.path.begin();
    // Oncoming traffic, one speed for the lane (so cars never run into each other).
    const double v_on = rng.uniform(7, 13);
    const int n_on = static_cast<int>(P.oncoming_per_100m * len / 100.0 + 0.5);
    const double span = drive_len + v_on * duration + 120;
    std::vector<double> used;
    for (int i = 0; i < n_on; ++i) {
      const double s0 = rng.uniform(0, span);
      bool clash = false;
      for (double u : used) clash = clash || std::abs(u - s0) < 12;
      if (clash) continue;
      used.push_back(s0);
      Mover m;
      m.s0 = s0;
      m.speed = v_on;
      m.dir = -1;
      m.d = P.lane_width / 2;
      m.length = rng.uniform(3.9, 4.9);
      m.width = rng.uniform(1.7, 1.9);
      m.color = pick(paint);
      m.seed = static_cast<uint32_t>(rng.next());
      m.id = next_id;
      next_id += 2;
      S.movers.push_back(m);
    }
    // Faster cars ahead in our lane.
    const double v_ahead = P.speed_max + rng.uniform(1.5, 4);
    const int n_ah = static_cast<int>(P.ahead_per_100m * len / 100.0 + 0.5);
    used.clear();
    for (int i = 0; i < n_ah; ++i) {
      const double s0 = rng.uniform(P.varied ? 10 : 25, 25 + drive_len + 100);  // faster: never caught up
      bool clash = false;
      for (double u : used) clash = clash || std::abs(u - s0) < 15;
      if (clash) continue;
      used.push_back(s0);
      Mover m;
      m.s0 = s0;
      m.speed = v_ahead;
      m.dir = 1;
      m.d = -P.lane_width / 2;
      m.length = rng.uniform(3.9, 4.9);
      m.width = rng.uniform(1.7, 1.9);
      m.color = pick(paint);
      m.seed = static_cast<uint32_t>(rng.next());
      m.id = next_id;
      next_id += 2;
      S.movers.push_back(m);
    }
  }

  // The car's speed over time: cruise targets that change every few seconds, slower in turns,
  // and stops (brake to 0, stand, go on). Sampled at the frame times.
  void drive(int n_frames) {
    const double dt = 0.005;
    const double duration = (n_frames - 1) / P.fps + 1e-9;
    std::vector<double> frame_t(static_cast<size_t>(n_frames));
    for (int i = 0; i < n_frames; ++i)
      frame_t[static_cast<size_t>(i)] = i == 0 ? 0.0 : i / P.fps + rng.uniform(-0.002, 0.002);
    // Stop times.
    // Stops: the times the car comes to stand (it brakes at `decel` before).
    std::vector<double> stops;
    for (double t = rng.uniform(0.3, 1.0) * P.stop_interval_s; t < duration; t += rng.uniform(0.5, 1.5) * P.stop_interval_s)
      stops.push_back(t);
    if (n_frames >= P.min_stop_frames && static_cast<int>(stops.size()) < P.min_stops) {
      stops.clear();
      for (int k = 0; k < P.min_stops; ++k) stops.push_back(duration * (k + rng.uniform(0.6, 0.8)) / (P.min_stops + 0.5));
    }
    size_t next_stop = 0;
    enum { Cruise, Braking, Standing } state = Cruise;
    double v = rng.uniform(P.speed_min, P.speed_max), target = v, s = 0, t = 0;
    if (!stops.empty()) stops[0] = std::max(stops[0], v / P.decel + 0.3);  // time to brake
    double next_change = rng.uniform(3, 8), stand_until = 0;
    const uint32_t wseed = static_cast<uint32_t>(rng.next());
    int fi = 0;
    double prev_s = -1;
    while (fi < n_frames) {
      if (t > next_change) {
        target = rng.uniform(P.speed_min, P.speed_max);
        next_change = t + rng.uniform(3, 8);
      }
      if (state == Cruise && next_stop < stops.size() && t >= stops[next_stop] - v / P.decel) state = Braking;
      double goal = 0;
      if (state == Cruise) {
        const double look = v * v / (2 * P.decel) + 8;
        const double kmax = max_abs_curvature(s, s + look);
        goal = kmax > 0 ? std::min(target, std::sqrt(P.lateral_accel / kmax)) : target;
      }
      if (state == Standing) {
        v = 0;
        if (t >= stand_until) {
          state = Cruise;
          ++next_stop;
        }
      } else {
        const double a = state == Braking ? -P.decel : std::clamp((goal - v) / 0.6, -P.decel, P.accel);
        v = std::max(0.0, v + a * dt);
        if (state == Braking && v == 0) {
          state = Standing;
          stand_until = t + rng.uniform(P.stop_min_s, P.stop_max_s);
        }
      }
      // Frames whose time falls in [t, t + dt): the speed is v throughout the step.
      while (fi < n_frames && frame_t[static_cast<size_t>(fi)] < t + dt) {
        FrameState f;
        f.t = frame_t[static_cast<size_t>(fi)];
        f.s = s + v * std::max(0.0, f.t - t);
        f.speed = v;
        f.moved = fi == 0 || f.s != prev_s;
        prev_s = f.s;
        S.frames.push_back(f);
        ++fi;
      }
      s += v * dt;
      t += dt;
    }
    // Poses: the car in the right lane, wandering a little; pitch, roll and bounce depend on
    // the distance driven only, so a standing car keeps exactly the same pose.
    for (FrameState& f : S.frames) {
      auto lateral = [&](double ss) { return -P.lane_width / 2 + 0.25 * (noise1(ss / 30.0, wseed) - 0.5); };
      const double d = lateral(f.s), dd = (lateral(f.s + 0.5) - lateral(f.s - 0.5));
      const PathPose pp = S.path.at(f.s);
      const Eigen::Vector2d p = pp.p + d * pp.left();
      const double yaw = pp.heading + std::atan(dd);
      double pitch = 0.006 * (noise1(f.s / 6.0, wseed + 1) - 0.5);
      double roll = 0.005 * (noise1(f.s / 8.0, wseed + 2) - 0.5);
      double z = 0.93 + 0.012 * (noise1(f.s / 3.0, wseed + 3) - 0.5);
      if (P.varied) {
        // The car follows the ground: nose up a rising road, tilted where it falls to a side.
        const Eigen::Vector2d g = S.terrain.gradient(p);
        pitch += S.mount_pitch - std::atan(g.dot(Eigen::Vector2d(std::cos(yaw), std::sin(yaw))));
        roll += std::atan(g.dot(Eigen::Vector2d(-std::sin(yaw), std::cos(yaw))));
        z += S.mount_height - 0.93 + S.terrain.height(p);
      }
      Eigen::Matrix3d R = (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
                           Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX())).toRotationMatrix();
      f.T_world_imu.setIdentity();
      f.T_world_imu.topLeftCorner<3, 3>() = R;
      f.T_world_imu.topRightCorner<3, 1>() = Eigen::Vector3d(p.x(), p.y(), z);
    }
  }

  void light() {
    const double az = rng.uniform(0, 2 * kPi);
    const double el = rng.uniform(P.sun_elevation_min_deg, P.sun_elevation_max_deg) * kPi / 180;
    S.sun_dir = Eigen::Vector3d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
    const float warm = static_cast<float>(std::clamp(1.0 - (el * 180 / kPi - 15) / 40, 0.0, 1.0));
    S.sun_color = Eigen::Vector3f(1.0f, 0.96f - 0.10f * warm, 0.90f - 0.22f * warm) * 3.2f;
    S.sky_zenith = rgb(0.30, 0.48, 0.80) * static_cast<float>(rng.uniform(0.8, 1.1));
    S.sky_horizon = rgb(0.78, 0.84, 0.92) * static_cast<float>(rng.uniform(0.85, 1.05));
    S.cloud_cover = static_cast<float>(rng.uniform(0.1, 0.65));
    S.tint = Eigen::Vector3f(static_cast<float>(rng.uniform(0.96, 1.04)), 1.0f, static_cast<float>(rng.uniform(0.95, 1.05)));
    const uint32_t ls = static_cast<uint32_t>(rng.next());
    for (FrameState& f : S.frames) {
      const double cloud = smoothstepf(0.45f, 0.8f, static_cast<float>(noise1(f.t / 4.0, ls)));
      f.sun_intensity = 1.0 - P.cloud_variation * cloud;
      const double wander = 2 * noise1(f.t / 6.0, ls + 7) - 1;
      f.exposure = std::exp(P.exposure_variation * wander) / std::sqrt(0.5 + 0.5 * f.sun_intensity);
    }
  }
};

template <class Rect>
void build_grid(Scene::Grid& g, int n, double cell, const Rect& rect) {
  // rect(i, lo, hi): bounds of item i in the grid's 2D coordinates.
  Eigen::Vector2d lo(1e300, 1e300), hi(-1e300, -1e300);
  std::vector<Eigen::Vector4d> r(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) {
    Eigen::Vector2d a, b;
    rect(i, a, b);
    r[static_cast<size_t>(i)] = {a.x(), a.y(), b.x(), b.y()};
    lo = lo.cwiseMin(a);
    hi = hi.cwiseMax(b);
  }
  if (n == 0) lo = hi = Eigen::Vector2d::Zero();
  g.cell = cell;
  while (((hi.x() - lo.x()) / g.cell + 1) * ((hi.y() - lo.y()) / g.cell + 1) > 4e6) g.cell *= 1.5;
  g.origin = lo;
  g.nx = static_cast<int>((hi.x() - lo.x()) / g.cell) + 1;
  g.ny = static_cast<int>((hi.y() - lo.y()) / g.cell) + 1;
  std::vector<int> count(static_cast<size_t>(g.nx) * g.ny + 1, 0);
  auto cells = [&](int i, auto&& fn) {
    const auto& b = r[static_cast<size_t>(i)];
    const int x0 = std::clamp(static_cast<int>((b[0] - lo.x()) / g.cell), 0, g.nx - 1);
    const int y0 = std::clamp(static_cast<int>((b[1] - lo.y()) / g.cell), 0, g.ny - 1);
    const int x1 = std::clamp(static_cast<int>((b[2] - lo.x()) / g.cell), 0, g.nx - 1);
    const int y1 = std::clamp(static_cast<int>((b[3] - lo.y()) / g.cell), 0, g.ny - 1);
    for (int y = y0; y <= y1; ++y)
      for (int x = x0; x <= x1; ++x) fn(y * g.nx + x);
  };
  for (int i = 0; i < n; ++i) cells(i, [&](int c) { ++count[static_cast<size_t>(c) + 1]; });
  for (size_t c = 1; c < count.size(); ++c) count[c] += count[c - 1];
  g.start = count;
  g.items.assign(static_cast<size_t>(count.back()), 0);
  std::vector<int> fill(count.begin(), count.end() - 1);
  for (int i = 0; i < n; ++i) cells(i, [&](int c) { g.items[static_cast<size_t>(fill[static_cast<size_t>(c)]++)] = i; });
}

}  // namespace

void Scene::movers_at(int frame, std::vector<Object>& out) const {
  const double t = frames.at(static_cast<size_t>(frame)).t;
  for (const Mover& m : movers) {
    const double s = m.s0 + m.dir * m.speed * t;
    if (s < path.begin() || s > path.end()) continue;
    const PathPose pp = path.at(s);
    const Eigen::Vector2d p = pp.p + m.d * pp.left();
    car_objects(p, pp.heading + (m.dir < 0 ? kPi : 0), m.length, m.width, m.color, m.seed, m.id, out, terrain.height(p));
  }
}

void Scene::objects_near(const Eigen::Vector2d& centre, double radius, int frame, std::vector<Object>& out) const {
  out.clear();
  const Grid& g = ground_grid;
  if (g.nx > 0 && !statics.empty()) {
    const int x0 = std::clamp(static_cast<int>((centre.x() - radius - g.origin.x()) / g.cell), 0, g.nx - 1);
    const int x1 = std::clamp(static_cast<int>((centre.x() + radius - g.origin.x()) / g.cell), 0, g.nx - 1);
    const int y0 = std::clamp(static_cast<int>((centre.y() - radius - g.origin.y()) / g.cell), 0, g.ny - 1);
    const int y1 = std::clamp(static_cast<int>((centre.y() + radius - g.origin.y()) / g.cell), 0, g.ny - 1);
    std::vector<char> seen(statics.size(), 0);
    for (int y = y0; y <= y1; ++y)
      for (int x = x0; x <= x1; ++x) {
        const int c = y * g.nx + x;
        for (int k = g.start[static_cast<size_t>(c)]; k < g.start[static_cast<size_t>(c) + 1]; ++k) {
          const int i = g.items[static_cast<size_t>(k)];
          if (seen[static_cast<size_t>(i)]) continue;
          seen[static_cast<size_t>(i)] = 1;
          const Object& o = statics[static_cast<size_t>(i)];
          const double dx = std::max({o.lo.x() - centre.x(), 0.0, centre.x() - o.hi.x()});
          const double dy = std::max({o.lo.y() - centre.y(), 0.0, centre.y() - o.hi.y()});
          if (dx * dx + dy * dy <= radius * radius) out.push_back(o);
        }
      }
  }
  movers_at(frame, out);
}

std::vector<PhotoTexture> load_photo_textures(const std::string& dir) {
  namespace fs = std::filesystem;
  std::vector<PhotoTexture> out;
  if (dir.empty()) return out;
  if (!fs::is_directory(dir)) fail("texture folder ", dir, " does not exist");
  std::vector<std::string> files;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.is_regular_file() && has_image_extension(e.path().string())) files.push_back(e.path().string());
  std::sort(files.begin(), files.end());
  for (const std::string& f : files) {
    cv::Mat img = load_image(f);  // sRGB in [0,1]
    cv::Mat lin;
    cv::pow(img, 2.2, lin);
    PhotoTexture t;
    t.levels.push_back(lin);
    while (t.levels.back().cols > 8 && t.levels.back().rows > 8) {
      cv::Mat d;
      cv::pyrDown(t.levels.back(), d);
      t.levels.push_back(d);
    }
    t.width_m = 10.0f;
    out.push_back(std::move(t));
  }
  if (out.empty()) fail("texture folder ", dir, " has no .png or .jpg images");
  return out;
}

Scene make_scene(const SceneParams& params, uint64_t seed, int n_frames, const std::vector<PhotoTexture>* photos) {
  VKDBA_CHECK(n_frames >= 1, "a drive needs at least one frame");
  Scene S;
  S.params = params;
  S.seed = seed;
  if (photos) S.photos = *photos;
  Builder b(S.params, S, seed);
  if (params.varied) b.draw_world();
  const double duration = (n_frames - 1) / params.fps;
  const double drive_len = duration * params.speed_max;
  b.build_path(drive_len + params.max_distance * 0.7 + 60);
  if (params.varied) b.junctions_and_squares();
  for (int side : {-1, 1}) {
    b.buildings(side);
    b.trees_and_poles(side);
    b.parked_cars(side);
  }
  if (params.varied) {
    b.cross_street_buildings();
    b.square_cars();
  }
  b.movers(drive_len, duration);
  b.drive(n_frames);
  b.light();
  // Indices over the statics.
  build_grid(S.ground_grid, static_cast<int>(S.statics.size()), 16.0, [&](int i, Eigen::Vector2d& lo, Eigen::Vector2d& hi) {
    lo = S.statics[static_cast<size_t>(i)].lo.head<2>();
    hi = S.statics[static_cast<size_t>(i)].hi.head<2>();
  });
  const Eigen::Vector3d L = S.sun_dir;
  S.shadow_e1 = Eigen::Vector3d::UnitZ().cross(L).normalized();
  S.shadow_e2 = L.cross(S.shadow_e1);
  build_grid(S.shadow_grid, static_cast<int>(S.statics.size()), 1.5, [&](int i, Eigen::Vector2d& lo, Eigen::Vector2d& hi) {
    const Object& o = S.statics[static_cast<size_t>(i)];
    lo = Eigen::Vector2d(1e300, 1e300);
    hi = -lo;
    for (int k = 0; k < 8; ++k) {
      const Eigen::Vector3d p((k & 1) ? o.hi.x() : o.lo.x(), (k & 2) ? o.hi.y() : o.lo.y(), (k & 4) ? o.hi.z() : o.lo.z());
      const Eigen::Vector2d q(p.dot(S.shadow_e1), p.dot(S.shadow_e2));
      lo = lo.cwiseMin(q);
      hi = hi.cwiseMax(q);
    }
  });
  return S;
}

}  // namespace vkdba::data::gen
