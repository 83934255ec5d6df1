// The model end to end: (1) the networks against the same networks in PyTorch (a golden file
// from tools/gen_model_golden.py: outputs, every parameter gradient, batch-norm running
// statistics); (2) one training step of the full model (BA on) at tiny sizes, whose parameter
// gradients match central finite differences of the loss.
#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <cmath>
#include <functional>
#include <memory>

#include "host/graph/graph.h"
#include "host/model/model.h"
#include "host/model/networks.h"
#include "host/model/nodes.h"
#include "kernels/adam.h"
#include "kernels/ba_ref.h"
#include "kernels/basic.h"
#include "kernels/avgpool_ref.h"
#include "kernels/photometric_ref.h"
#include "kernels/resample_ref.h"
#include "kernels/se3_ops_ref.h"
#include "kernels/smoothness_ref.h"
#include "kernels/warp_ref.h"
#include "tests/support/testing.h"

using namespace vkdba;
using namespace vkdba::graph;
using namespace vkdba::model;
using namespace vkdba::testing;

class ModelTest : public VkTest {};

// sum(w * y) as a terminal loss node: its backward adds w to y's gradient (dTotal/dterm = 1).
static Value dot_loss(Graph& g, const std::string& name, Value y, Value w) {
  Value l = g.value(name + ".out", {1});
  NodeSpec n{name, "dot", {y, w}, {l},
             [=](const Ctx& c) {
               Tensor tmp = c.scratch.alloc(c.t(y).shape, name + ".tmp");
               ops::mul(c.rec, c.t(y), c.t(w), tmp);
               ops::reduce(c.rec, tmp, c.t(l), ops::ReduceOp::Sum);
             },
             [=](const Ctx& c) { ops::axpby(c.rec, 1.0f, c.t(w), 1.0f, c.g(y), c.g(y)); },
             std::vector<Value>{w}};
  g.add(std::move(n));
  return l;
}

static std::vector<float> sin_weights(int64_t n, int k) {
  std::vector<float> w(n);
  for (int64_t i = 0; i < n; ++i) w[i] = static_cast<float>(std::sin(0.37 * i + k));
  return w;
}

// The names read back to the same value; a bad one names what it is and the choices.
TEST(ModelOptions, NamesRoundTrip) {
  for (BAMode m : {BAMode::Off, BAMode::On, BAMode::Prior}) EXPECT_EQ(parse_ba_mode(ba_mode_name(m)), m);
  for (SynthesisDepth d : {SynthesisDepth::Refined, SynthesisDepth::Network, SynthesisDepth::Both})
    EXPECT_EQ(parse_synthesis_depth(synthesis_depth_name(d)), d);
  for (DepthNorm n : {DepthNorm::DepthMean, DepthNorm::DispMean, DepthNorm::None})
    EXPECT_EQ(parse_depth_norm(depth_norm_name(n)), n);
  try {
    parse_ba_mode("of");
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(), "unknown BA mode 'of' (off, on or prior)");
  }
  try {
    choice("--decoder-bn", "yes", std::array{"off", "on"});
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(), "--decoder-bn takes off or on, not 'yes'");
  }
}

