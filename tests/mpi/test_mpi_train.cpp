// Data-parallel training on two ranks (ctest runs this under mpirun -np 2): after one step every
// rank holds the same parameters, and the averaged gradient is the mean of the gradients one
// process computes on the two halves of the global batch, which the ranks' shares are; with
// --sync-bn-stats the running statistics are the mean of the ranks' own; a step recorded in
// pieces (as the allreduce needs) is the same step; the buckets cover the gradient once; a run
// checkpointed by two ranks and resumed by one continues at the next snippets of the same order
// from the same weights.
//
// Every rank runs every test in the same order and reaches the same collectives whatever its
// checks found (no ASSERT before a collective), so a failure is reported, never a hang.
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>

#include "host/data/gen/dataset.h"
#include "host/eval/report.h"
#include "host/train/distributed.h"
#include "host/train/step_inputs.h"
#include "host/train/trainer.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::testing;
namespace fs = std::filesystem;

namespace {

const dist::Comm& world() { return dist::Comm::world(); }

// One folder for both ranks: rank 0's process id names it.
fs::path root() {
  static const fs::path r = [] {
    double pid = static_cast<double>(::getpid());
    dist::broadcast(world(), &pid, 1);
    return fs::temp_directory_path() / ("vkdba_test_mpi_" + std::to_string(static_cast<long long>(pid)));
  }();
  return r;
}

const data::GeneratedDataset& dataset() {
  static const fs::path dir = root() / "data";  // before rank 0 goes first: root() is collective
  static const data::GeneratedDataset ds = dist::root_first(world(), [] {
    data::GenerateConfig g;
    g.out = dir.string();
    g.height = 40;
    g.width = 48;
    g.drives = 1;
    g.frames = 16;
    g.test_drives = 0;
    g.odometry_sequences = {};
    g.progress = false;
    return data::generate_or_reuse(g);  // rank 0 writes it; the other finds it
  });
  return ds;
}

train::TrainConfig config(const std::string& run, int64_t steps) {
  train::TrainConfig c;
  c.model = model::preset_config("tiny");  // 40x48, batch 2 per rank
  c.model.ba = model::BAMode::Off;
  c.run_dir = (root() / run).string();
  c.data.root = dataset().root;
  c.data.split_file = dataset().train_split;
  c.data.threads = 1;
  c.steps = steps;
  c.checkpoint_every = 0;
  c.picture_every = 0;
  c.val_every = 0;
  c.progress = false;
  c.seed = 5;
  c.bucket_bytes = 8 << 10;  // several buckets even for the tiny model
  return c;
}

// Items [first, first + n) of a batch.
data::Batch slice(const data::Batch& b, int first, int n) {
  data::Batch s = b;
  s.B = n;
  const size_t per = static_cast<size_t>(b.S) * 3 * b.H * b.W;
  s.images.assign(b.images.begin() + first * per, b.images.begin() + (first + n) * per);
  s.images_aug.assign(b.images_aug.begin() + first * per, b.images_aug.begin() + (first + n) * per);
  s.K.assign(b.K.begin() + first * 9, b.K.begin() + (first + n) * 9);
  s.ids.assign(b.ids.begin() + first, b.ids.begin() + first + n);
  return s;
}

// The batches of epoch 0 as one process with the whole global batch reads them.
std::vector<data::Batch> global_batches(const train::TrainConfig& c, int global_batch, int count) {
  data::LoaderConfig lc = c.data;
  lc.height = c.model.height;
  lc.width = c.model.width;
  lc.batch = global_batch;
  lc.snippet = c.model.sources + 1;
  lc.seed = c.seed;
  data::Loader loader(lc);
  loader.start_epoch(0);
  std::vector<data::Batch> out(static_cast<size_t>(count));
  for (auto& b : out) EXPECT_TRUE(loader.next(b));
  return out;
}

// Positions where this rank's values differ from rank 0's (bit for bit), summed over ranks.
double differences_from_root(const std::vector<float>& mine) {
  std::vector<float> root_values = mine;
  dist::broadcast(world(), root_values.data(), root_values.size());
  double diff = 0;
  for (size_t i = 0; i < mine.size(); ++i) diff += std::memcmp(&mine[i], &root_values[i], 4) != 0;
  dist::allreduce_sum(world(), &diff, 1);
  return diff;
}

}  // namespace

class MpiTrain : public VkTest {};

