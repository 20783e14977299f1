// mtctl results, report, coverage and plan-coverage (commands.h).
#include <algorithm>
#include <map>
#include <ostream>
#include <set>

#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "client/ctl/commands/commands.h"
#include "client/report/report.h"
#include "common/status_macros.h"
#include "envs/coverage/coverage.h"
#include "envs/registry/registry.h"
#include "nlohmann/json.hpp"

namespace mtmarl::ctl {
namespace {

using json = nlohmann::json;

// Raw per-(eval job, task) rows from the coordinator, as EvalRows.
absl::StatusOr<std::vector<EvalRow>> FetchEvalRows(
    Session& session, const ResultsOptions& o,
    std::map<std::string, std::set<int64_t>>* seeds) {
  v1::QueryResultsRequest req;
  if (o.sweep) req.set_sweep(*o.sweep);
  if (o.env) req.set_env(*o.env);
  req.set_raw(true);
  req.set_by_task(true);
  req.set_limit(1000000);
  v1::QueryResultsResponse resp;
  RETURN_IF_ERROR(session.Call(&v1::Coordinator::Stub::QueryResults, req, &resp,
                               "results", 120));
  return JoinEvalRows(resp, o, seeds);
}

// Task names (short or full) of one env, resolved through the registry;
// empty `names` = the env's tasks of `default_split`.
absl::StatusOr<std::vector<const envs::Task*>> ResolveTasks(
    const std::string& env, const std::string& names,
    envs::Split default_split) {
  std::vector<const envs::Task*> out;
  if (names.empty()) return envs::TasksOf(env, default_split);
  for (absl::string_view n : absl::StrSplit(names, ',', absl::SkipEmpty())) {
    std::string full(n);
    if (full.find('/') == std::string::npos) full = env + "/" + full;
    auto task = envs::FindTask(full);
    if (!task.ok()) return task.status();
    if ((*task)->family != env) {
      return absl::InvalidArgumentError("task " + full + " is not an " + env +
                                        " task");
    }
    out.push_back(*task);
  }
  return out;
}

std::vector<coverage::Descriptor> DescriptorsOf(
    const std::vector<const envs::Task*>& tasks) {
  std::vector<coverage::Descriptor> out;
  for (const auto* t : tasks) {
    coverage::Descriptor d;
    for (const auto& [feature, value] : t->descriptor) d.push_back(value);
    out.push_back(d);
  }
  return out;
}

absl::Status CheckEnv(const std::string& env) {
  const auto& families = envs::Families();
  if (std::find(families.begin(), families.end(), env) == families.end()) {
    return absl::InvalidArgumentError("--env '" + env + "' is not one of " +
                                      absl::StrJoin(families, ", "));
  }
  return absl::OkStatus();
}

// Cells of `sweeps` none of whose eval jobs succeeded while some ended for
// good: they have no row in a results table, so they are named beside it.
std::vector<std::string> MissingCells(Session& session,
                                      const std::set<std::string>& sweeps) {
  std::vector<std::string> out;
  for (const auto& sw : sweeps) {
    auto jobs = AllJobs(session, sw, {}, {v1::EVAL});
    if (!jobs.ok()) continue;
    std::vector<EvalJobState> evals;
    for (const auto& j : *jobs) {
      evals.push_back({json::parse(j.axes_json().empty() ? "{}" : j.axes_json(),
                                   nullptr, false),
                       v1::JobState_Name(j.state())});
    }
    for (auto& line : CellsWithoutResults(sw, evals))
      out.push_back(std::move(line));
  }
  return out;
}

}  // namespace

std::vector<EvalRow> JoinEvalRows(
    const v1::QueryResultsResponse& resp, const ResultsOptions& o,
    std::map<std::string, std::set<int64_t>>* seeds) {
  // Rows come per (job, task, metric); join the metrics of one (job, task).
  std::map<std::pair<std::string, std::string>, EvalRow> joined;
  for (const auto& r : resp.rows()) {
    std::map<std::string, json> key;
    for (const auto& [k, v] : r.key()) {
      try {
        key[k] = json::parse(v);
      } catch (const std::exception&) {
        key[k] = v;
      }
    }
    auto str = [&](const char* k) -> std::string {
      auto it = key.find(k);
      if (it == key.end()) return "";
      return it->second.is_string() ? it->second.get<std::string>()
                                    : it->second.dump();
    };
    std::string task = str("task");
    const std::string job = r.job_id().empty() ? str("job") : r.job_id();
    EvalRow& row = joined[{job, task}];
    row.job = job;
    row.split = str("split");
    row.sweep = str("sweep");
    row.env = str("env");
    if (row.env.empty() && task.find('/') != std::string::npos)
      row.env = task.substr(0, task.find('/'));
    if (o.env && row.env.empty()) row.env = *o.env;
    if (task.find('/') != std::string::npos)
      task = task.substr(task.find('/') + 1);
    row.task = task;
    row.algo = str("algorithm");
    if (row.algo.empty()) row.algo = str("algo");
    row.train_job = str("train_job");
    row.checkpoint = str("checkpoint");
    if (key.count("provenance") && key["provenance"].is_object())
      row.provenance = key["provenance"];
    if (key.count("seed") && key["seed"].is_number())
      row.seed = key["seed"].get<int64_t>();
    const std::string metric = r.metric().empty() ? str("metric") : r.metric();
    if (metric == "return") row.mean_return = r.mean();
    if (metric == "return_std") row.std_return = r.mean();
    if (metric == "normalized_return" || metric == "normalized")
      row.normalized = r.mean();
    if (metric == "episodes") row.episodes = static_cast<int64_t>(r.mean());
    for (const auto& [k, v] : key) {
      static const std::set<std::string> fixed = {
          "task",       "split",    "metric",    "sweep", "env",
          "algorithm",  "algo",     "seed",      "job",   "train_job",
          "checkpoint", "episodes", "provenance"};
      if (!fixed.count(k)) row.params[k] = v;
    }
    if (!row.sweep.empty() && key.count("seed") && key["seed"].is_number()) {
      (*seeds)[row.sweep].insert(key["seed"].get<int64_t>());
    }
  }
  std::vector<EvalRow> out;
  for (auto& [k, r] : joined) {
    if (r.sweep.empty() && o.sweep) r.sweep = *o.sweep;
    out.push_back(std::move(r));
  }
  return out;
}

// mtctl coverage: proxy coverage of the test set for each prefix of a
// training-task order (paper §"Proxy coverage").
absl::Status CmdCoverage(Session& session, const CoverageOptions& o) {
  RETURN_IF_ERROR(CheckEnv(o.env));
  ASSIGN_OR_RETURN(const auto train,
                   ResolveTasks(o.env, o.train, envs::Split::kTrain));
  ASSIGN_OR_RETURN(const auto test,
                   ResolveTasks(o.env, o.test, envs::Split::kTest));
  std::vector<int> order(train.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = static_cast<int>(i);
  ASSIGN_OR_RETURN(const auto curve,
                   coverage::CoverageCurve(DescriptorsOf(train),
                                           DescriptorsOf(test), order));
  Table table;
  table.columns = {"N", "added task", "PC", "PC / PC(1)"};
  for (const auto& p : curve) {
    table.AddRow({p.num_train_tasks, train[p.added_task]->scenario, p.coverage,
                  p.normalized});
  }
  session.Print(table);
  return absl::OkStatus();
}

// mtctl plan-coverage: the order in which to add training tasks to maximise
// the test set's proxy coverage (greedy; exact optimum for small pools).
absl::Status CmdPlanCoverage(Session& session, const PlanCoverageOptions& o) {
  RETURN_IF_ERROR(CheckEnv(o.env));
  ASSIGN_OR_RETURN(const auto pool,
                   ResolveTasks(o.env, o.pool, envs::Split::kTrain));
  ASSIGN_OR_RETURN(const auto test,
                   ResolveTasks(o.env, o.test, envs::Split::kTest));
  coverage::PlanConfig config;
  config.budget = o.budget;
  ASSIGN_OR_RETURN(
      const auto plan,
      coverage::PlanCoverage(DescriptorsOf(pool), DescriptorsOf(test), config));
  Table table;
  table.columns = {"N",          "add (greedy)", "PC greedy",
                   "PC / PC(1)", "PC optimum",   "optimal set"};
  for (size_t k = 0; k < plan.greedy_curve.size(); ++k) {
    const auto& p = plan.greedy_curve[k];
    json opt = nullptr, opt_set = nullptr;
    if (k < plan.optimal_coverage.size()) {
      opt = plan.optimal_coverage[k];
      std::vector<std::string> names;
      for (int i : plan.optimal_subsets[k]) names.push_back(pool[i]->scenario);
      opt_set = absl::StrJoin(names, "+");
    }
    table.AddRow({p.num_train_tasks, pool[p.added_task]->scenario, p.coverage,
                  p.normalized, opt, opt_set});
  }
  session.Print(table);
  return absl::OkStatus();
}

// mtctl report: the paper's figures and tables for one sweep (client/report).
absl::Status CmdReport(Session& session, const std::string& sweep_id,
                       const std::string& out_dir) {
  ResultsOptions o;
  o.sweep = sweep_id;
  o.split = "all";
  std::map<std::string, std::set<int64_t>> seeds;
  ASSIGN_OR_RETURN(const auto rows, FetchEvalRows(session, o, &seeds));
  if (rows.empty()) {
    return absl::NotFoundError("sweep " + sweep_id +
                               " has no evaluation results yet");
  }
  report::ReportConfig config;
  config.out_dir = out_dir;
  config.title = "mtmarl report: " + sweep_id;
  // Proxy coverage of each env's test split as its training tasks are added
  // in the paper's order.
  std::set<std::string> envs_seen;
  for (const auto& r : rows) envs_seen.insert(r.env);
  for (const auto& env : envs_seen) {
    const auto train = envs::TasksOf(env, envs::Split::kTrain);
    const auto test = envs::TasksOf(env, envs::Split::kTest);
    if (train.empty() || test.empty()) continue;
    std::vector<int> order(train.size());
    for (size_t i = 0; i < order.size(); ++i) order[i] = static_cast<int>(i);
    auto curve = coverage::CoverageCurve(DescriptorsOf(train),
                                         DescriptorsOf(test), order);
    if (curve.ok()) config.coverage[env] = *curve;
  }
  ASSIGN_OR_RETURN(const auto files, report::WriteReport(rows, config));
  for (const auto& f : files.files)
    session.out() << out_dir << "/" << f << "\n";
  session.err() << "report: " << files.files.size() << " files from "
                << rows.size() << " result rows ("
                << report::ProvenanceLine(rows) << "); open " << out_dir
                << "/index.html\n";
  // What the sweep measured, where it has single- and multi-task cells.
  for (const report::StMtRatio& r : report::StMtRatios(rows)) {
    session.err() << "report: " << report::StMtReading(r) << "\n";
  }
  return absl::OkStatus();
}

absl::Status CmdResults(Session& session, ResultsCommandOptions options) {
  ResultsOptions& o = options.results;
  if (!options.pivot.empty())
    RETURN_IF_ERROR(ParsePivot(options.pivot, &o.pivot_rows, &o.pivot_cols));
  std::map<std::string, std::set<int64_t>> seeds;
  ASSIGN_OR_RETURN(const auto rows, FetchEvalRows(session, o, &seeds));
  // The coordinator applied --sweep (an id or a name); the rows carry the
  // sweep's name, so filtering them again by an id would drop them all.
  const std::optional<std::string> sweep_filter = o.sweep;
  o.sweep.reset();
  // Expected seeds per sweep: the seeds of its train jobs (every cell exists
  // from submit on, finished or not).
  std::set<std::string> sweeps;
  for (const auto& r : rows) sweeps.insert(r.sweep);
  if (sweeps.empty() && sweep_filter) sweeps.insert(*sweep_filter);
  for (const auto& sw : sweeps) {
    auto jobs = AllJobs(session, sw, {}, {v1::TRAIN});
    if (!jobs.ok()) continue;
    for (const auto& j : *jobs) {
      try {
        const json ax =
            json::parse(j.axes_json().empty() ? "{}" : j.axes_json());
        if (ax.contains("seed") && ax["seed"].is_number()) {
          o.expected_seeds[sw].insert(ax["seed"].get<int64_t>());
        }
      } catch (const std::exception&) {
      }
    }
  }
  const std::vector<std::string> missing_cells = MissingCells(session, sweeps);
  auto table = ComputeResults(rows, o);
  for (const auto& line : missing_cells) session.err() << line << "\n";
  if (!table.ok()) return table.status();
  session.Print(*table);
  if (!o.raw && !session.Json() && session.TableFormat()) {
    session.err() << "(" << o.metric << " return per seed = mean over the "
                  << o.split << " tasks; n = seeds; 95% CI from Student's t)\n";
  }
  return absl::OkStatus();
}

}  // namespace mtmarl::ctl
