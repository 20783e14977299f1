#include "common/rng.h"

#include <cinttypes>
#include <cmath>
#include <cstdio>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"

namespace mtmarl {

uint64_t SplitMix64(uint64_t& state) {
  uint64_t z = (state += 0x9E3779B97F4A7C15ULL);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

uint64_t DeriveSeed(uint64_t seed, uint64_t id) {
  uint64_t state = seed ^ (0xD1B54A32D192ED03ULL * (id + 1));
  SplitMix64(state);
  return SplitMix64(state);
}

void Rng::Seed(uint64_t seed, uint64_t stream) {
  uint64_t state = DeriveSeed(seed, stream);
  for (auto& word : s_) word = SplitMix64(state);
}

uint64_t Rng::Below(uint64_t n) {
  // Lemire's nearly-divisionless method with rejection for exact uniformity.
  __uint128_t m = static_cast<__uint128_t>(Next()) * n;
  uint64_t low = static_cast<uint64_t>(m);
  if (low < n) {
    const uint64_t threshold = (0 - n) % n;
    while (low < threshold) {
      m = static_cast<__uint128_t>(Next()) * n;
      low = static_cast<uint64_t>(m);
    }
  }
  return static_cast<uint64_t>(m >> 64);
}

double Rng::Normal() {
  double u1 = Uniform();
  while (u1 <= 0.0) u1 = Uniform();
  const double u2 = Uniform();
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * u2);
}

std::string Rng::SerializeState() const {
  char buf[100];
  std::snprintf(buf, sizeof(buf),
                "xoshiro256ss:%016" PRIx64 "%016" PRIx64 "%016" PRIx64
                "%016" PRIx64,
                s_[0], s_[1], s_[2], s_[3]);
  return buf;
}

absl::Status Rng::RestoreState(const std::string& state) {
  const std::string kPrefix = "xoshiro256ss:";
  if (state.size() != kPrefix.size() + 64 ||
      state.compare(0, kPrefix.size(), kPrefix) != 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("RNG state '", state,
                     "' is not of the form xoshiro256ss:<64 hex digits>"));
  }
  std::array<uint64_t, 4> words;
  for (int i = 0; i < 4; ++i) {
    const std::string hex = state.substr(kPrefix.size() + 16 * i, 16);
    char* end = nullptr;
    words[i] = std::strtoull(hex.c_str(), &end, 16);
    if (end != hex.c_str() + 16) {
      return absl::InvalidArgumentError(
          absl::StrCat("RNG state has a bad hex word '", hex, "'"));
    }
  }
  if (words[0] == 0 && words[1] == 0 && words[2] == 0 && words[3] == 0) {
    return absl::InvalidArgumentError(
        "RNG state is all zeros, which xoshiro cannot leave");
  }
  s_ = words;
  return absl::OkStatus();
}

}  // namespace mtmarl
