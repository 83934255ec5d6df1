// The graph executor on basic ops with known gradients: forward and backward of a small graph
// where one parameter feeds two nodes (gradients accumulate) and one node reads the same value
// twice; a long chain whose memory is reused, and the parameter store's safetensors round trip.
#include <unistd.h>

#include <cmath>
#include <filesystem>

#include "host/graph/graph.h"
#include "kernels/basic.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::graph;
using namespace vkdba::testing;

class GraphTest : public VkTest {};

static Value mul2(Graph& g, const std::string& name, Value x, Value y) {
  Value z = g.value(name + ".out", g.shape(x));
  NodeSpec n;
  n.name = name;
  n.op = "mul";
  n.ins = {x, y};
  n.outs = {z};
  n.fwd = [=](const Ctx& c) { ops::mul(c.rec, c.t(x), c.t(y), c.t(z)); };
  n.bwd = [=](const Ctx& c) {
    if (c.has_grad(x)) {
      Tensor tmp = c.scratch.alloc(c.t(x).shape, name + ".tmp");
      ops::mul(c.rec, c.g(z), c.t(y), tmp);
      ops::axpby(c.rec, 1.0f, tmp, 1.0f, c.g(x), c.g(x));
    }
    if (c.has_grad(y)) {
      Tensor tmp = c.scratch.alloc(c.t(x).shape, name + ".tmp2");
      ops::mul(c.rec, c.g(z), c.t(x), tmp);
      ops::axpby(c.rec, 1.0f, tmp, 1.0f, c.g(y), c.g(y));
    }
  };
  g.add(std::move(n));
  return z;
}

static Value axpby_node(Graph& g, const std::string& name, float a, Value x, float b, Value y) {
  Value z = g.value(name + ".out", g.shape(x));
  NodeSpec n{name, "axpby", {x, y}, {z},
             [=](const Ctx& c) { ops::axpby(c.rec, a, c.t(x), b, c.t(y), c.t(z)); },
             [=](const Ctx& c) {
               if (c.has_grad(x)) ops::axpby(c.rec, a, c.g(z), 1.0f, c.g(x), c.g(x));
               if (c.has_grad(y)) ops::axpby(c.rec, b, c.g(z), 1.0f, c.g(y), c.g(y));
             },
             std::vector<Value>{}};  // backward reads no value, only gradients
  g.add(std::move(n));
  return z;
}

// The loss: the sum of x. Its upstream gradient is the seed 1 (it is the loss node), so
// dx += 1 everywhere; the test checks the executor put the seed where backward reads it.
static Value sum_loss(Graph& g, Value x) {
  Value l = g.value("loss", {1});
  NodeSpec n{"sum", "reduce", {x}, {l},
             [=](const Ctx& c) { ops::reduce(c.rec, c.t(x), c.t(l), ops::ReduceOp::Sum); },
             [=](const Ctx& c) { ops::scale_shift(c.rec, c.g(x), 1.0f, 1.0f, c.g(x)); },
             std::vector<Value>{}};
  g.add(std::move(n));
  g.set_loss(l);
  return l;
}

TEST_F(GraphTest, KnownGradients) {
  const int64_t n = 1003;
  auto xv = random_floats(n, 1), yv = random_floats(n, 2), av = random_floats(n, 3);
  ParamStore ps;
  Graph g(ps);
  Value x = g.param("x", {n}, xv), y = g.param("y", {n}, yv);
  Value a = g.input("a", {n});
  Value z1 = mul2(g, "m1", x, y);
  Value z2 = mul2(g, "m2", z1, a);
  Value z3 = axpby_node(g, "ax", 0.5f, z2, 2.0f, x);  // x feeds m1 and ax
  Value z4 = mul2(g, "sq", z3, z3);                   // reads z3 twice
  sum_loss(g, z4);
  Executor ex(dev, g);
  ex.tensor(a).upload(av);
  Recorder rec(dev);
  ex.record(rec);
  rec.run();

  // L = sum (0.5 x y a + 2 x)^2
  auto f = [&](const std::vector<double>& p) {
    double L = 0;
    for (int64_t i = 0; i < n; ++i) {
      double u = 0.5 * p[i] * p[n + i] * av[i] + 2.0 * p[i];
      L += u * u;
    }
    return L;
  };
  std::vector<double> gx(n), gy(n);
  double L = 0;
  for (int64_t i = 0; i < n; ++i) {
    double u = 0.5 * xv[i] * yv[i] * av[i] + 2.0 * xv[i];
    L += u * u;
    gx[i] = 2 * u * (0.5 * yv[i] * av[i] + 2.0);
    gy[i] = 2 * u * 0.5 * xv[i] * av[i];
  }
  EXPECT_NEAR(ex.tensor(g.loss()).download()[0], L, 1e-4 * L);
  EXPECT_CLOSE(ps.grad("x").download(), gx, 1e-5);
  EXPECT_CLOSE(ps.grad("y").download(), gy, 1e-5);
  // The analytic formula itself against finite differences on a few entries.
  std::vector<double> p(2 * n);
  for (int64_t i = 0; i < n; ++i) p[i] = xv[i], p[n + i] = yv[i];
  for (int64_t i : {0, 17, 1002}) {
    auto q = p;
    q[i] += 1e-5;
    double up = f(q);
    q[i] -= 2e-5;
    EXPECT_NEAR((up - f(q)) / 2e-5, gx[i], 1e-4 * (1 + std::abs(gx[i])));
  }

  // A second step gives the same gradients: they are zeroed, not accumulated across steps.
  Recorder rec2(dev);
  ex.record(rec2);
  rec2.run();
  EXPECT_CLOSE(ps.grad("x").download(), gx, 1e-5);
  EXPECT_FALSE(ex.has_grad(a));
}

