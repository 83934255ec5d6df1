// The trainer's infrastructure on a tiny generated dataset: a run stopped and resumed from its
// checkpoint ends where an uninterrupted run ends; a checkpoint of another configuration is
// refused naming the key; a non-finite value stops the run naming the step and the op, and the
// last good checkpoint stays; no checkpoint ever holds a NaN; a corrupt or edited checkpoint is
// refused naming the tensor or key; a failed write (a full disk) stops the run naming the file; a
// refused run leaves its folder as it was.
#include <signal.h>
#include <sys/resource.h>
#include <unistd.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <optional>

#include <nlohmann/json.hpp>
#include <iterator>

#include "host/data/gen/dataset.h"
#include "host/eval/report.h"
#include "host/train/trainer.h"
#include "tests/support/files.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::testing;
namespace fs = std::filesystem;

namespace {




bool any_tmp(const fs::path& dir) {
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.path().extension() == ".tmp") return true;
  return false;
}

int logged_steps(const fs::path& log) {
  int n = 0;
  for (auto& j : eval::read_json_lines(log.string())) n += j.contains("loss");
  return n;
}

// A safetensors file as the writer made it before checksums (and as other tools do).
void write_unchecked(const fs::path& path, const TensorFile& f) {
  nlohmann::json j;
  j["__metadata__"] = f.metadata;
  std::string data;
  for (auto& [name, t] : f.tensors) {
    const uint64_t off = data.size(), bytes = t.data.size() * 4;
    j[name] = {{"dtype", "F32"}, {"shape", t.shape}, {"data_offsets", {off, off + bytes}}};
    data.append(reinterpret_cast<const char*>(t.data.data()), bytes);
  }
  const std::string h = j.dump();
  const uint64_t n = h.size();
  spit(path, std::string(reinterpret_cast<const char*>(&n), 8) + h + data);
}

// What a call throws ("" if nothing).
std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

}  // namespace

class TrainTest : public VkTest {
 protected:
  // Per process: ctest runs this file twice at once (default and subgroup-size-4 twins).
  static fs::path root() { return fs::temp_directory_path() / ("vkdba_test_train_" + std::to_string(::getpid())); }
  static data::GeneratedDataset& dataset() {
    static data::GeneratedDataset ds = [] {
      data::GenerateConfig g;
      g.out = (root() / "data").string();
      g.height = 40;
      g.width = 48;
      g.drives = 1;
      g.frames = 14;
      g.test_drives = 0;
      g.odometry_sequences = {};
      g.progress = false;
      g.force = true;
      return data::generate_dataset(g);
    }();
    return ds;
  }
  train::TrainConfig config(const std::string& run, int64_t steps) {
    train::TrainConfig c;
    c.model = model::preset_config("tiny");
    c.model.ba = model::BAMode::Off;
    c.run_dir = (root() / run).string();
    c.data.root = dataset().root;
    c.data.split_file = dataset().train_split;
    c.data.threads = 1;
    c.steps = steps;
    c.checkpoint_every = 2;
    c.picture_every = 0;
    c.progress = false;
    c.seed = 3;
    return c;
  }
};

TEST_F(TrainTest, ResumeContinuesExactly) {
  fs::remove_all(root() / "a");
  fs::remove_all(root() / "b");
  std::vector<float> straight, resumed;
  {
    train::Trainer t(dev, config("a", 4));
    auto s = t.run();
    EXPECT_EQ(s.steps, 4);
    straight = t.params().values().download();
  }
  {
    train::Trainer t(dev, config("b", 2));
    t.run();
  }
  {
    auto c = config("b", 4);
    c.resume = true;
    train::Trainer t(dev, c);
    auto s = t.run();
    EXPECT_EQ(s.steps, 4);
    EXPECT_EQ(s.steps_this_run, 2);
    resumed = t.params().values().download();
  }
  ASSERT_EQ(straight.size(), resumed.size());
  double worst = 0, scale = 0;
  for (size_t i = 0; i < straight.size(); ++i) {
    worst = std::max(worst, static_cast<double>(std::abs(straight[i] - resumed[i])));
    scale = std::max(scale, static_cast<double>(std::abs(straight[i])));
  }
  EXPECT_LE(worst, 1e-5 * scale) << "the resumed run diverged from the uninterrupted one";
  auto log = eval::read_json_lines((root() / "b" / "log.jsonl").string());
  int steps = 0;
  for (auto& j : log)
    if (j.contains("loss")) ++steps;
  EXPECT_EQ(steps, 4);

  // Another configuration refuses the checkpoint, naming the key.
  auto other = config("b", 6);
  other.resume = true;
  other.model.smoothness_weight = 0.5f;
  try {
    train::Trainer t(dev, other);
    t.run();
    FAIL() << "a checkpoint of another configuration was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("model.smoothness_weight"), std::string::npos) << e.what();
  }
}