TEST_F(ModelTest, NetworksMatchPyTorch) {
  const TensorFile f = read_safetensors(test_data("model_golden.safetensors"));
  const HostTensor& image = f.get("input.image");
  const int64_t B = image.shape[0], H = image.shape[2], W = image.shape[3];
  ParamStore ps;
  Graph g(ps);
  Layers L(g, 0, true);
  const EncoderConfig enc_cfg{4, {4, 4, 4, 4}};
  Value img = g.input("image", {B, 3, H, W}), pairs = g.input("pairs", {B, 6, H, W});
  auto enc = resnet18_encoder(L, "encoder", img, enc_cfg);
  auto disps = depth_decoder(L, "depth", enc, H, W, DecoderConfig{{4, 4, 4, 4, 4}, false});
  auto penc = resnet18_encoder(L, "pose_encoder", pairs, enc_cfg);
  Value pose = pose_decoder(L, "pose", penc[4], 8);
  std::vector<Value> terms, weights;
  for (int s = 0; s < 4; ++s) {
    weights.push_back(g.input("w" + std::to_string(s), g.shape(disps[s])));
    terms.push_back(dot_loss(g, "dot" + std::to_string(s), disps[s], weights.back()));
    g.keep(disps[s]);
  }
  weights.push_back(g.input("wp", g.shape(pose)));
  terms.push_back(dot_loss(g, "dotp", pose, weights.back()));
  g.keep(pose);
  total_loss(g, terms);
  Executor ex(dev, g);
  ps.load_from(f, false);

  ex.tensor(img).upload(image.data);
  // Pair b is (image b, image 1-b), as the generator builds it.
  const size_t plane = static_cast<size_t>(3 * H * W);
  std::vector<float> pv(2 * plane * B);
  for (int64_t b = 0; b < B; ++b) {
    std::copy_n(image.data.begin() + b * plane, plane, pv.begin() + 2 * b * plane);
    std::copy_n(image.data.begin() + (B - 1 - b) * plane, plane, pv.begin() + (2 * b + 1) * plane);
  }
  ex.tensor(pairs).upload(pv);
  for (int k = 0; k < 5; ++k) ex.tensor(weights[k]).upload(sin_weights(shape_numel(g.shape(weights[k])), k));
  Recorder rec(dev);
  ex.record(rec);
  rec.run();

  for (int s = 0; s < 4; ++s) {
    const HostTensor& want = f.get("out.disp_" + std::to_string(s), g.shape(disps[s]));
    EXPECT_CLOSE(ex.tensor(disps[s]).download(), to_double(want.data), 1e-4) << "disparity " << s;
  }
  EXPECT_CLOSE(ex.tensor(pose).download(), to_double(f.get("out.pose").data), 1e-4);
  EXPECT_NEAR(ex.tensor(g.loss()).download()[0], f.get("out.loss").data[0], 1e-3);
  int checked = 0;
  for (auto& e : ps.entries()) {
    if (e.trainable) {
      const HostTensor& want = f.get("grad." + e.name, e.shape);
      EXPECT_CLOSE(ps.grad(e.name).download(), to_double(want.data), 2e-3) << "gradient of " << e.name;
    } else {
      const HostTensor& want = f.get("after." + e.name, e.shape);
      EXPECT_CLOSE(ps.value(e.name).download(), to_double(want.data), 1e-4) << e.name << " after the step";
    }
    ++checked;
  }
  EXPECT_GT(checked, 100);
}

// Central differences along the gradient of one parameter tensor (normalised): a dense
// direction, so the kinks of L1, SSIM's clamp and ReLU average out over many pixels. The
// analytic directional derivative is |grad|.
// eps = 0 picks the step from the float loss's resolution: the smallest step over which the
// loss L0 changes by ~150 of its float quanta (h = 75 ulp(L0) / |grad|: its rounding, a few
// quanta, costs ~2%). Smaller steps cross fewer ReLU and max-pool kinks; at 1e-4
// depth.upconv_1_1.conv.bias (|grad| 0.001) reads 0.88 to 1.17 of |grad| from rounding alone.
static void expect_directional(ParamStore& ps, const std::string& name, const std::function<double(const std::vector<float>&)>& loss_at,
                               const std::vector<float>& base, double eps, double tol, int* compared, double L0 = 0) {
  const int idx = ps.find(name);
  ASSERT_GE(idx, 0) << name;
  const auto grad = ps.grad(idx).download();
  double norm = 0;
  for (float v : grad) norm += double(v) * v;
  norm = std::sqrt(norm);
  if (norm < 1e-7) {
    ADD_FAILURE() << name << " has no gradient";
    return;
  }
  if (eps == 0) {
    const float l = static_cast<float>(L0);
    eps = std::clamp(75 * (std::nextafter(l, INFINITY) - l) / norm, 1e-5, 3e-3);
  }
  auto v = base;
  const int64_t off = ps.entry(idx).offset;
  for (size_t i = 0; i < grad.size(); ++i) v[off + i] = static_cast<float>(base[off + i] + eps * grad[i] / norm);
  const double up = loss_at(v);
  for (size_t i = 0; i < grad.size(); ++i) v[off + i] = static_cast<float>(base[off + i] - eps * grad[i] / norm);
  const double fd = (up - loss_at(v)) / (2 * eps);
  EXPECT_NEAR(norm, fd, tol * norm) << name << ": |grad| " << norm << ", directional differences " << fd << " at step " << eps;
  ++*compared;
}


// Smooth random images: a sum of a few sinusoids per channel, shifted per frame.
static std::vector<float> pattern(int B, int H, int W, double shift, uint64_t seed) {
  std::vector<float> v(static_cast<size_t>(B) * 3 * H * W);
  auto r = random_floats(B * 3 * 6, seed, 0.5f, 2.0f);
  for (int b = 0; b < B; ++b)
    for (int c = 0; c < 3; ++c) {
      const float* q = &r[(b * 3 + c) * 6];
      for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
          const double u = x + shift;
          v[((static_cast<size_t>(b) * 3 + c) * H + y) * W + x] = static_cast<float>(
              0.5 + 0.2 * std::sin(q[0] * u * 0.3 + q[1]) * std::cos(q[2] * y * 0.25 + q[3]) + 0.1 * std::sin(q[4] * (u + y) * 0.2 + q[5]));
        }
    }
  return v;
}

