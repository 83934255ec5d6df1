#include "host/train/trainer.h"

#include <opencv2/imgcodecs.hpp>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <utility>
#include <nlohmann/json.hpp>

#include "host/common/file_io.h"
#include "host/common/progress.h"
#include "host/eval/colormap.h"
#include "host/eval/depth_io.h"
#include "host/eval/plot.h"
#include "host/eval/report.h"
#include "host/train/batch_dump.h"
#include "host/train/step_inputs.h"
#include "kernels/basic.h"
#include "kernels/gradnorm.h"

namespace vkdba::train {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

static double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

Trainer::Trainer(Device& dev, TrainConfig cfg) : dev_(dev), cfg_(std::move(cfg)) {
  if (cfg_.ema_decay < 0 || cfg_.ema_decay >= 1) fail("the weight average's decay must be in [0, 1), not ", cfg_.ema_decay);
  cfg_.model.seed = cfg_.seed;
  comm_ = cfg_.comm.value_or(dist::Comm::world());
  model_ = std::make_unique<model::TrainModel>(dev, params_, cfg_.model);
  if (comm_.size > 1)
    reducer_ = std::make_unique<dist::GradientReducer>(model_->executor(), params_, comm_, cfg_.bucket_bytes);
  norm_result_ = make_tensor(dev, {4}, "grad_norm.result");
  if (cfg_.ema_decay > 0) params_.enable_ema();  // after the model's build allocated the parameters
  st_.lr = cfg_.lr;
  // The pose networks' parameters ("pose_encoder.*", "pose.*") are registered one after the
  // other, so they are one contiguous range of the flat arena (checked here).
  int64_t count = 0;
  pose_begin_ = pose_end_ = 0;
  for (const auto& e : params_.entries()) {
    if (!e.trainable || e.name.rfind("pose", 0) != 0) continue;
    int64_t numel = 1;
    for (auto d : e.shape) numel *= d;
    if (count == 0) pose_begin_ = e.offset;
    pose_end_ = std::max(pose_end_, e.offset + numel);
    count += numel;
  }
  // Views start 256-byte aligned: extend the range over the padding up to the next entry.
  pose_end_ = std::min((pose_end_ + 63) / 64 * 64, params_.trainable_elems());
  for (const auto& e : params_.entries())
    if (e.trainable && e.name.rfind("pose", 0) != 0 && e.offset >= pose_begin_ && e.offset < pose_end_)
      fail("parameter ", e.name, " lies inside the pose networks' range of the parameter arena");
}

Trainer::~Trainer() = default;

std::string Trainer::checkpoint_path() const { return (fs::path(cfg_.run_dir) / "checkpoint.safetensors").string(); }

static std::map<std::string, std::string> run_config(const TrainConfig& c) {
  auto m = c.model.to_metadata();
  m["train.seed"] = std::to_string(c.seed);
  // Only when on, so checkpoints from before the option still load.
  if (c.ema_decay > 0) m["train.ema_decay"] = std::to_string(c.ema_decay);
  return m;
}

// Forward, backward and the gradient norm; with several ranks the gradient is their mean. A
// rank whose loss is not finite stops before the allreduce (the caller's check names the op);
// false then.
bool Trainer::forward_backward() {
  auto& ex = model_->executor();
  const Tensor grads = params_.grads().view(0, {params_.trainable_elems()});
  if (!reducer_) {
    if (!cfg_.replay_step || dev_.profiling()) {
      step_recording_.reset();  // another recording may place the step's temporaries anew
      Recorder rec(dev_);
      ex.record(rec);
      ops::grad_norm(rec, grads, norm_result_, cfg_.max_grad_norm);
      rec.run();
      return true;
    }
    if (step_recording_) {
      step_recording_->replay();
      ++replayed_steps_;
    } else {
      RecorderOptions o;
      o.replayable = true;
      step_recording_ = std::make_unique<Recorder>(dev_, o);
      ex.record(*step_recording_);
      step_recording_->run();
    }
    // Outside the replayed recording, recorded every step: with it inside, bench_step's BA steps
    // drifted from the 4th step on (docs/gpu.md).
    Recorder rec(dev_);
    ops::grad_norm(rec, grads, norm_result_, cfg_.max_grad_norm);
    rec.run();
    return true;
  }
  struct NonFinite {};
  try {
    Recorder rec(dev_);
    reducer_->run_step(rec, [&] {
      for (auto& [name, v] : model_->terms)
        if (!std::isfinite(ex.tensor(v).download()[0])) throw NonFinite{};
    });
  } catch (const NonFinite&) {
    return false;
  }
  allreduce_ms_ += reducer_->wait_ms();
  overlapped_ = reducer_->overlapped();
  Recorder rec(dev_);
  ops::grad_norm(rec, grads, norm_result_, cfg_.max_grad_norm);
  rec.run();
  return true;
}

// A non-finite averaged gradient reaches every rank: each re-runs its own step op by op, and the
// first rank that finds the op reports (and ends the job); the others wait to be ended with it.
int Trainer::culprit_rank(bool found) const {
  std::vector<double> flags(static_cast<size_t>(comm_.size), 0.0);
  flags[static_cast<size_t>(comm_.rank)] = found;
  dist::allreduce_sum(comm_, flags.data(), flags.size());
  for (size_t r = 0; r < flags.size(); ++r)
    if (flags[r] > 0) return static_cast<int>(r);
  return 0;
}

std::map<std::string, double> Trainer::step(const model::StepInputs& in) {
  auto& ex = model_->executor();
  model_->upload(in);
  const int64_t n = params_.trainable_elems();
  const bool reduced = forward_backward();
  std::map<std::string, double> out;
  bool finite = true;
  for (auto& [name, v] : model_->terms) {
    const double x = ex.tensor(v).download()[0];
    out[name] = x;
    finite = finite && std::isfinite(x);
  }
  // Mean |t| of the poses before and after the BA layer: with mean-normalised depth, the
  // translation's size says whether the warp sees motion at all (the log's early warning).
  auto mean_t = [&](graph::Value v) {
    const auto T = ex.tensor(v).download();
    double s = 0;
    for (size_t i = 0; i + 16 <= T.size(); i += 16) s += std::sqrt(T[i + 3] * T[i + 3] + T[i + 7] * T[i + 7] + T[i + 11] * T[i + 11]);
    return s / std::max<size_t>(1, T.size() / 16);
  };
  out["pose_t"] = mean_t(model_->pose_init);
  if (cfg_.model.ba != model::BAMode::Off) out["pose_t_ba"] = mean_t(model_->pose_out);
  const auto norm = norm_result_.download();
  out["grad_norm"] = norm[1];
  finite = finite && std::isfinite(norm[1]);
  if (!finite) {
    // Run the same step again node by node to find the first op whose output is not finite.
    Recorder rec(dev_);
    graph::CheckResult r = ex.run_checked(rec);
    if (reduced && comm_.size > 1 && culprit_rank(!r.ok) != comm_.rank) dist::barrier(comm_);
    fail("step ", st_.step + 1, comm_.size > 1 ? " (on this rank's share of the batch)" : "", ": the ",
         std::isfinite(out["loss"]) ? "gradient" : "loss", " is not finite (loss ", out["loss"], ", gradient norm ", norm[1], "); ",
         r.ok ? "no single op produced it when re-run op by op" : r.message(), ". The parameters were not updated; ",
         last_good());
  }
  ops::AdamParams ap;
  ap.lr = static_cast<float>(st_.lr);
  Recorder rec(dev_);
  auto adam = [&](int64_t b, int64_t e, double lr) {
    if (e <= b) return;
    ops::AdamParams q = ap;
    q.lr = lr;
    ops::adam_step(rec, params_.values().view(b, {e - b}), params_.grads().view(b, {e - b}),
                   params_.adam_m().view(b, {e - b}), params_.adam_v().view(b, {e - b}), st_.step + 1, q,
                   cfg_.max_grad_norm > 0 ? norm_result_ : Tensor{});
  };
  if (cfg_.pose_lr_scale == 1.0f || pose_end_ <= pose_begin_) {
    adam(0, n, ap.lr);
  } else {
    adam(0, pose_begin_, ap.lr);
    adam(pose_begin_, pose_end_, ap.lr * cfg_.pose_lr_scale);
    adam(pose_end_, n, ap.lr);
  }
  if (cfg_.ema_decay > 0) {
    const double t = static_cast<double>(st_.step + 1);
    const float d = static_cast<float>(std::min(cfg_.ema_decay, (1 + t) / (10 + t)));
    ops::axpby(rec, 1.0f - d, params_.values(), d, params_.ema(), params_.ema());
  }
  rec.run();
  if (cfg_.sync_bn_stats) allreduce_ms_ += dist::average(comm_, params_.buffers());
  ++st_.step;
  return out;
}

double Trainer::validate_batch(const model::StepInputs& in) {
  auto& ex = model_->executor();
  model_->upload(in);
  // Batch norm in training mode updates its running statistics; validation must not.
  const Tensor buf = params_.buffers();
  std::vector<float> saved;
  if (buf.defined()) saved = buf.download();
  Recorder rec(dev_);
  ex.record_forward(rec);
  rec.run();
  if (buf.defined()) buf.upload(saved);
  return ex.tensor(model_->terms.back().second).download()[0];
}

double Trainer::validate() {
  data::LoaderConfig lc = cfg_.data;
  lc.split_file = cfg_.val_split;
  lc.index = cfg_.val_index;
  lc.height = cfg_.model.height;
  lc.width = cfg_.model.width;
  lc.batch = cfg_.model.batch;
  lc.snippet = cfg_.model.sources + 1;
  lc.augment = false;
  lc.seed = cfg_.seed;
  data::Loader loader(lc);
  loader.start_epoch(0);
  data::Batch b;
  double sum = 0;
  int n = 0;
  while (n < cfg_.val_batches && loader.next(b)) {
    sum += validate_batch(make_step_inputs(b, cfg_.model));
    ++n;
  }
  return n ? sum / n : NAN;
}

// RGB planes [3,H,W] in [0,1] -> BGR bytes.
static cv::Mat rgb_planes_to_bgr(const float* p, int H, int W) {
  cv::Mat m(H, W, CV_8UC3);
  const size_t hw = static_cast<size_t>(H) * W;
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const size_t i = static_cast<size_t>(y) * W + x;
      auto px = [&](int c) { return cv::saturate_cast<uchar>(std::lround(255.0 * std::clamp(p[c * hw + i], 0.0f, 1.0f))); };
      m.at<cv::Vec3b>(y, x) = {px(2), px(1), px(0)};
    }
  return m;
}