// The step recorded once and replayed (--replay-step on) trains as recording it every step:
// the same losses in the log and the same parameters, with a profiled step in the middle (it
// records anew, and the step after it records again).
TEST_F(TrainTest, ReplayedStepsTrainAsRecordedOnes) {
  std::vector<std::vector<float>> params;
  std::vector<std::vector<double>> losses;
  std::vector<int64_t> replayed;
  for (bool replay : {false, true}) {
    const std::string run = replay ? "replay_on" : "replay_off";
    fs::remove_all(root() / run);
    auto c = config(run, 5);
    c.checkpoint_every = 0;
    c.replay_step = replay;
    c.profile_step = 3;
    train::Trainer t(dev, c);
    t.run();
    replayed.push_back(t.replayed_steps());
    params.push_back(t.params().values().download());
    losses.emplace_back();
    for (auto& j : eval::read_json_lines((root() / run / "log.jsonl").string()))
      if (j.contains("loss")) losses.back().push_back(j["loss"].get<double>());
  }
  EXPECT_EQ(replayed, (std::vector<int64_t>{0, 2}));  // steps 2 and 5: 1 records, 3 is profiled, 4 records
  EXPECT_EQ(losses[0].size(), 5u);
  EXPECT_EQ(losses[1], losses[0]);
  EXPECT_TRUE(params[1] == params[0]) << "the replayed run's parameters differ";
}

TEST_F(TrainTest, NonFiniteStopsNamingStepAndOp) {
  fs::remove_all(root() / "nan");
  auto c = config("nan", 6);
  c.checkpoint_every = 1;
  c.before_step = [](int64_t step, graph::ParamStore& ps) {
    if (step == 3) {
      Tensor w = ps.value("depth.dispconv_0.weight");
      auto v = w.download();
      v[0] = NAN;
      w.upload(v);
    }
  };
  train::Trainer t(dev, c);
  try {
    t.run();
    FAIL() << "a NaN weight did not stop the run";
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("step 3"), std::string::npos) << m;
    EXPECT_NE(m.find("depth.dispconv_0"), std::string::npos) << m;
  }
  TensorFile f = read_safetensors(t.checkpoint_path());
  EXPECT_EQ(f.metadata.at("state.step"), "2");
  for (float v : f.get("depth.dispconv_0.weight").data) ASSERT_TRUE(std::isfinite(v));
}

// Monodepth2's step schedule: the rate is multiplied by the factor at each N-epoch boundary,
// once, also when a run stops at the boundary and is resumed.
TEST_F(TrainTest, LearningRateStepsAtEpochBoundariesAndSurvivesResume) {
  fs::remove_all(root() / "lr");
  fs::remove_all(root() / "lr2");
  auto with_steps = [&](const std::string& run, int64_t steps) {
    auto c = config(run, steps);
    c.epochs = 3;
    c.lr_step_epochs = 1;
    c.lr_step_factor = 0.1f;
    return c;
  };
  const float lr0 = train::TrainConfig{}.lr;
  {
    train::Trainer t(dev, with_steps("lr", 0));  // all 3 epochs
    t.run();
  }
  std::vector<double> lr_of_step{0};
  int64_t epoch0_steps = 0;
  for (auto& j : eval::read_json_lines((root() / "lr" / "log.jsonl").string())) {
    if (!j.contains("loss")) continue;
    const int epoch = j["epoch"].get<int>();
    EXPECT_NEAR(j["lr"].get<double>(), lr0 * std::pow(0.1, epoch), 1e-3 * lr0 * std::pow(0.1, epoch))
        << "step " << j["step"] << " of epoch " << epoch;
    if (epoch == 0) ++epoch0_steps;
    lr_of_step.push_back(j["lr"].get<double>());
  }
  ASSERT_GE(epoch0_steps, 1);
  ASSERT_EQ(static_cast<int64_t>(lr_of_step.size()), 3 * epoch0_steps + 1) << "three epochs of equal length";
  // Stop exactly at the end of epoch 0, resume for one step: that step has the rate stepped once.
  {
    train::Trainer t(dev, with_steps("lr2", epoch0_steps));
    t.run();
  }
  auto c = with_steps("lr2", epoch0_steps + 1);
  c.resume = true;
  train::Trainer t(dev, c);
  t.run();
  EXPECT_NEAR(t.state().lr, lr_of_step[epoch0_steps + 1], 1e-6 * lr0);
}