TEST_F(MpiTrain, OneStepAveragesTheGradientsOfTheRanksShares) {
  auto c = config("step", 1);
  const int B = c.model.batch;
  std::vector<float> initial;
  std::vector<std::string> ids;
  c.before_step = [&](int64_t, graph::ParamStore& p) { initial = p.values().download(); };
  c.on_batch = [&](int64_t, const data::Batch& b) { ids = b.ids; };
  train::Trainer t(dev, c);
  const auto sum = t.run();
  EXPECT_EQ(sum.steps, 1);
  EXPECT_EQ(sum.world_size, 2);
  if (world().root()) {
    // What the log says of the step's buckets (8 KiB each here): how many were reduced while
    // backward still ran (a measurement, not a check: it depends on the machine's timing).
    const auto log = eval::read_json_lines((root() / "step" / "log.jsonl").string());
    EXPECT_EQ(log.size(), 1u);
    for (auto& j : log) {
      EXPECT_GT(j.value("buckets", 0), 2);
      std::printf("buckets reduced while backward ran: %d of %d\n", j.value("buckets_overlapped", -1), j.value("buckets", 0));
    }
  }
  const std::vector<float> averaged = t.params().grads().download();
  const std::vector<float> after = t.params().values().view(0, {t.params().trainable_elems()}).download();
  const std::vector<float> stats = t.params().buffers().download();

  // Every rank took the same step; the batch-norm running statistics are each rank's own.
  EXPECT_EQ(differences_from_root(after), 0) << "the ranks' parameters differ after one step";
  EXPECT_EQ(differences_from_root(averaged), 0) << "the ranks' averaged gradients differ";
  EXPECT_GT(differences_from_root(stats), 0) << "the ranks' running statistics are the same without --sync-bn-stats";

  // This rank's share is its half of the global batch of 2B in the one-process order.
  const data::Batch global = global_batches(c, 2 * B, 1)[0];
  EXPECT_EQ(ids, slice(global, world().rank * B, B).ids);

  // One process: the gradient of each half from the same starting weights, then their mean.
  if (world().root()) {
    auto one = c;
    one.comm = dist::Comm::self();
    one.run_dir = (root() / "step_reference").string();
    train::Trainer ref(dev, one);
    ref.params().values().upload(initial);
    std::vector<std::vector<float>> halves;
    for (int r = 0; r < 2; ++r) {
      ref.model().upload(train::make_step_inputs(slice(global, r * B, B), one.model));
      Recorder rec(dev);
      ref.model().executor().record(rec);
      rec.run();
      halves.push_back(ref.params().grads().download());
    }
    EXPECT_EQ(averaged.size(), halves[0].size());
    double worst = 0, scale = 0, apart = 0;
    for (size_t i = 0; i < std::min(averaged.size(), halves[0].size()); ++i) {
      const double mean = 0.5 * (static_cast<double>(halves[0][i]) + halves[1][i]);
      worst = std::max(worst, std::abs(averaged[i] - mean));
      scale = std::max(scale, std::abs(mean));
      apart = std::max(apart, std::abs(static_cast<double>(halves[0][i]) - halves[1][i]));
    }
    // The halves differ far beyond the tolerance: a gradient left unaveraged would fail.
    EXPECT_GT(apart, 100 * 1e-5 * scale);
    // Float sums in another order (atomics, the allreduce): a few ulps of the largest entry.
    EXPECT_WITHIN(worst, 0.0, 1e-5 * scale) << "the averaged gradient is not the mean of the halves' gradients";
    EXPECT_GT(t.params().trainable_elems(), 0);
  }
  dist::barrier(world());
}

TEST_F(MpiTrain, SyncedBatchNormStatisticsAreTheRanksMean) {
  auto c = config("sync_bn", 1);
  c.sync_bn_stats = true;
  std::vector<float> before;
  c.before_step = [&](int64_t, graph::ParamStore& p) { before = p.values().download(); };
  train::Trainer t(dev, c);
  t.run();
  const std::vector<float> stats = t.params().buffers().download();
  EXPECT_EQ(differences_from_root(stats), 0) << "--sync-bn-stats left the ranks' running statistics apart";
  // Each rank's own update, from the same start: a running mean moves by momentum * (batch mean -
  // running mean); the average of the ranks' updates is the average of their results.
  const int B = c.model.batch;
  const data::Batch global = global_batches(c, 2 * B, 1)[0];
  if (world().root()) {
    auto one = c;
    one.comm = dist::Comm::self();
    one.sync_bn_stats = false;
    one.run_dir = (root() / "sync_bn_reference").string();
    train::Trainer ref(dev, one);
    std::vector<double> mean(stats.size(), 0.0);
    for (int r = 0; r < 2; ++r) {
      ref.params().values().upload(before);
      ref.model().upload(train::make_step_inputs(slice(global, r * B, B), one.model));
      Recorder rec(dev);
      ref.model().executor().record_forward(rec);
      rec.run();
      const auto own = ref.params().buffers().download();
      for (size_t i = 0; i < std::min(own.size(), mean.size()); ++i) mean[i] += 0.5 * own[i];
    }
    double worst = 0, scale = 0;
    for (size_t i = 0; i < std::min(mean.size(), stats.size()); ++i) {
      worst = std::max(worst, std::abs(stats[i] - mean[i]));
      scale = std::max(scale, std::abs(mean[i]));
    }
    EXPECT_WITHIN(worst, 0.0, 1e-5 * scale) << "the synchronised statistics are not the mean of the ranks' own";
  }
  dist::barrier(world());
}

