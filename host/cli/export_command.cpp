#include "host/cli/export_command.h"

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <string>
#include <vector>

#include "host/cli/command_line.h"
#include "host/common/error.h"

extern char** environ;

namespace vkdba::cli {

namespace fs = std::filesystem;

namespace {

struct ExportArgs {
  std::string format, out;
  bool all_scales = false;
  int opset = 13;
};

// Runs argv (argv[0] a path) with the same stdout and stderr; its exit status, or -1 when it could
// not start or was killed.
int run_program(const std::vector<std::string>& args, bool quiet = false) {
  std::vector<char*> argv;
  for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  if (quiet) {
    posix_spawn_file_actions_addopen(&fa, STDOUT_FILENO, "/dev/null", O_WRONLY, 0);
    posix_spawn_file_actions_addopen(&fa, STDERR_FILENO, "/dev/null", O_WRONLY, 0);
  }
  pid_t pid = 0;
  const int rc = posix_spawn(&pid, argv[0], &fa, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  if (rc != 0) return -1;
  int status = 0;
  if (waitpid(pid, &status, 0) < 0 || !WIFEXITED(status)) return -1;
  return WEXITSTATUS(status);
}

// Debian's interpreter, which python3-torch and python3-onnx belong to (another python3 may
// come first on PATH); VKDBA_PYTHON overrides it.
std::string python() {
  const char* env = std::getenv("VKDBA_PYTHON");
  const std::string p = env && *env ? env : "/usr/bin/python3";
  if (access(p.c_str(), X_OK) != 0)
    fail("vkdba export runs its writers with ", p, ", which is not there: apt-get install -y python3 python3-torch",
         " python3-onnx (tools/setup.sh installs them), or set VKDBA_PYTHON to an interpreter that has torch");
  return p;
}

// The folder of the writers: VKDBA_TOOLS, else the source tree's tools/ this binary was built
// from, else tools/ beside or above the binary.
std::string tools_dir() {
  std::vector<fs::path> tried;
  if (const char* env = std::getenv("VKDBA_TOOLS"); env && *env) tried.push_back(env);
#ifdef VKDBA_TOOLS_DIR
  tried.push_back(VKDBA_TOOLS_DIR);
#endif
  std::error_code ec;
  const fs::path self = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) tried.insert(tried.end(), {self.parent_path() / "tools", self.parent_path().parent_path() / "tools"});
  std::string list;
  for (const fs::path& d : tried) {
    if (fs::is_regular_file(d / "export_onnx.py", ec) && fs::is_regular_file(d / "export_monodepth2.py", ec))
      return d.string();
    list += (list.empty() ? "" : ", ") + d.string();
  }
  fail("vkdba export: no tools folder with export_onnx.py and export_monodepth2.py (looked in ", list,
       "); set VKDBA_TOOLS to the source tree's tools/");
}

// Whether eval would use the weights' average: --eval-weights, else the run's --ema.
bool use_average(const std::string& run, const std::string& eval_weights) {
  if (!eval_weights.empty()) return eval_weights == "ema";
  const std::string path = (fs::path(run) / "options.txt").string();
  return settings_from(read_options_file(path), path, false).train.ema_decay > 0;
}

int export_run(const Settings& s, const ExportArgs& e) {
  std::error_code ec;
  if (s.run.empty()) fail("export needs --run DIR");
  if (!fs::is_directory(s.run, ec)) fail("--run ", s.run, " is not a folder");
  const fs::path ckpt = fs::path(s.run) / "checkpoint.safetensors";
  if (!fs::is_regular_file(ckpt, ec)) fail("--run ", s.run, " has no checkpoint (", ckpt.string(), "): train it first");
  if (e.format != "monodepth2" && e.format != "onnx") fail("--format takes monodepth2 or onnx, not '", e.format, "'");
  if (e.out.empty()) fail("export needs an output: vkdba export --run RUN --format ", e.format, " OUT");
  if (e.all_scales && e.format != "onnx") fail("--all-scales is for --format onnx (Monodepth2's decoder has all four heads)");
  if (e.opset < 13) fail("--opset takes 13 or later, not ", e.opset);
  if (e.format == "onnx" && fs::is_directory(e.out, ec)) fail("export: ", e.out, " is a folder; --format onnx writes a file");
  if (e.format == "monodepth2" && fs::exists(e.out, ec) && !fs::is_directory(e.out, ec))
    fail("export: ", e.out, " is a file; --format monodepth2 writes a folder of four files");
  fs::path target = fs::absolute(e.out, ec);
  if (!target.has_filename()) target = target.parent_path();  // "dir/" names dir
  const fs::path parent = target.parent_path();
  if (!fs::is_directory(parent, ec)) fail("export: the folder of ", e.out, " (", parent.string(), ") does not exist");

  const std::string py = python(), tools = tools_dir();
  const char* modules = e.format == "onnx" ? "import torch, onnx" : "import torch";
  if (run_program({py, "-c", modules}, true) != 0)
    fail("vkdba export --format ", e.format, " needs ", e.format == "onnx" ? "python3-torch and python3-onnx" : "python3-torch",
         " for ", py, ": apt-get install -y python3-torch", e.format == "onnx" ? " python3-onnx" : "",
         " (tools/setup.sh installs them)");
  std::vector<std::string> args = {py, (fs::path(tools) / (e.format == "onnx" ? "export_onnx.py" : "export_monodepth2.py")).string(),
                                   s.run, e.out};
  if (use_average(s.run, s.eval_weights)) args.push_back("--ema");
  if (e.format == "onnx") {
    args.insert(args.end(), {"--opset", std::to_string(e.opset)});
    if (e.all_scales) args.push_back("--all-scales");
  }
  const int rc = run_program(args);
  if (rc < 0) fail("vkdba export: ", args[1], " did not run to its end under ", py);
  return rc;  // the tool printed what it wrote, or what was wrong
}

}  // namespace

int export_main(int argc, char** argv) {
  CLI::App app{"vkdba export: a run's weights as Monodepth2's model folder or as an ONNX depth network"};
  app.name("vkdba export");
  ExportArgs e;
  app.add_option("out", e.out, "output: a folder (monodepth2) or a .onnx file");
  app.add_option("--format", e.format, "monodepth2 (encoder.pth, depth.pth, pose_encoder.pth, pose.pth) or onnx")
      ->type_name("monodepth2|onnx");
  app.add_flag("--all-scales", e.all_scales, "onnx: also the three coarser disparities (disparity_1..3)");
  app.add_option("--opset", e.opset, "onnx: the opset (13 or later)")->type_name("N");
  report_parse_errors(app, "vkdba export");
  try {
    TableOptions table(app, {"--run", "--eval-weights"});
    try {
      app.parse(argc, argv);
    } catch (const CLI::ParseError& err) {
      return app.exit(err) == 0 ? 0 : 1;
    }
    Settings s = settings_from(table.given(), "", false);
    if (e.format.empty()) fail("export needs --format monodepth2 or --format onnx");
    return export_run(s, e);
  } catch (const std::exception& err) {
    std::fprintf(stderr, "vkdba: %s\n", err.what());
    return 1;
  }
}

}  // namespace vkdba::cli