// The weights' moving average: after each step avg = d avg + (1 - d) w with the ramped decay
// d = min(decay, (1 + t) / (10 + t)), checked against the host recurrence over the weights seen
// before every step; it survives a resume exactly, and load_weights(average) reads it back.
TEST_F(TrainTest, WeightAverageFollowsItsRecurrenceAndSurvivesResume) {
  fs::remove_all(root() / "ema-a");
  fs::remove_all(root() / "ema-b");
  const double decay = 0.6;  // the ramp (0.18, 0.25, ...) reaches it at step 6
  std::vector<std::vector<float>> before;  // the weights before steps 1..N
  std::vector<float> straight_avg, straight_last;
  {
    auto c = config("ema-a", 8);
    c.ema_decay = decay;
    c.before_step = [&](int64_t, graph::ParamStore& p) { before.push_back(p.values().download()); };
    train::Trainer t(dev, c);
    t.run();
    straight_avg = t.params().ema().download();
    straight_last = t.params().values().download();
  }
  ASSERT_EQ(before.size(), 8u);
  std::vector<double> avg(before[0].begin(), before[0].end());
  for (int t = 1; t <= 8; ++t) {
    const double d = std::min(decay, (1.0 + t) / (10.0 + t));
    const std::vector<float>& w = t < 8 ? before[t] : straight_last;
    for (size_t i = 0; i < avg.size(); ++i) avg[i] = d * avg[i] + (1 - d) * w[i];
  }
  double worst = 0, moved = 0;
  for (size_t i = 0; i < avg.size(); ++i) {
    worst = std::max(worst, std::abs(avg[i] - straight_avg[i]));
    moved = std::max(moved, std::abs(avg[i] - static_cast<double>(straight_last[i])));
  }
  EXPECT_LE(worst, 1e-5) << "the average does not follow its recurrence";
  EXPECT_GT(moved, 1e-4) << "the average equals the last weights: the test would not see a missing update";

  {
    auto c = config("ema-b", 4);
    c.ema_decay = decay;
    train::Trainer t(dev, c);
    t.run();
  }
  auto c = config("ema-b", 8);
  c.ema_decay = decay;
  c.resume = true;
  train::Trainer t(dev, c);
  t.run();
  const auto resumed = t.params().ema().download();
  double diff = 0;
  for (size_t i = 0; i < resumed.size(); ++i) diff = std::max(diff, static_cast<double>(std::abs(resumed[i] - straight_avg[i])));
  EXPECT_LE(diff, 1e-5) << "the resumed average diverged from the uninterrupted one";

  // Evaluation reads the average back; a run without one says so.
  graph::ParamStore p;
  model::register_parameters(p, c.model);
  p.allocate(dev);
  train::load_weights(t.checkpoint_path(), p, c.model.to_metadata(), true);
  const auto loaded = p.values().download();
  for (size_t i = 0; i < loaded.size(); i += 97) ASSERT_EQ(loaded[i], resumed[i]) << "element " << i;
  fs::remove_all(root() / "ema-none");
  train::Trainer plain(dev, config("ema-none", 1));
  plain.run();
  try {
    train::load_weights(plain.checkpoint_path(), p, c.model.to_metadata(), true);
    FAIL() << "a checkpoint without an average gave one";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("no moving average of the weights"), std::string::npos) << e.what();
  }
}

