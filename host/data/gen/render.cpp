#include "host/data/gen/render.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>

#include "host/common/error.h"
#include "host/data/gen/intersect.h"
#include "host/data/gen/noise.h"
#include "host/data/rng.h"

namespace vkdba::data::gen {

namespace {

using V3 = Eigen::Vector3d;
using C3 = Eigen::Vector3f;
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kPi = 3.14159265358979323846;

// ---------------------------------------------------------------- surfaces

struct Surface {
  C3 albedo = C3::Constant(0.5f);
  float spec = 0;    // sun highlight strength
  float mirror = 0;  // sky reflection (glass)
};

C3 srgb(float r, float g, float b) { return {std::pow(r, 2.2f), std::pow(g, 2.2f), std::pow(b, 2.2f)}; }

struct Shader {
  const Scene& S;
  const FrameState& F;
  const std::vector<Object>& objs;
  std::vector<int> pieces;     // path pieces near the camera
  std::vector<int> mover_objs; // indices into objs of moving cars (shadow casters)

  C3 sky(const V3& dir_in, float fp) const {
    const V3 dir = dir_in.normalized();
    const float e = static_cast<float>(std::max(dir.z(), 0.0));
    C3 c = (S.sky_horizon + (S.sky_zenith - S.sky_horizon) * std::sqrt(e)) * 1.35f;
    const float mu = static_cast<float>(std::max(dir.dot(S.sun_dir), 0.0));
    const float mu2 = mu * mu, mu8 = mu2 * mu2 * mu2 * mu2;
    const float disc = mu > 0.99f ? std::pow(mu, 900.0f) : 0.0f;
    c += S.sun_color * (0.08f * mu8 + 2.0f * disc) * static_cast<float>(F.sun_intensity);
    if (dir.z() > 0.01) {
      const float x = static_cast<float>(dir.x() / dir.z()), y = static_cast<float>(dir.y() / dir.z());
      const float n = fbm2(x * 0.8f, y * 0.8f, static_cast<uint32_t>(S.seed) + 11u, 5, 1.0f, fp / std::max(e, 0.05f));
      const float cov = S.cloud_cover;
      const float cl = smoothstepf(1.0f - cov - 0.05f, 1.0f - cov + 0.25f, n) * smoothstepf(0.01f, 0.15f, e);
      const C3 white = C3::Constant(1.25f * (0.75f + 0.25f * static_cast<float>(F.sun_intensity)));
      c = c + (white - c) * cl;
    }
    return c;
  }

  Surface ground(const V3& p, float fp, float* reflect) const {
    double s = 0, d = 0;
    S.path.locate(p.head<2>(), s, d, &pieces);
    const float x = static_cast<float>(p.x()), y = static_cast<float>(p.y());
    const float fs = static_cast<float>(s), fd = static_cast<float>(d), ad = std::abs(fd);
    const SceneParams& P = S.params;
    const float lane = static_cast<float>(P.lane_width), hw = static_cast<float>(S.road_half_width());
    const float outer = static_cast<float>(S.sidewalk_outer());
    const uint32_t seed = static_cast<uint32_t>(S.seed);
    Surface out;
    // Varied worlds: a cross street's carriageway runs through our sidewalk and the yards; its
    // sidewalks and the squares are paved.
    int region = ad < hw ? 0 : ad < hw + 0.16f ? 1 : ad < outer ? 2 : 3;  // road, curb, sidewalk, yard
    if (region > 0 && !S.cross_streets.empty()) {
      if (S.cross_street_at(p.head<2>(), false)) region = 0;
      else if (region == 3 && S.cross_street_at(p.head<2>(), true)) region = 2;
    }
    if (region == 3 && S.square_at(s, d)) region = 2;
    if (region == 0) {
      float base = 0.055f * (0.72f + 0.56f * fbm2(x, y, seed + 1, 4, 4.0f, fp));
      base *= 0.8f + 0.4f * fbm2(x, y, seed + 2, 3, 0.07f, fp);
      if (ad > lane) base *= 1.12f;  // the parking strip: older asphalt
      // Tyre tracks darken the middle of each lane's wheel paths.
      const float wl = std::abs(ad - lane / 2);
      base *= 1.0f - 0.1f * std::exp(-(wl - 0.8f) * (wl - 0.8f) / 0.08f);
      C3 a = C3(base, base * 1.01f, base * 1.04f);
      // Markings: a dashed centre line (3 m paint, 6 m gap) and solid lane edges.
      float paint = box_cover(fd, -0.06f, 0.06f, fp) * periodic_cover(fs, 0.0f, 3.0f, 9.0f, fp);
      paint = std::max(paint, box_cover(ad, lane - 0.07f, lane + 0.07f, fp));
      paint *= 0.75f + 0.25f * fbm2(x, y, seed + 3, 3, 2.0f, fp);
      a = a + (C3::Constant(0.62f) - a) * paint;
      out.albedo = a;
      if (reflect) *reflect = 0.22f + 0.6f * paint;
    } else if (region == 1) {
      const float g = 0.24f * (0.8f + 0.4f * fbm2(fs, fd, seed + 4, 3, 3.0f, fp));
      out.albedo = C3(g, g, g * 1.02f);
      if (reflect) *reflect = 0.35f;
    } else if (region == 2) {
      const float tile = 0.3f;
      const float grout = 1.0f - (1.0f - periodic_cover(fs, 0.0f, 0.012f, tile, fp)) *
                                     (1.0f - periodic_cover(ad, 0.0f, 0.012f, tile, fp));
      const float h = hashf(static_cast<int32_t>(std::floor(fs / tile)), static_cast<int32_t>(std::floor(ad / tile)), 0, seed + 5);
      const float tv = 0.17f * (0.85f + 0.3f * lerpf(h, 0.5f, clamp01(fp / tile)));
      const float g = lerpf(tv, 0.07f, grout) * (0.85f + 0.3f * fbm2(x, y, seed + 6, 3, 1.0f, fp));
      out.albedo = C3(g * 1.03f, g, g * 0.96f);
      if (reflect) *reflect = 0.3f;
    } else {
      // Yards: grass and gravel patches.
      const float m = smoothstepf(0.4f, 0.6f, fbm2(x, y, seed + 7, 3, 0.06f, fp));
      const float n = fbm2(x, y, seed + 8, 4, 3.0f, fp);
      const C3 grass = srgb(0.30f, 0.40f, 0.17f) * (0.7f + 0.6f * n);
      const C3 gravel = srgb(0.50f, 0.47f, 0.42f) * (0.75f + 0.5f * n);
      out.albedo = gravel + (grass - gravel) * m;
      if (reflect) *reflect = 0.2f;
    }
    return out;
  }

