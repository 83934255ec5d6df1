#include "host/cli/ba_command.h"

#include <cmath>
#include <limits>

#include "host/cli/options.h"
#include "host/common/error.h"

namespace vkdba::cli {

void set_ba_option(BAOptions& o, const std::string& key, const std::string& t, const std::string& source) {
  constexpr double inf = std::numeric_limits<double>::infinity();
  Check at_least_0{Kind::Number, 0, inf};
  at_least_0.open_max = true;
  Check above_0 = at_least_0;
  above_0.open_min = true;
  if (key == "iterations") {
    o.iterations = static_cast<int>(parse_integer(source, t, 1, 1000));
  } else if (key == "eps") {
    o.eps = parse_number(source, t, above_0);
  } else if (key == "tau") {
    Check c = at_least_0;  // 0 or infinity: the plain step
    c.allow_inf = true;
    o.tau = parse_number(source, t, c);
  } else if (key == "lambda_min") {
    o.lambda_min = parse_number(source, t, at_least_0);
  } else if (key == "depth_prior") {
    o.depth_prior = parse_number(source, t, at_least_0);
  } else if (key == "truncate") {
    o.truncate = static_cast<int>(parse_integer(source, t, 0, 1000));
  } else if (key == "stop_grad_jacobian") {
    o.stop_grad_jacobian = parse_integer(source, t, 0, 1) == 1;
  } else {
    fail("unknown option '", source, "'");
  }
}

void check_ba_options(const BAOptions& o) {
  if (o.truncate > o.iterations)
    fail("--truncate ", o.truncate, " is more than the ", o.iterations, " iterations (0 differentiates all of them)");
}

void check_ba_inputs(const TensorFile& in) {
  for (auto& [name, t] : in.tensors)
    for (size_t i = 0; i < t.data.size(); ++i)
      if (!std::isfinite(t.data[i])) fail(in.source, ": tensor ", name, " has ", t.data[i], " at index ", i);
  if (in.has("depth")) {
    const auto& d = in.get("depth").data;
    for (size_t i = 0; i < d.size(); ++i)
      if (!(d[i] > 0)) fail(in.source, ": tensor depth has ", d[i], " at index ", i, ": depths must be positive");
  }
  if (in.has("K")) {
    const auto& k = in.get("K").data;
    for (size_t b = 0; b + 9 <= k.size(); b += 9)
      if (!(k[b] > 0) || !(k[b + 4] > 0))
        fail(in.source, ": tensor K[", b / 9, "] has fx = ", k[b], ", fy = ", k[b + 4], ": focal lengths must be positive");
  }
}

}  // namespace vkdba::cli