// A tiny step's inputs: smooth patterns, the sources shifted by -1.5 and +1.5 pixels.
static StepInputs tiny_inputs(const ModelConfig& cfg) {
  const int B = cfg.batch, H = cfg.height, W = cfg.width, S = cfg.sources;
  StepInputs in;
  in.target = pattern(B, H, W, 0.0, 1);
  for (int s = 0; s < S; ++s) in.sources.push_back(pattern(B, H, W, s == 0 ? -1.5 : 1.5, 1));
  auto norm = [](std::vector<float> v) {
    for (auto& x : v) x = (x - kImageMean) / kImageStd;
    return v;
  };
  const size_t plane = static_cast<size_t>(3) * H * W;
  for (int b = 0; b < B; ++b) {
    for (int f = 0; f <= (cfg.ba == BAMode::Off ? 0 : S); ++f) {
      const auto& src = f == 0 ? in.target : in.sources[f - 1];
      auto n = norm(std::vector<float>(src.begin() + b * plane, src.begin() + (b + 1) * plane));
      in.frames.insert(in.frames.end(), n.begin(), n.end());
    }
    for (int s = 0; s < S; ++s) {
      auto t = norm(std::vector<float>(in.target.begin() + b * plane, in.target.begin() + (b + 1) * plane));
      auto u = norm(std::vector<float>(in.sources[s].begin() + b * plane, in.sources[s].begin() + (b + 1) * plane));
      in.pairs.insert(in.pairs.end(), t.begin(), t.end());
      in.pairs.insert(in.pairs.end(), u.begin(), u.end());
    }
    const float K[9] = {0.8f * W, 0, 0.5f * (W - 1), 0, 0.8f * W, 0.5f * (H - 1), 0, 0, 1};
    in.K.insert(in.K.end(), K, K + 9);
  }
  return in;
}

// One training step of the whole model at tiny sizes: its parameter gradients against central
// differences of the loss along each parameter's gradient direction.
static void check_step(Device& dev, BAMode mode, double tol, double eps,
                       const std::function<void(ModelConfig&)>& variant = nullptr) {

  ModelConfig cfg = preset_config("tiny");
  cfg.ba = mode;
  if (variant) variant(cfg);
  // Sum over sources without auto-masking: the loss is then smooth in the parameters (the
  // minimum and the identity mask switch between branches, which differences cannot follow).
  cfg.photometric.reduce = ops::SourceReduce::Sum;
  cfg.photometric.automask = false;
  // Without the validity mask too: a pixel crossing the border would change the masked mean by a
  // jump as large as the differences measure (border padding keeps the loss continuous).
  cfg.photometric.use_valid_mask = false;
  ParamStore ps;
  TrainModel m(dev, ps, cfg);
  const StepInputs in = tiny_inputs(cfg);
  // Away from the identity pose: there every sample sits on a pixel centre, where the warp's
  // derivative is one-sided (spec) and central differences would straddle the kink.
  ps.value("pose.pose_2.bias").upload(std::vector<float>{8, 3, -5, 2, -3, 1});
  m.upload(in);
  auto& ex = m.executor();
  {
    Recorder rec(dev);
    ex.record(rec);
    rec.run();
  }
  const double L0 = ex.tensor(m.terms.back().second).download()[0];
  ASSERT_TRUE(std::isfinite(L0));
  auto loss_at = [&](const std::vector<float>& values) {
    ps.values().upload(values);
    Recorder rec(dev);
    ex.record_forward(rec);
    rec.run();
    return static_cast<double>(ex.tensor(m.terms.back().second).download()[0]);
  };
  const std::vector<float> base = ps.values().download();
  // The forward alone reproduces the step's loss (the differences below rely on it).
  const double again = loss_at(base);
  ASSERT_NEAR(again, L0, 1e-6 * std::abs(L0)) << "the forward is not repeatable";
  int compared = 0;
  // Not the pose encoder's stem (conv1, bn1): the loss sees it through 6 pose numbers per pair,
  // behind the stem's ReLU and max-pool at full resolution, so its differences follow the kinks
  // (pose_encoder.conv1.weight read 0.18, 0.58, 0.74 and 0.81 of |grad| at steps 3e-2 to 1e-3,
  // and 0.92 to 1.14 at ~5e-5 where the float loss's rounding takes over). Its kernels are the
  // convolution's and batch norm's, checked on their own; layer1.0.conv1 checks the encoder's
  // wiring (0.97-1.01 of |grad|).
  for (const char* name : {"depth.dispconv_0.weight", "depth.dispconv_3.weight", "depth.upconv_1_1.conv.bias", "encoder.layer1.0.conv1.weight",
                           "encoder.bn1.weight", "pose.pose_2.bias", "pose.squeeze.weight", "pose_encoder.layer1.0.conv1.weight",
                           "fpn.merge_1.weight", "ba.level1.mlp", "ba.level3.mlp"}) {
    if (cfg.ba == BAMode::Off && (std::string(name).rfind("ba.", 0) == 0 || std::string(name).rfind("fpn", 0) == 0)) continue;
    expect_directional(ps, name, loss_at, base, eps, tol, &compared, L0);
  }
  ps.values().upload(base);
  EXPECT_GE(compared, 5) << "too many parameters without gradient";
}

