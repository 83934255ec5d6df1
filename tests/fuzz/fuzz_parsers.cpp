// libFuzzer entry for the dataset parsers: every parser gets the input as text (and the lidar
// reader as bytes). The contract under test: a parser either returns or throws vkdba::Error;
// anything else (another exception, a crash, a sanitizer report) is a bug. What parses must
// also survive a write-and-read round trip unchanged.
//
// Built as a fuzzer with clang (docs/data.md), or compiled into tests/test_data_fuzz.cpp, which
// drives it with deterministic inputs under ctest.
#include <cstdint>
#include <cstdlib>
#include <string>
#include <string_view>

#include "host/common/error.h"
#include "host/data/calib_text.h"
#include "host/data/cityscapes.h"
#include "host/data/kitti_calib.h"
#include "host/data/kitti_raw.h"
#include "host/data/odometry.h"
#include "host/data/split.h"

namespace {

void check(bool ok) {
  if (!ok) std::abort();  // a round-trip property failed
}

template <class F>
void guarded(F&& f) {
  try {
    f();
  } catch (const vkdba::Error&) {
    // The documented failure mode.
  }
  // Any other exception escapes and fails the run.
}

const vkdba::data::KittiCalib& small_calib() {
  static const vkdba::data::KittiCalib k = [] {
    vkdba::data::KittiCalib c;
    for (auto& cam : c.cam) {
      cam.S_rect = Eigen::Vector2d(48, 16);
      cam.P_rect << 40, 0, 23.5, 2, 0, 40, 7.5, 0.1, 0, 0, 1, 0.001;
    }
    c.R_velo_to_cam << 0, -1, 0, 0, 0, -1, 1, 0, 0;
    return c;
  }();
  return k;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace vkdba::data;
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  guarded([&] {
    CalibText c = CalibText::parse(text, "fuzz");
    const CalibText again = CalibText::parse(c.text(), "again");
    check(again.keys() == c.keys());
    for (const std::string& k : c.keys()) {
      check(again.value(k) == c.value(k));
      guarded([&] { c.numbers(k, 0); });
      guarded([&] { c.mat34(k); });
    }
  });
  guarded([&] { parse_kitti_calib(text, text, text, "fuzz"); });
  guarded([&] {
    const auto e = parse_split(text, "fuzz");
    check(parse_split(format_split(e), "again") == e);
  });
  guarded([&] {
    const auto p = parse_odometry_poses(text, "fuzz");
    check(parse_odometry_poses(format_odometry_poses(p), "again").size() == p.size());
  });
  guarded([&] { parse_odometry_calib(text, "fuzz"); });
  guarded([&] { parse_odometry_times(text, "fuzz"); });
  guarded([&] {
    const Oxts o = parse_oxts(text, "fuzz");
    oxts_poses({o, o});
  });
  guarded([&] { parse_timestamps(text, "fuzz"); });
  guarded([&] {
    const CityscapesCamera c = parse_cityscapes_camera(text, "fuzz");
    check(parse_cityscapes_camera(format_cityscapes_camera(c), "again").fx == c.fx);
  });
  guarded([&] {
    const auto pts = parse_velodyne(data, size, "fuzz");
    gt_depth_from_points(small_calib(), pts.data(), pts.size() / 4, 2);
  });
  return 0;
}
