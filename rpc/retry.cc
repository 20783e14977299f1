#include "rpc/retry.h"

#include <algorithm>
#include <cmath>
#include <random>

namespace mtmarl::rpc {

double Backoff::Delay(int failures) const {
  const double base = std::min(
      max_s, initial_s *
                 std::pow(2.0, std::min(std::max(failures, 0), max_doublings)));
  if (jitter <= 0) return base;
  // Jitter spreads the retries of many workers after a restart.
  static thread_local std::mt19937 gen(std::random_device{}());
  std::uniform_real_distribution<double> factor(1 - jitter, 1 + jitter);
  return base * factor(gen);
}

bool IsTransient(absl::StatusCode code) {
  return code == absl::StatusCode::kUnavailable ||
         code == absl::StatusCode::kDeadlineExceeded ||
         code == absl::StatusCode::kAborted ||
         code == absl::StatusCode::kResourceExhausted ||
         code == absl::StatusCode::kUnknown;
}

bool IsTransient(const absl::Status& status) {
  return !status.ok() && IsTransient(status.code());
}

bool IsTransient(const grpc::Status& status) {
  return !status.ok() &&
         IsTransient(static_cast<absl::StatusCode>(status.error_code()));
}

}  // namespace mtmarl::rpc