TEST_F(ModelTest, TrainingStepGradientsMatchFiniteDifferencesNoBA) { check_step(dev, BAMode::Off, 0.2, 0); }

// With BA the loss is only piecewise smooth at these sizes: the layer's validity mask (a
// point leaving a 5x6 feature map) changes its normal equations by a jump. The layer itself
// is checked exactly against its double reference by its own tests; here the whole step's
// gradients must agree with the differences to within a loose bound.
// The step is 3e-3: at 1e-3 and 3e-4 the differences of depth.upconv_1_1.conv.bias (|grad|
// 2.5e-4, the smallest compared) swing from 0.2x to 1.8x of it as mask jumps fall inside or
// outside the step; at 3e-3 and 1e-2 they agree.
TEST_F(ModelTest, TrainingStepGradientsMatchFiniteDifferencesWithBA) { check_step(dev, BAMode::On, 0.6, 3e-3); }

// The options that change the graph: residual disparity heads (each finer logit adds the
// upsampled coarser one) and both depths in the scale-0 synthesis.
TEST_F(ModelTest, TrainingStepGradientsResidualHeadsNoBA) {
  check_step(dev, BAMode::Off, 0.2, 0, [](ModelConfig& c) { c.decoder.residual_heads = true; });
}
// (Residual heads with BA are not differenced: their initial depth, a sum of four random heads,
// puts the tiny BA layer where its mask jumps dominate: the differences of ba.level3.mlp read
// 0.45, 1.13 and 0.87 at steps 1e-3, 3e-3 and 1e-2 against a gradient of 0.28. The heads'
// graph is checked above, and the layer's gradients hold for any input depth.)
// The photometric terms of scales 1-3 at their own sizes: downsampled images, scaled K.
TEST_F(ModelTest, TrainingStepGradientsLossAtScaleResolutionNoBA) {
  check_step(dev, BAMode::Off, 0.2, 0, [](ModelConfig& c) { c.loss_at_scale_resolution = true; });
}
TEST_F(ModelTest, TrainingStepGradientsBothDepthsWithBA) {
  check_step(dev, BAMode::On, 0.6, 3e-3, [](ModelConfig& c) { c.synthesis = SynthesisDepth::Both; });
}


// stop_gradient: the value passes forward unchanged, and nothing flows back through it. Two
// smoothness terms read x, one through the node: x's gradient is the other term's alone.
// The step's forward and backward recorded once and replayed on each new batch gives the same
// losses and parameters over 5 steps, bit for bit, as recording it every step (Adam recorded
// each step in both, as its step count is a push constant). With BA, whose backward once kept
// stale sums in a replay.
TEST_F(ModelTest, ReplayedStepsMatchReRecordedSteps) {
  ModelConfig cfg = preset_config("tiny");
  cfg.ba = BAMode::Prior;
  auto train = [&](bool replay) {
    ParamStore ps;
    TrainModel m(dev, ps, cfg);
    const int64_t n = ps.trainable_elems();
    std::unique_ptr<Recorder> kept;
    std::vector<float> losses;
    for (int step = 1; step <= 5; ++step) {
      StepInputs in = tiny_inputs(cfg);
      for (auto& v : in.frames) v += 0.05f * step;  // a new batch each step
      for (auto& v : in.target) v = std::clamp(v + 0.02f * step, 0.0f, 1.0f);
      m.upload(in);
      if (replay && kept) {
        kept->replay();
      } else {
        RecorderOptions o;
        o.replayable = replay;
        auto rec = std::make_unique<Recorder>(dev, o);
        m.executor().record(*rec);
        rec->run();
        if (replay) kept = std::move(rec);
      }
      losses.push_back(m.executor().tensor(m.terms.back().second).download()[0]);
      Recorder rec(dev);
      ops::AdamParams ap;
      ap.lr = 1e-3;
      ops::adam_step(rec, ps.values().view(0, {n}), ps.grads().view(0, {n}), ps.adam_m().view(0, {n}),
                     ps.adam_v().view(0, {n}), step, ap);
      rec.run();
    }
    return std::make_pair(losses, ps.values().download());
  };
  const auto recorded = train(false), replayed = train(true);
  EXPECT_NE(recorded.first[0], recorded.first[4]);  // the batches and the parameters changed
  EXPECT_EQ(replayed.first, recorded.first);
  EXPECT_TRUE(replayed.second == recorded.second) << "the parameters after 5 steps differ";
}