void Trainer::write_picture(const model::StepInputs& in) {
  auto& ex = model_->executor();
  const int H = cfg_.model.height, W = cfg_.model.width;
  const auto disp = ex.tensor(model_->disp0).download();
  const auto warped = ex.tensor(model_->warped0).download();
  cv::Mat d(H, W, CV_32F, const_cast<float*>(disp.data()));
  std::vector<std::vector<cv::Mat>> rows = {
      {rgb_planes_to_bgr(in.target.data(), H, W), eval::colorize_disparity(d.clone()),
       rgb_planes_to_bgr(warped.data(), H, W), rgb_planes_to_bgr(in.sources[0].data(), H, W)}};
  cv::Mat grid = eval::picture_grid(rows, {"input", "disparity", "warped source", "source"}, std::max(W, 320));
  const fs::path dir = fs::path(cfg_.run_dir) / "pictures";
  fs::create_directories(dir);
  char name[64];
  std::snprintf(name, sizeof name, "step_%06lld.png", static_cast<long long>(st_.step));
  eval::write_image((dir / name).string(), grid);
}

std::string Trainer::last_good() const {
  if (good_step_ < 0) return "no checkpoint of this run was written before it";
  return "the last good checkpoint is " + checkpoint_path() + " (step " + std::to_string(good_step_) + ")";
}

