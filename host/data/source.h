#pragma once
// Where a command's data lives: the dataset kind, its root, the training, validation and test
// lists, the odometry sequences for pose and the Cityscapes root. The generated dataset fills
// the same description as KITTI raw on disk, so everything after it is one code path.
#include <string>
#include <vector>

namespace vkdba::data {

struct GeneratedDataset;

struct DatasetSource {
  std::string kind = "generated";    // generated | kitti | odometry | cityscapes
  std::string root;                  // what the loader reads (KITTI raw, odometry or Cityscapes root)
  std::string loader_format = "kitti_raw";  // kitti_raw | odometry | cityscapes (LoaderConfig/IndexConfig)
  std::string train_split, val_split;  // files ("" none; Cityscapes: "" = every train frame)
  std::string test_split;            // depth test list on the KITTI raw root ("" none)
  std::string odometry_root;         // pose evaluation ("" none)
  std::vector<std::string> odometry_sequences;
  bool filter_static = false;        // the static filter's default for this data
};

struct SourceOptions {
  std::string kind = "generated", data;
  std::string split;                  // NAME (shipped), DIR or FILE; "" the kind's default
  std::string test_split;             // FILE; overrides split for the depth test list
  std::vector<std::string> sequences;  // odometry sequences; empty: the kind's default
  std::string static_filter;          // "on" | "off" | "" (the kind's default)
  std::string cache_dir;              // where derived lists go (never the dataset)
  // Which lists are wanted. With both (train, then evaluate), --split and --sequences name the
  // training data and the test lists are --test-split's or the defaults.
  bool training = true, testing = false;
};

// The generated dataset as a source (the static filter on: its drives stop).
DatasetSource generated_source(const GeneratedDataset& ds);
// A dataset on disk: kitti (default split eigen_zhou to train, eigen to test), odometry (train
// on sequences 00-08, test 09 and 10), cityscapes (train on leftImg8bit_sequence/train). Fails
// naming the flag and the path when a folder or list is not there.
DatasetSource disk_source(const SourceOptions& o);
// The generated source with the options that override its lists (--split, --test-split,
// --sequences, --static-filter).
DatasetSource override_source(DatasetSource s, const SourceOptions& o);

// The folder of the shipped splits (splits/ beside the executable or in the source tree) and a
// shipped split by name; "" / an Error listing the names when there is none.
std::string shipped_splits_dir();
std::string shipped_split(const std::string& name);

// "09,10" -> {"09", "10"}; each a sequence folder name (numbers padded to 2 digits).
std::vector<std::string> parse_sequences(const std::string& text, const std::string& flag);

}  // namespace vkdba::data
