// vkdba-test: cpu-only
// Drives the libFuzzer entry of tests/fuzz/fuzz_parsers.cpp with a few thousand deterministic
// inputs (valid files of each format, then random byte edits, token swaps, odd numbers and
// truncations), so the parsers' contract -- return or throw vkdba::Error, never crash -- is
// checked by ctest without clang. docs/data.md shows how to run the real fuzzer.
#include <gtest/gtest.h>

#include <cstring>
#include <string>
#include <vector>

#include "host/data/gen/dataset.h"
#include "host/data/kitti_calib.h"
#include "host/data/odometry.h"
#include "host/data/rng.h"
#include "tests/fuzz/fuzz_parsers.cpp"

namespace {

std::vector<std::string> seeds() {
  using namespace vkdba::data;
  const KittiCalib k = make_kitti_calib(64, 192);
  OdometryCalib oc;
  for (int i = 0; i < 4; ++i) oc.P[i] = k.cam[i].P_rect;
  oc.Tr = k.velo_to_rect0();
  oc.has_Tr = true;
  std::vector<float> pts = {5, 0.5f, -1, 0.3f, 12, -3, 0.2f, 0.9f, -2, 1, 1, 1};
  std::string velo(reinterpret_cast<const char*>(pts.data()), pts.size() * 4);
  return {
      format_cam_to_cam(k),
      format_velo_to_cam(k),
      format_imu_to_velo(k),
      "2011_09_26/2011_09_26_drive_0002_sync 0000000069 l\n2011_09_26/2011_09_26_drive_0022_sync 473 r\n",
      format_odometry_poses({Eigen::Matrix4d::Identity(), Eigen::Matrix4d::Identity() * 2}),
      format_odometry_calib(oc),
      "0.000000e+00\n1.037359e-01\n",
      "49.015003823272 8.4342971002335 116.43 0.03 0.009 -2.6 -7.2 4.5 8.5 0.007 -0.15 -0.2 -0.1 9.78 -0.2 "
      "-0.3 9.7 -0.02 -0.01 -0.002 -0.02 -0.002 -0.002 0.1 0.05 4 10 4 4 0\n",
      "2011-09-26 13:02:25.964389445\n2011-09-26 13:02:26.074398247\n",
      R"({"extrinsic": {"baseline": 0.21, "pitch": 0.038, "roll": 0, "x": 1.7, "y": 0.1, "yaw": -0.02, "z": 1.18},)"
      R"( "intrinsic": {"fx": 2262.52, "fy": 2265.3, "u0": 1096.98, "v0": 513.137}})",
      velo,
      "",
      ":",
      "a:\n",
  };
}

// Tokens that stress number parsing and layout.
const char* kTokens[] = {"nan", "inf", "-inf", "1e999", "-0", "+1", "0x1p3", "1e-400", "99999999999999999999",
                         "-1", " ", "\t", "\r", "\n", "\r\n", ":", "::", "{", "}", "\"", "[]", "l", "r", "P_rect_02:",
                         "R:", "T:", "S_rect_02: 0 0", "intrinsic", "\0", "e", "."};

std::string mutate(std::string s, vkdba::data::Rng& rng) {
  const int edits = static_cast<int>(rng.uniform_int(1, 8));
  for (int e = 0; e < edits; ++e) {
    const size_t pos = s.empty() ? 0 : static_cast<size_t>(rng.uniform_int(0, static_cast<int64_t>(s.size()) - 1));
    switch (rng.uniform_int(0, 5)) {
      case 0:  // flip a byte
        if (!s.empty()) s[pos] = static_cast<char>(rng.next());
        break;
      case 1:  // delete a run
        if (!s.empty()) s.erase(pos, static_cast<size_t>(rng.uniform_int(1, 16)));
        break;
      case 2: {  // insert a token
        const char* t = kTokens[rng.uniform_int(0, sizeof(kTokens) / sizeof(kTokens[0]) - 1)];
        s.insert(pos, t, std::max<size_t>(1, std::strlen(t)));
        break;
      }
      case 3:  // truncate
        s.resize(pos);
        break;
      case 4:  // duplicate a slice
        if (!s.empty()) s.insert(pos, s.substr(static_cast<size_t>(rng.uniform_int(0, static_cast<int64_t>(s.size()) - 1)), 32));
        break;
      default:  // random bytes
        for (int i = 0; i < 4; ++i) s.insert(s.begin() + static_cast<std::ptrdiff_t>(std::min(pos, s.size())), static_cast<char>(rng.next()));
    }
  }
  return s;
}

int run(const std::string& s) { return LLVMFuzzerTestOneInput(reinterpret_cast<const uint8_t*>(s.data()), s.size()); }

}  // namespace

TEST(DataFuzz, SeedsParse) {
  for (const std::string& s : seeds()) EXPECT_EQ(run(s), 0);
}

TEST(DataFuzz, MutatedInputsNeverCrash) {
  vkdba::data::Rng rng(20240601);
  const auto base = seeds();
  int n = 0;
  for (int round = 0; round < 3000; ++round) {
    std::string s = base[static_cast<size_t>(rng.uniform_int(0, static_cast<int64_t>(base.size()) - 1))];
    s = mutate(s, rng);
    if (rng.chance(0.2)) s += mutate(base[static_cast<size_t>(rng.uniform_int(0, static_cast<int64_t>(base.size()) - 1))], rng);
    ASSERT_EQ(run(s), 0);
    ++n;
  }
  EXPECT_EQ(n, 3000);
}

TEST(DataFuzz, RandomBytesNeverCrash) {
  vkdba::data::Rng rng(7);
  for (int round = 0; round < 1000; ++round) {
    std::string s(static_cast<size_t>(rng.uniform_int(0, 300)), '\0');
    const bool printable = rng.chance(0.5);
    for (char& c : s) c = printable ? " 0123456789.e-:\nlrPTRS_"[rng.uniform_int(0, 23)] : static_cast<char>(rng.next());
    ASSERT_EQ(run(s), 0);
  }
}
