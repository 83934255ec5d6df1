#pragma once
// Checkpoints: the weights (PyTorch names), the Adam moments, the step and the configuration
// as safetensors metadata, with a CRC-32 of every tensor and of the header, written
// atomically (tmp, fsync, rename, fsync of the folder) so a killed run finds either the
// previous checkpoint or the new one, never half of one.
//
// Nothing poisoned: a checkpoint is written only when every value in it is finite, and read
// only when its checksums match, its state parses in full and its weights are finite; each
// refusal names the file and the tensor or key at fault.
#include <map>
#include <string>

#include "host/common/safetensors.h"
#include "host/graph/params.h"

namespace vkdba::train {

struct TrainState {
  int64_t step = 0;            // optimizer steps taken
  int epoch = 0;               // current epoch
  // Snippets of the current epoch's order already consumed (by every rank together), so that a
  // run resumed with another number of ranks starts where this one stopped.
  int64_t samples_in_epoch = 0;
  int world_size = 1;          // ranks that trained the last step (a record; resuming may change it)
  double lr = 0;               // current learning rate (after plateau halvings)
  double best_val = 1e30;      // best validation loss so far
  int bad_vals = 0;            // validations since the last improvement
  double train_seconds = 0;    // wall time spent training before this run segment
};

// Fails (leaving the file at path as it was) when a tensor holds a NaN or an infinity.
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

// Fails naming the first tensor that holds a NaN or an infinity (with how many, and where the
// first is); what: how the message starts ("checkpoint x.safetensors").
void check_finite(const TensorFile& f, const std::string& what);

}  // namespace vkdba::train
