#pragma once
// Writes generated drives in the field's on-disk formats: KITTI raw (date folder with the three
// calibration files; drives with image_02, image_03, velodyne_points, oxts, timestamps), KITTI
// odometry (sequences/XX, poses/XX.txt), Cityscapes sequences (optional), split lists, and the
// exact ground truth of the renderer for tests (<drive>/exact/). docs/data.md has the layout.
#include <cstdint>
#include <string>
#include <vector>

#include "host/data/gen/scene.h"
#include "host/data/kitti_calib.h"

namespace vkdba::data {

struct GenerateConfig {
  std::string out;                 // dataset root
  uint64_t seed = 0;
  int height = 64, width = 192;    // KITTI image size (375 x 1242 is KITTI's own)
  int drives = 2;                  // training drives
  int frames = 100;                // frames per training drive
  int test_drives = 1;             // drives listed in the Eigen-style test list
  int test_frames = 80;            // frames per test drive
  int test_list_per_drive = 8;     // test-list entries per test drive
  double val_fraction = 0.1;       // of the training frames, listed in val_files.txt instead
  std::vector<std::string> odometry_sequences = {"09"};
  int odometry_frames = 60;
  int cityscapes_sequences = 0;    // 30-frame sequences at 17 Hz, images width x width/2
  std::string date = "2011_09_26";
  bool write_lidar = true;
  double lidar_fov_deg = 360;      // horizontal field of the simulated lidar (forward-centred)
  double lidar_azimuth_step_deg = 0;  // 0: max(0.18, the image's horizontal pixel angle)
  double lidar_noise_m = 0.02;
  int threads = 0;                 // 0: all hardware threads
  bool progress = true;            // a progress bar on stderr
  bool force = false;              // write into a non-empty folder not made by the generator
  gen::SceneParams scene;
};

struct GeneratedDataset {
  std::string root;
  std::string train_split, val_split, test_split;  // split files (lines relative to root)
  std::string odometry_root;                       // holds sequences/ and poses/
  std::vector<std::string> odometry_sequences;
  std::string cityscapes_root;                     // empty when none were written
  std::vector<std::string> train_drives, test_drives;  // "date/drive" folders
  bool cached = false;                             // true when an existing dataset was reused
};

// The KITTI 2011_09_26 rig with the rectified intrinsics scaled to width x height (square
// pixels: fx = fy = 721.5377 * width / 1242; principal point by the pixel-centre rule), every
// value rounded to the digits the calibration files print.
KittiCalib make_kitti_calib(int height, int width);

// Drive folder names: test drives take 0002, 0004, ...; training drives the other numbers.
std::string drive_folder(const std::string& date, int number);

GeneratedDataset generate_dataset(const GenerateConfig& cfg);

// The marker written last; its text describes the configuration.
std::string generation_marker(const GenerateConfig& cfg);
constexpr const char* kMarkerFile = ".vkdba_generated";

// The main command's small dataset, in the varied world: 16 training drives of 13 frames (too
// short to stop), 10 test drives (0002, 0004, ..., 0020) of 14 frames with 10 test-list entries
// each (100 test frames), odometry sequence 09 (60 frames) and one Cityscapes sequence, lidar
// over the front 120 degrees. Reused when the marker of the same configuration is present.
GenerateConfig default_dataset_config(const std::string& root, uint64_t seed, int height, int width);
GeneratedDataset generate_default_dataset(const std::string& root, uint64_t seed = 0, int height = 64,
                                          int width = 192);
// generate_dataset(cfg), unless cfg.out holds a dataset of the same configuration (its marker):
// then that one is returned with cached = true. Replacing another configuration says so on stderr.
GeneratedDataset generate_or_reuse(const GenerateConfig& cfg);

// The paths of a dataset written with cfg (nothing is generated).
GeneratedDataset dataset_paths(const GenerateConfig& cfg);

// The scenes generate_dataset renders (for tests that need the geometry): KITTI raw drive
// <number> of `frames` frames, and an odometry sequence.
gen::Scene raw_drive_scene(const GenerateConfig& cfg, int drive_number, int frames);
gen::Scene odometry_scene(const GenerateConfig& cfg, const std::string& name);

}  // namespace vkdba::data
