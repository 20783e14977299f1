// File: client/report/report.h
//
// `mtctl report SWEEP --out DIR`: the paper's figures and tables from eval
// result rows (client/results/results.h EvalRow), written as files:
//   task_diversity_<env>.{png,svg}  normalised return vs number of training
//                                   tasks, train and test panels, one line per
//                                   algorithm, mean ± std bands over seeds (the
//                                   paper's figures: "mean and standard
//                                   deviation across runs")
//   st_mt_ratio.{png,svg}           MT/ST on test tasks per env, averaged over
//                                   algorithms (paper Fig. 1): headline at the
//                                   largest k with its 95% CI, best k >= 2
//                                   beside it (see StMtRatio)
//   dataset_size.{png,svg}, model_size.{png,svg}, quality.{png,svg}
//                                   when the rows have those axes
//   coverage_<env>.{png,svg}        proxy coverage vs N, when curves are given
//   table.md, table.tex             aggregate table (per env and combined,
//                                   mean ± stderr as the paper's table, best
//                                   in bold)
//   summary.json                    every number plotted
//   index.html                      shows them all
// Per seed, a value is the mean normalised return over the split's tasks;
// across seeds: mean, std (figures) and standard error (table, ratio CI).
// Every caption and figure title states the seeds n and episodes per task.
// Plots are drawn by gnuplot (pngcairo + svg terminals), not by hand.
// Thread-compatible; writes only under `out_dir`.
#ifndef MTMARL_CLIENT_REPORT_REPORT_H_
#define MTMARL_CLIENT_REPORT_REPORT_H_

#include <map>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "client/results/results.h"
#include "envs/coverage/coverage.h"

namespace mtmarl::report {

struct ReportConfig {
  std::string out_dir;              // created if missing
  std::string title = "mtmarl";     // page title (e.g. the sweep name)
  std::string gnuplot = "gnuplot";  // gnuplot executable
  // Proxy-coverage curves to plot per env (optional).
  std::map<std::string, std::vector<coverage::CoveragePoint>> coverage;
};

// Mean, sample std (ddof 1) and standard error over seeds of one point; std
// and stderr are 0 for one seed (nothing to show).
struct SeedStat {
  int n = 0;
  double mean = 0.0;
  double std_ = 0.0;
  double stderr_ = 0.0;
  long long episodes = 0;  // episodes per task (max over rows)
};

// One series of a figure: x -> stat.
struct Series {
  std::string env, algo, split;
  std::map<double, SeedStat> points;
};

// Aggregates rows by (env, algo, split, value of `axis`) -> SeedStat. Rows
// without `axis` are skipped; rows of other axes' values are pooled as the
// same point only if the caller filtered them (Series are what is plotted).
std::vector<Series> AggregateByAxis(const std::vector<ctl::EvalRow>& rows,
                                    const std::string& axis);

// ST -> MT ratio on one env's test tasks, averaged over the algorithms that
// have a test series with k = 1 (single task, ST) and at least one k >= 2
// (number of training tasks; a positive ST mean is required).
//   headline      mean over algos of  mean(k_max) / mean(k = 1), k_max the
//                 largest k of that algorithm: can fall below 1.
//   ci95_low/high delta method: var(r) ~ r^2 (se_mt^2/mt^2 + se_st^2/st^2)
//                 per algo (seeds of the two runs independent), summed over
//                 algos / count^2; half-width t(0.975, df) * se with df by
//                 Welch-Satterthwaite over the seed groups. NaN when a group
//                 has fewer than 2 seeds.
//   best_k        mean over algos of  max over k >= 2 of mean(k) / mean(1):
//                 the paper's Fig. 1 form ("maximum performance gain"),
//                 printed beside the headline and labelled as best k.
struct StMtRatio {
  std::string env;
  int algos = 0;
  double largest_k = 0;  // max k_max over algos
  double headline = 0;
  double ci95_low = 0, ci95_high = 0;
  double best_k = 0;
  int n_min = 0, n_max = 0;  // seeds per point
  long long episodes = 0;    // episodes per task (max)
};
// One entry per env that has such series, in env order.
std::vector<StMtRatio> StMtRatios(const std::vector<ctl::EvalRow>& rows);

// One line saying what `ratio` measured, for the terminal: e.g.
//   "lbf: multi-task / single-task on held-out test tasks = 0.85 at k = 5
//    (95% CI 0.70-1.00; best k >= 2: 0.95), 2 algorithms, 3 seeds, 320
//    episodes per task: below 1, not significant at this scale (the CI
//    contains 1)"
// "significant" means the 95% CI excludes 1; without a CI (fewer than 2
// seeds) it says so.
std::string StMtReading(const StMtRatio& ratio);

struct ReportFiles {
  std::vector<std::string> files;  // paths written, relative to out_dir
};

// Which code produced `rows`: "code: commit 0123456789ab (40 rows), Release,
// GNU 12.2.0", one entry per commit (by their eval attempts' provenance,
// "unknown" where none was recorded), ending "; MIXED COMMITS" when there is
// more than one. The report prints it under every table and figure and in
// summary.json ("provenance").
std::string ProvenanceLine(const std::vector<ctl::EvalRow>& rows);

// Writes the report. INVALID_ARGUMENT for no rows; INTERNAL when gnuplot fails
// (its stderr is in the message).
absl::StatusOr<ReportFiles> WriteReport(const std::vector<ctl::EvalRow>& rows,
                                        const ReportConfig& config);

// The aggregate table alone (also used by tests): Markdown and LaTeX.
struct AggregateTable {
  std::vector<std::string> envs;   // columns, plus "combined" last
  std::vector<std::string> algos;  // rows
  // value[algo][env]
  std::map<std::string, std::map<std::string, SeedStat>> value;
  std::string markdown, latex;
  std::string note;  // "n = 3 seeds, 320 episodes per task" (in the caption)
};
AggregateTable MakeAggregateTable(const std::vector<ctl::EvalRow>& rows);

}  // namespace mtmarl::report

#endif  // MTMARL_CLIENT_REPORT_REPORT_H_