TEST_F(MpiTrain, AStepRecordedInPiecesIsTheSameStep) {
  auto c = config("pieces", 1);
  c.comm = dist::Comm::self();
  train::Trainer t(dev, c);
  const data::Batch b = global_batches(c, c.model.batch, 1)[0];
  t.model().upload(train::make_step_inputs(b, c.model));
  auto& ex = t.model().executor();
  std::vector<float> whole, pieces;
  {
    Recorder rec(dev);
    ex.record(rec);
    rec.run();
    whole = t.params().grads().download();
  }
  {
    Recorder rec(dev);
    const int n = ex.steps();
    std::vector<size_t> marks;
    // Forward, two pieces of backward, the rest.
    const std::vector<int> cuts = {0, n / 2, n / 2 + n / 8, n - 3, n};
    for (size_t k = 0; k + 1 < cuts.size(); ++k) {
      ex.record_steps(rec, cuts[k], cuts[k + 1] - 1);
      marks.push_back(rec.flush());
    }
    rec.wait(marks[1]);
    EXPECT_TRUE(rec.finished(marks[1]));
    EXPECT_TRUE(rec.finished(marks[0]));
    rec.run();
    pieces = t.params().grads().download();
  }
  double worst = 0, scale = 0;
  for (size_t i = 0; i < whole.size(); ++i) {
    worst = std::max(worst, static_cast<double>(std::abs(whole[i] - pieces[i])));
    scale = std::max(scale, static_cast<double>(std::abs(whole[i])));
  }
  EXPECT_GT(scale, 0);
  EXPECT_WITHIN(worst, 0.0, 1e-6 * scale) << "the pieces made another gradient";
  dist::barrier(world());
}

TEST_F(MpiTrain, BucketsCoverTheGradientOnceInBackwardOrder) {
  auto c = config("buckets", 1);
  c.comm = dist::Comm::self();
  train::Trainer t(dev, c);
  const auto buckets = dist::plan_buckets(t.model().executor(), t.params(), c.bucket_bytes);
  EXPECT_GT(buckets.size(), 2u);
  std::vector<std::pair<int64_t, int64_t>> ranges;
  for (size_t k = 0; k < buckets.size(); ++k) {
    ranges.push_back({buckets[k].begin, buckets[k].end});
    if (k) {
      EXPECT_LE(buckets[k - 1].ready_step, buckets[k].ready_step);
    }
    EXPECT_GE(buckets[k].ready_step, t.model().executor().steps() / 2);
    EXPECT_LT(buckets[k].ready_step, t.model().executor().steps());
  }
  std::sort(ranges.begin(), ranges.end());
  EXPECT_EQ(ranges.front().first, 0);
  EXPECT_EQ(ranges.back().second, t.params().trainable_elems());
  for (size_t k = 1; k < ranges.size(); ++k) EXPECT_EQ(ranges[k].first, ranges[k - 1].second);
  // At most bucket_bytes, unless one parameter alone is larger.
  for (const auto& b : buckets) {
    int64_t largest = 0;
    for (const auto& e : t.params().entries())
      if (e.trainable && e.offset >= b.begin && e.offset < b.end) largest = std::max(largest, shape_numel(e.shape));
    const int64_t padded_bytes = (largest + 63) / 64 * 64 * 4;  // views are 256-byte aligned
    EXPECT_LE(4 * (b.end - b.begin), std::max(static_cast<int64_t>(c.bucket_bytes), padded_bytes));
  }
  // Backward finishes the last layers first: the first bucket to go is not the arena's first.
  EXPECT_GT(buckets.front().begin, 0);
  dist::barrier(world());
}

