#include "worker/data/stats.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/status_macros.h"

namespace mtmarl::data {
namespace {

double Quantile(const std::vector<double>& sorted, double p) {
  if (sorted.empty()) return 0;
  const double pos = p * (sorted.size() - 1);
  const size_t lo = static_cast<size_t>(std::floor(pos));
  const size_t hi = std::min(lo + 1, sorted.size() - 1);
  return sorted[lo] + (pos - lo) * (sorted[hi] - sorted[lo]);
}

nlohmann::json SummaryJson(const ReturnSummary& s) {
  nlohmann::json j = {{"episodes", s.episodes},
                      {"timesteps", s.timesteps},
                      {"mean", s.mean},
                      {"std", s.std},
                      {"min", s.min},
                      {"p25", s.p25},
                      {"median", s.median},
                      {"p75", s.p75},
                      {"max", s.max},
                      {"terminated", s.terminated},
                      {"truncated", s.truncated}};
  if (std::isfinite(s.normalised_mean)) {
    j["normalised_mean"] = s.normalised_mean;
  } else {
    j["normalised_mean"] = nullptr;
  }
  return j;
}

}  // namespace

ReturnSummary Summarise(std::vector<double> returns, int64_t timesteps,
                        double reference) {
  ReturnSummary s;
  s.episodes = static_cast<int64_t>(returns.size());
  s.timesteps = timesteps;
  if (returns.empty()) {
    s.normalised_mean = std::numeric_limits<double>::quiet_NaN();
    return s;
  }
  std::sort(returns.begin(), returns.end());
  double sum = 0;
  for (double r : returns) sum += r;
  s.mean = sum / returns.size();
  double var = 0;
  for (double r : returns) var += (r - s.mean) * (r - s.mean);
  s.std = std::sqrt(var / returns.size());
  s.min = returns.front();
  s.max = returns.back();
  s.p25 = Quantile(returns, 0.25);
  s.median = Quantile(returns, 0.5);
  s.p75 = Quantile(returns, 0.75);
  s.normalised_mean = reference != 0 ? s.mean / reference
                                     : std::numeric_limits<double>::quiet_NaN();
  return s;
}

absl::StatusOr<DatasetStats> ComputeStats(const std::string& dir) {
  ASSIGN_OR_RETURN(auto reader, DatasetReader::Open(dir));
  const DatasetManifest& m = reader->manifest();
  const int R = m.rollouts;
  std::vector<std::vector<double>> returns(R);
  std::vector<int64_t> steps(R, 0), term(R, 0), trunc(R, 0);

  const int64_t T = m.timesteps;
  const int64_t block = 1 << 16;
  std::vector<float> team(block);
  std::vector<uint8_t> te(block), tr(block);
  std::vector<int32_t> ro(block);
  double ret = 0;
  int64_t open_steps = 0;  // steps of the current (unfinished) episode
  int current = 0;
  for (int64_t start = 0; start < T; start += block) {
    const int64_t n = std::min(block, T - start);
    RETURN_IF_ERROR(
        reader->array(kTeamRewards).ReadRows(start, n, team.data()));
    RETURN_IF_ERROR(reader->array(kTerminated).ReadRows(start, n, te.data()));
    RETURN_IF_ERROR(reader->array(kTruncated).ReadRows(start, n, tr.data()));
    RETURN_IF_ERROR(reader->array(kRollout).ReadRows(start, n, ro.data()));
    for (int64_t i = 0; i < n; ++i) {
      const int j = ro[i];
      const int64_t row = start + i;
      if (j < 0 || j >= R || j < current || row < m.checkpoints[j].first_row ||
          row >= m.checkpoints[j].first_row + m.checkpoints[j].timesteps) {
        return absl::DataLossError(
            absl::StrCat(dir, ": row ", row, " has rollout ", j,
                         ", which disagrees with the manifest"));
      }
      if (j != current && open_steps > 0) {
        return absl::DataLossError(
            absl::StrCat(dir, ": an episode of rollout ", current,
                         " does not end before row ", row));
      }
      current = j;
      ret += team[i];
      ++open_steps;
      ++steps[j];
      if (te[i] || tr[i]) {
        returns[j].push_back(ret);
        term[j] += te[i] ? 1 : 0;
        trunc[j] += (!te[i] && tr[i]) ? 1 : 0;
        ret = 0;
        open_steps = 0;
      }
    }
  }
  if (open_steps > 0) {
    return absl::DataLossError(
        absl::StrCat(dir, ": the last episode has no end flag"));
  }

  DatasetStats stats;
  stats.dir = dir;
  stats.task = m.task;
  stats.rollouts = R;
  stats.reference_return = m.reference.mean;
  std::vector<double> all, low, high;
  int64_t steps_all = 0, steps_low = 0, steps_high = 0;
  int64_t term_low = 0, term_high = 0, trunc_low = 0, trunc_high = 0;
  for (int j = 0; j < R; ++j) {
    if (static_cast<int64_t>(returns[j].size()) != m.checkpoints[j].episodes) {
      return absl::DataLossError(absl::StrCat(
          dir, ": rollout ", j, " holds ", returns[j].size(),
          " episodes, the manifest says ", m.checkpoints[j].episodes));
    }
    DatasetStats::Checkpoint c;
    c.rollout = j;
    c.quality = m.checkpoints[j].quality;
    c.returns = Summarise(returns[j], steps[j], m.reference.mean);
    c.returns.terminated = term[j];
    c.returns.truncated = trunc[j];
    stats.checkpoints.push_back(c);
    const bool is_low = RolloutInSubset(j, R, QualityFilter::kLow);
    all.insert(all.end(), returns[j].begin(), returns[j].end());
    steps_all += steps[j];
    (is_low ? low : high)
        .insert((is_low ? low : high).end(), returns[j].begin(),
                returns[j].end());
    (is_low ? steps_low : steps_high) += steps[j];
    (is_low ? term_low : term_high) += term[j];
    (is_low ? trunc_low : trunc_high) += trunc[j];
  }
  stats.all = Summarise(all, steps_all, m.reference.mean);
  stats.all.terminated = term_low + term_high;
  stats.all.truncated = trunc_low + trunc_high;
  stats.low = Summarise(low, steps_low, m.reference.mean);
  stats.low.terminated = term_low;
  stats.low.truncated = trunc_low;
  stats.high = Summarise(high, steps_high, m.reference.mean);
  stats.high.terminated = term_high;
  stats.high.truncated = trunc_high;
  return stats;
}

nlohmann::json StatsToJson(const DatasetStats& s) {
  nlohmann::json cps = nlohmann::json::array();
  for (const auto& c : s.checkpoints) {
    nlohmann::json j = SummaryJson(c.returns);
    j["rollout"] = c.rollout;
    j["quality"] = c.quality;
    cps.push_back(std::move(j));
  }
  return {{"dir", s.dir},
          {"task", s.task},
          {"rollouts", s.rollouts},
          {"reference_return", s.reference_return},
          {"subsets",
           {{"all", SummaryJson(s.all)},
            {"low", SummaryJson(s.low)},
            {"high", SummaryJson(s.high)}}},
          {"checkpoints", std::move(cps)}};
}

std::string StatsToTable(const DatasetStats& s) {
  std::string out = absl::StrFormat(
      "dataset %s\ntask %s  rollouts %d  episodes %d  timesteps %d  reference "
      "return (expert) "
      "%.4g\n\n",
      s.dir, s.task, s.rollouts, s.all.episodes, s.all.timesteps,
      s.reference_return);
  static constexpr char header[] =
      "%-10s %7s %9s %11s %10s %10s %10s %10s %10s %10s %8s\n";
  static constexpr char row[] =
      "%-10s %7s %9d %11d %10.4g %10.4g %10.4g %10.4g %10.4g %10.4g %8s\n";
  auto norm = [](double x) {
    return std::isfinite(x) ? absl::StrFormat("%.3f", x) : std::string("-");
  };
  out += absl::StrFormat(header, "subset", "quality", "episodes", "timesteps",
                         "mean", "std", "min", "median", "max", "iqr", "norm");
  auto line = [&](const std::string& name, const std::string& q,
                  const ReturnSummary& r) {
    out += absl::StrFormat(row, name, q, r.episodes, r.timesteps, r.mean, r.std,
                           r.min, r.median, r.max, r.p75 - r.p25,
                           norm(r.normalised_mean));
  };
  line("all", "", s.all);
  line("low", "", s.low);
  line("high", "", s.high);
  out += "\n";
  out += absl::StrFormat(header, "rollout", "quality", "episodes", "timesteps",
                         "mean", "std", "min", "median", "max", "iqr", "norm");
  for (const auto& c : s.checkpoints) {
    line(absl::StrCat(c.rollout), absl::StrFormat("%.3f", c.quality),
         c.returns);
  }
  return out;
}

}  // namespace mtmarl::data
