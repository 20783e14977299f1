// File: client/report/report.h
//
// `mtctl report SWEEP --out DIR`: the paper's figures and tables from eval
// result rows (client/ctl/results.h EvalRow), written as files:
//   task_diversity_<env>.{png,svg}  normalised return vs number of training
//                                   tasks, train and test panels, one line per
//                                   algorithm, mean ± stderr bands over seeds
//   st_mt_ratio.{png,svg}           MT/ST on test tasks per env, averaged over
//                                   algorithms (paper Fig. 1)
//   dataset_size.{png,svg}, model_size.{png,svg}, quality.{png,svg}
//                                   when the rows have those axes
//   coverage_<env>.{png,svg}        proxy coverage vs N, when curves are given
//   table.md, table.tex             aggregate table (per env and combined,
//                                   mean ± stderr, best in bold)
//   summary.json                    every number plotted
//   index.html                      shows them all
// Per seed, a value is the mean normalised return over the split's tasks;
// across seeds: mean and standard error. Every figure states n and episodes.
// Plots are drawn by gnuplot (pngcairo + svg terminals), not by hand.
// Thread-compatible; writes only under `out_dir`.
#ifndef MTMARL_CLIENT_REPORT_REPORT_H_
#define MTMARL_CLIENT_REPORT_REPORT_H_

#include <map>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "client/ctl/results.h"
#include "envs/coverage/coverage.h"

namespace mtmarl::report {

struct ReportConfig {
  std::string out_dir;              // created if missing
  std::string title = "mtmarl";     // page title (e.g. the sweep name)
  std::string gnuplot = "gnuplot";  // gnuplot executable
  // Proxy-coverage curves to plot per env (optional).
  std::map<std::string, std::vector<coverage::CoveragePoint>> coverage;
};

// Mean and standard error over seeds of one plotted point.
struct SeedStat {
  int n = 0;
  double mean = 0.0;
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

struct ReportFiles {
  std::vector<std::string> files;  // paths written, relative to out_dir
};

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
};
AggregateTable MakeAggregateTable(const std::vector<ctl::EvalRow>& rows);

}  // namespace mtmarl::report

#endif  // MTMARL_CLIENT_REPORT_REPORT_H_