// A failed write (a full disk) stops the run naming the file, the reason and what is kept.
template <class F>
void Trainer::checked_write(F&& write) {
  try {
    write();
  } catch (const std::exception& e) {  // vkdba::Error, or a folder that cannot be made
    fail("step ", st_.step, ": ", e.what(), "; the run stops: ", last_good());
  }
}

void Trainer::save(const std::map<std::string, std::string>& config) {
  st_.world_size = comm_.size;
  if (comm_.root()) checked_write([&] { save_checkpoint(checkpoint_path(), params_, st_, config); });
  good_step_ = st_.step;
}

// Keeps only the log lines of steps the checkpoint has (a killed run may have logged more, or
// half a line), rewritten atomically so a kill now loses nothing.
static void truncate_log(const std::string& path, int64_t last_step) {
  if (!fs::exists(path)) return;
  std::ifstream in(path);
  std::string keep, line;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    auto j = nlohmann::json::parse(line, nullptr, false);
    if (!j.is_discarded() && j.is_object() && j.contains("step") && j["step"].is_number_integer() &&
        j["step"].get<int64_t>() <= last_step)
      keep += line + "\n";
  }
  in.close();
  io::write_file_atomic(path, keep);
}

// The state to start from: the checkpoint's when resuming (an error if there is none). Nothing
// in the run folder changes here.
void Trainer::load_state(const std::map<std::string, std::string>& config) {
  const std::string ckpt = checkpoint_path();
  good_step_ = -1;
  if (cfg_.resume) {
    if (!fs::exists(ckpt)) fail("no checkpoint at ", ckpt, " to resume from");
    st_ = load_checkpoint(ckpt, params_, config);
    good_step_ = st_.step;
  } else {
    st_ = TrainState{};
    st_.lr = cfg_.lr;
  }
}