  // Lidar reflectance of the ground: paint, asphalt, curb, paving or yard (no texture detail).
  float ground_reflectance(const V3& p) const {
    double s = 0, d = 0;
    S.path.locate(p.head<2>(), s, d, &pieces);
    const double ad = std::abs(d), lane = S.params.lane_width, hw = S.road_half_width();
    if (ad >= hw && S.cross_street_at(p.head<2>(), false)) return 0.22f;
    if (ad < hw) {
      const bool centre_paint = ad < 0.06 && std::fmod(std::fmod(s, 9.0) + 9.0, 9.0) < 3.0;
      return centre_paint || std::abs(ad - lane) < 0.07 ? 0.8f : 0.22f;
    }
    if (ad < hw + 0.16) return 0.35f;
    return ad < S.sidewalk_outer() ? 0.3f : 0.2f;
  }

  Surface facade(const Object& o, int face, const V3& local, float fp) const {
    Surface out;
    const uint32_t seed = o.seed;
    if (face == 4 || face == 5) {
      const float n = fbm2(static_cast<float>(local.x()), static_cast<float>(local.y()), seed, 3, 0.5f, fp);
      out.albedo = C3::Constant(0.06f + 0.04f * n);
      return out;
    }
    const bool along = face >= 2;  // the long faces (local +-y) run along the street
    const float len = static_cast<float>(2 * (along ? o.h.x() : o.h.y()));
    const float u = static_cast<float>((along ? local.x() : local.y()) + len / 2);
    const float z = static_cast<float>(local.z() + o.c.z() - o.z0);
    const float height = static_cast<float>(o.c.z() + o.h.z() - o.z0);
    if (o.photo >= 0 && o.photo < static_cast<int>(S.photos.size())) {
      const PhotoTexture& t = S.photos[static_cast<size_t>(o.photo)];
      const cv::Mat& l0 = t.levels[0];
      const float texels_per_m = l0.cols / t.width_m;
      const float lod = std::log2(std::max(1.0f, fp * texels_per_m));
      const int li = std::min(static_cast<int>(lod), static_cast<int>(t.levels.size()) - 1);
      const cv::Mat& L = t.levels[static_cast<size_t>(li)];
      const float sc = texels_per_m * L.cols / static_cast<float>(l0.cols);
      float tx = u * sc, ty = (height - z) * sc;
      tx -= L.cols * std::floor(tx / L.cols);
      ty -= L.rows * std::floor(ty / L.rows);
      const int x0 = static_cast<int>(tx) % L.cols, y0 = static_cast<int>(ty) % L.rows;
      const int x1 = (x0 + 1) % L.cols, y1 = (y0 + 1) % L.rows;
      const float ax = tx - std::floor(tx), ay = ty - std::floor(ty);
      auto px = [&](int yy, int xx) {
        const cv::Vec3f v = L.at<cv::Vec3f>(yy, xx);
        return C3(v[0], v[1], v[2]);
      };
      out.albedo = (px(y0, x0) * (1 - ax) + px(y0, x1) * ax) * (1 - ay) + (px(y1, x0) * (1 - ax) + px(y1, x1) * ax) * ay;
      out.albedo *= 0.8f;
      return out;
    }
    C3 wall;
    if (o.style == 1) {  // brick
      const float course = 0.075f, brick = 0.25f;
      const float row = std::floor(z / course);
      const float uu = u + (static_cast<int>(row) & 1 ? brick / 2 : 0.0f);
      const float mortar = 1.0f - (1.0f - periodic_cover(z, 0.0f, 0.011f, course, fp)) *
                                      (1.0f - periodic_cover(uu, 0.0f, 0.011f, brick, fp));
      const float h = hashf(static_cast<int32_t>(std::floor(uu / brick)), static_cast<int32_t>(row), 1, seed);
      const float var = lerpf(0.8f + 0.4f * h, 1.0f, clamp01(fp / brick));
      wall = o.color * var;
      wall = wall + (C3::Constant(0.32f) - wall) * (mortar * 0.8f);
    } else {  // plaster
      wall = o.color * (0.85f + 0.3f * fbm2(u, z, seed, 4, 0.4f, fp));
    }
    wall *= 0.8f + 0.2f * smoothstepf(0.0f, 1.2f, z);  // dirt near the ground
    // Windows on a grid of floors.
    const float fh = o.param[0], ws = o.param[1];
    const int n_win = static_cast<int>(len / ws), n_floor = static_cast<int>((height - 0.6f) / fh);
    if (n_win >= 1 && n_floor >= 1) {
      const float margin = (len - n_win * ws) / 2, uw = u - margin;
      const int k = static_cast<int>(std::floor(z / fh));
      const bool shop = k == 0 && (seed & 3u) == 0;
      const float ww = shop ? ws * 0.78f : o.param[2], wh = shop ? 2.1f : o.param[3];
      const float sill = shop ? 0.35f : 0.9f;
      const float in_u = box_cover(uw, 0.0f, n_win * ws, fp), in_z = box_cover(z, 0.0f, n_floor * fh, fp);
      const float a0 = (ws - ww) / 2, fr = 0.08f;
      const float zc = z - fh * static_cast<float>(k);
      const float glass = in_u * in_z * periodic_cover(uw, a0, a0 + ww, ws, fp) * box_cover(zc, sill, sill + wh, fp);
      const float frame = std::max(0.0f, in_u * in_z * periodic_cover(uw, a0 - fr, a0 + ww + fr, ws, fp) *
                                             box_cover(zc, sill - fr, sill + wh + fr, fp) - glass);
      const float hwin = hashf(static_cast<int32_t>(std::floor(uw / ws)), k, 2, seed);
      const C3 glass_c = srgb(0.10f, 0.12f, 0.15f) * (0.5f + 1.0f * hwin);
      C3 c = wall + (o.color2 - wall) * frame;
      c = c + (glass_c - c) * glass;
      out.albedo = c;
      out.mirror = 0.35f * glass;
      out.spec = 0.4f * glass;
    } else {
      out.albedo = wall;
    }
    return out;
  }