TEST_F(ModelTest, StopGradientPassesValuesButNoGradient) {
  const int B = 2, H = 12, W = 16;
  std::vector<float> xv(B * H * W);
  for (size_t i = 0; i < xv.size(); ++i) xv[i] = 0.2f + 0.1f * std::sin(0.37f * i);
  auto grad_of_x = [&](bool with_stopped, double* loss) {
    ParamStore ps;
    Graph g(ps);
    Value x = g.param("x", {B, 1, H, W}, xv);
    Value img = g.input("img", {B, 3, H, W});
    std::vector<Value> terms = {smoothness(g, "direct", x, img, 0.1f)};
    if (with_stopped) terms.push_back(smoothness(g, "stopped", stop_gradient(g, "stop", x), img, 0.3f));
    total_loss(g, terms);
    Executor ex(dev, g);
    ex.tensor(img).upload(pattern(B, H, W, 0.0, 2));
    Recorder rec(dev);
    ex.record(rec);
    rec.run();
    *loss = ex.tensor(g.loss()).download()[0];
    return ps.grad("x").download();
  };
  double l1 = 0, l2 = 0;
  const auto g1 = grad_of_x(false, &l1), g2 = grad_of_x(true, &l2);
  // The stopped term's forward counts: 0.3 / 0.1 of the direct one, on the same values.
  EXPECT_NEAR(l2, 4 * l1, 1e-5 * l2);
  ASSERT_GT(l1, 0);
  double norm = 0;
  for (size_t i = 0; i < g1.size(); ++i) {
    EXPECT_EQ(g1[i], g2[i]) << "element " << i;
    norm += std::abs(g1[i]);
  }
  EXPECT_GT(norm, 0);
}

// With ba_depth_gradient off the BA layer reads the CNN's depth as a constant: with the refined
// depth at scale 0, the finest head (dispconv_0, which reaches the loss only through the
// layer) gets no gradient, while the layer's own parameters and the coarser heads still do.
TEST_F(ModelTest, BADepthGradientOffStopsTheLayersDepthGradient) {
  for (bool on : {true, false}) {
    ModelConfig cfg = preset_config("tiny");
    cfg.ba = BAMode::On;
    cfg.ba_depth_gradient = on;
    ParamStore ps;
    TrainModel m(dev, ps, cfg);
    m.upload(tiny_inputs(cfg));
    Recorder rec(dev);
    m.executor().record(rec);
    rec.run();
    auto l1 = [&](const char* name) {
      double s = 0;
      for (float v : ps.grad(name).download()) s += std::abs(v);
      return s;
    };
    SCOPED_TRACE(on ? "depth gradient on" : "depth gradient off");
    if (on) EXPECT_GT(l1("depth.dispconv_0.weight"), 0);
    else EXPECT_EQ(l1("depth.dispconv_0.weight"), 0);
    EXPECT_GT(l1("depth.dispconv_1.weight"), 0);
    EXPECT_GT(l1("ba.level1.mlp"), 0);
    EXPECT_GT(l1("fpn.merge_1.weight"), 0);
  }
}

// The loss-side chain alone, piece by piece: disparity -> depth -> mean normalisation -> warp ->
// photometric, and the smoothness term. The device's gradient is compared with the chain's
// gradient computed in double on the CPU references (their backward functions, each checked
// against differences in its own test), and that reference gradient with central differences
// of the double loss. Differences of the float loss cannot do this job: along x's gradient the
// loss changes by 2 eps |grad| ~ 1e-5 over a step, while its float32 rounding moves with the
// machine's summation order by ~1e-7 to 1e-6, so the quotient was off by up to 7% on some CPUs
// while the gradient was right to 1e-5.
enum class Chain { Depth, Disp, DispNorm, DispNormUp, Smooth, All };

struct ChainProblem {
  static constexpr int B = 2, S = 2, H = 24, W = 32;
  Chain chain;
  std::vector<double> target, K;
  std::vector<std::vector<double>> src;
  bool photometric() const { return chain != Chain::Smooth; }
  bool smooth() const { return chain == Chain::Smooth || chain == Chain::All; }
  bool disparity() const { return chain != Chain::Depth; }
  bool normalised() const { return chain == Chain::DispNorm || chain == Chain::DispNormUp || chain == Chain::All; }
};

struct ChainRef {
  double loss = 0;
  std::vector<double> gx, gp;               // dL/dx, dL/dpv
  std::vector<std::vector<double>> masks;   // the warp's validity masks (the loss's only jumps)
};