// However the weights go bad after the step's own check (here an Adam moment; on the command
// line a rate of inf), no checkpoint holding a NaN is written: the run stops naming the tensor
// and the checkpoint kept. Inference and evaluation refuse non-finite weights as well.
TEST_F(TrainTest, NoCheckpointHoldsANonFiniteValue) {
  fs::remove_all(root() / "poison");
  auto c = config("poison", 6);
  c.checkpoint_every = 1;
  std::string first;
  c.before_step = [&](int64_t step, graph::ParamStore& ps) {
    for (const auto& e : ps.entries())
      if (e.trainable && e.offset == 0) first = e.name;  // the parameter Adam's element 0 belongs to
    if (step != 3) return;
    Tensor m = ps.adam_m();  // finite loss and gradient; the update itself turns NaN
    auto v = m.download();
    v[0] = NAN;
    m.upload(v);
  };
  train::Trainer t(dev, c);
  std::string m = error_of([&] { t.run(); });
  EXPECT_NE(m.find("step 3"), std::string::npos) << m;
  EXPECT_NE(m.find(first + "'"), std::string::npos) << m;
  EXPECT_NE(m.find("non-finite"), std::string::npos) << m;
  EXPECT_NE(m.find("last good checkpoint is " + t.checkpoint_path() + " (step 2)"), std::string::npos) << m;
  TensorFile f = read_safetensors(t.checkpoint_path());
  EXPECT_TRUE(f.verified);
  EXPECT_EQ(f.metadata.at("state.step"), "2");
  EXPECT_FALSE(any_tmp(root() / "poison"));

  // An infinite rate: the first update is not finite, so not even the first checkpoint is written.
  fs::remove_all(root() / "inf");
  auto ci = config("inf", 3);
  ci.checkpoint_every = 1;
  ci.lr = INFINITY;
  train::Trainer ti(dev, ci);
  m = error_of([&] { ti.run(); });
  EXPECT_NE(m.find("step 1"), std::string::npos) << m;
  EXPECT_NE(m.find("non-finite"), std::string::npos) << m;
  EXPECT_NE(m.find("no checkpoint of this run"), std::string::npos) << m;
  EXPECT_FALSE(fs::exists(ti.checkpoint_path()));

  // A poisoned file (written around the guard) is refused by inference and evaluation.
  f.tensors.at(first).data[1] = INFINITY;
  const fs::path bad = root() / "poison" / "bad.safetensors";
  write_safetensors(bad.string(), f);
  graph::ParamStore p;
  model::register_parameters(p, c.model);
  p.allocate(dev);
  m = error_of([&] { train::load_weights(bad.string(), p, c.model.to_metadata()); });
  EXPECT_NE(m.find(bad.string()), std::string::npos) << m;
  EXPECT_NE(m.find(first + "' holds 1 non-finite"), std::string::npos) << m;
}

// A flipped bit, a zeroed range or an edited step is refused naming the file and the tensor or
// key; a resume never starts from a partly parsed state.
TEST_F(TrainTest, CorruptCheckpointsAreRefused) {
  fs::remove_all(root() / "crc");
  auto c = config("crc", 2);
  train::Trainer t(dev, c);
  t.run();
  const fs::path ckpt = t.checkpoint_path(), copy = root() / "crc" / "copy.safetensors";
  const std::string good = slurp(ckpt);
  uint64_t hlen = 0;
  std::memcpy(&hlen, good.data(), 8);
  graph::ParamStore p;
  model::register_parameters(p, c.model);
  p.allocate(dev);
  const auto config = c.model.to_metadata();
  auto load_error = [&](const std::string& bytes) {
    spit(copy, bytes);
    return error_of([&] { train::load_weights(copy.string(), p, config); });
  };
  ASSERT_EQ(load_error(good), "");

  std::string bytes = good;
  bytes[8 + hlen + (good.size() - 8 - hlen) / 2] ^= 0x04;  // one bit in the middle of the data
  std::string m = load_error(bytes);
  EXPECT_NE(m.find(copy.string()), std::string::npos) << m;
  EXPECT_NE(m.find("fails its CRC-32 check"), std::string::npos) << m;
  EXPECT_NE(m.find("tensor '"), std::string::npos) << m;

  bytes = good;
  std::fill(bytes.end() - 4096, bytes.end(), '\0');  // a zeroed block at the end
  m = load_error(bytes);
  EXPECT_NE(m.find("fails its CRC-32 check"), std::string::npos) << m;

  // The state parsed strictly: "12abc" and "abc" name the file and the key (the checksums are
  // recomputed, so only the parse can refuse them).
  for (const std::string v : {"12abc", "abc", "-1", ""}) {
    TensorFile f = read_safetensors(ckpt.string());
    f.metadata["state.step"] = v;
    write_safetensors(copy.string(), f);
    m = error_of([&] { train::load_checkpoint(copy.string(), p, config); });
    EXPECT_NE(m.find(copy.string()), std::string::npos) << v << ": " << m;
    EXPECT_NE(m.find("'state.step' is '" + v + "'"), std::string::npos) << v << ": " << m;
  }
  TensorFile f = read_safetensors(ckpt.string());
  f.metadata["state.lr"] = "2e-4x";
  write_safetensors(copy.string(), f);
  m = error_of([&] { train::load_checkpoint(copy.string(), p, config); });
  EXPECT_NE(m.find("'state.lr' is '2e-4x'"), std::string::npos) << m;

  // A checkpoint from before checksums (format 1, no "crc32") still loads.
  f = read_safetensors(ckpt.string());
  f.metadata["format"] = "vkdba-checkpoint-1";
  write_unchecked(copy, f);
  EXPECT_FALSE(read_safetensors(copy.string()).verified);
  EXPECT_EQ(error_of([&] { train::load_weights(copy.string(), p, config); }), "");
  EXPECT_EQ(train::load_checkpoint(copy.string(), p, config).step, 2);
  // One of format 2 that lost its checksums does not.
  f.metadata["format"] = "vkdba-checkpoint-2";
  write_unchecked(copy, f);
  m = error_of([&] { train::load_weights(copy.string(), p, config); });
  EXPECT_NE(m.find("no checksums"), std::string::npos) << m;
}

