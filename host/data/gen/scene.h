#pragma once
// The generator's street scenes: a road along a path of straights and arcs, sidewalks, building
// facades at varying setbacks, poles and signs, trees and bushes, parked and moving cars, a sky
// and a sun; a car that drives the road with speed changes, turns and stops. World frame: x
// east, y north, z up, the road on z = 0 (the OXTS convention). All of it follows from
// (SceneParams, seed, frame count); docs/data.md describes the parameters.
#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace vkdba::data::gen {

struct SceneParams {
  // Street cross-section (metres): one lane each way, a parking strip and a sidewalk each side.
  double lane_width = 3.5;
  double parking_width = 2.2;
  double sidewalk_width = 3.0;
  // Path: straights, gentle curves and sharp turns (heading kept within +-90 deg of the start,
  // so the street never crosses itself).
  double straight_min = 35, straight_max = 120;
  double turn_prob = 0.45;                       // a junction is a sharp turn (else a gentle curve)
  double turn_radius_min = 12, turn_radius_max = 25;
  double curve_radius_min = 70, curve_radius_max = 220;
  // Buildings along both sides.
  double setback_min = 0.0, setback_max = 6.0;   // from the back of the sidewalk
  double building_width_min = 8, building_width_max = 26;
  double building_depth_min = 8, building_depth_max = 16;
  double building_height_min = 6, building_height_max = 24;
  double building_gap_prob = 0.15;               // chance of a gap (yard) after a building
  double brick_prob = 0.4;                       // else plaster
  // Street furniture and vegetation.
  double pole_spacing = 26;                      // lamp posts on both sides
  double sign_prob = 0.35;                       // a pole carries a sign plate
  double tree_spacing = 13;
  double tree_prob = 0.55;
  double bush_prob = 0.35;                       // per building front
  // Vehicles.
  double parked_prob = 0.45;                     // per 6 m parking slot
  double oncoming_per_100m = 0.7;                // cars in the opposite lane
  double ahead_per_100m = 0.15;                  // faster cars ahead in our lane
  // The drive.
  double fps = 10;
  double speed_min = 6, speed_max = 13;          // m/s, cruise targets
  double accel = 1.6, decel = 2.6;               // m/s^2
  double lateral_accel = 2.2;                    // speed limit in turns: v^2 * curvature <= this
  double stop_interval_s = 14;                   // mean time between stops
  double stop_min_s = 0.8, stop_max_s = 2.5;     // standing time (frames with no motion)
  int min_stops = 1;                             // at least this many stops in drives of ...
  int min_stop_frames = 100;                     // ... at least this many frames
  // Light: the sun's elevation per drive; clouds and exposure vary along it.
  double sun_elevation_min_deg = 15, sun_elevation_max_deg = 60;
  double cloud_variation = 0.35;                 // sun intensity dips by up to this fraction
  double exposure_variation = 0.2;               // log-exposure wanders by +- this
  double noise_sigma = 0.006;                    // sensor noise (of the [0,1] output)
  // Rendering.
  int supersample = 2;                           // rays per pixel at object and shadow edges: supersample^2
  double max_distance = 300;                     // metres; farther is fog
  std::string texture_dir;                       // optional folder of photos used on some facades
  double photo_texture_prob = 0.5;
  // World variation. On (the default), each drive draws its own street (an alley, a street or a
  // boulevard: lane, parking and sidewalk widths, setbacks), terrain (level or hilly) and camera
  // mount (height and pitch); along it come cross streets, open squares and stretches of dense
  // or empty parking. Off: the classic street above (one cross-section, level, one mount), the
  // same bytes as before these worlds existed. The draws come from their own random stream.
  bool varied = true;
  int street_class = -1;                         // 0 alley, 1 street, 2 boulevard; -1: drawn (30/40/30%)
  double cross_streets_per_100m = 1.0;           // junctions: gaps in the facades with a street behind
  double squares_per_100m = 0.4;                 // open squares: one side's facades 16-36 m back
  double level_prob = 0.25;                      // drives on level ground; the others on hills
  double grade_max = 0.12;                       // bound of the terrain's steepest grade
  double mount_height_range = 0.3;               // camera height varies by +- this between drives (m)
  double mount_pitch_deg = 3.0;                  // and the vehicle's pitch by +- this
};

