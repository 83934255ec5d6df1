// vkdba: the main command. With no arguments it generates a small dataset (once, cached),
// trains the cpu preset for 20 epochs, evaluates depth and pose on the generated test
// split and writes a report. Subcommands: all (the default), train, eval, infer, export.
#include <algorithm>
#include <array>
#include <Eigen/LU>
#include <opencv2/imgproc.hpp>

#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "host/cli/command_line.h"
#include "host/cli/dataset_setup.h"
#include "host/cli/export_command.h"
#include "host/data/gen/dataset.h"
#include "host/data/intrinsics.h"
#include "host/data/odometry.h"
#include "host/eval/baselines.h"
#include "host/eval/dataset_eval.h"
#include "host/eval/drivers.h"
#include "host/eval/infer_io.h"
#include "host/eval/report.h"
#include "host/model/model.h"
#include "host/model/pretrained.h"
#include "host/runtime/runtime.h"
#include "host/train/trainer.h"

using namespace vkdba;
namespace fs = std::filesystem;

using cli::Settings;

static const char* kCommands[][2] = {
    {"all", "(default) generate the dataset if needed, train, evaluate, write the report"},
    {"train", "train only (--resume continues a run)"},
    {"eval", "evaluate a run's checkpoint on the test split and odometry sequence; write the report"},
    {"infer", "depth maps for images, folders or videos: vkdba infer --run DIR --out DIR PATH..."},
    {"export", "a run as Monodepth2's model folder or ONNX: vkdba export --run DIR --format monodepth2|onnx OUT"}};

// CV_32FC3 RGB (any size) -> planes [3,H,W] at the model's size.
static std::vector<float> to_planes(const cv::Mat& rgb, int H, int W) {
  cv::Mat r;
  cv::resize(rgb, r, cv::Size(W, H), 0, 0, cv::INTER_AREA);
  std::vector<float> p(static_cast<size_t>(3) * H * W);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const cv::Vec3f v = r.at<cv::Vec3f>(y, x);
      for (int c = 0; c < 3; ++c) p[(static_cast<size_t>(c) * H + y) * W + x] = v[c];
    }
  return p;
}

struct EvalOutcome {
  eval::DepthEvalResult depth, flat, mean_depth;
  bool has_depth = false, has_mean_depth = false;  // pose-only data (odometry) has no depth
  std::vector<eval::OdometryEvalResult> pose;
  double pose_init_ate = 0;
  double pose_network_ate = -1;  // with BA: the trained pose network alone
  std::vector<eval::ReportFrame> frames;
};

// K0: the sequence's camera at its own image size (the BA layer needs it at the model's).
static eval::PosePredictor pose_predictor(model::PoseInference& net, const model::ModelConfig& m, const Eigen::Matrix3d& K0) {
  return [&net, m, K0](const std::vector<cv::Mat>& frames) {
    std::vector<std::pair<std::vector<float>, std::vector<float>>> pairs;
    std::vector<float> K;
    for (size_t i = 0; i + 1 < frames.size(); ++i) {
      pairs.push_back({to_planes(frames[i], m.height, m.width), to_planes(frames[i + 1], m.height, m.width)});
      const Eigen::Matrix3d k = data::scale_intrinsics(K0, static_cast<double>(m.width) / frames[i].cols,
                                                       static_cast<double>(m.height) / frames[i].rows);
      for (int e = 0; e < 9; ++e) K.push_back(static_cast<float>(k(e / 3, e % 3)));
    }
    auto T = net.run(pairs, K);
    // T_i maps camera-i points to camera i+1: X_{i+1} = T_i X_i, so camera i+1 to the first
    // camera is P_{i+1} = P_i T_i^-1.
    std::vector<Eigen::Matrix4d> poses = {Eigen::Matrix4d::Identity()};
    for (auto& t : T) {
      Eigen::Matrix4d M;
      for (int r = 0; r < 4; ++r)
        for (int c = 0; c < 4; ++c) M(r, c) = t[r * 4 + c];
      M.row(3) << 0, 0, 0, 1;
      poses.push_back(poses.back() * M.inverse());
    }
    return poses;
  };
}

