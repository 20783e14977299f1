// File: client/results/stats.h
//
// Summary statistics over seeds for `mtctl results`: n, mean, sample standard
// deviation (ddof = 1), standard error std/sqrt(n), min, max and a two-sided
// 95% confidence interval mean ± t(0.975, n-1)·stderr from Student's
// t-distribution (t = 12.71 for n = 2, 4.30 for n = 3, 1.96 as n → ∞).
// Pure functions; thread-safe.
#ifndef MTMARL_CLIENT_RESULTS_STATS_H_
#define MTMARL_CLIENT_RESULTS_STATS_H_

#include <vector>

namespace mtmarl::ctl {

struct Summary {
  int n = 0;
  double mean = 0;
  // Undefined (NaN) when n < 2, like std, stderr and the CI bounds.
  double std = 0;
  double stderr_ = 0;
  double ci95_low = 0;
  double ci95_high = 0;
  double min = 0;
  double max = 0;
};

// Summarises `values` (NaN entries are an error of the caller; n = 0 gives
// all-NaN fields).
Summary Summarize(const std::vector<double>& values);

// Regularised incomplete beta function I_x(a, b), a, b > 0, 0 <= x <= 1.
double RegularizedIncompleteBeta(double a, double b, double x);

// Cumulative distribution of Student's t with `df` > 0 degrees of freedom.
double StudentTCdf(double t, double df);

// Quantile of Student's t: the t with StudentTCdf(t, df) = p, 0 < p < 1.
double StudentTQuantile(double p, double df);

}  // namespace mtmarl::ctl

#endif  // MTMARL_CLIENT_RESULTS_STATS_H_
