// vkdba-test: cpu-only
// Nothing lost, nothing poisoned, at the file level: safetensors files carry CRC-32s that catch
// a flipped bit, a zeroed range or an edited header, naming the tensor or the header; files
// without them (other tools') still read; a failed write (a full disk, simulated by the
// file-size limit, or /dev/full) is an Error naming the file and the reason, leaves the old
// file as it was and no temporary file behind; a log line is written whole or not at all; a
// kill -9 in the middle of writes leaves the old file or the new one, whole.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>

#include "host/common/error.h"
#include "host/common/file_io.h"
#include "host/common/safetensors.h"
#include "tests/support/files.h"
#include "tests/support/testing.h"

using namespace vkdba;
namespace fs = std::filesystem;
using vkdba::testing::FileSizeLimit;
using vkdba::testing::slurp;
using vkdba::testing::spit;
using vkdba::testing::TempDir;

namespace {




TensorFile sample() {
  TensorFile f;
  f.tensors["a"] = {{10, 10}, std::vector<float>(100)};
  f.tensors["b"] = {{3}, {1.5f, -2.0f, 4.25f}};
  for (int i = 0; i < 100; ++i) f.tensors["a"].data[i] = 0.01f * i - 0.3f;
  f.metadata["state.step"] = "12";
  f.metadata["note"] = "hello";
  return f;
}

std::string error_of(const std::string& path) {
  try {
    read_safetensors(path);
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

// The byte offset where the data section starts.
uint64_t data_start(const std::string& bytes) {
  uint64_t h = 0;
  std::memcpy(&h, bytes.data(), 8);
  return 8 + h;
}

}  // namespace

TEST(Safetensors, Crc32MatchesTheStandardCheckValue) {
  EXPECT_EQ(crc32("123456789", 9), 0xCBF43926u);  // the CRC-32/ISO-HDLC check value
  EXPECT_EQ(crc32("", 0), 0u);
  // Continuation equals one pass, also across the 8-byte blocks.
  const std::string s = "the quick brown fox jumps over the lazy dog, twice over";
  for (size_t cut : {0, 1, 7, 8, 13, 40})
    EXPECT_EQ(crc32(s.data() + cut, s.size() - cut, crc32(s.data(), cut)), crc32(s.data(), s.size())) << cut;
}

TEST(Safetensors, RoundTripIsVerified) {
  TempDir dir("st_roundtrip");
  write_safetensors(dir / "f.safetensors", sample());
  TensorFile g = read_safetensors(dir / "f.safetensors");
  EXPECT_TRUE(g.verified);
  EXPECT_EQ(g.metadata, sample().metadata);  // the checksums are not part of what the caller sees
  EXPECT_EQ(g.get("a", {10, 10}).data, sample().tensors["a"].data);
  EXPECT_EQ(g.get("b", {3}).data, sample().tensors["b"].data);
  EXPECT_FALSE(fs::exists(dir / "f.safetensors.tmp"));
}

TEST(Safetensors, CorruptionIsCaughtAndNamed) {
  TempDir dir("st_corrupt");
  const std::string path = dir / "f.safetensors";
  write_safetensors(path, sample());
  const std::string good = slurp(path);
  const uint64_t d0 = data_start(good);  // "a" first (400 bytes), then "b"

  std::string bad = good;
  bad[d0 + 400 + 5] ^= 0x10;  // one bit of b
  spit(path, bad);
  std::string m = error_of(path);
  EXPECT_NE(m.find("tensor 'b'"), std::string::npos) << m;
  EXPECT_NE(m.find("file bytes [" + std::to_string(d0 + 400) + ", " + std::to_string(d0 + 412) + ")"),
            std::string::npos)
      << m;
  EXPECT_NE(m.find(path), std::string::npos) << m;

  bad = good;
  std::fill(bad.begin() + static_cast<long>(d0) + 100, bad.begin() + static_cast<long>(d0) + 300, '\0');  // zeroed
  spit(path, bad);
  m = error_of(path);
  EXPECT_NE(m.find("tensor 'a'"), std::string::npos) << m;

  // An edited header value of the same length (the step, "12" -> "13") fails the header's.
  bad = good;
  const size_t at = bad.find("\"state.step\":\"12\"");
  ASSERT_NE(at, std::string::npos);
  bad[at + 15] = '3';
  spit(path, bad);
  m = error_of(path);
  EXPECT_NE(m.find("header"), std::string::npos) << m;
  EXPECT_NE(m.find("CRC-32"), std::string::npos) << m;

  spit(path, good);
  EXPECT_EQ(error_of(path), "");
}

// A file as other tools write it: no "crc32" in the metadata. It reads, unverified.
TEST(Safetensors, FilesWithoutChecksumsStillRead) {
  TempDir dir("st_plain");
  nlohmann::json h = {{"x", {{"dtype", "F32"}, {"shape", {2}}, {"data_offsets", {0, 8}}}},
                      {"__metadata__", {{"format", "pt"}}}};
  std::string header = h.dump();
  uint64_t n = header.size();
  std::string bytes(reinterpret_cast<const char*>(&n), 8);
  const float v[2] = {3.5f, -1.0f};
  bytes += header + std::string(reinterpret_cast<const char*>(v), 8);
  spit(dir / "plain.safetensors", bytes);
  TensorFile f = read_safetensors(dir / "plain.safetensors");
  EXPECT_FALSE(f.verified);
  EXPECT_EQ(f.get("x", {2}).data, (std::vector<float>{3.5f, -1.0f}));
  EXPECT_EQ(f.metadata.at("format"), "pt");
}

TEST(Safetensors, FailedWriteKeepsTheOldFileAndRemovesItsTemporary) {
  TempDir dir("st_full");
  const std::string path = dir / "f.safetensors";
  write_safetensors(path, sample());
  const std::string before = slurp(path);
  TensorFile big;
  big.tensors["w"] = {{4096}, std::vector<float>(4096, 1.0f)};
  std::string m;
  {
    FileSizeLimit full(4000);
    try {
      write_safetensors(path, big);
    } catch (const Error& e) {
      m = e.what();
    }
  }
  ASSERT_FALSE(m.empty()) << "a write past the file-size limit succeeded";
  EXPECT_NE(m.find(path + ".tmp"), std::string::npos) << m;
  EXPECT_NE(m.find(std::strerror(EFBIG)), std::string::npos) << m;
  EXPECT_FALSE(fs::exists(path + ".tmp")) << "the failed write left its temporary file";
  EXPECT_EQ(slurp(path), before);

  // The same for any atomically written file.
  {
    FileSizeLimit full(10);
    EXPECT_THROW(io::write_file_atomic(dir / "t.txt", std::string(100, 'x')), Error);
  }
  EXPECT_FALSE(fs::exists(dir / "t.txt"));
  EXPECT_FALSE(fs::exists(dir / "t.txt.tmp"));
}

TEST(Safetensors, LogLinesAreWholeOrAbsent) {
  try {
    io::AppendFile f("/dev/full", false);
    f.write_line("{\"step\": 1}");
    FAIL() << "a write to /dev/full succeeded";
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("/dev/full"), std::string::npos) << m;
    EXPECT_NE(m.find(std::strerror(ENOSPC)), std::string::npos) << m;
  }
  TempDir dir("st_log");
  const std::string path = dir / "log.jsonl";
  io::AppendFile log(path, true);
  log.write_line("{\"step\": 1}");
  log.write_line("{\"step\": 2}");
  const std::string two = slurp(path);
  {
    FileSizeLimit full(two.size() + 5);  // the next line fits only in part
    EXPECT_THROW(log.write_line("{\"step\": 3, \"loss\": 0.25}"), Error);
  }
  EXPECT_EQ(slurp(path), two) << "a cut line was left in the log";
  log.write_line("{\"step\": 3}");  // the log goes on where it was
  EXPECT_EQ(slurp(path), two + "{\"step\": 3}\n");
  io::AppendFile again(path, false);  // reopened: appends
  again.write_line("{\"step\": 4}");
  EXPECT_EQ(slurp(path), two + "{\"step\": 3}\n{\"step\": 4}\n");
}

// A writer killed (SIGKILL) at random moments of back-to-back 4 MB writes, after 1-3 finished
// ones: the file at the path is always one whole version (its checksums match and every value
// is that version's).
TEST(Safetensors, KillDuringWritesLeavesAWholeFile) {
  TempDir dir("st_kill");
  const std::string path = dir / "f.safetensors";
  auto version = [](int v) {
    TensorFile f;
    f.tensors["w"] = {{1 << 20}, std::vector<float>(1 << 20, static_cast<float>(v))};
    f.metadata["version"] = std::to_string(v);
    return f;
  };
  write_safetensors(path, version(0));
  std::mt19937 rng(7);
  int newest = 0;
  for (int round = 0; round < 8; ++round) {
    int done[2];  // the writer sends a byte after each finished write
    ASSERT_EQ(::pipe(done), 0);
    const pid_t child = ::fork();
    ASSERT_GE(child, 0);
    if (child == 0) {
      ::close(done[0]);
      try {
        for (int v = 1;; ++v) {
          write_safetensors(path, version(1000 * (round + 1) + v));
          if (::write(done[1], "w", 1) != 1) break;
        }
      } catch (...) {
      }
      ::_exit(1);
    }
    ::close(done[1]);
    char c;
    for (int k = 1 + round % 3; k > 0; --k) ASSERT_EQ(::read(done[0], &c, 1), 1) << "the writer failed";
    ::usleep(rng() % 30000);  // then a kill somewhere in the following writes
    ::kill(child, SIGKILL);
    int status = 0;
    ::waitpid(child, &status, 0);
    ::close(done[0]);
    ASSERT_TRUE(WIFSIGNALED(status)) << "the writer stopped by itself (a write failed)";
    const TensorFile f = read_safetensors(path);  // throws on a torn file
    EXPECT_TRUE(f.verified);
    const int v = std::stoi(f.metadata.at("version"));
    for (float x : f.tensors.at("w").data) ASSERT_EQ(x, static_cast<float>(v)) << "round " << round;
    newest = std::max(newest, v);
  }
  EXPECT_GT(newest, 1000) << "the test saw only the first version";
}
