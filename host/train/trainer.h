#pragma once
// The trainer: Adam over the flat parameters, epochs over the loader's snippets, validation
// with learning-rate halving on plateaus and Monodepth2's step decay, atomic checkpoints every N steps and at the end
// (a resumed run continues where it stopped), a progress bar, a JSON-lines log of every loss term,
// pictures (input / disparity / warped source), a profiler capture of one chosen step, and a
// guard that stops on a non-finite loss or gradient naming the step and the first op at fault.
// Every write is checked: a failed one (a full disk) stops the run naming the file and the
// reason, and the last good checkpoint stays; no checkpoint holding a NaN is ever written.
// With several ranks (host/train/distributed.h) each trains on its share of every global batch,
// the gradients are averaged, and rank 0 alone writes into the run folder.
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "host/common/file_io.h"
#include "host/data/loader.h"
#include "host/graph/params.h"
#include "host/model/model.h"
#include "host/train/checkpoint.h"
#include "host/train/distributed.h"
#include "kernels/adam.h"

namespace vkdba::train {

struct TrainConfig {
  model::ModelConfig model;
  std::string run_dir = "runs/train";
  data::LoaderConfig data;   // root, split_file; size/batch/seed are taken from model and seed
  std::string val_split;     // empty: no validation
  std::shared_ptr<const data::FrameIndex> val_index;  // with data.index: the validation split's
  int64_t steps = 0;         // stop after this many steps in all (0: no limit)
  double minutes = 0;        // stop after this much training time in this run (0: no limit)
  int epochs = 20;           // stop after this many epochs
  float lr = 2e-4f;          // Monodepth2's; preset_train_config sets each preset's
  // The pose networks' learning rate is lr times this. The warp sees mean-normalised depth,
  // so the translation must grow from ~0.01 v at initialisation to ~0.04 (0.8 m per frame over
  // a ~20 m mean depth) by training the pose networks alone. (Measured on one batch: 10x did
  // not make it grow faster in 20 steps; a knob for experiments, default off.)
  float pose_lr_scale = 1.0f;
  float max_grad_norm = 0;   // clip the global gradient norm (0: no clipping)
  // Decay of the weights' exponential moving average, updated after every Adam step and saved
  // in the checkpoint (0: none). The decay ramps up as min(d, (1 + t) / (10 + t)) so the first
  // steps' weights do not linger.
  double ema_decay = 0;
  int val_every = 200;       // steps between validations
  int val_batches = 4;
  int plateau_patience = 2;  // validations without improvement before halving the learning rate
  float lr_factor = 0.5f;
  // Monodepth2's step schedule: the learning rate is multiplied by lr_step_factor after every
  // lr_step_epochs epochs (its 15 of 20, x0.1), so the last epochs settle instead of the final
  // weights being wherever the full-rate noise left them (0 epochs: off).
  int lr_step_epochs = 15;
  float lr_step_factor = 0.1f;
  int checkpoint_every = 100;
  int picture_every = 100;   // 0: none
  bool resume = false;       // continue from the run's checkpoint (an error if there is none)
  int64_t profile_step = -1; // capture a per-kernel table and a Chrome trace of this step
  bool check_every_op = false;  // debug: check every op's output for NaN/Inf (slow)
  // Write the starting state and every step's batch into this folder (host/train/batch_dump.h),
  // so a peer implementation trains on exactly what this run did (empty: none).
  std::string dump_batches;
  // Record the step's forward and backward once and resubmit it each step (the shapes never
  // change within a run); a profiled step is recorded anew, and the next one records again.
  bool replay_step = false;
  // Called once the run has started: after the checkpoint (resume) and the training split were
  // accepted and the log was opened. The command line saves the run's options there, so a
  // refused run leaves them as they were.
  std::function<void()> on_started;
  uint64_t seed = 0;
  bool progress = true;
  // Data parallel (host/train/distributed.h): the ranks that train together, each with
  // model.batch snippets of every global batch (unset: the process's MPI world). Only rank 0
  // writes into the run folder.
  std::optional<dist::Comm> comm;
  // Average the batch-norm running statistics across ranks after every step (the batch
  // statistics of the forward stay each rank's own); off, each rank keeps its own and the
  // checkpoint holds rank 0's.
  bool sync_bn_stats = false;
  uint64_t bucket_bytes = 4u << 20;  // gradient allreduce granularity
  // Testing hook: called with each step's batch (this rank's share) before the step.
  std::function<void(int64_t step, const data::Batch&)> on_batch;
  // Testing hook: called before each step's record with the step number.
  std::function<void(int64_t step, graph::ParamStore&)> before_step;
};

// A preset's model (model::preset_config) and the schedule that goes with it: its learning rate.
TrainConfig preset_train_config(const std::string& preset);

struct TrainSummary {
  int64_t steps = 0;            // total optimizer steps (including those before a resume)
  int64_t steps_this_run = 0;
  double mean_step_ms = 0;      // excluding the first two steps of the run (pipeline warm-up)
  double seconds = 0;
  double last_loss = 0;
  uint64_t peak_activation_bytes = 0, unplanned_activation_bytes = 0, param_bytes = 0;
  uint64_t device_peak_bytes = 0;
  std::string checkpoint;
  std::string memory_summary;
  int world_size = 1;
  double mean_allreduce_ms = 0;  // per step, time blocked in MPI (0 on one process)
};

class Trainer {
 public:
  Trainer(Device& dev, TrainConfig cfg);
  ~Trainer();
  TrainSummary run();
  graph::ParamStore& params() { return params_; }
  int64_t replayed_steps() const { return replayed_steps_; }  // steps run by TrainConfig::replay_step's replay
  model::TrainModel& model() { return *model_; }
  const TrainState& state() const { return st_; }
  std::string checkpoint_path() const;

