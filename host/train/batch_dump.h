#pragma once
// What a training run trained on, for a peer implementation to train on the same: the weights
// and optimizer state it started from (a checkpoint, start.safetensors) and every step's batch
// as the loader gave it (batch_NNNNNN.safetensors: images, augmented images, K), so the peer
// needs neither the dataset nor the loader's shuffling and augmentation.
#include <map>
#include <string>

#include "host/data/loader.h"
#include "host/graph/params.h"
#include "host/train/checkpoint.h"

namespace vkdba::train {

// DIR/start.safetensors: save_checkpoint of the state the run starts from.
void dump_start(const std::string& dir, const graph::ParamStore& params, const TrainState& st,
                const std::map<std::string, std::string>& config);
// DIR/batch_<step>.safetensors (step: the optimizer step this batch was for, from 1): images and
// images_aug [B, S, 3, H, W], K [B, 3, 3]; metadata step, epoch, samples_in_epoch, lr and ids.
// With grads (the run's first step), also the step's gradient of every trainable parameter as
// "grad.<name>": the peer's gradient is compared at weights both sides share exactly.
void dump_batch(const std::string& dir, int64_t step, const TrainState& st, const data::Batch& b,
                const graph::ParamStore* grads = nullptr);

}  // namespace vkdba::train
