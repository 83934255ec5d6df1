// vkdba_baselines: what a depth network must beat on a KITTI-layout dataset, scored exactly as
// `vkdba eval` scores the network (lidar ground truth, Garg crop, median scaling, 80 m cap):
// the flat map and the training split's mean depth map.
//
//   vkdba_baselines --data DIR [--source auto|exact|lidar] [--flat-size HxW] [--json FILE]
//
// DIR holds splits/train_files.txt and splits/test_files.txt (e.g. vkdba_generate --default).
#include <CLI/CLI.hpp>
#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>

#include "host/common/error.h"
#include "host/data/image_io.h"
#include "host/data/kitti_raw.h"
#include "host/data/split.h"
#include "host/eval/baselines.h"

namespace fs = std::filesystem;
using namespace vkdba;

int main(int argc, char** argv) {
  std::string data_dir, source = "auto", flat_size, json_out, train_split, test_split;
  CLI::App app{"vkdba_baselines: the flat-map and mean-depth-map baselines of a dataset's test split"};
  app.add_option("--data", data_dir, "dataset root (KITTI raw layout with splits/)")->required();
  app.add_option("--train-split", train_split, "training split (default DATA/splits/train_files.txt)");
  app.add_option("--test-split", test_split, "test split (default DATA/splits/test_files.txt)");
  app.add_option("--source", source, "depth of the training frames: exact (renderer), lidar, auto")->capture_default_str();
  app.add_option("--flat-size", flat_size, "size of the flat map, HxW (default: the test images' size)");
  app.add_option("--json", json_out, "also write both results as JSON");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  try {
    if (train_split.empty()) train_split = (fs::path(data_dir) / "splits" / "train_files.txt").string();
    if (test_split.empty()) test_split = (fs::path(data_dir) / "splits" / "test_files.txt").string();
    const auto src = static_cast<eval::DepthSource>(choice("--source", source, std::array{"exact", "lidar", "auto"}));
    const auto test = data::read_split(test_split);
    cv::Size fs_size = data::image_size(data::kitti_image_path((fs::path(data_dir) / test.front().folder).string(),
                                                               test.front().cam(), test.front().frame));
    if (!flat_size.empty()) {
      int h = 0, w = 0;
      if (std::sscanf(flat_size.c_str(), "%dx%d", &h, &w) != 2 || h <= 0 || w <= 0)
        fail("--flat-size takes HxW (e.g. 64x192), not '", flat_size, "'");
      fs_size = cv::Size(w, h);
    }
    eval::SplitEvalOptions so;
    so.progress = false;
    const eval::DepthEvalResult flat = eval::flat_depth_baseline(data_dir, test_split, fs_size.height, fs_size.width, so);
    const eval::MeanDepthBaseline mean = eval::mean_depth_baseline(data_dir, train_split, test_split, src, so);
    std::printf("%zu test images (%s), mean depth map of %lld training frames (%s depth)\n", test.size(),
                test_split.c_str(), static_cast<long long>(mean.mean.frames), eval::depth_source_name(mean.mean.source));
    std::printf("flat depth map:\n%s", eval::format_depth_table(flat).c_str());
    std::printf("mean depth map:\n%s", eval::format_depth_table(mean.result).c_str());
    // Per test drive: where a constant does well and where it does not.
    std::map<std::string, std::array<double, 3>> drives;  // flat sum, mean sum, count
    for (size_t i = 0; i < test.size() && i < mean.result.per_image.size(); ++i) {
      auto& d = drives[test[i].folder];
      d[0] += flat.per_image[i].abs_rel;
      d[1] += mean.result.per_image[i].abs_rel;
      d[2] += 1;
    }
    std::printf("abs_rel per test drive (flat map, mean depth map):\n");
    for (const auto& [name, d] : drives)
      std::printf("  %s  %3.0f frames  %.3f  %.3f\n", name.c_str(), d[2], d[0] / d[2], d[1] / d[2]);
    if (!json_out.empty()) {
      nlohmann::json j = {{"flat_baseline", eval::to_json(flat)},
                          {"mean_depth_baseline", eval::to_json(mean.result)},
                          {"mean_depth_source", eval::depth_source_name(mean.mean.source)},
                          {"mean_depth_frames", mean.mean.frames}};
      std::ofstream(json_out) << j.dump(2) << "\n";
    }
  } catch (const Error& e) {
    std::fprintf(stderr, "vkdba_baselines: %s\n", e.what());
    return 1;
  }
  return 0;
}
