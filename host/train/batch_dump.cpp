#include "host/train/batch_dump.h"

#include <cstdio>
#include <filesystem>
#include <sstream>

#include "host/common/error.h"
#include "host/common/safetensors.h"

namespace vkdba::train {

namespace fs = std::filesystem;

void dump_start(const std::string& dir, const graph::ParamStore& params, const TrainState& st,
                const std::map<std::string, std::string>& config) {
  save_checkpoint((fs::path(dir) / "start.safetensors").string(), params, st, config);
}

void dump_batch(const std::string& dir, int64_t step, const TrainState& st, const data::Batch& b,
                const graph::ParamStore* grads) {
  const std::vector<int64_t> frames = {b.B, b.S, 3, b.H, b.W};
  const size_t n = static_cast<size_t>(b.B) * b.S * 3 * b.H * b.W;
  if (b.images.size() != n || b.images_aug.size() != n || b.K.size() != static_cast<size_t>(9) * b.B)
    fail("dump_batch: the batch of step ", step, " holds ", b.images.size(), " / ", b.images_aug.size(), " / ",
         b.K.size(), " values, not ", n, " / ", n, " / ", 9 * b.B);
  TensorFile f;
  f.tensors["images"] = {frames, b.images};
  f.tensors["images_aug"] = {frames, b.images_aug};
  f.tensors["K"] = {{b.B, 3, 3}, b.K};
  if (grads)
    for (size_t i = 0; i < grads->size(); ++i)
      if (grads->entry(i).trainable)
        f.tensors["grad." + grads->entry(i).name] = {grads->entry(i).shape, grads->grad(static_cast<int>(i)).download()};
  std::ostringstream lr, ids;
  lr.precision(17);
  lr << st.lr;
  for (size_t i = 0; i < b.ids.size(); ++i) ids << (i ? "\n" : "") << b.ids[i];
  f.metadata = {{"step", std::to_string(step)}, {"epoch", std::to_string(st.epoch)},
                {"samples_in_epoch", std::to_string(st.samples_in_epoch)}, {"lr", lr.str()}, {"ids", ids.str()}};
  char name[40];
  std::snprintf(name, sizeof name, "batch_%06lld.safetensors", static_cast<long long>(step));
  fs::create_directories(dir);
  write_safetensors((fs::path(dir) / name).string(), f);
}

}  // namespace vkdba::train