// The run starts: a resumed log keeps the lines of the checkpoint's steps; a fresh run starts a
// new log and keeps the one it replaces beside it (log.jsonl.prev).
io::AppendFile Trainer::start() {
  io::AppendFile log;
  if (!comm_.root()) return log;  // only rank 0 writes into the run folder
  checked_write([&] { fs::create_directories(cfg_.run_dir); });
  const std::string log_path = (fs::path(cfg_.run_dir) / "log.jsonl").string();
  if (cfg_.resume) {
    const std::string ranks = st_.world_size == comm_.size ? ""
        : ", trained by " + std::to_string(st_.world_size) + " ranks, now " + std::to_string(comm_.size);
    std::cerr << "resuming from " << checkpoint_path() << " at step " << st_.step << " (epoch " << st_.epoch << ", lr "
              << st_.lr << ranks << ")\n";
    checked_write([&] { truncate_log(log_path, st_.step); });
    log = io::AppendFile(log_path, false);
  } else {
    if (fs::exists(log_path)) checked_write([&] { fs::rename(log_path, log_path + ".prev"); });
    log = io::AppendFile(log_path, true);
  }
  if (cfg_.on_started) cfg_.on_started();  // rank 0 only
  return log;
}

// The validation loss, logged; the rate halves after plateau_patience validations without gain.
void Trainer::validate_and_log(io::AppendFile& log) {
  double val = comm_.root() ? validate() : 0;
  dist::broadcast(comm_, &val, 1);  // every rank takes the same learning-rate decision
  nlohmann::json v;
  v["step"] = st_.step;
  v["val_loss"] = val;
  if (val < st_.best_val * (1 - 1e-3)) {
    st_.best_val = val;
    st_.bad_vals = 0;
  } else if (++st_.bad_vals >= cfg_.plateau_patience) {
    st_.lr *= cfg_.lr_factor;
    st_.bad_vals = 0;
    v["lr_halved_to"] = st_.lr;
  }
  if (comm_.root()) checked_write([&] { log.write_line(v.dump()); });
}

void Trainer::write_profile() {
  const fs::path base = fs::path(cfg_.run_dir) / ("profile_step_" + std::to_string(st_.step));
  checked_write([&] {
    io::write_file_atomic(base.string() + ".txt", dev_.profiler().table(60));
    io::write_file_atomic(base.string() + ".json", dev_.profiler().chrome_trace_json());
  });
  std::cerr << "\nprofile of step " << st_.step << ": " << base.string() << ".txt, " << base.string() << ".json\n";
}

