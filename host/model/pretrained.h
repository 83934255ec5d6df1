#pragma once
// Weights people already have, in the model's encoders: torchvision's ResNet-18 state dict as
// safetensors (tools/torch_to_safetensors.py writes one from a .pth). Its names are
// torchvision's (`conv1.weight`, `layer1.0.downsample.0.weight`, ...); `fc.*` and the
// batch-norm counters `*.num_batches_tracked` are ignored. Both the depth encoder and the pose
// encoder start from it; the pose encoder's 6-channel stem is the 3-channel one repeated over
// its two frames and halved (Monodepth2's way), so a pair of equal frames gives the image's
// response. The weights expect ImageNet's input statistics: use InputNorm::ImageNet with them.
#include <string>
#include <utility>
#include <vector>

#include "host/common/safetensors.h"
#include "host/graph/params.h"
#include "host/model/model.h"

namespace vkdba::model {

// torchvision's ResNet-18 tensors (without fc and the counters) with their shapes, for a stem
// of in_channels inputs, in state-dict order.
std::vector<std::pair<std::string, Shape>> resnet18_tensor_shapes(int in_channels = 3);

// Copies the ResNet-18 in `path` into the encoders of the model in `params` (registered and
// allocated: e.g. a Trainer's params(), or register_parameters + allocate), and into the weight
// average when one is kept. Fails naming the tensor and the file for a missing, unexpected or
// misshapen tensor, and refuses a model whose encoders are not ResNet-18's widths (stem 64,
// stages 64,128,256,512: the paper preset; the cpu preset's are narrower). Returns the number
// of parameter tensors written.
int load_pretrained_resnet18(graph::ParamStore& params, const ModelConfig& cfg, const std::string& path);
int load_pretrained_resnet18(graph::ParamStore& params, const ModelConfig& cfg, const TensorFile& file);

}  // namespace vkdba::model
