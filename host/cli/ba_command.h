#pragma once
// vkdba_ba's options and inputs, checked before the layer runs: a NaN, a zero focal length or a
// negative count would otherwise give a NaN result and exit 0.
#include <string>

#include "host/common/safetensors.h"
#include "kernels/ba_options.h"

namespace vkdba::cli {

// Sets one BA option from its text through the table's checkers. key: the option's name with
// underscores ("lambda_min"); source: how to name it in errors ("--lambda-min", "IN.safetensors
// metadata lambda_min").
void set_ba_option(BAOptions& o, const std::string& key, const std::string& text, const std::string& source);
// The checks between options (--truncate at most --iterations).
void check_ba_options(const BAOptions& o);
// Every tensor finite, depth positive, each K's focal lengths positive; errors name the tensor,
// the index and the value.
void check_ba_inputs(const TensorFile& in);

}  // namespace vkdba::cli
