#include "host/cli/dataset_setup.h"

#include <cstdio>
#include <filesystem>
#include <memory>
#include <sstream>

#include "host/common/error.h"
#include "host/data/frame_index.h"
#include "host/data/gen/dataset.h"
#include "host/train/checkpoint.h"

namespace vkdba::cli {

namespace fs = std::filesystem;

namespace {

data::SourceOptions source_options(const Settings& a, bool training, bool testing) {
  data::SourceOptions o;
  o.kind = a.dataset;
  o.data = a.data;
  o.split = a.split;
  o.test_split = a.test_split;
  if (!a.sequences.empty()) o.sequences = data::parse_sequences(a.sequences, "--sequences");
  o.static_filter = a.static_filter;
  o.cache_dir = cache_dir(a);
  o.training = training;
  o.testing = testing;
  return o;
}

std::shared_ptr<const data::FrameIndex> index_of(const Settings& a, const data::DatasetSource& src,
                                                 const train::TrainConfig& tc, const std::string& split) {
  data::IndexConfig ic;
  ic.format = src.loader_format;
  ic.root = src.root;
  ic.split_file = split;
  ic.snippet = tc.model.sources + 1;
  ic.frame_stride = tc.data.frame_stride;
  ic.skip_missing = a.skip_missing;
  ic.cache_dir = cache_dir(a);
  ic.threads = std::max(4, tc.data.threads);  // waiting on the file system, not computing
  ic.progress = a.train.progress;
  auto index = std::make_shared<data::FrameIndex>(data::build_frame_index(ic));
  std::fprintf(stderr, "vkdba: %s: %zu entries, %zu with neighbours outside their video left out%s", split.c_str(),
               index->entries, index->past_end, index->from_cache ? " (index from the cache)" : "");
  if (index->skipped)
    std::fprintf(stderr, "; --skip-missing: %zu entries left out for %zu missing frames (the first: %s)", index->skipped,
                 index->missing.size(), index->missing.front().c_str());
  std::fprintf(stderr, "\n");
  return index;
}

}  // namespace

std::string cache_dir(const Settings& a) { return a.cache.empty() ? (fs::path(a.run) / "cache").string() : a.cache; }

void check_data_options(const Settings& a) {
  if (!a.sequences.empty()) data::parse_sequences(a.sequences, "--sequences");
  eval::InferOptions io;
  apply_save_list(a.save, io);
  std::error_code ec;
  if (!a.init.empty()) {
    if (a.train.resume) fail("--init starts a new run from another run's weights; --resume continues this one: not both");
    if (!fs::is_regular_file(fs::path(a.init) / "checkpoint.safetensors", ec))
      fail("--init ", a.init, ": no checkpoint (", (fs::path(a.init) / "checkpoint.safetensors").string(), ")");
  }
  if (a.dataset != "generated" && a.data_seed)
    fail("--data-seed sets the generated dataset; --dataset ", a.dataset, " reads one on disk");
  if (a.dataset != "generated" && (a.train_drives || a.drive_frames))
    fail(a.train_drives ? "--train-drives" : "--drive-frames", " sets the generated dataset; --dataset ", a.dataset,
         " reads one on disk");
  // The cache may not be inside the dataset: it may be read-only, and nothing is written there.
  if (a.dataset != "generated" && !a.data.empty()) {
    const fs::path data = fs::weakly_canonical(fs::absolute(a.data), ec);
    const fs::path cache = fs::weakly_canonical(fs::absolute(cache_dir(a)), ec);
    const auto mis = std::mismatch(data.begin(), data.end(), cache.begin(), cache.end());
    if (mis.first == data.end())
      fail("--cache ", cache_dir(a), " is inside the dataset --data ", a.data, ": nothing is written into a dataset");
  }
}

data::DatasetSource dataset_source(const Settings& a, bool training, bool testing) {
  const data::SourceOptions o = source_options(a, training, testing);
  if (a.dataset != "generated") return data::disk_source(o);
  const model::ModelConfig& m = a.train.model;
  // The generator reuses a dataset it wrote before with the same configuration.
  data::GenerateConfig cfg = data::default_dataset_config(a.data, a.data_seed.value_or(a.train.seed), m.height, m.width);
  cfg.scene.varied = a.world == "varied";
  if (a.train_drives) cfg.drives = a.train_drives;
  if (a.drive_frames) cfg.frames = a.drive_frames;
  return data::override_source(data::generated_source(data::generate_or_reuse(cfg)), o);
}

void configure_training_data(const Settings& a, const data::DatasetSource& src, train::TrainConfig& tc) {
  tc.data.root = src.root;
  tc.data.format = src.loader_format;
  tc.data.split_file = src.train_split;
  tc.data.filter_static = src.filter_static;
  tc.data.cache_dir = cache_dir(a);
  tc.val_split = src.val_split;
  if (src.filter_static && src.loader_format == "odometry")
    fail("--static-filter on reads whole KITTI raw or Cityscapes videos, not odometry sequences");
  // Cityscapes has no split to index (every sequence frame of the train folder is a centre),
  // and the static filter needs every frame of a video.
  if (src.filter_static || src.loader_format == "cityscapes") return;
  tc.data.index = index_of(a, src, tc, src.train_split);
  if (!tc.val_split.empty()) tc.val_index = index_of(a, src, tc, tc.val_split);
}

void check_test_frames(const Settings& a, const data::DatasetSource& src) {
  data::IndexConfig ic;
  ic.root = src.root;
  ic.split_file = src.test_split;
  ic.snippet = 1;
  ic.mention_skip = false;  // a test list is scored whole
  ic.threads = 4;  // waiting on the file system, not computing
  ic.progress = a.train.progress;
  data::build_frame_index(ic);
}

void load_init_weights(const Settings& a, graph::ParamStore& params) {
  const std::string ckpt = (fs::path(a.init) / "checkpoint.safetensors").string();
  try {
    train::load_weights(ckpt, params, a.train.model.to_metadata(), false);
  } catch (const Error& e) {
    fail("--init ", a.init, ": its weights do not fit this model: ", e.what());
  }
  std::fprintf(stderr, "vkdba: starting from the weights of %s\n", ckpt.c_str());
}

void apply_save_list(const std::string& list, eval::InferOptions& io) {
  io.write_npy = io.write_png16 = io.write_color = false;
  std::stringstream ss(list);
  bool any = false;
  for (std::string item; std::getline(ss, item, ',');) {
    if (item == "npy") io.write_npy = true;
    else if (item == "png16") io.write_png16 = true;
    else if (item == "color") io.write_color = true;
    else fail("--save takes a list of npy, png16 and color separated by commas, not '", list, "'");
    any = true;
  }
  if (!any) fail("--save takes a list of npy, png16 and color separated by commas, not '", list, "'");
}

}  // namespace vkdba::cli