  // One training step on a given batch (used by run() and by tests): records forward,
  // backward and the gradient norm, checks the loss terms and the norm, then applies Adam.
  // Returns the loss terms by name (and "grad_norm").
  std::map<std::string, double> step(const model::StepInputs& in);
  // Forward only on a batch (validation): the total loss.
  double validate_batch(const model::StepInputs& in);

 private:
  void write_picture(const model::StepInputs& in);
  double validate();
  // The checkpoint of the current state; a refusal (a non-finite value, a failed write) stops
  // the run naming the tensor or the file, and the checkpoint kept.
  void save(const std::map<std::string, std::string>& config);
  template <class F>
  void checked_write(F&& write);
  std::string last_good() const;  // "the last good checkpoint is ... (step N)", for messages
  void load_state(const std::map<std::string, std::string>& config);
  io::AppendFile start();
  void validate_and_log(io::AppendFile& log);
  void write_profile();
  void add_measurements(TrainSummary& sum, const std::vector<double>& step_ms) const;
  bool forward_backward();
  int culprit_rank(bool found) const;
  double log_step(io::AppendFile& log, const std::map<std::string, double>& terms, double ms, double time_s);
  void sync_start();
  Device& dev_;
  TrainConfig cfg_;
  dist::Comm comm_;
  std::unique_ptr<dist::GradientReducer> reducer_;  // with several ranks
  double allreduce_ms_ = 0;  // time in MPI since the last step's log line
  double allreduce_total_ms_ = 0;  // in this run
  int overlapped_ = 0;  // the last step's buckets reduced while backward still ran
  graph::ParamStore params_;
  std::unique_ptr<model::TrainModel> model_;
  TrainState st_;
  Tensor norm_result_;
  std::unique_ptr<Recorder> step_recording_;  // replay_step: the forward and backward, recorded once
  int64_t replayed_steps_ = 0;
  int64_t pose_begin_ = 0, pose_end_ = 0;  // the pose networks' range of the parameter arena
  int64_t good_step_ = -1;  // step of the checkpoint this run loaded or wrote last (-1: none)
};

}  // namespace vkdba::train
