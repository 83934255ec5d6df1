#pragma once
// The files of a split's snippets, found from the split alone: for every entry the centre and
// its neighbours (frame +- k * stride) are resolved to .png or .jpg by asking for those files,
// in parallel, never by listing a drive. A video's frame count comes from its timestamps file
// (KITTI raw image_0c/timestamps.txt, odometry times.txt), so a neighbour past either end of a
// video drops the snippet, and a file missing inside it is a missing frame. The result can be
// cached in a folder of its own (never inside the dataset, which may be read-only).
#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

namespace vkdba::data {

struct IndexConfig {
  // "kitti_raw": root/<date>/<drive>/image_0c/data/<10 digits>, K from the date's calibration.
  // "odometry": root/sequences/<NN>/image_c/<6 digits>, K from the sequence's calib.txt, and a
  // split folder is a sequence number ("9" and "09" name the same one).
  std::string format = "kitti_raw";
  std::string root, split_file;
  int snippet = 3, frame_stride = 1;
  bool skip_missing = false;  // train on the snippets that have all their frames
  bool mention_skip = true;   // the error on a missing frame names --skip-missing
  std::string cache_dir;      // "": no cache
  int threads = 2;
  bool progress = true;
};

// One monocular video of the split. paths is dense in frame numbers from first_frame, with ""
// for the frames no snippet uses, so a snippet's neighbours are its centre's index +- stride.
struct IndexClip {
  std::string name;  // the split's folder
  char side = 'l';
  int64_t first_frame = 0;
  std::vector<std::string> paths;
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();  // at the clip's image size
  std::vector<std::pair<int64_t, std::string>> centres;  // frame number, the entry's id
};

struct FrameIndex {
  std::vector<IndexClip> clips;
  size_t entries = 0;       // lines of the split
  size_t skipped = 0;       // entries left out for a missing frame (--skip-missing)
  size_t past_end = 0;      // entries whose neighbours fall outside their video
  std::vector<std::string> missing;  // every missing file (the first ones with skip_missing)
  std::string cache_file;   // where the index was read from or written to ("" without a cache)
  bool from_cache = false;
};

// Fails on a missing frame naming the first few missing files and how many there are (unless
// skip_missing), or when no snippet is left.
FrameIndex build_frame_index(const IndexConfig& cfg);

// An odometry split folder ("9", "09") as the sequence folder name ("09").
std::string odometry_sequence_name(const std::string& folder);

}  // namespace vkdba::data
