// vkdba-test: cpu-only
// The generator's varied world: drives differ in street class, terrain and camera mount; cross
// streets and squares open the facades; the ground marcher finds the first crossing; the road
// and the cross streets stay clear; and the mean depth map of some drives predicts other drives
// worse than in the classic street. The classic world keeps its parameters.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>

#include "host/data/gen/dataset.h"
#include "host/data/gen/render.h"
#include "host/data/gen/scene.h"
#include "host/data/rng.h"
#include "host/eval/baselines.h"

using namespace vkdba;
using namespace vkdba::data;

namespace {

// Distance from the path of the nearest point of an object's footprint outline.
double footprint_distance(const gen::Scene& S, const gen::Object& o) {
  double nearest = 1e300, s, d;
  for (int i = 0; i < 16; ++i) {
    Eigen::Vector2d q;
    if (o.shape == gen::Shape::Box) {
      const double a = std::cos(i * M_PI / 8), b = std::sin(i * M_PI / 8), m = std::max(std::abs(a), std::abs(b));
      const Eigen::Vector2d l(a / m * o.h.x(), b / m * o.h.y());
      q = {o.c.x() + o.cos_yaw * l.x() - o.sin_yaw * l.y(), o.c.y() + o.sin_yaw * l.x() + o.cos_yaw * l.y()};
    } else {
      q = {o.c.x() + o.h.x() * std::cos(i * M_PI / 8), o.c.y() + o.h.y() * std::sin(i * M_PI / 8)};
    }
    nearest = std::min(nearest, S.path.locate(q, s, d));
  }
  return nearest;
}

gen::Scene scene(uint64_t seed, bool varied, int frames = 20) {
  gen::SceneParams p;
  p.varied = varied;
  return gen::make_scene(p, seed, frames);
}

}  // namespace

TEST(Worlds, DrivesDifferInStreetTerrainAndMount) {
  double outer_lo = 1e9, outer_hi = 0, mount_lo = 1e9, mount_hi = 0, pitch_lo = 1e9, pitch_hi = -1e9;
  double facade_lo = 1e9, facade_hi = 0;
  int level = 0, hilly = 0, cross = 0, squares = 0;
  for (uint64_t seed = 1; seed <= 16; ++seed) {
    const gen::Scene S = scene(seed, true);
    outer_lo = std::min(outer_lo, S.sidewalk_outer());
    outer_hi = std::max(outer_hi, S.sidewalk_outer());
    mount_lo = std::min(mount_lo, S.mount_height);
    mount_hi = std::max(mount_hi, S.mount_height);
    pitch_lo = std::min(pitch_lo, S.mount_pitch);
    pitch_hi = std::max(pitch_hi, S.mount_pitch);
    cross += static_cast<int>(S.cross_streets.size());
    squares += static_cast<int>(S.squares.size());
    if (S.terrain.level()) {
      ++level;
    } else {
      ++hilly;
      EXPECT_GT(S.terrain.max_grade, 0.02);
      EXPECT_LE(S.terrain.max_grade, S.params.grade_max + 1e-12);
    }
    // Facades the car passes close by (near the start of the drive, where it is).
    for (const auto& o : S.statics)
      if (o.mat == gen::Material::Facade && (o.c.head<2>() - S.path.at(0).p).norm() < 150) {
        const double dist = footprint_distance(S, o);
        facade_lo = std::min(facade_lo, dist);
        facade_hi = std::max(facade_hi, dist);
      }
    // The car rides on the ground at its mount height (plus a bounce of +-6 mm).
    for (const auto& f : S.frames) {
      const Eigen::Vector2d p = f.T_world_imu.topRightCorner<2, 1>();
      EXPECT_NEAR(f.T_world_imu(2, 3) - S.terrain.height(p), S.mount_height, 0.007) << "seed " << seed;
    }
  }
  EXPECT_LT(outer_lo, 5.5);   // alleys
  EXPECT_GT(outer_hi, 10.0);  // boulevards
  EXPECT_LT(facade_lo, 5.0);
  EXPECT_GT(facade_hi, 30.0);  // squares
  EXPECT_GT(mount_hi - mount_lo, 0.3);
  EXPECT_GT((pitch_hi - pitch_lo) * 180 / M_PI, 2.0);
  EXPECT_GE(level, 1);
  EXPECT_GE(hilly, 8);
  EXPECT_GE(cross, 8);
  EXPECT_GE(squares, 4);
}

TEST(Worlds, ClassicKeepsTheOldStreet) {
  const gen::SceneParams p0;
  const gen::Scene S = scene(3, false);
  EXPECT_EQ(S.params.lane_width, p0.lane_width);
  EXPECT_EQ(S.params.sidewalk_width, p0.sidewalk_width);
  EXPECT_EQ(S.params.setback_max, p0.setback_max);
  EXPECT_TRUE(S.terrain.level());
  EXPECT_TRUE(S.cross_streets.empty());
  EXPECT_TRUE(S.squares.empty());
  for (const auto& f : S.frames) EXPECT_NEAR(f.T_world_imu(2, 3), 0.93, 0.007);
}