// The model's poses (with BA in the config: the BA layer's refinement of the pose network's);
// network_only: the pose network's alone.
static double evaluate_pose_only(Device& dev, graph::ParamStore& params, model::ModelConfig m,
                                 const data::DatasetSource& ds, bool progress, std::vector<eval::OdometryEvalResult>* out,
                                 bool network_only = false) {
  if (network_only) m.ba = model::BAMode::Off;
  model::PoseInference net(dev, params, m, 4);
  eval::PoseEvalOptions po;
  po.progress = progress;
  double sum = 0;
  for (auto& seq : ds.odometry_sequences) {
    const auto calib = data::read_odometry_calib((fs::path(ds.odometry_root) / "sequences" / seq).string());
    const Eigen::Matrix3d K0 = calib.P[2].block<3, 3>(0, 0);
    auto r = eval::evaluate_pose_odometry(ds.odometry_root, seq, pose_predictor(net, m, K0), po);
    sum += r.ate.mean;
    if (out) out->push_back(std::move(r));
  }
  return ds.odometry_sequences.empty() ? 0 : sum / ds.odometry_sequences.size();
}

// The model's depth for one image at the model's size; with post_process, Monodepth's flip average.
static cv::Mat predict_depth(model::DepthInference& net, const model::ModelConfig& m, const cv::Mat& rgb, bool post_process) {
  auto d = net.run({to_planes(rgb, m.height, m.width)});
  cv::Mat depth = cv::Mat(m.height, m.width, CV_32F, d[0].data()).clone();
  if (!post_process) return depth;
  cv::Mat mirrored;
  cv::flip(rgb, mirrored, 1);
  auto f = net.run({to_planes(mirrored, m.height, m.width)});
  return eval::flip_post_process(depth, cv::Mat(m.height, m.width, CV_32F, f[0].data()));
}

static EvalOutcome evaluate(Device& dev, graph::ParamStore& params, const model::ModelConfig& m,
                            const data::DatasetSource& ds, const Settings& a) {
  EvalOutcome e;
  if (ds.test_split.empty()) {
    evaluate_pose_only(dev, params, m, ds, a.train.progress, &e.pose);
    if (m.ba != model::BAMode::Off) e.pose_network_ate = evaluate_pose_only(dev, params, m, ds, false, nullptr, true);
    return e;
  }
  model::DepthInference net(dev, params, m, 1, a.depth_head);
  eval::SplitEvalOptions so;
  so.max_images = a.max_images;
  so.progress = a.train.progress;
  so.depth.median_scaling = a.median_scaling;
  so.gt_cache_dir = a.dataset == "generated" ? "" : cli::cache_dir(a) + "/gt";
  so.on_frame = [&](int64_t i, const cv::Mat& rgb, const cv::Mat& gt, const cv::Mat& pred) {
    if (i < 4) e.frames.push_back({"test_" + std::to_string(i), rgb.clone(), gt.clone(), pred.clone(), "", "", ""});
  };
  eval::DepthPredictor predict = [&](const cv::Mat& rgb) { return predict_depth(net, m, rgb, a.post_process); };
  const std::string& split = ds.test_split;
  if (ds.kind != "generated") cli::check_test_frames(a, ds);
  e.depth = eval::evaluate_depth_split(ds.root, split, predict, so);
  e.has_depth = true;
  // The baseline the model must beat: a flat depth map (after the same median scaling).
  so.on_frame = nullptr;
  so.progress = false;
  e.flat = eval::flat_depth_baseline(ds.root, split, m.height, m.width, so);
  // The harder one: the training frames' mean depth map, predicted for every test image. A model
  // that only learnt the dataset's average layout scores about this.
  // (It reads every training frame's depth: on the generated data only.)
  if (ds.kind == "generated") {
    e.mean_depth = eval::mean_depth_baseline(ds.root, ds.train_split, split, eval::DepthSource::Auto, so).result;
    e.has_mean_depth = true;
  }
  evaluate_pose_only(dev, params, m, ds, a.train.progress, &e.pose);
  if (m.ba != model::BAMode::Off) e.pose_network_ate = evaluate_pose_only(dev, params, m, ds, false, nullptr, true);
  return e;
}

// Whether eval and infer use the weights' moving average (trained with --ema) or the last step's.
static bool use_average(const Settings& a) { return a.eval_weights.empty() ? a.train.ema_decay > 0 : a.eval_weights == "ema"; }

static fs::path checkpoint_of(const Settings& a) { return fs::path(a.run) / "checkpoint.safetensors"; }