// The step's log line (rank 0 writes it); returns the step's time in MPI and starts the next's.
double Trainer::log_step(io::AppendFile& log, const std::map<std::string, double>& terms, double ms, double time_s) {
  nlohmann::json j;
  j["step"] = st_.step;
  j["epoch"] = st_.epoch;
  j["lr"] = st_.lr;
  for (auto& [k, v] : terms) j[k] = v;
  j["step_ms"] = ms;
  j["time_s"] = time_s;
  if (comm_.size > 1) {
    j["world_size"] = comm_.size;
    j["allreduce_ms"] = allreduce_ms_;
    j["buckets"] = reducer_->buckets().size();
    j["buckets_overlapped"] = overlapped_;
  }
  const double wait = std::exchange(allreduce_ms_, 0.0);
  allreduce_total_ms_ += wait;
  if (comm_.root()) checked_write([&] { log.write_line(j.dump()); });
  return wait;
}

// Every rank starts from rank 0's weights (a resumed run's are the same file's anyway), so a
// difference in initialisation can never split the ranks apart.
void Trainer::sync_start() {
  if (comm_.size == 1) return;
  for (const Tensor& t : {params_.values(), params_.ema()}) {
    if (!t.defined()) continue;
    std::vector<float> h = t.download();
    dist::broadcast(comm_, h.data(), h.size());
    t.upload(h);
  }
}