// Ground height z = sum of three sine waves (two along the drive's first heading, one across);
// all zero on level ground.
struct Terrain {
  double amp[3] = {0, 0, 0}, freq[3] = {0, 0, 0}, phase[3] = {0, 0, 0};
  Eigen::Vector2d dir[3] = {Eigen::Vector2d::UnitX(), Eigen::Vector2d::UnitX(), Eigen::Vector2d::UnitY()};
  double max_grade = 0, max_abs = 0;  // bounds of |gradient| and |height|
  bool level() const { return max_abs == 0; }
  double height(const Eigen::Vector2d& p) const;
  Eigen::Vector2d gradient(const Eigen::Vector2d& p) const;
  Eigen::Vector3d normal(const Eigen::Vector2d& p) const;
  // First t in (0, tmax) where O + t D meets the ground; false when none.
  bool intersect(const Eigen::Vector3d& O, const Eigen::Vector3d& D, double tmax, double& t) const;
};

// A street joining ours from one side: its axis leaves our path at arc length s.
struct CrossStreet {
  double s = 0;
  int side = 1;                                            // +1 left, -1 right
  Eigen::Vector2d p = Eigen::Vector2d::Zero();             // our path's point at s
  Eigen::Vector2d dir = Eigen::Vector2d::UnitX();          // away from our street
  Eigen::Vector2d along = Eigen::Vector2d::UnitY();        // our path's tangent at s
  double half_width = 4, sidewalk = 2, length = 80;
};

// A stretch [s0, s1] of one side whose facades stand far back, the space paved.
struct Square {
  double s0 = 0, s1 = 0;
  int side = 1;
  double setback = 20;
};

// ---------------------------------------------------------------- the road path

struct PathPiece {
  Eigen::Vector2d p0 = Eigen::Vector2d::Zero();
  double h0 = 0;   // heading (radians, 0 = east, counter-clockwise)
  double s0 = 0;   // arc length at the start
  double len = 0;
  double k = 0;    // signed curvature (1/m), 0 = straight, > 0 turns left
  // Derived by RoadPath::add for fast queries.
  Eigen::Vector2d t0 = Eigen::Vector2d::Zero(), l0 = Eigen::Vector2d::Zero();  // tangent and left normal at the start
  Eigen::Vector2d pe = Eigen::Vector2d::Zero(), le = Eigen::Vector2d::Zero();  // end point and its left normal
  Eigen::Vector2d centre = Eigen::Vector2d::Zero();  // arcs: centre of the circle
  double radius = 0, a0 = 0;    // arcs: radius, angle of p0 seen from the centre
  Eigen::Vector4d bounds = Eigen::Vector4d::Zero();  // xmin, ymin, xmax, ymax
};

struct PathPose {
  Eigen::Vector2d p;
  double heading;
  Eigen::Vector2d tangent() const { return {std::cos(heading), std::sin(heading)}; }
  Eigen::Vector2d left() const { return {-std::sin(heading), std::cos(heading)}; }
};

class RoadPath {
 public:
  void start(const Eigen::Vector2d& p, double heading, double s0);
  void add(double len, double curvature);
  double begin() const { return s_begin_; }
  double end() const { return s_end_; }
  PathPose at(double s) const;                     // beyond the ends: straight extrapolation
  Eigen::Vector2d point(double s, double d) const;  // d > 0 left of the path
  double curvature(double s) const;
  // Arc length s and signed lateral offset d of the nearest path point; distance = |d| when the
  // foot lies on the path. pieces: candidate piece indices (all when null).
  double locate(const Eigen::Vector2d& q, double& s, double& d, const std::vector<int>* pieces = nullptr) const;
  const std::vector<PathPiece>& pieces() const { return pieces_; }
  // Indices of pieces passing within r of q.
  std::vector<int> pieces_near(const Eigen::Vector2d& q, double r) const;

 private:
  int piece_at(double s) const;
  std::vector<PathPiece> pieces_;
  double s_begin_ = 0, s_end_ = 0;
};

// ---------------------------------------------------------------- objects

enum class Shape : uint8_t { Box, Cylinder, Ellipsoid };
enum class Material : uint8_t { Facade, Roof, Pole, Sign, CarBody, CarCabin, Foliage, Bark };

