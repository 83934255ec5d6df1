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
// a + b elementwise: what an accumulating backward leaves in a gradient that held a.
std::vector<double> accumulated(std::span<const float> a, std::span<const double> b);

// max |got - want| / max(max |want|, floor): the error relative to the output's magnitude.
double scaled_error(std::span<const float> got, std::span<const double> want, double floor = 1e-6);

// Every tolerance check records its margin, observed error / tolerance: with VKDBA_MARGINS=DIR
// each test process appends "test, file:line, observed, tolerance" rows to a file in DIR, so
// that runs under several drivers and settings can be summarised (tools/margins.py). On failure
// the message gives the observed error, the tolerance and the margin.
void record_margin(const char* file, int line, double observed, double tol);

struct WithinAt {
  const char* file;
  int line;
  ::testing::AssertionResult operator()(const char* a_expr, const char* b_expr, const char* tol_expr, double a, double b,
                                        double tol) const;
};
struct CloseAt {
  const char* file;
  int line;
  ::testing::AssertionResult operator()(const char* got_expr, const char* want_expr, const char* tol_expr,
                                        std::span<const float> got, std::span<const double> want, double tol) const;
};

// |got - want| <= tol, recorded.
#define EXPECT_WITHIN(got, want, tol) EXPECT_PRED_FORMAT3((::vkdba::testing::WithinAt{__FILE__, __LINE__}), got, want, tol)
#define ASSERT_WITHIN(got, want, tol) ASSERT_PRED_FORMAT3((::vkdba::testing::WithinAt{__FILE__, __LINE__}), got, want, tol)
// gtest's own near-checks, re-pointed so that they are recorded too (same meaning).
#undef EXPECT_NEAR
#undef ASSERT_NEAR
#define EXPECT_NEAR(a, b, tol) EXPECT_WITHIN(a, b, tol)
#define ASSERT_NEAR(a, b, tol) ASSERT_WITHIN(a, b, tol)
// scaled_error(got, want) <= tol, recorded.
#define EXPECT_CLOSE(got, want, tol) EXPECT_PRED_FORMAT3((::vkdba::testing::CloseAt{__FILE__, __LINE__}), got, want, tol)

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