// A full disk (the file-size limit) at a checkpoint or a log line stops the run naming the file
// and the reason; the last good checkpoint stays, no temporary file is left, and the log ends
// at its last complete line.
TEST_F(TrainTest, FailedWritesStopTheRunAndKeepTheLastCheckpoint) {
  fs::remove_all(root() / "full-ckpt");
  auto c = config("full-ckpt", 6);  // checkpoints at 2, 4, 6 (372 kB each; the log ~2 kB)
  std::optional<FileSizeLimit> full;
  c.before_step = [&](int64_t step, graph::ParamStore&) {
    if (step == 4) full.emplace(64 << 10);
  };
  train::Trainer t(dev, c);
  std::string m = error_of([&] { t.run(); });
  full.reset();
  EXPECT_NE(m.find("step 4"), std::string::npos) << m;
  EXPECT_NE(m.find(t.checkpoint_path() + ".tmp"), std::string::npos) << m;
  EXPECT_NE(m.find(std::strerror(EFBIG)), std::string::npos) << m;
  EXPECT_NE(m.find("(step 2)"), std::string::npos) << m;
  EXPECT_FALSE(any_tmp(root() / "full-ckpt")) << "the failed checkpoint left its temporary file";
  TensorFile f = read_safetensors(t.checkpoint_path());
  EXPECT_TRUE(f.verified);
  EXPECT_EQ(f.metadata.at("state.step"), "2");

  fs::remove_all(root() / "full-log");
  auto cl = config("full-log", 6);
  const fs::path log = root() / "full-log" / "log.jsonl";
  cl.before_step = [&](int64_t step, graph::ParamStore&) {
    if (step == 3) full.emplace(fs::file_size(log) + 10);  // step 3's line fits only in part
  };
  train::Trainer tl(dev, cl);
  m = error_of([&] { tl.run(); });
  full.reset();
  EXPECT_NE(m.find("step 3"), std::string::npos) << m;
  EXPECT_NE(m.find(log.string()), std::string::npos) << m;
  EXPECT_NE(m.find(std::strerror(EFBIG)), std::string::npos) << m;
  EXPECT_EQ(logged_steps(log), 2) << "the log does not end at its last complete line";
  EXPECT_EQ(read_safetensors(tl.checkpoint_path()).metadata.at("state.step"), "2");
  // The run resumes from there and ends as if nothing happened.
  cl.before_step = nullptr;
  cl.resume = true;
  train::Trainer again(dev, cl);
  EXPECT_EQ(again.run().steps, 6);
  EXPECT_EQ(logged_steps(log), 6);
}

// A run that is refused (no checkpoint to resume from, a training split without one batch)
// changes nothing in its folder: the log and what on_started would write stay as they were.
TEST_F(TrainTest, RefusedRunLeavesTheRunFolderAsItWas) {
  fs::remove_all(root() / "r");
  fs::create_directories(root() / "r");
  const std::string log = (root() / "r" / "log.jsonl").string(), before = "{\"step\":1,\"loss\":0.5}\n";
  std::ofstream(log) << before;
  auto log_text = [&] {
    std::ifstream in(log);
    return std::string(std::istreambuf_iterator<char>(in), {});
  };
  bool started = false;
  auto c = config("r", 1);
  c.on_started = [&] { started = true; };
  c.resume = true;
  try {
    train::Trainer(dev, c).run();
    FAIL() << "resumed without a checkpoint";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("no checkpoint at"), std::string::npos) << e.what();
  }
  const std::string split = (root() / "one_line.txt").string();
  {
    std::ifstream in(dataset().train_split);
    std::string first;
    std::getline(in, first);
    std::ofstream(split) << first << "\n";
  }
  c.resume = false;
  c.data.split_file = split;
  try {
    train::Trainer(dev, c).run();
    FAIL() << "trained on a split without one batch";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("not one batch"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(started);
  EXPECT_EQ(log_text(), before);
  // A fresh run that starts keeps the log it replaces beside it.
  c.data.split_file = dataset().train_split;
  train::Trainer(dev, c).run();
  EXPECT_TRUE(started);
  std::ifstream prev(log + ".prev");
  EXPECT_EQ(std::string(std::istreambuf_iterator<char>(prev), {}), before);
  fs::remove_all(root() / "r");
}
