#pragma once
// Checkpoints: the weights (PyTorch names), the Adam moments, the step and the configuration
// as safetensors metadata, written atomically (tmp + rename, then fsync of file and folder) so
// a killed run finds either the previous checkpoint or the new one, never half of one.
#include <map>
#include <string>

#include "host/graph/params.h"

namespace vkdba::train {

struct TrainState {
  int64_t step = 0;            // optimizer steps taken
  int epoch = 0;               // current epoch
  int64_t batch_in_epoch = 0;  // batches of the current epoch already consumed
  double lr = 0;               // current learning rate (after plateau halvings)
  double best_val = 1e30;      // best validation loss so far
  int bad_vals = 0;            // validations since the last improvement
  double train_seconds = 0;    // wall time spent training before this run segment
};

void save_checkpoint(const std::string& path, const graph::ParamStore& params, const TrainState& st,
                     const std::map<std::string, std::string>& config);
// Loads weights and moments into params; refuses (vkdba::Error naming the key and both values)
// a checkpoint whose config differs from `config` in any key the config has.
TrainState load_checkpoint(const std::string& path, graph::ParamStore& params,
                           const std::map<std::string, std::string>& config);
// Loads weights only (for evaluation and inference); the config check is the same. average:
// the weights' moving average instead (a run trained with TrainConfig::ema_decay).
void load_weights(const std::string& path, graph::ParamStore& params, const std::map<std::string, std::string>& config,
                  bool average = false);

// Makes a renamed file durable: fsync of the file, then of its folder.
void sync_file_and_dir(const std::string& path);

}  // namespace vkdba::train