  Surface car(const Object& o, int face, const V3& l) const {
    Surface out;
    out.albedo = o.color;
    out.spec = 0.35f;
    const float hx = static_cast<float>(o.h.x()), hy = static_cast<float>(o.h.y());
    const float lx = static_cast<float>(l.x()), ly = static_cast<float>(l.y());
    const float z = static_cast<float>(l.z() + o.c.z() - o.z0);
    if (o.mat == Material::CarCabin) {
      bool glass = false;
      if (face == 2 || face == 3) glass = l.z() > -0.16 && std::abs(lx) < hx - 0.12f && std::abs(lx) > 0.05f;
      else if (face == 0 || face == 1) glass = l.z() > -0.16 && std::abs(ly) < hy - 0.1f;
      if (glass) {
        out.albedo = C3::Constant(0.02f);
        out.mirror = 0.45f;
        out.spec = 0.8f;
      }
      return out;
    }
    if (face == 2 || face == 3) {
      const float wx = hx - 0.8f;
      for (float c : {wx, -wx}) {
        const float r = std::hypot(lx - c, z - 0.33f);
        if (r < 0.33f) {
          out.albedo = r < 0.19f ? C3::Constant(0.3f) : C3::Constant(0.025f);
          out.spec = 0.05f;
          return out;
        }
      }
      if (z < 0.3f) out.albedo = C3::Constant(0.04f);
    } else if (face == 0 || face == 1) {
      const bool front = face == 0;
      const float ay = std::abs(ly);
      if (ay < 0.26f && z > 0.38f && z < 0.5f) out.albedo = C3::Constant(0.7f);                    // plate
      else if (ay > hy - 0.5f && ay < hy - 0.1f && z > 0.72f && z < 0.9f)
        out.albedo = front ? C3(0.8f, 0.78f, 0.7f) : C3(0.5f, 0.02f, 0.02f);                       // lights
      else if (front && ay < hy - 0.55f && z > 0.6f && z < 0.85f) out.albedo = C3::Constant(0.03f);  // grille
      else if (z < 0.3f) out.albedo = C3::Constant(0.04f);
    }
    return out;
  }

  Surface sign(const Object& o, int face, const V3& l) const {
    Surface out;
    out.albedo = C3::Constant(0.25f);
    const int front = o.param[0] > 0 ? 0 : 1;
    if (face != front) return out;
    const float half = static_cast<float>(o.h.y());
    const float y = static_cast<float>(l.y()) / half, z = static_cast<float>(l.z()) / half;
    out.spec = 0.3f;
    if (o.style == 0) {
      const float r = std::hypot(y, z);
      if (r < 0.68f) out.albedo = C3::Constant(0.75f);
      else if (r < 0.97f) out.albedo = C3(0.55f, 0.03f, 0.03f);
    } else if (o.style == 1) {
      if (std::max(std::abs(y), std::abs(z)) > 0.85f) out.albedo = C3::Constant(0.75f);
      else if (std::abs(y) < 0.12f && z > -0.6f && z < 0.3f) out.albedo = C3::Constant(0.75f);
      else if (std::abs(y) + std::abs(z - 0.3f) < 0.35f && z >= 0.3f) out.albedo = C3::Constant(0.75f);
      else out.albedo = C3(0.02f, 0.12f, 0.45f);
    } else {
      const float m = std::abs(y) + std::abs(z);
      if (m < 0.8f) out.albedo = C3(0.7f, 0.5f, 0.02f);
      else if (m < 0.97f) out.albedo = C3::Constant(0.02f);
    }
    return out;
  }