// The chain in double: its loss and, by the references' backward functions, its gradient.
static ChainRef chain_ref(const ChainProblem& q, const std::vector<double>& x, const std::vector<double>& pv) {
  const int B = q.B, S = q.S, H = q.H, W = q.W;
  const size_t n = size_t(B) * H * W, hw = size_t(H) * W;
  const double a = double(1.0f / 100.0f), b = double(1.0f / 0.1f - 1.0f / 100.0f);  // disp_to_depth(0.1, 100)
  ChainRef r;
  r.gx.assign(n, 0);
  r.gp.assign(pv.size(), 0);
  std::vector<double> u = x;
  if (q.chain == Chain::DispNormUp)
    u = ref::resample_forward(true, B, H / 2, W / 2, H, W, ref::avgpool_forward(B, H, W, H / 2, W / 2, x));
  std::vector<double> d = u;
  if (q.disparity())
    for (auto& v : d) v = 1 / (a + b * v);
  std::vector<double> mean(B, 1), y = d;
  if (q.normalised())
    for (int i = 0; i < B; ++i) {
      double s = 0;
      for (size_t k = 0; k < hw; ++k) s += d[i * hw + k];
      mean[i] = s / hw + 1e-7;
      for (size_t k = 0; k < hw; ++k) y[i * hw + k] = d[i * hw + k] / mean[i];
    }
  if (q.photometric()) {
    std::vector<double> pose(size_t(B) * S * 16);
    for (int k = 0; k < B * S; ++k) {
      const auto P = ref::pose_vec_pose<double>({pv[6 * k], pv[6 * k + 1], pv[6 * k + 2], pv[6 * k + 3], pv[6 * k + 4], pv[6 * k + 5]});
      std::copy(P.begin(), P.end(), pose.begin() + 16 * k);
    }
    const ref::ImageDims id{B, 3, H, W};
    std::vector<std::vector<double>> warped(S), maps(S), gmaps(S, std::vector<double>(n, 0));
    r.masks.resize(S);
    for (int s = 0; s < S; ++s) {
      ref::warp_forward({B, 3, H, W, S, s}, q.src[s], y, pose, q.K, warped[s], r.masks[s]);
      maps[s] = ref::photometric_map(id, warped[s], q.target, 0.85);
    }
    r.loss += ref::photometric_loss(maps, {}, r.masks, ref::LossOptions{}, &gmaps);
    std::vector<double> gy(n, 0), gpose(pose.size(), 0), none;
    for (int s = 0; s < S; ++s) {
      std::vector<double> gw(warped[s].size(), 0);
      ref::photometric_map_backward(id, warped[s], q.target, gmaps[s], 0.85, gw);
      ref::warp_backward({B, 3, H, W, S, s}, q.src[s], y, pose, q.K, gw, none, gy, gpose);
    }
    for (int k = 0; k < B * S; ++k) {
      ref::Pose<double> gT;
      std::copy_n(gpose.begin() + 16 * k, 16, gT.begin());
      std::array<double, 6> g6{};
      ref::pose_vec_pose_backward<double>({pv[6 * k], pv[6 * k + 1], pv[6 * k + 2], pv[6 * k + 3], pv[6 * k + 4], pv[6 * k + 5]}, gT, g6);
      for (int e = 0; e < 6; ++e) r.gp[6 * k + e] += g6[e];
    }
    std::vector<double> gd = gy;
    if (q.normalised())  // y = d / m: gd = (gy - mean(gy * y)) / m
      for (int i = 0; i < B; ++i) {
        double s = 0;
        for (size_t k = 0; k < hw; ++k) s += gy[i * hw + k] * y[i * hw + k];
        for (size_t k = 0; k < hw; ++k) gd[i * hw + k] = (gy[i * hw + k] - s / hw) / mean[i];
      }
    std::vector<double> gu = gd;
    if (q.disparity())
      for (size_t k = 0; k < n; ++k) gu[k] = -b * d[k] * d[k] * gd[k];
    if (q.chain == Chain::DispNormUp) { const auto a = ref::avgpool_backward(B, H, W, H / 2, W / 2, ref::resample_backward(true, B, H / 2, W / 2, H, W, gu)); r.gx.resize(a.size(), 0.0); for (size_t i = 0; i < a.size(); ++i) r.gx[i] += a[i]; }
    else
      for (size_t k = 0; k < n; ++k) r.gx[k] += gu[k];
  }
  if (q.smooth()) {
    r.loss += ref::smoothness(x, q.target, B, 3, H, W, 0.1);
    ref::smoothness_backward(x, q.target, B, 3, H, W, 0.1, r.gx);
  }
  return r;
}

