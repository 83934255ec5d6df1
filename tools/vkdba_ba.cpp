// Runs one level of the feature-metric BA layer from a safetensors file and writes the result.
//   vkdba_ba IN.safetensors OUT.safetensors [--iterations N] [--eps X] [--tau X]
//            [--lambda-min X] [--depth-prior X] [--truncate K] [--stop-grad-jacobian]
// Inputs (the BA-layer spec's names): feat_t [B,C,H,W], feat_s [B,S,C,H,W], depth [B,1,H,W],
// pose [B,S,4,4], K [B,3,3] at this level, mlp.0.weight [128,C], mlp.0.bias [128],
// mlp.1.weight [128,128], mlp.1.bias [128], mlp.2.weight [1,128], mlp.2.bias [1]; optional
// grad_depth_out, grad_pose_out. Options may also come from the file's metadata (same names,
// underscores); flags win. Outputs: depth_out, pose_out, lambda [B, iterations], and with an
// upstream gradient, grad_feat_t, grad_feat_s, grad_depth, grad_pose, grad_mlp.*.
#include <cstdio>
#include <cstdlib>
#include <string>

#include "host/cli/ba_command.h"
#include "host/common/safetensors.h"
#include "host/runtime/runtime.h"
#include "kernels/ba.h"

using namespace vkdba;