  Surface surface(const Object& o, int face, const V3& local, const V3& p, float fp) const {
    switch (o.mat) {
      case Material::Facade:
      case Material::Roof:
        return facade(o, face, local, fp);
      case Material::CarBody:
      case Material::CarCabin:
        return car(o, face, local);
      case Material::Sign:
        return sign(o, face, local);
      case Material::Pole: {
        Surface s;
        s.albedo = o.color * (0.85f + 0.3f * fbm2(static_cast<float>(p.z()), static_cast<float>(p.x() + p.y()), o.seed, 2, 1.0f, fp));
        s.spec = 0.25f;
        return s;
      }
      case Material::Foliage: {
        Surface s;
        const float x = static_cast<float>(p.x()), y = static_cast<float>(p.y()), z = static_cast<float>(p.z());
        const float n = fbm3(x, y, z, o.seed, 4, 2.0f, fp);
        s.albedo = o.color2 + (o.color - o.color2) * smoothstepf(0.3f, 0.7f, n);
        const float g = fbm3(x, y, z, o.seed + 9, 2, 6.0f, fp);
        s.albedo *= 0.55f + 0.6f * smoothstepf(0.35f, 0.6f, g);
        return s;
      }
      case Material::Bark: {
        Surface s;
        const float a = static_cast<float>(std::atan2(local.y(), local.x()) * o.h.x());
        s.albedo = o.color * (0.6f + 0.8f * fbm2(a * 4.0f, static_cast<float>(p.z()) * 1.5f, o.seed, 3, 1.0f, fp));
        return s;
      }
    }
    return {};
  }

  bool shadowed(const V3& p) const {
    const V3& L = S.sun_dir;
    const Scene::Grid& g = S.shadow_grid;
    double t;
    int f;
    V3 l;
    if (g.nx > 0) {
      const int cx = static_cast<int>(std::floor((p.dot(S.shadow_e1) - g.origin.x()) / g.cell));
      const int cy = static_cast<int>(std::floor((p.dot(S.shadow_e2) - g.origin.y()) / g.cell));
      if (cx >= 0 && cy >= 0 && cx < g.nx && cy < g.ny) {
        const int c = cy * g.nx + cx;
        for (int k = g.start[static_cast<size_t>(c)]; k < g.start[static_cast<size_t>(c) + 1]; ++k)
          if (intersect(S.statics[static_cast<size_t>(g.items[static_cast<size_t>(k)])], p, L, 1e-6, 1e4, t, f, l)) return true;
      }
    }
    for (int i : mover_objs)
      if (intersect(objs[static_cast<size_t>(i)], p, L, 1e-6, 1e4, t, f, l)) return true;
    return false;
  }

  // Whether the sun reaches a hit (false for surfaces facing away from it).
  bool sunlit(const Object* o, int face, const V3& local, const V3& O, const V3& D, double t) const {
    V3 n = o ? normal_of(*o, face, local) : S.terrain.normal((O + t * D).head<2>());
    if (n.dot(D) > 0) n = -n;
    return n.dot(S.sun_dir) > 0 && !shadowed(O + t * D + n * 0.01);
  }