TrainSummary Trainer::run() {
  const auto config = run_config(cfg_);
  const std::string ckpt = checkpoint_path();
  // Everything that can refuse the run comes before the run folder changes: the checkpoint to
  // resume from, then the data.
  load_state(config);
  sync_start();
  data::LoaderConfig lc = cfg_.data;
  lc.height = cfg_.model.height;
  lc.width = cfg_.model.width;
  lc.batch = cfg_.model.batch;
  lc.snippet = cfg_.model.sources + 1;
  lc.seed = cfg_.seed;
  lc.shards = comm_.size;
  lc.shard = comm_.rank;
  data::Loader loader(lc);
  if (loader.batches_per_epoch() == 0)
    fail("the training split ", lc.split_file, " has ", loader.size(), " snippets: not one batch of ", lc.batch,
         comm_.size > 1 ? " on each of " + std::to_string(comm_.size) + " ranks" : "");
  io::AppendFile log = start();
  const std::string& dump = cfg_.dump_batches;
  if (!dump.empty()) checked_write([&] { dump_start(dump, params_, st_, config); });

  TrainSummary sum;
  const int64_t start_step = st_.step;
  const auto t0 = Clock::now();
  const double before = st_.train_seconds;
  std::vector<double> step_ms;
  allreduce_total_ms_ = 0;
  // The bar counts steps to the first limit: the epochs', --steps', or the time's (estimated
  // from the first steps).
  int64_t total = static_cast<int64_t>(cfg_.epochs) * static_cast<int64_t>(loader.batches_per_epoch());
  if (cfg_.steps > 0) total = std::min(total, cfg_.steps);
  std::unique_ptr<Progress> bar;
  if (cfg_.progress && comm_.root()) bar = std::make_unique<Progress>("train", total, start_step, "steps");
  auto out_of_time = [&] { return cfg_.minutes > 0 && seconds_since(t0) > cfg_.minutes * 60; };
  auto done = [&] { return (cfg_.steps > 0 && st_.step >= cfg_.steps) || out_of_time(); };

  data::Batch batch;
  while (st_.epoch < cfg_.epochs && !done()) {
    // Resuming inside an epoch: its batches start after what was consumed.
    loader.start_epoch(st_.epoch, static_cast<size_t>(st_.samples_in_epoch));
    while (!done() && loader.next(batch)) {
      if (cfg_.on_batch) cfg_.on_batch(st_.step + 1, batch);
      const model::StepInputs in = make_step_inputs(batch, cfg_.model);
      if (cfg_.before_step) cfg_.before_step(st_.step + 1, params_);
      const bool profile = st_.step + 1 == cfg_.profile_step;
      if (profile) {
        dev_.profiler().clear();
        dev_.set_profiling(true);
      }
      const auto ts = Clock::now();
      std::map<std::string, double> terms;
      if (cfg_.check_every_op) {
        // Debug mode: every op's output is checked as the step runs.
        model_->upload(in);
        Recorder rec(dev_);
        graph::CheckResult r = model_->executor().run_checked(rec);
        if (!r.ok) fail("step ", st_.step + 1, ": ", r.message(), "; ", last_good());
      }
      terms = step(in);
      const double ms = 1000 * seconds_since(ts);
      if (!dump.empty())
        checked_write([&] { dump_batch(dump, st_.step, st_, batch, st_.step == start_step + 1 ? &params_ : nullptr); });
      if (profile) {
        dev_.set_profiling(false);
        if (comm_.root()) write_profile();
      }
      step_ms.push_back(ms);
      st_.samples_in_epoch += static_cast<int64_t>(lc.batch) * comm_.size;
      const double wait_ms = log_step(log, terms, ms, before + seconds_since(t0));
      sum.last_loss = terms["loss"];
      if (bar && step_ms.size() == 3 && cfg_.minutes > 0) {
        // A time limit: estimate its step count from the first steps.
        const double per = (step_ms[1] + step_ms[2]) / 2000.0;
        bar->set_total(std::min(total, st_.step + static_cast<int64_t>(std::max(0.0, cfg_.minutes * 60 - seconds_since(t0)) / per)));
      }
      if (bar) {
        char extra[128];
        int k = std::snprintf(extra, sizeof extra, "loss %.4f lr %.2g", terms["loss"], st_.lr);
        if (comm_.size > 1)
          std::snprintf(extra + k, sizeof extra - k, " | %d ranks, allreduce %.0f ms", comm_.size, wait_ms);
        bar->update(st_.step, extra);
      }
      if (comm_.root() && cfg_.picture_every > 0 && st_.step % cfg_.picture_every == 0) checked_write([&] { write_picture(in); });
      if (!cfg_.val_split.empty() && cfg_.val_every > 0 && st_.step % cfg_.val_every == 0) validate_and_log(log);
      if (cfg_.checkpoint_every > 0 && st_.step % cfg_.checkpoint_every == 0) {
        st_.train_seconds = before + seconds_since(t0);
        save(config);
      }
    }
    if (!done()) {
      ++st_.epoch;
      st_.samples_in_epoch = 0;
      // At the epoch boundary, once: a resume inside the next epoch restores the stepped rate.
      if (cfg_.lr_step_epochs > 0 && st_.epoch % cfg_.lr_step_epochs == 0 && st_.epoch < cfg_.epochs) {
        st_.lr *= cfg_.lr_step_factor;
        nlohmann::json v;
        v["step"] = st_.step;
        v["epoch"] = st_.epoch;
        v["lr_stepped_to"] = st_.lr;
        if (comm_.root()) checked_write([&] { log.write_line(v.dump()); });
      }
    }
  }
  if (bar) bar->finish();
  st_.train_seconds = before + seconds_since(t0);
  save(config);

  sum.steps = st_.step;
  sum.steps_this_run = st_.step - start_step;
  sum.seconds = seconds_since(t0);
  sum.checkpoint = ckpt;
  sum.world_size = comm_.size;
  if (!step_ms.empty()) sum.mean_allreduce_ms = allreduce_total_ms_ / static_cast<double>(step_ms.size());
  add_measurements(sum, step_ms);
  return sum;
}

void Trainer::add_measurements(TrainSummary& sum, const std::vector<double>& step_ms) const {
  if (step_ms.size() > 2) {
    double s = 0;
    for (size_t i = 2; i < step_ms.size(); ++i) s += step_ms[i];
    sum.mean_step_ms = s / (step_ms.size() - 2);
  } else if (!step_ms.empty()) {
    sum.mean_step_ms = step_ms.back();
  }
  auto& ex = model_->executor();
  sum.peak_activation_bytes = ex.peak_bytes();
  sum.unplanned_activation_bytes = ex.unplanned_bytes();
  sum.param_bytes = params_.values().bytes() + 3 * params_.grads().bytes();
  sum.device_peak_bytes = dev_.peak_bytes_allocated();
  sum.memory_summary = ex.memory_summary();
}

}  // namespace vkdba::train