namespace {

const char* kMlpNames[6] = {"mlp.0.weight", "mlp.0.bias", "mlp.1.weight", "mlp.1.bias", "mlp.2.weight", "mlp.2.bias"};

int run(int argc, char** argv) {
  if (argc < 3) {
    std::fprintf(stderr,
                 "usage: %s IN.safetensors OUT.safetensors [--iterations N] [--eps X] [--tau X] [--lambda-min X]\n"
                 "       [--depth-prior X] [--truncate K] [--stop-grad-jacobian]\n",
                 argv[0]);
    return 2;
  }
  TensorFile in = read_safetensors(argv[1]);
  BAOptions o;
  o.levels = 1;
  for (const char* key : {"iterations", "eps", "tau", "lambda_min", "depth_prior", "truncate", "stop_grad_jacobian"})
    if (in.metadata.count(key)) cli::set_ba_option(o, key, in.metadata.at(key), std::string(argv[1]) + " metadata " + key);
  for (int i = 3; i < argc; ++i) {
    std::string a = argv[i];
    if (a.rfind("--", 0) != 0) fail("unexpected argument '", a, "'");
    std::string key = a.substr(2);
    for (char& c : key)
      if (c == '-') c = '_';
    if (key == "stop_grad_jacobian") {
      o.stop_grad_jacobian = true;
      continue;
    }
    if (i + 1 >= argc) fail("option ", a, " needs a value");
    cli::set_ba_option(o, key, argv[i + 1], a);
    ++i;
  }
  cli::check_ba_options(o);
  cli::check_ba_inputs(in);
  const HostTensor& ft = in.get("feat_t");
  if (ft.shape.size() != 4) fail("tensor feat_t has shape ", shape_str(ft.shape), ", expected [B,C,H,W]");
  const int64_t B = ft.shape[0], C = ft.shape[1], H = ft.shape[2], W = ft.shape[3];
  const HostTensor& fs = in.get("feat_s");
  if (fs.shape.size() != 5) fail("tensor feat_s has shape ", shape_str(fs.shape), ", expected [B,S,C,H,W]");
  const int64_t S = fs.shape[1];
  in.get("feat_s", {B, S, C, H, W});
  const HostTensor& depth = in.get("depth", {B, 1, H, W});
  const HostTensor& pose = in.get("pose", {B, S, 4, 4});
  const HostTensor& K = in.get("K", {B, 3, 3});
  const std::vector<int64_t> mshapes[6] = {{128, C}, {128}, {128, 128}, {128}, {1, 128}, {1}};
  BAMlpLayout lay(C);
  std::vector<float> mlp;
  for (int i = 0; i < 6; ++i) {
    const HostTensor& t = in.get(kMlpNames[i], mshapes[i]);
    mlp.insert(mlp.end(), t.data.begin(), t.data.end());
  }

  Device dev;
  auto up = [&](const HostTensor& t, const std::string& name) { return make_tensor(dev, t.shape, name, t.data); };
  Tensor tft = up(ft, "feat_t"), tfs = up(fs, "feat_s"), td = up(depth, "depth"), tT = up(pose, "pose"), tK = up(K, "K");
  Tensor tm = make_tensor(dev, {lay.total}, "mlp", mlp);
  Tensor dout = make_tensor(dev, {B, 1, H, W}, "depth_out"), Tout = make_tensor(dev, {B, S, 4, 4}, "pose_out");
  ops::BALevelOp op(dev, static_cast<int>(B), static_cast<int>(S), static_cast<int>(C), static_cast<int>(H),
                    static_cast<int>(W), o);
  {
    Recorder rec(dev);
    op.forward(rec, tft, tfs, td, tT, tK, 1.0f, 1.0f, tm, dout, Tout);
    rec.run();
  }
  TensorFile outf;
  outf.tensors["depth_out"] = {{B, 1, H, W}, dout.download()};
  outf.tensors["pose_out"] = {{B, S, 4, 4}, Tout.download()};
  outf.tensors["lambda"] = {{B, o.iterations}, op.lambda().download()};
  outf.metadata["iterations"] = std::to_string(o.iterations);
  outf.metadata["eps"] = std::to_string(o.eps);
  outf.metadata["tau"] = std::to_string(o.tau);
  outf.metadata["lambda_min"] = std::to_string(o.lambda_min);
  outf.metadata["depth_prior"] = std::to_string(o.depth_prior);
  if (in.has("grad_depth_out") || in.has("grad_pose_out")) {
    Tensor gdo = in.has("grad_depth_out") ? up(in.get("grad_depth_out", {B, 1, H, W}), "grad_depth_out")
                                          : make_tensor(dev, {B, 1, H, W}, "grad_depth_out");
    Tensor gTo = in.has("grad_pose_out") ? up(in.get("grad_pose_out", {B, S, 4, 4}), "grad_pose_out")
                                         : make_tensor(dev, {B, S, 4, 4}, "grad_pose_out");
    Tensor gft = make_tensor(dev, tft.shape, "grad_feat_t"), gfs = make_tensor(dev, tfs.shape, "grad_feat_s");
    Tensor gd = make_tensor(dev, td.shape, "grad_depth"), gT = make_tensor(dev, tT.shape, "grad_pose");
    Tensor gm = make_tensor(dev, tm.shape, "grad_mlp");
    Recorder rec(dev);
    op.backward(rec, gdo, gTo, gft, gfs, gd, gT, gm);
    rec.run();
    outf.tensors["grad_feat_t"] = {ft.shape, gft.download()};
    outf.tensors["grad_feat_s"] = {fs.shape, gfs.download()};
    outf.tensors["grad_depth"] = {depth.shape, gd.download()};
    outf.tensors["grad_pose"] = {pose.shape, gT.download()};
    auto g = gm.download();
    const int64_t offs[7] = {lay.w0, lay.b0, lay.w1, lay.b1, lay.w2, lay.b2, lay.total};
    for (int i = 0; i < 6; ++i)
      outf.tensors[std::string("grad_") + kMlpNames[i]] = {mshapes[i],
                                                          std::vector<float>(g.begin() + offs[i], g.begin() + offs[i + 1])};
  }
  write_safetensors(argv[2], outf);
  std::fprintf(stderr, "vkdba_ba: B=%lld S=%lld C=%lld %lldx%lld, %d iterations -> %s\n", static_cast<long long>(B),
               static_cast<long long>(S), static_cast<long long>(C), static_cast<long long>(H),
               static_cast<long long>(W), o.iterations, argv[2]);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return run(argc, argv);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "vkdba_ba: %s\n", e.what());
    return 1;
  }
}