// Everything that can refuse the command, before it generates, computes or writes anything.
static void check_before_acting(const Settings& a) {
  std::error_code ec;
  if (fs::exists(a.run, ec) && !fs::is_directory(a.run, ec)) fail("--run ", a.run, " is not a folder");
  const bool trains = a.command == "all" || a.command == "train";
  if ((!trains || a.train.resume) && !fs::exists(checkpoint_of(a)))
    fail("--run ", a.run, " has no checkpoint (", checkpoint_of(a).string(), ")",
         a.train.resume ? " to resume from" : ": train it first");
  if (trains && !a.pretrained.empty() && !fs::is_regular_file(a.pretrained, ec))
    fail("--pretrained ", a.pretrained, ": no such file");
  // The report plots the training curves.
  if (a.command == "eval" && !fs::exists(fs::path(a.run) / "log.jsonl"))
    fail("--run ", a.run, " has no log.jsonl, which the report plots: eval needs a run trained by vkdba train");
  if (a.command == "infer") {
    if (a.inputs.empty() || a.out.empty()) fail("infer needs --out DIR and at least one input path");
    for (auto& p : a.inputs)
      if (!fs::exists(p, ec)) fail("infer: no such file or folder: ", p);
    return;
  }
  cli::check_data_options(a);
  if (trains && a.dataset == "cityscapes" && a.command == "all")
    fail("--dataset cityscapes has no depth ground truth: train it with vkdba train, evaluate with --dataset kitti");
  // vkdba generates its dataset: a folder with other files in it is not one.
  if (a.dataset == "generated" && fs::exists(a.data, ec)) {
    if (!fs::is_directory(a.data, ec)) fail("--data ", a.data, " is not a folder");
    if (!fs::is_empty(a.data, ec) && !fs::exists(fs::path(a.data) / data::kMarkerFile, ec))
      fail("--data ", a.data, " is not empty and holds no dataset vkdba generated (no ", data::kMarkerFile,
           "): choose a new or empty folder, or one vkdba generated");
  }
  if (!a.test_split.empty() && !fs::is_regular_file(a.test_split, ec)) fail("--test-split ", a.test_split, " is not a file");
  if (a.dataset != "generated" && !fs::is_directory(a.data, ec)) fail("--data ", a.data, " is not a folder");
}

static void load_run_weights(const Settings& a, graph::ParamStore& params, const model::ModelConfig& m, bool average) {
  train::load_weights(checkpoint_of(a).string(), params, m.to_metadata(), average);
}

static int infer(Device& dev, const Settings& a, const model::ModelConfig& m, bool average) {
  graph::ParamStore params;
  model::register_parameters(params, m);
  params.allocate(dev);
  load_run_weights(a, params, m, average);
  model::DepthInference net(dev, params, m, 1, a.depth_head);
  eval::InferOptions io;
  io.out_dir = a.out;
  io.batch_size = 1;
  io.progress = a.train.progress;
  cli::apply_save_list(a.save, io);
  auto st = eval::run_inference(a.inputs, eval::batch_of([&](const cv::Mat& rgb) {
    const cv::Mat out = predict_depth(net, m, rgb, a.post_process);
    cv::Mat r;
    cv::resize(out, r, rgb.size(), 0, 0, cv::INTER_LINEAR);
    return r;
  }), io);
  std::cout << "wrote " << st.written.size() << " files for " << st.frames << " frames into " << a.out << "\n";
  return 0;
}

static void print_outcome(const EvalOutcome& e, const Settings& a, const model::ModelConfig& m, bool average,
                          double init_ate, double init_model_ate) {
  if (e.has_depth) {
    char mean[64] = "";
    if (e.has_mean_depth) std::snprintf(mean, sizeof mean, ", training set's mean depth map: %.4f", e.mean_depth.mean.abs_rel);
    std::printf("depth abs_rel %.4f (flat depth map: %.4f%s), a1 %.3f%s%s%s\n", e.depth.mean.abs_rel,
                e.flat.mean.abs_rel, mean, e.depth.mean.a1,
                a.depth_head ? (" (disparity head " + std::to_string(a.depth_head) + ")").c_str() : "",
                a.post_process ? " (flip post-processing)" : "", a.median_scaling ? "" : " (no median scaling)");
    std::printf("%s", eval::format_depth_table(e.depth).c_str());
  }
  for (auto& p : e.pose)
    std::printf("pose ATE on sequence %s: %.4f +- %.4f%s%s\n", p.sequence.c_str(), p.ate.mean, p.ate.std,
                m.ba != model::BAMode::Off ? " (BA-refined)" : "",
                init_ate >= 0 ? (" (pose network at initialisation: " + std::to_string(init_ate) + ")").c_str() : "");
  if (e.pose_network_ate >= 0) std::printf("pose ATE, pose network alone: %.4f\n", e.pose_network_ate);
  if (init_model_ate >= 0) std::printf("pose ATE, model with BA at initialisation: %.4f\n", init_model_ate);
  if (a.train.ema_decay > 0) std::printf("weights: %s\n", average ? "the moving average (--ema)" : "the last step's");
}

