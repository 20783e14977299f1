#include "worker/data/obs_standardise.h"

#include <cmath>

#include "absl/strings/str_cat.h"

namespace mtmarl::data {

void ObsStandardisation::ApplyRow(float* row) const {
  const size_t w = mean.size();
  for (size_t f = 0; f < w; ++f) row[f] = (row[f] - mean[f]) / stddev[f];
}

nlohmann::json ObsStandardisation::ToJson() const {
  return {{"mean", mean}, {"std", stddev}};
}

absl::StatusOr<ObsStandardisation> ObsStandardisation::FromJson(
    const nlohmann::json& j, int width) {
  ObsStandardisation s;
  try {
    s.mean = j.at("mean").get<std::vector<float>>();
    s.stddev = j.at("std").get<std::vector<float>>();
  } catch (const nlohmann::json::exception& e) {
    return absl::InvalidArgumentError(
        absl::StrCat("observation standardisation: ", e.what()));
  }
  if (static_cast<int>(s.mean.size()) != width ||
      static_cast<int>(s.stddev.size()) != width) {
    return absl::InvalidArgumentError(absl::StrCat(
        "observation standardisation has ", s.mean.size(), " means and ",
        s.stddev.size(), " stds; the layout has ", width, " features"));
  }
  for (float x : s.stddev) {
    if (!(x > 0) || !std::isfinite(x)) {
      return absl::InvalidArgumentError(
          "observation standardisation: every std must be > 0 and finite");
    }
  }
  return s;
}

ObsStatsAccumulator::ObsStatsAccumulator(int width) : width_(width) {}

void ObsStatsAccumulator::BeginTask() {
  TaskSums t;
  t.sum.assign(width_, 0.0);
  t.sum_sq.assign(width_, 0.0);
  tasks_.push_back(std::move(t));
}

void ObsStatsAccumulator::AddRow(const float* row) {
  TaskSums& t = tasks_.back();
  ++t.rows;
  for (int f = 0; f < width_; ++f) {
    t.sum[f] += row[f];
    t.sum_sq[f] += static_cast<double>(row[f]) * row[f];
  }
}

absl::StatusOr<ObsStandardisation> ObsStatsAccumulator::Finish(
    int keep_begin, int keep_end) const {
  std::vector<const TaskSums*> used;
  for (const TaskSums& t : tasks_) {
    if (t.rows > 0) used.push_back(&t);
  }
  if (used.empty()) {
    return absl::InvalidArgumentError(
        "observation standardisation: no rows to compute statistics from");
  }
  const double k = static_cast<double>(used.size());
  ObsStandardisation s;
  s.mean.resize(width_);
  s.stddev.resize(width_);
  for (int f = 0; f < width_; ++f) {
    if (f >= keep_begin && f < keep_end) {
      s.mean[f] = 0.f;
      s.stddev[f] = 1.f;
      continue;
    }
    // Mixture of the tasks with equal weights: E[x] = mean of the task
    // means, E[x^2] = mean of the task second moments.
    double m = 0, m2 = 0;
    for (const TaskSums* t : used) {
      m += t->sum[f] / t->rows / k;
      m2 += t->sum_sq[f] / t->rows / k;
    }
    const double var = std::max(0.0, m2 - m * m);
    const double sd = std::sqrt(var);
    s.mean[f] = static_cast<float>(m);
    s.stddev[f] = sd > 1e-6 ? static_cast<float>(sd) : 1.f;
  }
  return s;
}

}  // namespace mtmarl::data
