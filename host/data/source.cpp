#include "host/data/source.h"

#include <filesystem>
#include <sstream>

#include "host/common/error.h"
#include "host/data/frame_index.h"
#include "host/data/gen/dataset.h"
#include "host/data/odometry.h"
#include "host/data/text.h"

namespace vkdba::data {

namespace fs = std::filesystem;

namespace {

bool is_dir(const fs::path& p) {
  std::error_code ec;
  return fs::is_directory(p, ec);
}
bool is_file(const fs::path& p) {
  std::error_code ec;
  return fs::is_regular_file(p, ec);
}

// --split as a folder: a shipped name or a path.
fs::path split_folder(const std::string& split) {
  if (is_dir(split)) return split;
  if (split.find('/') == std::string::npos && !is_file(split)) return shipped_split(split);
  return "";
}

// The training and validation lists of --split (a folder with train_files.txt, or one file).
void train_lists(DatasetSource& s, const std::string& split) {
  if (is_file(split)) {
    s.train_split = split;
    return;
  }
  const fs::path d = split_folder(split);
  if (d.empty()) fail("--split ", split, ": no such file or folder, and no shipped split of that name");
  if (!is_file(d / "train_files.txt"))
    fail("--split ", split, ": ", (d / "train_files.txt").string(), " does not exist (a training split folder holds ",
         "train_files.txt and optionally val_files.txt)");
  s.train_split = (d / "train_files.txt").string();
  if (is_file(d / "val_files.txt")) s.val_split = (d / "val_files.txt").string();
}

// The depth test list: --test-split FILE, else --split FILE or the folder's test_files.txt.
std::string test_list(const SourceOptions& o, const std::string& fallback) {
  if (!o.test_split.empty()) {
    if (!is_file(o.test_split)) fail("--test-split ", o.test_split, " is not a file");
    return o.test_split;
  }
  const std::string split = o.split.empty() || o.training ? fallback : o.split;
  if (is_file(split)) return split;
  const fs::path d = split_folder(split);
  if (d.empty()) fail("--split ", split, ": no such file or folder, and no shipped split of that name");
  if (!is_file(d / "test_files.txt"))
    fail("--split ", split, ": ", (d / "test_files.txt").string(),
         " does not exist (eval takes a test list: a FILE, or a folder holding test_files.txt such as eigen)");
  return (d / "test_files.txt").string();
}

// Every frame of the training sequences as "seq frame l" lines, from times.txt (no listing).
std::string odometry_train_list(const std::string& root, const std::vector<std::string>& seqs, const std::string& cache) {
  std::string text, name = "odometry_train";
  for (const std::string& q : seqs) {
    name += "_" + q;
    const fs::path times = fs::path(root) / "sequences" / q / "times.txt";
    size_t n = 0;
    if (is_file(times)) n = read_odometry_times(times.string()).size();
    else n = list_odometry_frames(root, q).size();
    for (size_t f = 0; f < n; ++f) text += q + " " + std::to_string(f) + " l\n";
  }
  if (cache.empty()) fail("the odometry training list needs a cache folder (--cache DIR)");
  const std::string path = (fs::path(cache) / (name + ".txt")).string();
  write_text_file(path, text);
  return path;
}

bool static_filter(const SourceOptions& o, bool fallback) {
  return o.static_filter.empty() ? fallback : o.static_filter == "on";
}

}  // namespace

std::vector<std::string> parse_sequences(const std::string& text, const std::string& flag) {
  std::vector<std::string> out;
  std::stringstream ss(text);
  for (std::string item; std::getline(ss, item, ',');) {
    if (item.empty() || item.find_first_of(" /\\.") != std::string::npos)
      fail(flag, " takes sequence names separated by commas (e.g. 09,10), not '", text, "'");
    out.push_back(odometry_sequence_name(item));
  }
  if (out.empty()) fail(flag, " takes sequence names separated by commas (e.g. 09,10), not '", text, "'");
  return out;
}

std::string shipped_splits_dir() {
  std::vector<fs::path> places;
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    const fs::path d = exe.parent_path();
    places = {d / "splits", d.parent_path() / "splits", d.parent_path() / "share" / "vkdba" / "splits"};
  }
#ifdef VKDBA_SOURCE_SPLITS
  places.push_back(VKDBA_SOURCE_SPLITS);
#endif
  for (const fs::path& p : places)
    if (is_file(p / "README.md")) return p.lexically_normal().string();
  return "";
}

