#pragma once
// Shared test support: one validated device per test process, random data, tolerance checks
// and central finite differences.
#include <gtest/gtest.h>

#include <cstdint>
#include <filesystem>
#include <functional>
#include <span>
#include <string>
#include <vector>

#include "host/runtime/runtime.h"

namespace vkdba::testing {

// The process-wide device, with the Khronos validation layer on when it is installed.
Device& device();

// Base fixture: fails the test if the validation layer said anything during it.
class VkTest : public ::testing::Test {
 protected:
  void SetUp() override;
  void TearDown() override;
  Device& dev = device();
};

std::vector<float> random_floats(size_t n, uint64_t seed, float lo = -1.0f, float hi = 1.0f);
std::vector<double> to_double(std::span<const float> v);
std::vector<float> to_float(std::span<const double> v);

// max |got - want| / max(max |want|, floor): the error relative to the output's magnitude.
double scaled_error(std::span<const float> got, std::span<const double> want, double floor = 1e-6);
#define EXPECT_CLOSE(got, want, tol) \
  EXPECT_LE(::vkdba::testing::scaled_error(got, want), tol) << "comparing " #got " with " #want

// Central differences of f at x: df/dx_i = (f(x + h e_i) - f(x - h e_i)) / 2h.
std::vector<double> numeric_gradient(const std::function<double(const std::vector<double>&)>& f,
                                     std::vector<double> x, double h = 1e-6);
// Checks the analytic gradient `grad` of f against central differences, scaled.
void expect_gradient(const std::function<double(const std::vector<double>&)>& f, const std::vector<double>& x,
                     const std::vector<double>& grad, double tol = 1e-6, double h = 1e-6, const std::string& what = "");

// A fresh folder under the system temp dir, removed on destruction. Named per process: ctest
// runs a file's twins (default and subgroup-size-4) at the same time.
struct TempDir {
  std::filesystem::path path;
  explicit TempDir(const std::string& tag);
  ~TempDir();
  std::string operator/(const std::string& f) const { return (path / f).string(); }
};

// Path of a file under tests/data (the VKDBA_TEST_DATA environment variable).
std::string test_data(const std::string& name);

}  // namespace vkdba::testing
