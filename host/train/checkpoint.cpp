#include "host/train/checkpoint.h"

#include <charconv>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <limits>
#include <sstream>

namespace vkdba::train {

// Version 2 carries checksums (safetensors "crc32"); version 1 predates them.
static const char* const kFormat = "vkdba-checkpoint-2";
static const char* const kFormatUnchecked = "vkdba-checkpoint-1";

static std::string num(double v) {
  std::ostringstream os;
  os.precision(17);
  os << v;
  return os.str();
}

void check_finite(const TensorFile& f, const std::string& what) {
  for (const auto& [name, t] : f.tensors) {
    size_t bad = 0, first = 0;
    for (size_t i = t.data.size(); i-- > 0;)
      if (!std::isfinite(t.data[i])) ++bad, first = i;
    if (bad)
      fail(what, ": tensor '", name, "' holds ", bad, " non-finite values of ", t.data.size(), " (the first, ",
           t.data[first], ", at index ", first, ")");
  }
}

void save_checkpoint(const std::string& path, const graph::ParamStore& params, const TrainState& st,
                     const std::map<std::string, std::string>& config) {
  TensorFile f;
  params.save_to(f, true);
  check_finite(f, "not writing checkpoint " + path + " (the one there, if any, is kept)");
  f.metadata = config;
  f.metadata["format"] = kFormat;
  f.metadata["state.step"] = std::to_string(st.step);
  f.metadata["state.epoch"] = std::to_string(st.epoch);
  f.metadata["state.samples_in_epoch"] = std::to_string(st.samples_in_epoch);
  f.metadata["state.world_size"] = std::to_string(st.world_size);
  f.metadata["state.lr"] = num(st.lr);
  f.metadata["state.best_val"] = num(st.best_val);
  f.metadata["state.bad_vals"] = std::to_string(st.bad_vals);
  f.metadata["state.train_seconds"] = num(st.train_seconds);
  const auto parent = std::filesystem::path(path).parent_path();
  if (!parent.empty()) std::filesystem::create_directories(parent);
  write_safetensors(path, f);  // atomic and durable
}

// Reads, verifies the checksums and the format, and checks the values are finite.
static TensorFile read_checked(const std::string& path) {
  TensorFile f = read_safetensors(path);
  auto it = f.metadata.find("format");
  const std::string format = it == f.metadata.end() ? "" : it->second;
  if (format != kFormat && format != kFormatUnchecked)
    fail("checkpoint ", path, " has format '", format, "', not ", kFormat, " (nor the older ", kFormatUnchecked, ")");
  if (!f.verified && format == kFormat)
    fail("checkpoint ", path, " has no checksums (the metadata key 'crc32' is gone): it cannot be verified");
  if (!f.verified)
    std::cerr << "vkdba: checkpoint " << path << " predates checksums (" << kFormatUnchecked
              << "): its data cannot be verified\n";
  check_finite(f, "checkpoint " + path);
  return f;
}

static void check_config(const TensorFile& f, const std::string& path, const std::map<std::string, std::string>& config) {
  for (auto& [k, v] : config) {
    auto it = f.metadata.find(k);
    if (it == f.metadata.end())
      fail("checkpoint ", path, " has no '", k, "' in its configuration (this run has ", k, " = ", v, ")");
    if (it->second != v)
      fail("checkpoint ", path, " was written with ", k, " = ", it->second, ", but this run has ", k, " = ", v,
           ": it belongs to another configuration");
  }
}

static const std::string& meta(const TensorFile& f, const std::string& k, const std::string& path) {
  auto it = f.metadata.find(k);
  if (it == f.metadata.end()) fail("checkpoint ", path, " lacks the metadata key '", k, "'");
  return it->second;
}

// The whole value must parse: "12abc" is an error, not 12.
template <class Int>
static Int meta_int(const TensorFile& f, const std::string& k, const std::string& path) {
  const std::string& s = meta(f, k, path);
  int64_t v = 0;
  const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc{} || end != s.data() + s.size() || v < 0 || v > std::numeric_limits<Int>::max())
    fail("checkpoint ", path, ": the metadata key '", k, "' is '", s, "', not a non-negative integer");
  return static_cast<Int>(v);
}

static double meta_double(const TensorFile& f, const std::string& k, const std::string& path) {
  const std::string& s = meta(f, k, path);
  double v = 0;
  const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc{} || end != s.data() + s.size() || !std::isfinite(v))
    fail("checkpoint ", path, ": the metadata key '", k, "' is '", s, "', not a finite number");
  return v;
}

TrainState load_checkpoint(const std::string& path, graph::ParamStore& params,
                           const std::map<std::string, std::string>& config) {
  TensorFile f = read_checked(path);
  check_config(f, path, config);
  TrainState st;
  st.step = meta_int<int64_t>(f, "state.step", path);
  st.epoch = meta_int<int>(f, "state.epoch", path);
  // Checkpoints of one process before data parallelism counted batches of model.batch.
  if (f.metadata.count("state.samples_in_epoch"))
    st.samples_in_epoch = meta_int<int64_t>(f, "state.samples_in_epoch", path);
  else
    st.samples_in_epoch = meta_int<int64_t>(f, "state.batch_in_epoch", path) * meta_int<int>(f, "model.batch", path);
  if (f.metadata.count("state.world_size")) st.world_size = meta_int<int>(f, "state.world_size", path);
  st.lr = meta_double(f, "state.lr", path);
  st.best_val = meta_double(f, "state.best_val", path);
  st.bad_vals = meta_int<int>(f, "state.bad_vals", path);
  st.train_seconds = meta_double(f, "state.train_seconds", path);
  if (st.lr <= 0) fail("checkpoint ", path, ": the metadata key 'state.lr' is ", st.lr, ", not a positive rate");
  params.load_from(f, true);  // after the state parsed, so a refused checkpoint changes nothing
  return st;
}

void load_weights(const std::string& path, graph::ParamStore& params, const std::map<std::string, std::string>& config,
                  bool average) {
  TensorFile f = read_checked(path);
  check_config(f, path, config);
  if (average && !f.metadata.count("train.ema_decay"))
    fail("checkpoint ", path, " holds no moving average of the weights: its run kept none");
  params.load_from(f, false, average ? "ema." : "");
}

}  // namespace vkdba::train