TEST_F(MpiTrain, ResumeByOneRankContinuesATwoRankRun) {
  auto c = config("resume", 2);
  const int B = c.model.batch;
  std::vector<float> two_rank_end;
  {
    train::Trainer t(dev, c);
    t.run();
    two_rank_end = t.params().values().download();
  }
  dist::barrier(world());  // rank 0's checkpoint is written
  if (world().root()) {
    const TensorFile two_rank = read_safetensors((root() / "resume" / "checkpoint.safetensors").string());
    auto one = c;
    one.comm = dist::Comm::self();
    one.steps = 3;
    one.resume = true;
    std::vector<float> start;
    std::vector<std::string> ids;
    one.before_step = [&](int64_t, graph::ParamStore& p) { start = p.values().download(); };
    one.on_batch = [&](int64_t, const data::Batch& b) { ids = b.ids; };
    train::Trainer t(dev, one);
    const auto sum = t.run();
    EXPECT_EQ(sum.steps, 3);
    EXPECT_EQ(sum.steps_this_run, 1);
    EXPECT_EQ(sum.world_size, 1);
    EXPECT_EQ(start, two_rank_end) << "the resumed run did not start from the two ranks' weights";
    // Two steps of two ranks consumed 4B snippets of epoch 0's order; the next B are these.
    const auto order = global_batches(c, B, 5);
    EXPECT_EQ(ids, order[4].ids);
    // The log goes on: steps 1 and 2 of two ranks, step 3 of one.
    std::vector<int64_t> steps, worlds;
    for (auto& j : eval::read_json_lines((root() / "resume" / "log.jsonl").string()))
      if (j.contains("loss")) {
        steps.push_back(j["step"].get<int64_t>());
        worlds.push_back(j.value("world_size", 1));
      }
    EXPECT_EQ(steps, (std::vector<int64_t>{1, 2, 3}));
    EXPECT_EQ(worlds, (std::vector<int64_t>{2, 2, 1}));

    // A checkpoint from before data parallelism counts batches of model.batch: 4 batches of B
    // are the same position.
    TensorFile old = two_rank;
    old.metadata.erase("state.samples_in_epoch");
    old.metadata.erase("state.world_size");
    old.metadata["state.batch_in_epoch"] = "4";
    old.metadata.erase("crc32");
    auto legacy = one;
    legacy.run_dir = (root() / "resume_legacy").string();
    fs::create_directories(legacy.run_dir);
    write_safetensors((fs::path(legacy.run_dir) / "checkpoint.safetensors").string(), old);
    ids.clear();
    train::Trainer l(dev, legacy);
    EXPECT_EQ(l.run().steps, 3);
    EXPECT_EQ(ids, order[4].ids) << "a batch_in_epoch checkpoint resumed elsewhere in the epoch";
  }
  dist::barrier(world());
}

// Run alone by tests/mpi/rank_failure.sh, since it ends the job: rank 1's weights turn NaN at step
// 2; the averaged gradient is NaN on both ranks, rank 1 finds its op, names itself and aborts
// every rank while rank 0 waits. The script checks the messages and that the step-1 checkpoint
// is byte for byte the copy made here.
TEST_F(MpiTrain, DISABLED_NonFiniteStepOnOneRankEndsTheJob) {
  auto c = config("failure", 1);
  c.checkpoint_every = 1;
  {
    train::Trainer t(dev, c);
    t.run();
  }
  dist::barrier(world());
  const fs::path ckpt = fs::path(c.run_dir) / "checkpoint.safetensors";
  if (world().root()) {
    fs::copy_file(ckpt, ckpt.string() + ".kept", fs::copy_options::overwrite_existing);
    std::printf("run folder: %s\n", c.run_dir.c_str());
    std::fflush(stdout);
  }
  dist::barrier(world());
  c.resume = true;
  c.steps = 3;
  c.before_step = [](int64_t, graph::ParamStore& p) {
    if (world().rank != 1) return;
    std::vector<float> v = p.values().download();
    std::fill(v.begin(), v.begin() + 64, NAN);  // the first weight's first values
    p.values().upload(v);
  };
  try {
    train::Trainer t(dev, c);
    t.run();
  } catch (const std::exception& e) {
    dist::abort_job(world(), e.what());
  }
  ADD_FAILURE() << "the run went on past a non-finite loss";
}

int main(int argc, char** argv) {
  ::testing::InitGoogleTest(&argc, argv);
  dist::init(&argc, &argv);
  if (world().size != 2) {
    std::fprintf(stderr, "test_mpi_train runs under mpirun -np 2 (ctest does that), not as %d process(es)\n",
                 world().size);
    return 1;
  }
  int rc = RUN_ALL_TESTS();
  double failed = rc != 0;
  dist::allreduce_sum(world(), &failed, 1);
  if (world().root()) fs::remove_all(root());
  dist::finalize();
  return failed > 0 ? 1 : 0;
}