// The marcher's hit against dense sampling of the height above the ground along the ray.
TEST(Worlds, GroundMarcherFindsTheFirstCrossing) {
  gen::Scene S;
  for (uint64_t seed = 1; S.terrain.level(); ++seed) S = scene(seed, true, 2);
  const gen::Terrain& T = S.terrain;
  Rng rng(11);
  int hits = 0, misses = 0;
  for (int i = 0; i < 300; ++i) {
    const Eigen::Vector2d p(rng.uniform(-200, 200), rng.uniform(-200, 200));
    const Eigen::Vector3d O(p.x(), p.y(), T.height(p) + rng.uniform(0.5, 3.0));
    const double az = rng.uniform(0, 2 * M_PI), el = rng.uniform(-0.3, 0.05);
    const Eigen::Vector3d D = Eigen::Vector3d(std::cos(az), std::sin(az), std::tan(el)) * rng.uniform(0.8, 1.3);
    auto f = [&](double t) { return O.z() + t * D.z() - T.height(O.head<2>() + t * D.head<2>()); };
    double t = -1;
    const bool hit = T.intersect(O, D, 300, t);
    // First sign change on a 1 cm grid.
    double first = -1;
    for (double u = 0.01; u < 300; u += 0.01)
      if (f(u) <= 0) {
        first = u;
        break;
      }
    if (first < 0) {
      EXPECT_FALSE(hit) << i;
      ++misses;
      continue;
    }
    ++hits;
    ASSERT_TRUE(hit) << i << ": the ground is crossed at " << first;
    EXPECT_NEAR(t, first, 0.011 + 1e-9) << i;
    EXPECT_LT(std::abs(f(t)), 1e-6 * (1 + t)) << i;
  }
  EXPECT_GT(hits, 150);
  EXPECT_GT(misses, 10);
  // Level ground: the plane.
  gen::Terrain flat;
  double t = 0;
  ASSERT_TRUE(flat.intersect(Eigen::Vector3d(0, 0, 2), Eigen::Vector3d(1, 0, -0.5), 100, t));
  EXPECT_DOUBLE_EQ(t, 4.0);
  EXPECT_FALSE(flat.intersect(Eigen::Vector3d(0, 0, 2), Eigen::Vector3d(1, 0, 0.1), 100, t));
}

// Nothing but poles, signs and overhanging crowns stands on our road, and nothing at all on a
// cross street's carriageway.
TEST(Worlds, RoadsStayClear) {
  for (uint64_t seed = 1; seed <= 8; ++seed) {
    const gen::Scene S = scene(seed, true);
    for (const auto& o : S.statics) {
      if (o.mat == gen::Material::Pole || o.mat == gen::Material::Sign) continue;
      if (o.mat == gen::Material::Foliage && o.c.z() - o.h.z() - S.terrain.height(o.c.head<2>()) > 1.8) continue;
      const double dist = footprint_distance(S, o);
      if (o.mat == gen::Material::Facade) EXPECT_GT(dist, S.sidewalk_outer() - 0.1) << "seed " << seed << " building " << o.id;
      else if (o.mat == gen::Material::CarBody || o.mat == gen::Material::CarCabin) EXPECT_GT(dist, S.params.lane_width - 0.3);
      else EXPECT_GT(dist, S.road_half_width()) << "seed " << seed << " object " << o.id;
      EXPECT_EQ(S.cross_street_at(o.c.head<2>(), false), nullptr) << "seed " << seed << " object " << o.id << " on a cross street";
    }
  }
}

// The point of the varied world: the training drives' mean depth map (the best constant) is a
// worse predictor of other drives than in the classic street.
TEST(Worlds, TheMeanDepthMapPredictsVariedDrivesWorse) {
  const KittiCalib calib = make_kitti_calib(32, 96);
  auto score = [&](bool varied) {
    auto depths = [&](uint64_t first_seed) {
      std::vector<cv::Mat> out;
      for (uint64_t seed = first_seed; seed < first_seed + 6; ++seed) {
        const gen::Scene S = scene(seed, varied, 30);
        for (int f : {4, 14, 24})
          out.push_back(gen::render_view(S, f, gen::kitti_camera(calib, S.frames[f].T_world_imu, 2), 1).depth);
      }
      return out;
    };
    std::vector<cv::Mat> train = depths(100), test = depths(200);
    for (cv::Mat& d : train) d.setTo(cv::Scalar(80.0), d == 0);  // sky: far
    const cv::Mat mean = eval::mean_depth_map(train);
    return eval::evaluate_depth(test, std::vector<cv::Mat>(test.size(), mean), eval::DepthEvalOptions{}).mean.abs_rel;
  };
  const double classic = score(false), varied = score(true);
  std::printf("mean depth map abs_rel: classic %.3f, varied %.3f\n", classic, varied);
  EXPECT_GT(varied, classic + 0.05);
}