  // Radiance seen along a ray that hit `o` (or the ground when o is null) at parameter t.
  // lit: the result of sunlit() when already known (-1: compute it).
  C3 shade(const Object* o, int face, const V3& local, const V3& O, const V3& D, double t, float fp, int lit = -1) const {
    const V3 p = O + t * D;
    V3 n = o ? normal_of(*o, face, local) : S.terrain.normal(p.head<2>());
    if (n.dot(D) > 0) n = -n;
    Surface sf = o ? surface(*o, face, local, p, fp) : ground(p, fp, nullptr);
    const double ndl = n.dot(S.sun_dir);
    float sun = 0;
    if (ndl > 0 && (lit < 0 ? !shadowed(p + n * 0.01) : lit == 1)) sun = static_cast<float>(ndl * F.sun_intensity);
    float amb = static_cast<float>(0.55 + 0.45 * n.z());
    if (std::abs(n.z()) < 0.5) amb *= 0.65f + 0.35f * smoothstepf(0.0f, 2.5f, static_cast<float>(p.z() - S.terrain.height(p.head<2>())));
    const C3 ambient = (S.sky_zenith * 0.6f + S.sky_horizon * 0.4f) * (amb * (0.9f + 0.3f * S.cloud_cover));
    C3 c = sf.albedo.cwiseProduct(S.sun_color * sun + ambient);
    const V3 Dn = D.normalized();
    if (sf.spec > 0 && sun > 0) {
      const V3 h = (S.sun_dir - Dn).normalized();
      c += S.sun_color * (sf.spec * sun * std::pow(static_cast<float>(std::max(0.0, n.dot(h))), 80.0f) * 0.5f);
    }
    if (sf.mirror > 0) {
      const V3 r = Dn - 2 * Dn.dot(n) * n;
      const float g = 1.0f - static_cast<float>(std::abs(Dn.dot(n)));
      const float fres = sf.mirror * (0.4f + 0.6f * g * g * g);
      c += (r.z() > 0 ? sky(r, 0.05f) : S.sky_horizon * 0.4f) * fres;
    }
    const float dist = static_cast<float>(t * D.norm());
    const float fog = 1.0f - std::exp(-dist / 700.0f);
    return c + (S.sky_horizon * 1.3f - c) * fog;
  }
};

// Tiles of 8x8 pixels listing the objects whose projection may cover them, nearest first.
struct Bins {
  static constexpr int kTile = 8;
  int nx = 0, ny = 0;
  std::vector<int> start, items;
  std::vector<double> zmin;           // per object: a lower bound of its camera depth
  std::vector<Eigen::Vector4f> rect;  // per object: pixel bounds x0, y0, x1, y1 (inclusive)
};

Bins bin_objects(const std::vector<Object>& objs, const CameraView& v, const Eigen::Matrix3d& R_cw) {
  Bins b;
  b.nx = (v.width + Bins::kTile - 1) / Bins::kTile;
  b.ny = (v.height + Bins::kTile - 1) / Bins::kTile;
  b.zmin.assign(objs.size(), kInf);
  b.rect.assign(objs.size(), Eigen::Vector4f(1, 1, -1, -1));
  std::vector<Eigen::Vector4i> rect(objs.size(), Eigen::Vector4i(0, 0, -1, -1));
  const double near = 0.05;
  for (size_t i = 0; i < objs.size(); ++i) {
    V3 w[8], c[8];
    corners(objs[i], w);
    double zlo = kInf;
    for (int k = 0; k < 8; ++k) {
      c[k] = R_cw * (w[k] - v.C);
      zlo = std::min(zlo, c[k].z());
    }
    double u0 = kInf, v0 = kInf, u1 = -kInf, v1 = -kInf;
    int count = 0;
    auto add = [&](const V3& q) {
      const double u = v.fx * q.x() / q.z() + v.cx, vv = v.fy * q.y() / q.z() + v.cy;
      u0 = std::min(u0, u);
      u1 = std::max(u1, u);
      v0 = std::min(v0, vv);
      v1 = std::max(v1, vv);
      ++count;
    };
    for (int k = 0; k < 8; ++k)
      if (c[k].z() >= near) add(c[k]);
    for (int k = 0; k < 8; ++k)
      for (int bit = 1; bit < 8; bit <<= 1) {
        const int m = k | bit;
        if (m == k) continue;
        const V3 &a = c[k], &e = c[m];
        if ((a.z() < near) != (e.z() < near)) add(a + (e - a) * ((near - a.z()) / (e.z() - a.z())));
      }
    if (!count) continue;  // entirely behind the camera
    b.zmin[i] = std::max(0.0, zlo);
    const int x0 = std::max(0, static_cast<int>(std::floor(u0 - 1.0)));
    const int x1 = std::min(v.width - 1, static_cast<int>(std::ceil(u1 + 1.0)));
    const int y0 = std::max(0, static_cast<int>(std::floor(v0 - 1.0)));
    const int y1 = std::min(v.height - 1, static_cast<int>(std::ceil(v1 + 1.0)));
    if (x0 > x1 || y0 > y1) continue;
    b.rect[i] = Eigen::Vector4f(static_cast<float>(u0 - 1.0), static_cast<float>(v0 - 1.0), static_cast<float>(u1 + 1.0),
                                static_cast<float>(v1 + 1.0));
    rect[i] = Eigen::Vector4i(x0 / Bins::kTile, y0 / Bins::kTile, x1 / Bins::kTile, y1 / Bins::kTile);
  }
  std::vector<int> count(static_cast<size_t>(b.nx) * b.ny + 1, 0);
  for (const auto& r : rect)
    for (int y = r[1]; y <= r[3]; ++y)
      for (int x = r[0]; x <= r[2]; ++x) ++count[static_cast<size_t>(y * b.nx + x) + 1];
  for (size_t k = 1; k < count.size(); ++k) count[k] += count[k - 1];
  b.start = count;
  b.items.assign(static_cast<size_t>(count.back()), 0);
  std::vector<int> fill(count.begin(), count.end() - 1);
  for (size_t i = 0; i < rect.size(); ++i) {
    const auto& r = rect[i];
    for (int y = r[1]; y <= r[3]; ++y)
      for (int x = r[0]; x <= r[2]; ++x) b.items[static_cast<size_t>(fill[static_cast<size_t>(y * b.nx + x)]++)] = static_cast<int>(i);
  }
  for (size_t t = 0; t + 1 < b.start.size(); ++t)
    std::sort(b.items.begin() + b.start[t], b.items.begin() + b.start[t + 1],
              [&](int p, int q) { return b.zmin[static_cast<size_t>(p)] < b.zmin[static_cast<size_t>(q)]; });
  return b;
}

struct TraceResult {
  double t = kInf;
  int obj = -2;  // -2 nothing, -1 ground, else index
  int face = 0;
  V3 local;
};

// (px, py): the ray's pixel position; objects whose projected bounds miss it are skipped.
TraceResult trace(const Terrain& terrain, const std::vector<Object>& objs, const int* items, int n_items, const Bins& bins,
                  float px, float py, const V3& O, const V3& D, double tmax) {
  const std::vector<double>& zmin = bins.zmin;
  TraceResult r;
  r.t = tmax;
  double tg;
  if (terrain.intersect(O, D, r.t, tg)) {
    r.t = tg;
    r.obj = -1;
  }
  double t;
  int f;
  V3 l;
  for (int k = 0; k < n_items; ++k) {
    const int i = items[k];
    if (zmin[static_cast<size_t>(i)] >= r.t) break;
    const Eigen::Vector4f& b = bins.rect[static_cast<size_t>(i)];
    if (px < b[0] || py < b[1] || px > b[2] || py > b[3]) continue;
    if (intersect(objs[static_cast<size_t>(i)], O, D, 1e-9, r.t, t, f, l)) {
      r.t = t;
      r.obj = i;
      r.face = f;
      r.local = l;
    }
  }
  return r;
}

// Approximately standard normal: the sum of four 16-bit uniforms (Irwin-Hall), rescaled.
inline double gauss_from(uint64_t key) {
  const uint64_t h = splitmix64(key);
  const double sum = static_cast<double>((h & 0xffff) + ((h >> 16) & 0xffff) + ((h >> 32) & 0xffff) + (h >> 48)) / 65536.0;
  return (sum - 2.0) * 1.7320508075688772;  // variance of the sum is 4/12
}

// Display transform: 1 - exp(-1.1 x), then gamma 1/2.2, tabulated over x in [0, 8].
struct ToneCurve {
  static constexpr int N = 4096;
  static constexpr float kMax = 8.0f;
  float lut[N + 1];
  ToneCurve() {
    for (int i = 0; i <= N; ++i) lut[i] = std::pow(1.0f - std::exp(-1.1f * kMax * i / N), 1.0f / 2.2f);
  }
  float operator()(float x) const {
    const float f = std::clamp(x, 0.0f, kMax) * (N / kMax);
    const int i = std::min(static_cast<int>(f), N - 1);
    return lut[i] + (lut[i + 1] - lut[i]) * (f - i);
  }
};
const ToneCurve& tone_curve() {
  static const ToneCurve t;
  return t;
}

}  // namespace

// ---------------------------------------------------------------- rig

Eigen::Matrix4d world_from_velo(const KittiCalib& calib, const Eigen::Matrix4d& T_world_imu) {
  return T_world_imu * calib.imu_to_velo().inverse();
}

Eigen::Matrix4d world_from_rect0(const KittiCalib& calib, const Eigen::Matrix4d& T_world_imu) {
  return world_from_velo(calib, T_world_imu) * calib.velo_to_rect0().inverse();
}

CameraView kitti_camera(const KittiCalib& calib, const Eigen::Matrix4d& T_world_imu, int cam) {
  const Eigen::Matrix4d T = world_from_rect0(calib, T_world_imu);
  const Eigen::Matrix3d K = calib.K_rect(cam);
  const V3 t = calib.rect_offset(cam);
  CameraView v;
  v.R_wc = T.topLeftCorner<3, 3>();
  v.C = (T * Eigen::Vector4d(-t.x(), -t.y(), -t.z(), 1.0)).head<3>();
  v.fx = K(0, 0);
  v.fy = K(1, 1);
  v.cx = K(0, 2);
  v.cy = K(1, 2);
  v.width = calib.width(cam);
  v.height = calib.height(cam);
  VKDBA_CHECK(std::abs(K(0, 1)) < 1e-12 && std::abs(K(1, 0)) < 1e-12 && std::abs(K(2, 0)) < 1e-12 &&
                  std::abs(K(2, 1)) < 1e-12 && std::abs(K(2, 2) - 1) < 1e-12,
              "the renderer needs P_rect without skew and with P(2,2) = 1");
  return v;
}

// ---------------------------------------------------------------- camera

RenderOutput render_view(const Scene& S, int frame, const CameraView& v, uint64_t noise_key) {
  const FrameState& F = S.frames.at(static_cast<size_t>(frame));
  std::vector<Object> objs;
  S.objects_near(v.C.head<2>(), S.params.max_distance, frame, objs);
  const Eigen::Matrix3d R_cw = v.R_wc.inverse();
  Bins bins = bin_objects(objs, v, R_cw);
  Shader sh{S, F, objs, S.path.pieces_near(v.C.head<2>(), S.params.max_distance + S.sidewalk_outer() + 50), {}};
  const int first_mover = S.movers.empty() ? std::numeric_limits<int>::max() : S.movers.front().id;
  for (size_t i = 0; i < objs.size(); ++i)
    if (objs[i].id >= first_mover) sh.mover_objs.push_back(static_cast<int>(i));

  RenderOutput out;
  out.rgb.create(v.height, v.width, CV_8UC3);
  out.depth.create(v.height, v.width, CV_32F);
  out.id.create(v.height, v.width, CV_32S);
  const int ss = std::max(1, S.params.supersample);
  const float pix_angle = static_cast<float>(1.0 / v.fx);
  const double tmax = S.params.max_distance;
  const float exposure = static_cast<float>(F.exposure);
  const float sigma = static_cast<float>(S.params.noise_sigma);
  const ToneCurve& tone = tone_curve();
  auto ray_dir = [&](double u, double vv) {
    return V3(v.R_wc * V3((u - v.cx) / v.fx, (vv - v.cy) / v.fy, 1.0));
  };
  auto tile_items = [&](int x, int y, const int*& items, int& n) {
    const int tile = (y / Bins::kTile) * bins.nx + x / Bins::kTile;
    items = bins.items.data() + bins.start[static_cast<size_t>(tile)];
    n = bins.start[static_cast<size_t>(tile) + 1] - bins.start[static_cast<size_t>(tile)];
  };
  // One sample: trace and shade (lit < 0: shadow test here).
  auto sample = [&](const V3& D, const TraceResult& r, float fp_scale, int lit) -> C3 {
    if (r.obj == -2) return D.z() < 0 ? C3(S.sky_horizon * 1.3f) : sh.sky(D, pix_angle * fp_scale);
    const Object* o = r.obj >= 0 ? &objs[static_cast<size_t>(r.obj)] : nullptr;
    const V3 n = o ? normal_of(*o, r.face, r.local) : S.terrain.normal((v.C + r.t * D).head<2>());
    const float cosi = static_cast<float>(std::max(0.15, std::abs(n.dot(D.normalized()))));
    const float fp = static_cast<float>(r.t * D.norm()) * pix_angle * fp_scale / cosi;
    return sh.shade(o, r.face, r.local, v.C, D, r.t, fp, lit);
  };
  // Pass 1: the pixel-centre rays give the exact depth and id, and what the sun does there.
  const int W = v.width, H = v.height;
  std::vector<TraceResult> centre(static_cast<size_t>(W) * H);
  std::vector<int8_t> lit(static_cast<size_t>(W) * H, 0);
  for (int y = 0; y < H; ++y) {
    float* dep = out.depth.ptr<float>(y);
    int* ids = out.id.ptr<int>(y);
    for (int x = 0; x < W; ++x) {
      const int* items;
      int n_items;
      tile_items(x, y, items, n_items);
      const V3 D = ray_dir(x, y);
      const TraceResult r = trace(S.terrain, objs, items, n_items, bins, static_cast<float>(x), static_cast<float>(y), v.C, D, tmax);
      const size_t i = static_cast<size_t>(y) * W + x;
      centre[i] = r;
      dep[x] = r.obj >= -1 ? static_cast<float>(r.t) : 0.0f;
      ids[x] = r.obj == -1 ? 0 : r.obj >= 0 ? objs[static_cast<size_t>(r.obj)].id : -1;
      if (r.obj >= -1) lit[i] = sh.sunlit(r.obj >= 0 ? &objs[static_cast<size_t>(r.obj)] : nullptr, r.face, r.local, v.C, D, r.t) ? 1 : 0;
    }
  }
  // Pass 2: a pixel whose 3x3 neighbourhood shows one surface, one face and one shadow state is
  // shaded once at its centre (textures are band-limited by the footprint); the others -- object
  // and shadow edges -- get ss x ss samples.
  auto key = [&](int x, int y) {
    const size_t i = static_cast<size_t>(y) * W + x;
    return static_cast<int64_t>(out.id.at<int>(y, x)) * 16 + centre[i].face * 2 + lit[i];
  };
  for (int y = 0; y < H; ++y) {
    cv::Vec3b* rgb = out.rgb.ptr<cv::Vec3b>(y);
    for (int x = 0; x < W; ++x) {
      const int64_t k0 = key(x, y);
      bool edge = false;
      for (int dy = -1; dy <= 1 && !edge; ++dy)
        for (int dx = -1; dx <= 1 && !edge; ++dx) {
          const int xx = std::clamp(x + dx, 0, W - 1), yy = std::clamp(y + dy, 0, H - 1);
          edge = key(xx, yy) != k0;
        }
      C3 acc = C3::Zero();
      if (!edge || ss == 1) {
        const size_t i = static_cast<size_t>(y) * W + x;
        acc = sample(ray_dir(x, y), centre[i], 1.0f, lit[i]);
      } else {
        const int* items;
        int n_items;
        tile_items(x, y, items, n_items);
        for (int sy = 0; sy < ss; ++sy)
          for (int sx = 0; sx < ss; ++sx) {
            const double u = x + (sx + 0.5) / ss - 0.5, vv = y + (sy + 0.5) / ss - 0.5;
            const V3 D = ray_dir(u, vv);
            acc += sample(D, trace(S.terrain, objs, items, n_items, bins, static_cast<float>(u), static_cast<float>(vv), v.C, D, tmax),
                          1.0f / ss, -1);
          }
        acc /= static_cast<float>(ss * ss);
      }
      for (int c = 0; c < 3; ++c) {
        float val = tone(acc[c] * S.tint[c] * exposure);
        val += sigma * static_cast<float>(gauss_from(hash_key(noise_key, static_cast<uint64_t>(y), static_cast<uint64_t>(x),
                                                              static_cast<uint64_t>(c))));
        rgb[x][c] = static_cast<uchar>(std::clamp(std::lround(val * 255.0f), 0L, 255L));  // R, G, B
      }
    }
  }
  return out;
}

// ---------------------------------------------------------------- lidar

std::vector<double> lidar_elevations_deg() {
  std::vector<double> e;
  for (int i = 0; i < 32; ++i) e.push_back(2.0 - i / 3.0);
  for (int i = 0; i < 32; ++i) e.push_back(-8.83 - i * 0.5);
  return e;
}

std::vector<float> lidar_scan(const Scene& S, int frame, const Eigen::Matrix4d& T_wv, const LidarParams& lp, uint64_t key) {
  const V3 O = T_wv.topRightCorner<3, 1>();
  const Eigen::Matrix3d R = T_wv.topLeftCorner<3, 3>();
  std::vector<Object> objs;
  S.objects_near(O.head<2>(), lp.max_range, frame, objs);
  // Azimuth bins (world azimuth around the lidar), nearest first by horizontal distance.
  const int NB = 720;
  const double bin_w = 2 * kPi / NB;
  std::vector<double> hmin(objs.size());
  std::vector<std::vector<int>> bins(NB);
  for (size_t i = 0; i < objs.size(); ++i) {
    const Object& o = objs[i];
    const double dx = std::max({o.lo.x() - O.x(), 0.0, O.x() - o.hi.x()});
    const double dy = std::max({o.lo.y() - O.y(), 0.0, O.y() - o.hi.y()});
    hmin[i] = std::hypot(dx, dy);
    if (hmin[i] < 1e-9) {
      for (auto& b : bins) b.push_back(static_cast<int>(i));
      continue;
    }
    V3 w[8];
    corners(o, w);
    const double a_ref = std::atan2(w[0].y() - O.y(), w[0].x() - O.x());
    double lo = 0, hi = 0;
    for (int k = 1; k < 8; ++k) {
      double a = std::atan2(w[k].y() - O.y(), w[k].x() - O.x()) - a_ref;
      a = std::remainder(a, 2 * kPi);
      lo = std::min(lo, a);
      hi = std::max(hi, a);
    }
    const int b0 = static_cast<int>(std::floor((a_ref + lo) / bin_w)) - 1, b1 = static_cast<int>(std::floor((a_ref + hi) / bin_w)) + 1;
    for (int b = b0; b <= b1 && b - b0 < NB; ++b) bins[static_cast<size_t>(((b % NB) + NB) % NB)].push_back(static_cast<int>(i));
  }
  for (auto& b : bins)
    std::sort(b.begin(), b.end(), [&](int p, int q) { return hmin[static_cast<size_t>(p)] < hmin[static_cast<size_t>(q)]; });
  Shader sh{S, S.frames.at(static_cast<size_t>(frame)), objs, S.path.pieces_near(O.head<2>(), lp.max_range + 20), {}};

  const auto elev = lidar_elevations_deg();
  const double step = lp.azimuth_step_deg * kPi / 180;
  const double half = std::min(lp.fov_deg, 360.0) * kPi / 360;
  const int n_az = std::max(1, static_cast<int>(std::floor(2 * half / step + 1e-9)));
  std::vector<float> pts;
  pts.reserve(static_cast<size_t>(n_az) * elev.size() * 4 / 2);
  // The scanner spins; points are written in azimuth order, beam by beam.
  for (size_t e = 0; e < elev.size(); ++e) {
    const double el = elev[e] * kPi / 180;
    for (int a = 0; a < n_az; ++a) {
      const double az = half - (a + 0.5) * (2 * half / n_az);  // left to right
      const V3 dl(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
      const V3 D = R * dl;
      double wa = std::atan2(D.y(), D.x());
      int b = static_cast<int>(std::floor(wa / bin_w));
      b = ((b % NB) + NB) % NB;
      TraceResult r;
      r.t = lp.max_range;
      double tg;
      if (S.terrain.intersect(O, D, r.t, tg)) {
        r.t = tg;
        r.obj = -1;
      }
      double t;
      int f;
      V3 l;
      for (int i : bins[static_cast<size_t>(b)]) {
        if (hmin[static_cast<size_t>(i)] >= r.t) break;
        if (intersect(objs[static_cast<size_t>(i)], O, D, 1e-9, r.t, t, f, l)) {
          r.t = t;
          r.obj = i;
          r.face = f;
        }
      }
      if (r.obj == -2) continue;
      const uint64_t k = hash_key(key, e, static_cast<uint64_t>(a));
      const double range = r.t + lp.noise_m * gauss_from(k);
      float refl;
      if (r.obj == -1) {
        refl = sh.ground_reflectance(O + r.t * D);
      } else {
        switch (objs[static_cast<size_t>(r.obj)].mat) {
          case Material::Facade: case Material::Roof: refl = 0.3f; break;
          case Material::CarBody: refl = 0.45f; break;
          case Material::CarCabin: refl = 0.08f; break;
          case Material::Sign: refl = 0.9f; break;
          case Material::Pole: refl = 0.5f; break;
          case Material::Foliage: refl = 0.18f; break;
          case Material::Bark: refl = 0.25f; break;
          default: refl = 0.3f;
        }
      }
      refl = std::clamp(refl + 0.05f * static_cast<float>(gauss_from(k ^ 0x77ull)), 0.0f, 1.0f);
      const V3 p = range * dl;
      pts.push_back(static_cast<float>(p.x()));
      pts.push_back(static_cast<float>(p.y()));
      pts.push_back(static_cast<float>(p.z()));
      pts.push_back(refl);
    }
  }
  return pts;
}

}  // namespace vkdba::data::gen
