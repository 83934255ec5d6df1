// vkdba-test: cpu-only
// Data parallelism without a device: the launchers' variables give the world size (and a build
// without MPI refuses a launch of several ranks, naming the variable); the loaders of N shards
// together read each global batch of one loader with N times the batch, in the same order, also
// when an epoch is resumed part way through. The training itself: tests/mpi/test_mpi_train.cpp.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "host/common/error.h"
#include "host/data/gen/dataset.h"
#include "host/data/loader.h"
#include "host/train/distributed.h"

using namespace vkdba;
namespace fs = std::filesystem;

namespace {

const char* const kVariables[] = {"OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_SIZE", "SLURM_STEP_NUM_TASKS",
                                  "SLURM_NTASKS", "SLURM_STEP_ID"};

// Clears the launchers' variables for the test and restores them after.
struct CleanEnvironment {
  std::vector<std::pair<std::string, std::string>> saved;
  CleanEnvironment() {
    for (const char* v : kVariables)
      if (const char* x = std::getenv(v)) saved.push_back({v, x});
    for (const char* v : kVariables) ::unsetenv(v);
  }
  ~CleanEnvironment() {
    for (const char* v : kVariables) ::unsetenv(v);
    for (auto& [k, v] : saved) ::setenv(k.c_str(), v.c_str(), 1);
  }
};

}  // namespace

TEST(Distributed, LauncherSizeComesFromTheLaunchersVariables) {
  CleanEnvironment env;
  std::string var;
  EXPECT_EQ(dist::launcher_size(&var), 0);
  ::setenv("SLURM_NTASKS", "8", 1);  // a batch script's: not a job step
  EXPECT_EQ(dist::launcher_size(&var), 0);
  ::setenv("SLURM_STEP_ID", "0", 1);  // srun's step
  EXPECT_EQ(dist::launcher_size(&var), 8);
  EXPECT_EQ(var, "SLURM_NTASKS");
  ::setenv("SLURM_STEP_NUM_TASKS", "4", 1);
  EXPECT_EQ(dist::launcher_size(&var), 4);
  ::setenv("OMPI_COMM_WORLD_SIZE", "2", 1);
  EXPECT_EQ(dist::launcher_size(&var), 2);
  EXPECT_EQ(var, "OMPI_COMM_WORLD_SIZE");
  ::setenv("OMPI_COMM_WORLD_SIZE", "two", 1);  // not a number: the next variable
  EXPECT_EQ(dist::launcher_size(&var), 4);
}

TEST(Distributed, ABuildWithoutMpiRefusesSeveralRanks) {
  if (dist::built_with_mpi()) GTEST_SKIP() << "built with MPI: tests/mpi/test_mpi_train.cpp runs several ranks";
  CleanEnvironment env;
  dist::init(nullptr, nullptr);  // no launcher: one process
  EXPECT_EQ(dist::Comm::world().size, 1);
  ::setenv("PMI_SIZE", "1", 1);  // one rank under a launcher is one process
  dist::init(nullptr, nullptr);
  ::setenv("OMPI_COMM_WORLD_SIZE", "2", 1);
  try {
    dist::init(nullptr, nullptr);
    ADD_FAILURE() << "a launch of 2 ranks was accepted without MPI";
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("built without MPI"), std::string::npos) << m;
    EXPECT_NE(m.find("OMPI_COMM_WORLD_SIZE=2"), std::string::npos) << m;
  }
}

TEST(Distributed, ShardsTogetherReadTheGlobalBatchesInOrder) {
  const fs::path root = fs::temp_directory_path() / ("vkdba_test_distributed_" + std::to_string(::getpid()));
  data::GenerateConfig g;
  g.out = (root / "data").string();
  g.height = 40;
  g.width = 48;
  g.drives = 1;
  g.frames = 16;
  g.test_drives = 0;
  g.odometry_sequences = {};
  g.progress = false;
  g.force = true;
  const data::GeneratedDataset ds = data::generate_dataset(g);
  data::LoaderConfig lc;
  lc.root = ds.root;
  lc.split_file = ds.train_split;
  lc.height = 40;
  lc.width = 48;
  lc.batch = 1;
  lc.threads = 1;
  lc.seed = 9;
  const int N = 3;
  auto global = lc;
  global.batch = N * lc.batch;
  data::Loader one(global);
  std::vector<std::unique_ptr<data::Loader>> shards;
  for (int r = 0; r < N; ++r) {
    auto c = lc;
    c.shards = N;
    c.shard = r;
    shards.push_back(std::make_unique<data::Loader>(c));
    EXPECT_EQ(shards.back()->batches_per_epoch(), one.batches_per_epoch());
  }
  ASSERT_GE(one.batches_per_epoch(), 2u);
  for (int epoch = 0; epoch < 2; ++epoch)
    for (size_t skip : {size_t{0}, size_t{2}}) {
      one.start_epoch(epoch, skip);
      for (auto& s : shards) s->start_epoch(epoch, skip);
      data::Batch whole, part;
      size_t batches = 0;
      while (one.next(whole)) {
        for (int r = 0; r < N; ++r) {
          ASSERT_TRUE(shards[static_cast<size_t>(r)]->next(part)) << "shard " << r << " ended early";
          EXPECT_EQ(part.ids[0], whole.ids[static_cast<size_t>(r)]) << "epoch " << epoch << ", skip " << skip;
          // The same snippet, augmented the same way (keyed by the snippet, not the loader).
          const size_t n = part.images_aug.size();
          EXPECT_TRUE(std::equal(part.images_aug.begin(), part.images_aug.end(), whole.images_aug.begin() + r * n));
        }
        ++batches;
      }
      for (auto& s : shards) EXPECT_FALSE(s->next(part));
      EXPECT_EQ(batches, (one.size() - skip) / static_cast<size_t>(N));
    }
  fs::remove_all(root);
}
