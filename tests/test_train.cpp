// The trainer's infrastructure on a tiny generated dataset: a run stopped and resumed from its
// checkpoint ends where an uninterrupted run ends; a checkpoint of another configuration is
// refused naming the key; a non-finite value stops the run naming the step and the op, and the
// last good checkpoint stays.
#include <unistd.h>

#include <cmath>
#include <filesystem>

#include "host/data/gen/dataset.h"
#include "host/eval/report.h"
#include "host/train/trainer.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::testing;
namespace fs = std::filesystem;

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
