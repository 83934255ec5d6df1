#pragma once
// The main command's data: which dataset the options name (generated or on disk), the loader
// settings and split indexes that training needs, and the checks of the data options that run
// before anything is generated, computed or written.
#include <string>

#include "host/cli/options.h"
#include "host/data/source.h"
#include "host/eval/infer_io.h"

namespace vkdba::cli {

// --cache, else <run>/cache: indexes, ground truth and filter results (never the dataset).
std::string cache_dir(const Settings& a);

// Refuses bad data options naming the flag: --sequences, --save, --init (no run or a resumed one),
// --static-filter with data that cannot take it, --data of a kind that does not fit.
void check_data_options(const Settings& a);

// The source of the command: the generated dataset (generated or reused in --data at the model's
// size) with the options' lists, or the dataset on disk: the training lists, the test lists or both.
data::DatasetSource dataset_source(const Settings& a, bool training, bool testing);

// Fills tc's loader settings from the source; without the static filter the training and
// validation lists are indexed (build_frame_index: a missing frame is an error naming it, or
// skipped with --skip-missing), and what was found is said on stderr.
void configure_training_data(const Settings& a, const data::DatasetSource& src, train::TrainConfig& tc);

// Every image of the depth test list is there (one parallel pass, a progress bar); else an
// error naming the first few missing files and how many there are.
void check_test_frames(const Settings& a, const data::DatasetSource& src);

// --init RUN: that run's last weights into params, refused naming the run when its model differs.
void load_init_weights(const Settings& a, graph::ParamStore& params);

// --save npy,png16,color as the writers of InferOptions.
void apply_save_list(const std::string& list, eval::InferOptions& io);

}  // namespace vkdba::cli
