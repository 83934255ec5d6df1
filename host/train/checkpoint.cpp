#include "host/train/checkpoint.h"

#include <fcntl.h>
#include <unistd.h>

#include <filesystem>
#include <sstream>

namespace vkdba::train {

void sync_file_and_dir(const std::string& path) {
  int fd = ::open(path.c_str(), O_RDONLY);
  if (fd >= 0) {
    ::fsync(fd);
    ::close(fd);
  }
  std::string dir = std::filesystem::path(path).parent_path().string();
  if (dir.empty()) dir = ".";
  fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY);
  if (fd >= 0) {
    ::fsync(fd);
    ::close(fd);
  }
}

static std::string num(double v) {
  std::ostringstream os;
  os.precision(17);
  os << v;
  return os.str();
}

void save_checkpoint(const std::string& path, const graph::ParamStore& params, const TrainState& st,
                     const std::map<std::string, std::string>& config) {
  TensorFile f;
  params.save_to(f, true);
  f.metadata = config;
  f.metadata["format"] = "vkdba-checkpoint-1";
  f.metadata["state.step"] = std::to_string(st.step);
  f.metadata["state.epoch"] = std::to_string(st.epoch);
  f.metadata["state.batch_in_epoch"] = std::to_string(st.batch_in_epoch);
  f.metadata["state.lr"] = num(st.lr);
  f.metadata["state.best_val"] = num(st.best_val);
  f.metadata["state.bad_vals"] = std::to_string(st.bad_vals);
  f.metadata["state.train_seconds"] = num(st.train_seconds);
  const auto parent = std::filesystem::path(path).parent_path();
  if (!parent.empty()) std::filesystem::create_directories(parent);
  write_safetensors(path, f);
  sync_file_and_dir(path);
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

TrainState load_checkpoint(const std::string& path, graph::ParamStore& params,
                           const std::map<std::string, std::string>& config) {
  TensorFile f = read_safetensors(path);
  check_config(f, path, config);
  params.load_from(f, true);
  TrainState st;
  st.step = std::stoll(meta(f, "state.step", path));
  st.epoch = std::stoi(meta(f, "state.epoch", path));
  st.batch_in_epoch = std::stoll(meta(f, "state.batch_in_epoch", path));
  st.lr = std::stod(meta(f, "state.lr", path));
  st.best_val = std::stod(meta(f, "state.best_val", path));
  st.bad_vals = std::stoi(meta(f, "state.bad_vals", path));
  st.train_seconds = std::stod(meta(f, "state.train_seconds", path));
  return st;
}

void load_weights(const std::string& path, graph::ParamStore& params, const std::map<std::string, std::string>& config,
                  bool average) {
  TensorFile f = read_safetensors(path);
  check_config(f, path, config);
  if (average && !f.metadata.count("train.ema_decay"))
    fail("checkpoint ", path, " has no weight average: its run was trained without --ema");
  params.load_from(f, false, average ? "ema." : "");
}

}  // namespace vkdba::train
