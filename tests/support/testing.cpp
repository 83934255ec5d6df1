#include "tests/support/testing.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <mutex>
#include <random>
#include <sstream>
#include <unistd.h>

namespace vkdba::testing {

Device& device() {
  static std::unique_ptr<Device> dev = [] {
    DeviceOptions o;
    const char* v = std::getenv("VKDBA_VALIDATION");
    o.validation = !(v && std::string(v) == "0");  // tests validate unless told not to
    return std::make_unique<Device>(o);
  }();
  return *dev;
}

void VkTest::SetUp() { dev.take_validation_messages(); }

void VkTest::TearDown() {
  auto msgs = dev.take_validation_messages();
  for (auto& m : msgs) ADD_FAILURE() << "validation layer: " << m;
}

std::vector<float> random_floats(size_t n, uint64_t seed, float lo, float hi) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> d(lo, hi);
  std::vector<float> v(n);
  for (auto& x : v) x = d(rng);
  return v;
}

std::vector<double> to_double(std::span<const float> v) { return {v.begin(), v.end()}; }
std::vector<float> to_float(std::span<const double> v) {
  std::vector<float> o(v.size());
  for (size_t i = 0; i < v.size(); ++i) o[i] = static_cast<float>(v[i]);
  return o;
}

std::vector<double> accumulated(std::span<const float> a, std::span<const double> b) {
  std::vector<double> r(b.size());
  for (size_t i = 0; i < b.size(); ++i) r[i] = a[i] + b[i];
  return r;
}

double scaled_error(std::span<const float> got, std::span<const double> want, double floor) {
  if (got.size() != want.size()) return INFINITY;
  double mag = floor, err = 0;
  for (size_t i = 0; i < want.size(); ++i) {
    mag = std::max(mag, std::abs(want[i]));
    double e = std::abs(static_cast<double>(got[i]) - want[i]);
    if (!(e <= err)) err = std::isnan(e) ? INFINITY : e;
  }
  return err / mag;
}

void record_margin(const char* file, int line, double observed, double tol) {
  static const char* dir = std::getenv("VKDBA_MARGINS");
  if (!dir || !*dir) return;
  static std::mutex mu;
  static FILE* out = [] {
    std::filesystem::create_directories(dir);
    const std::string exe = std::filesystem::read_symlink("/proc/self/exe").filename().string();
    const char* width = std::getenv("LP_NATIVE_VECTOR_WIDTH");  // the _sg4 twins set 128
    const std::string p = std::string(dir) + "/" + exe + "-w" + (width ? width : "native") + "-" + std::to_string(::getpid()) + ".tsv";
    return std::fopen(p.c_str(), "a");
  }();
  if (!out) return;
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  const std::string test = info ? std::string(info->test_suite_name()) + "." + info->name() : "(none)";
  std::lock_guard<std::mutex> lock(mu);
  std::fprintf(out, "%s\t%s:%d\t%.6g\t%.6g\n", test.c_str(), std::filesystem::path(file).filename().c_str(), line,
               observed, tol);
  std::fflush(out);
}

static std::string margin_text(double observed, double tol) {
  std::ostringstream s;
  s << "observed " << observed << ", tolerance " << tol;
  if (tol > 0) s << " (margin " << observed / tol << ")";
  return s.str();
}

::testing::AssertionResult WithinAt::operator()(const char* a_expr, const char* b_expr, const char* tol_expr, double a,
                                                double b, double tol) const {
  const double e = std::abs(a - b);
  record_margin(file, line, std::isnan(e) ? INFINITY : e, tol);
  if (e <= tol) return ::testing::AssertionSuccess();
  std::ostringstream s;
  s.precision(17);
  s << "|" << a_expr << " - " << b_expr << "| <= " << tol_expr << " fails: " << a_expr << " = " << a << ", " << b_expr
    << " = " << b << "; " << margin_text(e, tol);
  return ::testing::AssertionFailure() << s.str();
}

::testing::AssertionResult CloseAt::operator()(const char* got_expr, const char* want_expr, const char* tol_expr,
                                               std::span<const float> got, std::span<const double> want,
                                               double tol) const {
  const double e = scaled_error(got, want);
  record_margin(file, line, e, tol);
  if (e <= tol) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << "comparing " << got_expr << " with " << want_expr << " (tolerance " << tol_expr
                                       << ", sizes " << got.size() << " and " << want.size()
                                       << "): scaled error " << margin_text(e, tol);
}

std::vector<double> numeric_gradient(const std::function<double(const std::vector<double>&)>& f,
                                     std::vector<double> x, double h) {
  std::vector<double> g(x.size());
  for (size_t i = 0; i < x.size(); ++i) {
    double x0 = x[i];
    x[i] = x0 + h;
    double fp = f(x);
    x[i] = x0 - h;
    double fm = f(x);
    x[i] = x0;
    g[i] = (fp - fm) / (2 * h);
  }
  return g;
}

void expect_gradient(const std::function<double(const std::vector<double>&)>& f, const std::vector<double>& x,
                     const std::vector<double>& grad, double tol, double h, const std::string& what) {
  auto num = numeric_gradient(f, x, h);
  ASSERT_EQ(num.size(), grad.size()) << what;
  double mag = 1e-8, err = 0;
  size_t worst = 0;
  for (size_t i = 0; i < num.size(); ++i) {
    mag = std::max(mag, std::abs(num[i]));
    double e = std::abs(num[i] - grad[i]);
    if (e > err || std::isnan(e)) { err = std::isnan(e) ? INFINITY : e; worst = i; }
  }
  record_margin(__FILE__, __LINE__, err / mag, tol);
  EXPECT_LE(err / mag, tol) << what << ": " << margin_text(err / mag, tol) << ", worst index " << worst << " analytic " << grad[worst] << " numeric "
                            << num[worst];
}

TempDir::TempDir(const std::string& tag)
    : path(std::filesystem::temp_directory_path() / ("vkdba_" + tag + "_" + std::to_string(::getpid()))) {
  std::filesystem::remove_all(path);
  std::filesystem::create_directories(path);
}

TempDir::~TempDir() {
  std::error_code ec;
  std::filesystem::remove_all(path, ec);
}

std::string test_data(const std::string& name) {
  const char* d = std::getenv("VKDBA_TEST_DATA");
  return std::string(d ? d : "tests/data") + "/" + name;
}

}  // namespace vkdba::testing