// The reference gradient against central differences of the double loss along a direction v.
// The step is small enough that no sample crosses the image border (the validity mask, the
// loss's only jumps, is the same at both ends: checked, not assumed).
static void expect_ref_directional(const ChainProblem& q, const std::vector<double>& x, const std::vector<double>& pv,
                                   const ChainRef& r, bool along_x, const std::vector<double>& v, const char* what) {
  const double h = 1e-6;
  auto moved = [&](double t) {
    auto xm = x, pm = pv;
    auto& target = along_x ? xm : pm;
    for (size_t i = 0; i < v.size(); ++i) target[i] += t * v[i];
    return chain_ref(q, xm, pm);
  };
  const ChainRef up = moved(h), down = moved(-h);
  ASSERT_EQ(up.masks, r.masks) << what << ": a sample crossed the border within the step";
  ASSERT_EQ(down.masks, r.masks) << what << ": a sample crossed the border within the step";
  const auto& g = along_x ? r.gx : r.gp;
  double analytic = 0;
  for (size_t i = 0; i < v.size(); ++i) analytic += g[i] * v[i];
  const double fd = (up.loss - down.loss) / (2 * h);
  // Relative 1e-5, with a floor for the double loss's own rounding over the step (~1e-16 / h).
  EXPECT_WITHIN(fd, analytic, 1e-5 * std::abs(analytic) + 1e-9) << what << ": the double reference's gradient";
}

static void check_chain(Device& dev, Chain chain, bool fused) {
  ChainProblem q{chain};
  const int B = q.B, S = q.S, H = q.H, W = q.W;
  ParamStore ps;
  Graph g(ps);
  Layers L(g, 0, true);
  std::vector<float> dv(B * H * W);
  for (size_t i = 0; i < dv.size(); ++i) dv[i] = 1.0f + 0.3f * std::sin(0.1f * i);
  if (chain != Chain::Depth)
    for (auto& d : dv) d = 0.1f + 0.05f * d;  // a sigmoid disparity
  const auto pvals = random_floats(B * S * 6, 3, -2, 2);
  Value x = g.param("x", {B, 1, H, W}, dv);
  Value pv = g.param("pv", {B * S, 6}, pvals);
  Value target = g.input("target", {B, 3, H, W}), K = g.input("K", {B, 3, 3});
  std::vector<Value> src = {g.input("s0", {B, 3, H, W}), g.input("s1", {B, 3, H, W})};
  Value depth = x;
  if (chain == Chain::DispNormUp) {
    Value small = L.resize("down", x, ops::Resample::Area, H / 2, W / 2);
    depth = L.resize("up", small, ops::Resample::Bilinear, H, W);
  }
  if (q.disparity()) depth = disp_to_depth(g, "d2d", depth, 0.1f, 100.0f);
  if (q.normalised()) depth = mean_norm(g, "norm", depth);
  Value T = pose_vec(g, "pose_vec", pv, B, S);
  std::vector<Value> terms;
  if (q.photometric()) {
    ops::PhotometricLossOptions po;
    if (fused) {
      terms.push_back(warp_photometric_loss(g, "photo", target, src, depth, T, K, po));
    } else {
      std::vector<Warped> w;
      for (int s = 0; s < S; ++s) w.push_back(warp(g, "warp" + std::to_string(s), src[s], depth, T, s, K));
      terms.push_back(photometric_loss(g, "photo", target, w, src, po));
    }
  }
  if (q.smooth()) terms.push_back(smoothness(g, "smooth", x, target, 0.1f));
  total_loss(g, terms);
  Executor ex(dev, g);
  const auto tv = pattern(B, H, W, 0.0, 1), s0 = pattern(B, H, W, -1.5, 1), s1 = pattern(B, H, W, 1.5, 1);
  ex.tensor(target).upload(tv);
  ex.tensor(src[0]).upload(s0);
  ex.tensor(src[1]).upload(s1);
  std::vector<float> kv;
  for (int b = 0; b < B; ++b) kv.insert(kv.end(), {0.8f * W, 0, 0.5f * (W - 1), 0, 0.8f * W, 0.5f * (H - 1), 0, 0, 1});
  ex.tensor(K).upload(kv);
  Recorder rec(dev);
  ex.record(rec);
  rec.run();

  q.target = to_double(tv);
  q.src = {to_double(s0), to_double(s1)};
  q.K = to_double(kv);
  const auto xd = to_double(dv), pd = to_double(pvals);
  const ChainRef r = chain_ref(q, xd, pd);
  SCOPED_TRACE("chain " + std::to_string(static_cast<int>(chain)) + (fused ? " fused warp" : ""));
  EXPECT_WITHIN(ex.tensor(g.loss()).download()[0], r.loss, 1e-5 * r.loss) << "the loss";
  // Float against double through a bilinear warp and an L1 + SSIM loss: observed <= 4e-5 of
  // the largest gradient element (docs/testing.md has the margins).
  EXPECT_CLOSE(ps.grad("x").download(), r.gx, 2e-4) << "dL/dx";
  if (q.photometric()) {
    EXPECT_CLOSE(ps.grad("pv").download(), r.gp, 2e-4) << "dL/dpv";
  }
  // The reference itself, along its own gradient and along a fixed dense direction.
  auto unit = [](std::vector<double> v) {
    double s = 0;
    for (double e : v) s += e * e;
    for (auto& e : v) e /= std::sqrt(s);
    return v;
  };
  std::vector<double> dense(xd.size());
  for (size_t i = 0; i < dense.size(); ++i) dense[i] = std::sin(0.61 * i + 0.3);
  expect_ref_directional(q, xd, pd, r, true, unit(r.gx), "x, along the gradient");
  expect_ref_directional(q, xd, pd, r, true, unit(dense), "x, a dense direction");
  if (q.photometric()) expect_ref_directional(q, xd, pd, r, false, unit(r.gp), "pv, along the gradient");
}

