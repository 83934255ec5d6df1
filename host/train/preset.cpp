#include "host/train/trainer.h"

namespace vkdba::train {

TrainConfig preset_train_config(const std::string& preset) {
  TrainConfig c;
  c.model = model::preset_config(preset);
  // The cpu preset's 1000 steps learn depth faster at twice Monodepth2's rate: over three seeds
  // 0.225 / 0.236 / 0.250 against 0.239 / 0.239 / 0.247 at 2e-4 (docs/results.md).
  if (preset == "cpu") c.lr = 4e-4f;
  // Its default data has 128 short streets, 283 steps an epoch: 5 epochs, the last at a tenth of
  // the rate, keep the main command near 20 minutes on 2 cores; Monodepth2's 20 with the step
  // after 15 stay for the paper preset.
  if (preset == "cpu") c.epochs = 5, c.lr_step_epochs = 4;
  c.seed = c.model.seed;
  return c;
}

}  // namespace vkdba::train