// given: the run's options (saved, then the command line's), which training saves once it starts.
static int run(const Settings& a, const cli::Given& given) {
  check_before_acting(a);
  const dist::Comm& world = dist::Comm::world();
  if (world.size > 1 && a.command != "train" && a.command != "all")
    fail("only train and all run on several ranks; run ", a.command, " as one process");
  Device dev(dist::device_options(world));
  const model::ModelConfig& m = a.train.model;
  const bool average = use_average(a);
  if (a.command == "infer") return infer(dev, a, m, average);

  graph::ParamStore own;
  if (a.command == "eval") {
    // The checkpoint is checked against the model before the dataset is generated.
    model::register_parameters(own, m);
    own.allocate(dev);
    load_run_weights(a, own, m, average);
  }
  // Rank 0 generates (or finds) the dataset, then the others find it.
  const bool trains = a.command == "all" || a.command == "train";
  const data::DatasetSource ds =
      dist::root_first(world, [&] { return cli::dataset_source(a, trains, a.command != "train"); });
  double init_ate = -1, init_model_ate = -1;
  train::TrainSummary sum;
  std::unique_ptr<train::Trainer> trainer;
  if (a.command == "all" || a.command == "train") {
    train::TrainConfig tc = a.train;
    tc.run_dir = a.run;
    cli::configure_training_data(a, ds, tc);
    // The run's options are saved once training starts: with --resume, the merged ones (the
    // saved, then the command line's) and only after the checkpoint was accepted, so a later
    // eval or resume sees e.g. a longer --epochs and a refused resume changes nothing.
    const std::string options_file = (fs::path(a.run) / "options.txt").string();
    tc.on_started = [options_file, &given] { cli::write_options_file(options_file, given); };
    trainer = std::make_unique<train::Trainer>(dev, tc);
    // A resumed run has its own weights; a fresh one may start from ImageNet's.
    if (!a.pretrained.empty() && !a.train.resume) model::load_pretrained_resnet18(trainer->params(), m, a.pretrained);
    if (!a.init.empty()) cli::load_init_weights(a, trainer->params());
    if (a.command == "all" && !a.train.resume && !ds.odometry_sequences.empty() && world.root()) {
      // The baseline: the pose network at initialisation; with BA also the model at
      // initialisation (the layer aligns features of the untrained encoder).
      init_ate = evaluate_pose_only(dev, trainer->params(), m, ds, false, nullptr, true);
      if (m.ba != model::BAMode::Off) init_model_ate = evaluate_pose_only(dev, trainer->params(), m, ds, false, nullptr);
    }
    sum = trainer->run();
    if (!world.root()) return 0;  // rank 0 alone reports and evaluates
    std::printf("trained %lld steps (%lld in this run, %.1f s, %.0f ms/step); %s\n", static_cast<long long>(sum.steps),
                static_cast<long long>(sum.steps_this_run), sum.seconds, sum.mean_step_ms, sum.memory_summary.c_str());
    std::printf("checkpoint: %s\n", sum.checkpoint.c_str());
    if (a.command == "train") return 0;
    if (average) {
      // After training, the trainer's parameters are the last step's; the average is read back
      // from the checkpoint just written.
      model::register_parameters(own, m);
      own.allocate(dev);
      load_run_weights(a, own, m, average);
    }
  }
  graph::ParamStore& params = trainer && !average ? trainer->params() : own;
  EvalOutcome e = evaluate(dev, params, m, ds, a);
  nlohmann::json ej = eval::eval_json(e.has_depth ? &e.depth : nullptr, e.pose);
  if (e.has_depth) ej["flat_baseline"] = eval::to_json(e.flat);
  if (e.has_mean_depth) ej["mean_depth_baseline"] = eval::to_json(e.mean_depth);
  ej["dataset"] = {{"kind", ds.kind}, {"root", ds.root}};
  if (e.has_depth) ej["dataset"]["test_split"] = ds.test_split;
  if (!ds.odometry_sequences.empty()) ej["dataset"]["sequences"] = ds.odometry_sequences;
  if (init_ate >= 0) ej["pose_init_ate"] = init_ate;
  if (init_model_ate >= 0) ej["pose_init_ate_with_ba"] = init_model_ate;
  if (e.pose_network_ate >= 0) ej["pose_network_ate"] = e.pose_network_ate;
  ej["config"] = m.to_metadata();
  if (a.depth_head != 0) ej["depth_head"] = a.depth_head;
  if (a.post_process) ej["post_process"] = true;
  if (a.train.ema_decay > 0) ej["weights"] = average ? "ema" : "last";
  if (sum.steps > 0) {
    ej["train"] = {{"steps", sum.steps}, {"mean_step_ms", sum.mean_step_ms},
                   {"peak_activation_bytes", sum.peak_activation_bytes}, {"param_bytes", sum.param_bytes}};
  }
  if (!e.pose.empty()) eval::write_sequence_outputs(e.pose, a.run);
  eval::write_eval_json((fs::path(a.run) / "eval.json").string(), ej);
  print_outcome(e, a, m, average, init_ate, init_model_ate);

  eval::ReportInputs ri;
  ri.title = "vkdba " + m.preset + " preset, BA " + model::ba_mode_name(m.ba);
  ri.run_dir = a.run;
  ri.log_path = (fs::path(a.run) / "log.jsonl").string();
  ri.eval = ej;
  ri.frames = e.frames;
  if (!e.pose.empty()) {
    ri.gt_trajectory = e.pose[0].gt_trajectory;
    ri.pred_trajectory = e.pose[0].pred_trajectory;
  }
  auto ro = eval::write_report(ri, a.run);
  std::printf("report: %s\n", ro.markdown.c_str());
  return 0;
}

