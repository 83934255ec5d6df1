#pragma once
// The loader's batches as the model's graph inputs.
#include "host/data/loader.h"
#include "host/model/model.h"

namespace vkdba::train {

// The loader's batch (frames [B, S+1, 3, H, W], the target in the middle) -> the model's inputs.
model::StepInputs make_step_inputs(const data::Batch& b, const model::ModelConfig& cfg);

}  // namespace vkdba::train