std::string shipped_split(const std::string& name) {
  const std::string dir = shipped_splits_dir();
  if (dir.empty()) fail("split '", name, "': the shipped splits/ folder was not found beside the executable");
  const fs::path p = fs::path(dir) / name;
  if (name.empty() || name.find_first_of("/.") != std::string::npos || !is_dir(p)) {
    std::string names;
    for (const auto& e : fs::directory_iterator(dir))
      if (e.is_directory()) names += (names.empty() ? "" : ", ") + e.path().filename().string();
    fail("split '", name, "' is neither a file, a folder nor a shipped split (", names, " in ", dir, ")");
  }
  return p.string();
}

DatasetSource generated_source(const GeneratedDataset& ds) {
  DatasetSource s;
  s.kind = "generated";
  s.root = ds.root;
  s.train_split = ds.train_split;
  s.val_split = ds.val_split;
  s.test_split = ds.test_split;
  s.odometry_root = ds.odometry_root;
  s.odometry_sequences = ds.odometry_sequences;
  s.filter_static = true;
  return s;
}

DatasetSource override_source(DatasetSource s, const SourceOptions& o) {
  if (!o.split.empty() && o.training) {
    s.val_split.clear();
    train_lists(s, o.split);
  }
  if (o.testing) {
    s.test_split = test_list(o, s.test_split);
    if (!o.sequences.empty()) s.odometry_sequences = o.sequences;
  }
  s.filter_static = static_filter(o, s.filter_static);
  return s;
}

DatasetSource disk_source(const SourceOptions& o) {
  DatasetSource s;
  s.kind = o.kind;
  s.root = o.data;
  if (o.data.empty()) fail("--dataset ", o.kind, " needs --data, the dataset's root folder");
  if (!is_dir(o.data)) fail("--data ", o.data, " is not a folder");
  if (o.kind == "kitti") {
    if (o.training) train_lists(s, o.split.empty() ? "eigen_zhou" : o.split);
    if (o.testing) s.test_split = test_list(o, "eigen");
    s.filter_static = static_filter(o, false);  // the shipped lists are already filtered
  } else if (o.kind == "odometry") {
    s.loader_format = "odometry";
    if (!is_dir(fs::path(o.data) / "sequences"))
      fail("--data ", o.data, " has no sequences/ folder (the KITTI odometry layout: sequences/XX, poses/XX.txt)");
    s.odometry_root = o.data;
    if (o.training) {
      const fs::path d = o.split.empty() || o.split == "odom" ? fs::path() : split_folder(o.split);
      if (is_file(o.split) || (!d.empty() && is_file(d / "train_files.txt"))) {
        train_lists(s, o.split);
      } else {
        std::vector<std::string> seqs = o.testing ? std::vector<std::string>{} : o.sequences;
        if (seqs.empty())
          for (int q = 0; q <= 8; ++q) seqs.push_back(odometry_sequence_name(std::to_string(q)));
        s.train_split = odometry_train_list(o.data, seqs, o.cache_dir);
      }
    }
    if (o.testing) s.odometry_sequences = o.sequences.empty() ? std::vector<std::string>{"09", "10"} : o.sequences;
    if (static_filter(o, false)) fail("--static-filter on reads whole KITTI raw or Cityscapes videos, not odometry");
  } else if (o.kind == "cityscapes") {
    s.loader_format = "cityscapes";
    for (const char* sub : {"leftImg8bit_sequence", "camera"})
      if (!is_dir(fs::path(o.data) / sub))
        fail("--data ", o.data, " has no ", sub, "/ folder (the Cityscapes layout: leftImg8bit_sequence/ and camera/)");
    if (!o.split.empty()) {
      if (!is_file(o.split)) fail("--split ", o.split, " is not a file (Cityscapes takes a list of 'city/city_seq frame l' lines)");
      s.train_split = o.split;
    }
    if (o.testing) fail("--dataset cityscapes has no depth ground truth: evaluate with --dataset kitti or odometry");
    s.filter_static = static_filter(o, false);
  } else {
    fail("--dataset ", o.kind, ": expected generated, kitti, odometry or cityscapes");
  }
  return s;
}

}  // namespace vkdba::data
