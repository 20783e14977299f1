// File: common/rng.h
//
// The project's one random number generator type. Every component that draws
// random numbers owns an Rng seeded explicitly from (seed, stream), so runs are
// reproducible bit for bit; nothing uses the global rand().
//
// Engine: xoshiro256** seeded through SplitMix64. Integer and float draws use
// our own mapping (not <random> distributions, whose output differs between
// standard libraries), so a seed gives the same numbers on every platform.
// The full state serialises to a string for checkpoints.
//
// Not thread-safe: one Rng per thread / env instance.
#ifndef MTMARL_COMMON_RNG_H_
#define MTMARL_COMMON_RNG_H_

#include <array>
#include <cstdint>
#include <limits>
#include <string>

#include "absl/status/statusor.h"

namespace mtmarl {

class Rng {
 public:
  using result_type = uint64_t;

  // Streams with different `stream` ids are independent for the same seed
  // (e.g. stream = env instance id, or worker id).
  explicit Rng(uint64_t seed = 0, uint64_t stream = 0) { Seed(seed, stream); }

  void Seed(uint64_t seed, uint64_t stream = 0);

  // 64 uniformly random bits.
  uint64_t Next() {
    const uint64_t result = Rotl(s_[1] * 5, 7) * 9;
    const uint64_t t = s_[1] << 17;
    s_[2] ^= s_[0];
    s_[3] ^= s_[1];
    s_[1] ^= s_[2];
    s_[0] ^= s_[3];
    s_[2] ^= t;
    s_[3] = Rotl(s_[3], 45);
    return result;
  }

  // UniformRandomBitGenerator interface, so std::shuffle etc. work.
  static constexpr uint64_t min() { return 0; }
  static constexpr uint64_t max() {
    return std::numeric_limits<uint64_t>::max();
  }
  uint64_t operator()() { return Next(); }

  // Uniform integer in [0, n). REQUIRES: n > 0. Unbiased (Lemire's method).
  uint64_t Below(uint64_t n);
  // Uniform integer in [lo, hi], inclusive. REQUIRES: lo <= hi.
  int64_t UniformInt(int64_t lo, int64_t hi) {
    return lo + static_cast<int64_t>(Below(static_cast<uint64_t>(hi - lo) + 1));
  }
  // Uniform double in [0, 1) with 53 random bits.
  double Uniform() { return static_cast<double>(Next() >> 11) * 0x1.0p-53; }
  // Uniform float in [lo, hi).
  float UniformFloat(float lo, float hi) {
    return lo + static_cast<float>(Uniform()) * (hi - lo);
  }
  // True with probability p.
  bool Bernoulli(double p) { return Uniform() < p; }
  // Standard normal (Box-Muller, one value per call).
  double Normal();

  // Serialised state ("xoshiro256ss:<4 hex words>") and its inverse.
  std::string SerializeState() const;
  absl::Status RestoreState(const std::string& state);

  bool operator==(const Rng& other) const { return s_ == other.s_; }

 private:
  static uint64_t Rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  std::array<uint64_t, 4> s_;
};

// SplitMix64 step: a good 64-bit mixer, also useful to derive seeds.
uint64_t SplitMix64(uint64_t& state);
// Derives a child seed from a parent seed and a list of ids (e.g. job, task).
uint64_t DeriveSeed(uint64_t seed, uint64_t id);

}  // namespace mtmarl

#endif  // MTMARL_COMMON_RNG_H_
