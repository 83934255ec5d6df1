#pragma once
// Deterministic random numbers for the data layer. Everything random in the generator and the
// loader is derived from a seed by hashing (splitmix64), never from a generator shared between
// threads, so results do not depend on the number of threads or their timing.
#include <cmath>
#include <cstdint>

namespace vkdba::data {

inline uint64_t splitmix64(uint64_t x) {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}

// A key from several integers: hash_key(seed, drive, frame, ...).
inline uint64_t hash_key(uint64_t a) { return splitmix64(a); }
template <class... Rest>
inline uint64_t hash_key(uint64_t a, uint64_t b, Rest... rest) {
  return hash_key(splitmix64(a) ^ (b + 0x632be59bd9b4e019ull + (a << 6) + (a >> 2)), rest...);
}

// Uniform double in [0, 1) from 64 random bits.
inline double unit_from_bits(uint64_t bits) { return static_cast<double>(bits >> 11) * 0x1.0p-53; }

// A small sequential generator (splitmix64 stream). Own distributions, so the numbers are the
// same with every standard library.
class Rng {
 public:
  explicit Rng(uint64_t seed) : s_(splitmix64(seed)) {}
  uint64_t next() { return splitmix64(s_ += 0x9e3779b97f4a7c15ull); }
  double uniform() { return unit_from_bits(next()); }
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  // Integer in [lo, hi] (inclusive).
  int64_t uniform_int(int64_t lo, int64_t hi) {
    return lo + static_cast<int64_t>(uniform() * static_cast<double>(hi - lo + 1));
  }
  bool chance(double p) { return uniform() < p; }
  double normal() {
    double u1 = uniform(), u2 = uniform();
    if (u1 < 1e-300) u1 = 1e-300;
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
  }

 private:
  uint64_t s_;
};

}  // namespace vkdba::data