TEST_F(ModelTest, LossChainGradients) {
  for (Chain c : {Chain::Depth, Chain::Disp, Chain::DispNorm, Chain::DispNormUp, Chain::Smooth, Chain::All}) check_chain(dev, c, false);
  // The training step's photometric term: each warp fused into its map.
  for (Chain c : {Chain::Depth, Chain::Disp, Chain::DispNorm, Chain::DispNormUp, Chain::All}) check_chain(dev, c, true);
}

// The model's pose with BA (the layer refining the pose network's on one source): a pose of
// SE(3), different from the network's alone on textured frames that differ, and K is required.
TEST_F(ModelTest, PoseInferenceWithBA) {
  ModelConfig cfg = preset_config("tiny");
  cfg.ba = BAMode::On;
  ParamStore ps;
  register_parameters(ps, cfg);
  ps.allocate(dev);
  const int H = cfg.height, W = cfg.width;
  std::vector<std::pair<std::vector<float>, std::vector<float>>> pairs;
  for (int i = 0; i < 2; ++i) {
    pairs.push_back({pattern(1, H, W, 0.0, 7 + i), pattern(1, H, W, 0.7, 7 + i)});
  }
  const std::vector<float> K1 = {0.8f * W, 0, 0.5f * (W - 1), 0, 0.8f * W, 0.5f * (H - 1), 0, 0, 1};
  std::vector<float> K = K1;
  K.insert(K.end(), K1.begin(), K1.end());
  PoseInference with_ba(dev, ps, cfg, 2);
  ModelConfig off = cfg;
  off.ba = BAMode::Off;
  PoseInference alone(dev, ps, off, 2);
  EXPECT_THROW(with_ba.run(pairs), Error);
  const auto Tb = with_ba.run(pairs, K), Tn = alone.run(pairs);
  double moved = 0;
  for (int i = 0; i < 2; ++i) {
    Eigen::Matrix3d R;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 4; ++c) {
        ASSERT_TRUE(std::isfinite(Tb[i][r * 4 + c]));
        if (c < 3) R(r, c) = Tb[i][r * 4 + c];
        moved += std::abs(Tb[i][r * 4 + c] - Tn[i][r * 4 + c]);
      }
    EXPECT_LT((R * R.transpose() - Eigen::Matrix3d::Identity()).norm(), 1e-4);
    EXPECT_EQ(Tb[i][15], 1.0f);
  }
  EXPECT_GT(moved, 1e-4) << "the BA layer did not change the pose network's pose";
}

// Depth from a coarser head (the diagnostic of eval --depth-head): finite, in the depth range,
// not the finest head's; a head the model lacks is refused naming it.
TEST_F(ModelTest, DepthInferenceFromEachHead) {
  ModelConfig cfg = preset_config("tiny");
  ParamStore ps;
  register_parameters(ps, cfg);
  ps.allocate(dev);
  const auto img = pattern(1, cfg.height, cfg.width, 0.0, 5);
  DepthInference h0(dev, ps, cfg, 1, 0), h1(dev, ps, cfg, 1, 1);
  const auto d0 = h0.run({img})[0], d1 = h1.run({img})[0];
  ASSERT_EQ(d0.size(), d1.size());
  double diff = 0;
  for (size_t i = 0; i < d1.size(); ++i) {
    ASSERT_GE(d1[i], cfg.min_depth * 0.999f);
    ASSERT_LE(d1[i], cfg.max_depth * 1.001f);
    diff += std::abs(d1[i] - d0[i]);
  }
  EXPECT_GT(diff / d1.size(), 1e-4 * cfg.min_depth) << "head 1 gave head 0's depth";
  try {
    DepthInference bad(dev, ps, cfg, 1, cfg.scales);
    FAIL() << "head " << cfg.scales << " was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("depth head " + std::to_string(cfg.scales)), std::string::npos) << e.what();
  }
}