int main(int argc, char** argv) {
  // export has its own options (vkdba export --help); it reads the run's checkpoint, not its settings.
  if (argc > 1 && std::string(argv[1]) == "export") return cli::export_main(argc - 1, argv + 1);
  CLI::App app{"vkdba: self-supervised depth and ego-motion with a feature-metric BA layer"};
  app.name("vkdba");
  app.require_subcommand(0, 1);
  std::vector<std::string> inputs;
  for (auto& [name, help] : kCommands) {
    CLI::App* c = app.add_subcommand(name, help);
    c->fallthrough();
    c->set_help_flag();  // --help after a command shows the one list of options
    if (std::string(name) == "infer") c->add_option("paths", inputs, "images, folders or videos");
  }
  cli::report_parse_errors(app, "vkdba");
  try {
    dist::init(&argc, &argv);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "vkdba: %s\n", e.what());
    return 1;
  }
  struct Finalize {
    ~Finalize() { dist::finalize(); }
  } finalize_at_exit;
  // A rank that fails ends the whole job, naming itself; the others would wait for it forever.
  const auto stop = [](const std::string& message) {
    if (dist::Comm::world().size > 1) dist::abort_job(dist::Comm::world(), message);
    std::fprintf(stderr, "vkdba: %s\n", message.c_str());
    return 1;
  };
  try {
    cli::TableOptions table(app);
    try {
      app.parse(argc, argv);
    } catch (const CLI::CallForHelp&) {
      // After a command too: the one list of options (CLI11 would show the command's own).
      std::cout << app.get_formatter()->make_help(&app, "vkdba", CLI::AppFormatMode::Normal);
      return 0;
    } catch (const CLI::ParseError& e) {
      return app.exit(e) == 0 ? 0 : 1;
    }
    const cli::Given command_line = table.given();
    // The command line's values are checked first, alone; the checks between options wait for
    // the run's saved ones.
    Settings a = cli::settings_from(command_line, "", false);
    a.command = app.get_subcommands().empty() ? "all" : app.get_subcommands()[0]->get_name();
    cli::Given given = command_line;
    // Eval, infer and resume: the run's saved options first, then the command line's, which win.
    if (a.command == "eval" || a.command == "infer" || a.train.resume) {
      const std::string path = (fs::path(a.run) / "options.txt").string();
      const cli::Given saved = cli::read_options_file(path);
      cli::settings_from(saved, path, false);
      std::string shown;
      for (auto& [f, v] : saved)
        if (std::none_of(command_line.begin(), command_line.end(), [&](auto& c) { return c.first == f; }))
          shown += " " + f + " " + v;
      if (!shown.empty()) std::fprintf(stderr, "vkdba: the run's options (%s):%s\n", path.c_str(), shown.c_str());
      given = cli::merged(saved, command_line);
      // The run's --split and --sequences name its training data; eval's are its own.
      if (a.command != "train") given = cli::without_saved(given, command_line, {"--split", "--sequences"});
    }
    const std::string command = a.command;
    a = cli::settings_from(given);
    a.command = command;
    a.inputs = inputs;
    return run(a, given);
  } catch (const std::exception& e) {
    return stop(std::string(e.what()) + cli::metadata_hint(e.what()));
  }
}
