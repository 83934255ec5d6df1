// Generates a synthetic street-scene dataset in the KITTI raw, KITTI odometry and (optionally)
// Cityscapes formats, with Eigen-style split lists and the renderer's exact depth and poses.
// docs/data.md describes the layout and every scene parameter.
//
//   vkdba_generate --out DIR [--seed N] [--height H] [--width W] [--drives N] [--frames N]
//                  [--test-drives N] [--test-frames N] [--odometry-sequences 09,10] ...
#include <CLI/CLI.hpp>
#include <array>
#include <cstdio>
#include <sstream>

#include "host/common/error.h"
#include "host/data/gen/dataset.h"

int main(int argc, char** argv) {
  vkdba::data::GenerateConfig c;
  vkdba::data::gen::SceneParams& s = c.scene;
  std::string odo = "09";
  bool quiet = false, kitti_size = false;
  CLI::App app{"vkdba_generate: renders street scenes driven through by a car and writes them as KITTI raw "
               "(stereo images, 64-beam lidar, OXTS, calibration), KITTI odometry and Cityscapes, with split "
               "lists and exact ground truth."};
  app.add_option("--out", c.out, "output folder (the dataset root)")->required();
  app.add_option("--seed", c.seed, "random seed; the same seed gives the same dataset")->capture_default_str();
  app.add_option("--height", c.height, "image height")->capture_default_str();
  app.add_option("--width", c.width, "image width")->capture_default_str();
  app.add_flag("--kitti-size", kitti_size, "KITTI's own image size, 375x1242 (overrides --height/--width)");
  app.add_option("--drives", c.drives, "training drives")->capture_default_str();
  app.add_option("--frames", c.frames, "frames per training drive")->capture_default_str();
  app.add_option("--test-drives", c.test_drives, "test drives (the Eigen-style test list)")->capture_default_str();
  app.add_option("--test-frames", c.test_frames, "frames per test drive")->capture_default_str();
  app.add_option("--test-list", c.test_list_per_drive, "test-list entries per test drive")->capture_default_str();
  app.add_option("--val-fraction", c.val_fraction, "fraction of training frames listed for validation")->capture_default_str();
  app.add_option("--odometry-sequences", odo, "comma-separated odometry sequence names (empty for none)")->capture_default_str();
  app.add_option("--odometry-frames", c.odometry_frames, "frames per odometry sequence")->capture_default_str();
  app.add_option("--cityscapes-sequences", c.cityscapes_sequences, "30-frame Cityscapes sequences")->capture_default_str();
  app.add_option("--date", c.date, "KITTI date folder")->capture_default_str();
  app.add_option("--lidar-fov", c.lidar_fov_deg, "horizontal lidar field in degrees (360 = full sweep)")->capture_default_str();
  app.add_option("--lidar-step", c.lidar_azimuth_step_deg, "lidar azimuth step in degrees (0 = automatic)")->capture_default_str();
  app.add_option("--lidar-noise", c.lidar_noise_m, "lidar range noise (m, standard deviation)")->capture_default_str();
  bool no_lidar = false;
  app.add_flag("--no-lidar", no_lidar, "do not write velodyne_points");
  app.add_option("--threads", c.threads, "render threads (0 = all cores)")->capture_default_str();
  app.add_flag("--quiet", quiet, "no progress bar");
  app.add_flag("--force", c.force, "write into a non-empty folder that the generator did not make");
  // Scene parameters.
  app.add_option("--supersample", s.supersample, "rays per pixel side (2 = 4 rays per pixel)")->capture_default_str();
  app.add_option("--texture-dir", s.texture_dir, "folder of photos used as facade textures");
  app.add_option("--photo-prob", s.photo_texture_prob, "share of facades textured by photos")->capture_default_str();
  app.add_option("--speed-min", s.speed_min, "slowest cruise speed (m/s)")->capture_default_str();
  app.add_option("--speed-max", s.speed_max, "fastest cruise speed (m/s)")->capture_default_str();
  app.add_option("--stop-interval", s.stop_interval_s, "mean seconds between stops")->capture_default_str();
  app.add_option("--min-stops", s.min_stops, "stops at least in drives of 40 frames or more")->capture_default_str();
  app.add_option("--turn-prob", s.turn_prob, "chance that a junction is a sharp turn")->capture_default_str();
  app.add_option("--parked-prob", s.parked_prob, "chance of a parked car per parking slot")->capture_default_str();
  app.add_option("--oncoming", s.oncoming_per_100m, "oncoming cars per 100 m of road")->capture_default_str();
  app.add_option("--tree-prob", s.tree_prob, "chance of a tree per sidewalk slot")->capture_default_str();
  app.add_option("--setback-max", s.setback_max, "largest building setback from the sidewalk (m)")->capture_default_str();
  app.add_option("--noise", s.noise_sigma, "sensor noise (standard deviation of [0,1] pixel values)")->capture_default_str();
  app.add_option("--exposure-variation", s.exposure_variation, "log-exposure wander along a drive")->capture_default_str();
  std::string world = "varied";
  app.add_option("--world", world,
                 "varied: each drive its own street class, terrain and camera mount, with cross streets and "
                 "squares; classic: one level street, the same mount")
      ->capture_default_str();
  bool main_dataset = false;
  app.add_flag("--default", main_dataset,
               "the main command's dataset (generate_default_dataset) at --seed, --height, --width and --world; "
               "the other size and count options are ignored");
  app.footer("Example: vkdba_generate --out data_cache/kitti --seed 1 --drives 3 --frames 50\n"
             "Layout and parameters: docs/data.md");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  if (kitti_size) {
    c.height = 375;
    c.width = 1242;
  }
  c.write_lidar = !no_lidar;
  c.progress = !quiet;
  try {
    s.varied = vkdba::choice("--world", world, std::array{"classic", "varied"}) == 1;
  } catch (const vkdba::Error& e) {
    std::fprintf(stderr, "vkdba_generate: %s\n", e.what());
    return 1;
  }
  if (main_dataset) {
    vkdba::data::GenerateConfig d = vkdba::data::default_dataset_config(c.out, c.seed, c.height, c.width);
    d.scene.varied = s.varied;
    d.threads = c.threads;
    d.progress = c.progress;
    d.force = c.force;
    c = d;
  }
  c.odometry_sequences.clear();
  std::stringstream ss(odo);
  for (std::string item; std::getline(ss, item, ',');)
    if (!item.empty()) c.odometry_sequences.push_back(item);
  try {
    const auto d = vkdba::data::generate_dataset(c);
    std::printf("wrote %s\n  KITTI raw: %zu training drives, %zu test drives under %s/%s\n", d.root.c_str(),
                d.train_drives.size(), d.test_drives.size(), d.root.c_str(), c.date.c_str());
    std::printf("  splits: %s, %s, %s\n", d.train_split.c_str(), d.val_split.c_str(), d.test_split.c_str());
    if (!d.odometry_sequences.empty()) std::printf("  odometry: %s (%zu sequences)\n", d.odometry_root.c_str(), d.odometry_sequences.size());
    if (!d.cityscapes_root.empty()) std::printf("  cityscapes: %s\n", d.cityscapes_root.c_str());
  } catch (const vkdba::Error& e) {
    std::fprintf(stderr, "vkdba_generate: %s\n", e.what());
    return 1;
  }
  return 0;
}