// chunk 0: one arena; 32 KiB: two 16 KiB tensors per buffer, so the step spans several buffers
// (what a device's allocation limit forces on large steps).
class GraphChunkTest : public VkTest, public ::testing::WithParamInterface<uint64_t> {};

TEST_P(GraphChunkTest, ChainReusesMemoryAndStaysCorrect) {
  const int64_t n = 4096;
  const int K = 24;
  auto xv = random_floats(n, 4), yv = random_floats(n, 5);
  ParamStore ps;
  Graph g(ps);
  Value x = g.param("x", {n}, xv), y = g.param("y", {n}, yv);
  Value v = mul2(g, "m0", x, y);
  for (int k = 0; k < K; ++k) v = axpby_node(g, "c" + std::to_string(k), 0.9f, v, 0.1f, y);
  sum_loss(g, mul2(g, "sq", v, v));
  ExecutorOptions opts;
  opts.arena_chunk_bytes = GetParam();
  Executor ex(dev, g, opts);
  verify_plan(ex.ranges(), ex.plan());
  EXPECT_LT(ex.peak_bytes(), ex.unplanned_bytes() / 4) << ex.memory_summary();
  if (GetParam()) {
    EXPECT_GT(ex.plan().chunks(), 1u) << ex.memory_summary();
  }
  Recorder rec(dev);
  ex.record(rec);
  rec.run();
  // v_K = 0.9^K x y + c y with c = 0.1 (1 - 0.9^K) / 0.1 = 1 - 0.9^K; L = sum v_K^2.
  const double pk = std::pow(0.9, K), c = 1 - pk;
  std::vector<double> gx(n), gy(n);
  for (int64_t i = 0; i < n; ++i) {
    double vk = pk * xv[i] * yv[i] + c * yv[i];
    gx[i] = 2 * vk * pk * yv[i];
    gy[i] = 2 * vk * (pk * xv[i] + c);
  }
  EXPECT_CLOSE(ps.grad("x").download(), gx, 1e-4);
  EXPECT_CLOSE(ps.grad("y").download(), gy, 1e-4);
}

INSTANTIATE_TEST_SUITE_P(Arena, GraphChunkTest, ::testing::Values(uint64_t{0}, uint64_t{32768}));

TEST_F(GraphTest, CheckedRunNamesTheFirstNonFiniteNode) {
  const int64_t n = 64;
  std::vector<float> xv(n, 1.0f), yv(n, 2.0f);
  xv[5] = INFINITY;
  ParamStore ps;
  Graph g(ps);
  Value x = g.param("x", {n}, std::vector<float>(n, 1.0f)), y = g.param("y", {n}, yv);
  Value z = mul2(g, "first", x, y);
  sum_loss(g, mul2(g, "second", z, z));
  Executor ex(dev, g);
  Recorder rec(dev);
  EXPECT_TRUE(ex.run_checked(rec).ok);
  ps.value("x").upload(xv);
  Recorder rec2(dev);
  CheckResult r = ex.run_checked(rec2);
  EXPECT_FALSE(r.ok);
  EXPECT_EQ(r.node, "first");
  EXPECT_EQ(r.phase, "forward");
  EXPECT_NE(r.message().find("first"), std::string::npos);
}

TEST_F(GraphTest, ParamsRoundTripThroughSafetensors) {
  ParamStore ps;
  ps.add("enc.conv1.weight", {4, 3, 3, 3}, random_floats(108, 9));
  ps.add("enc.bn1.running_mean", {4}, {1, 2, 3, 4}, false);
  ps.add("head.bias", {5}, random_floats(5, 10));
  ps.allocate(dev);
  EXPECT_EQ(ps.trainable_count(), 113);
  EXPECT_EQ(ps.value("head.bias").offset % 256, 0u);
  TensorFile f;
  ps.save_to(f, true);
  EXPECT_TRUE(f.has("optimizer.exp_avg.enc.conv1.weight"));
  EXPECT_FALSE(f.has("optimizer.exp_avg.enc.bn1.running_mean"));
  const std::string path = (std::filesystem::temp_directory_path() / ("vkdba_test_params_" + std::to_string(::getpid()) + ".safetensors")).string();
  write_safetensors(path, f);

  ParamStore other;
  other.add("enc.conv1.weight", {4, 3, 3, 3}, std::vector<float>(108, 0.0f));
  other.add("enc.bn1.running_mean", {4}, std::vector<float>(4, 0.0f), false);
  other.add("head.bias", {5}, std::vector<float>(5, 0.0f));
  other.allocate(dev);
  other.load_from(read_safetensors(path), true);
  EXPECT_EQ(other.value("enc.conv1.weight").download(), ps.value("enc.conv1.weight").download());
  EXPECT_EQ(other.value("enc.bn1.running_mean").download(), (std::vector<float>{1, 2, 3, 4}));

  ParamStore wrong;
  wrong.add("head.bias", {6}, std::vector<float>(6, 0.0f));
  wrong.allocate(dev);
  try {
    wrong.load_from(read_safetensors(path), false);
    FAIL() << "a misshapen tensor loaded";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("head.bias"), std::string::npos) << e.what();
  }
  std::filesystem::remove(path);
}
