#pragma once
// `vkdba export --run RUN --format monodepth2|onnx OUT`: a run's weights out of vkdba, as
// Monodepth2's four-file model folder or as an ONNX graph of the depth network. The formats'
// writers are tools/export_monodepth2.py and tools/export_onnx.py (PyTorch's .pth pickles and
// ONNX's protobuf are theirs to write); this command checks its arguments and the run first,
// then runs the tool with Debian's python3 and names the package when one is missing.
namespace vkdba::cli {

// argv[0] is "export". Returns the exit status: 0 on success, 1 with a message on stderr.
int export_main(int argc, char** argv);

}  // namespace vkdba::cli