struct Object {
  Shape shape = Shape::Box;
  Material mat = Material::Facade;
  Eigen::Vector3d c = Eigen::Vector3d::Zero();  // centre (world)
  double yaw = 0;                               // rotation about z: local x = (cos, sin)
  Eigen::Vector3d h = Eigen::Vector3d::Ones();  // half extents (box), (r, r, half height) (cylinder), radii (ellipsoid)
  double cos_yaw = 1, sin_yaw = 0;
  Eigen::Vector3f color = Eigen::Vector3f::Constant(0.5f), color2 = Eigen::Vector3f::Constant(0.5f);
  uint32_t seed = 0;
  int style = 0;          // material variant
  int photo = -1;         // photo texture index, or -1
  float param[4] = {0, 0, 0, 0};
  float z0 = 0;           // ground height under it (facade and car patterns are relative to it)
  int id = 0;             // unique per object in a scene (>= 1); 0 is the ground
  // Axis-aligned bounds (world), filled by finish().
  Eigen::Vector3d lo = Eigen::Vector3d::Zero(), hi = Eigen::Vector3d::Zero();
  void finish();
};

// A car following the road at constant speed (direction +1 along s, -1 against it).
struct Mover {
  double s0 = 0, speed = 0, d = 0;
  int dir = 1;
  double length = 4.4, width = 1.8;
  Eigen::Vector3f color;
  uint32_t seed = 0;
  int id = 0;  // ids id (body) and id + 1 (cabin)
};

// A car shape (body and cabin boxes) at a ground position and heading, on ground at height z0.
void car_objects(const Eigen::Vector2d& p, double heading, double length, double width, const Eigen::Vector3f& color,
                 uint32_t seed, int id, std::vector<Object>& out, double z0 = 0);

// ---------------------------------------------------------------- the drive

struct FrameState {
  double t = 0;            // seconds from the first frame
  double s = 0;            // arc length of the car
  double speed = 0;        // m/s at this frame
  bool moved = true;       // the car moved since the previous frame (false while standing)
  Eigen::Matrix4d T_world_imu = Eigen::Matrix4d::Identity();
  double sun_intensity = 1, exposure = 1;
};

struct PhotoTexture {
  std::vector<cv::Mat> levels;  // CV_32FC3 linear RGB, level 0 full size, then halved
  float width_m = 10;           // metres covered by the texture's width on a facade
};

struct Scene {
  SceneParams params;
  uint64_t seed = 0;
  RoadPath path;
  std::vector<Object> statics;
  std::vector<Mover> movers;
  std::vector<FrameState> frames;
  Eigen::Vector3d sun_dir;     // towards the sun, unit
  Eigen::Vector3f sun_color, sky_zenith, sky_horizon, tint;
  float cloud_cover = 0.3f;
  std::vector<PhotoTexture> photos;
  Terrain terrain;
  std::vector<CrossStreet> cross_streets;
  std::vector<Square> squares;
  double mount_height = 0.93;  // IMU above the ground (m)
  double mount_pitch = 0;      // the vehicle's static pitch (rad)
  // The cross street whose carriageway (or, with sidewalk, its sidewalks too) holds p, or null.
  const CrossStreet* cross_street_at(const Eigen::Vector2d& p, bool with_sidewalk) const;
  // The square holding the point at arc length s and lateral offset d beyond our sidewalk, or null.
  const Square* square_at(double s, double d) const;
  double road_half_width() const { return params.lane_width + params.parking_width; }
  double sidewalk_outer() const { return road_half_width() + params.sidewalk_width; }

  // Spatial indices over the statics (built by make_scene).
  struct Grid {
    Eigen::Vector2d origin;
    double cell = 16;
    int nx = 0, ny = 0;
    std::vector<int> start, items;  // CSR: cell c holds items[start[c] .. start[c+1])
  };
  Grid ground_grid;  // world XY
  Grid shadow_grid;  // the plane perpendicular to sun_dir, axes shadow_e1, shadow_e2
  Eigen::Vector3d shadow_e1, shadow_e2;

  // All objects (statics near `centre` within `radius`, and the movers at frame f).
  void objects_near(const Eigen::Vector2d& centre, double radius, int frame, std::vector<Object>& out) const;
  void movers_at(int frame, std::vector<Object>& out) const;
};

// Builds the scene for a drive of n_frames. photos: optional textures (shared between drives).
Scene make_scene(const SceneParams& params, uint64_t seed, int n_frames,
                 const std::vector<PhotoTexture>* photos = nullptr);
// Loads every .png/.jpg of a folder as a photo texture (linear RGB, with a mip chain).
std::vector<PhotoTexture> load_photo_textures(const std::string& dir);

}  // namespace vkdba::data::gen
