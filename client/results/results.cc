#include "client/results/results.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"
#include "client/results/stats.h"
#include "client/results/where.h"
#include "fmt/format.h"

namespace mtmarl::ctl {
namespace {

// Arrays (e.g. a train-task list) become "a+b+c" so they are one cell.
nlohmann::json Scalar(const nlohmann::json& v) {
  if (!v.is_array()) return v;
  std::vector<std::string> parts;
  for (const auto& e : v)
    parts.push_back(e.is_string() ? e.get<std::string>() : e.dump());
  return absl::StrJoin(parts, "+");
}

// Orders keys numerically when both are numbers, else as text.
bool LessJson(const nlohmann::json& a, const nlohmann::json& b) {
  if (a.is_number() && b.is_number()) return a.get<double>() < b.get<double>();
  if (a.is_number() != b.is_number()) return a.is_number();
  return a.dump() < b.dump();
}

struct KeyLess {
  bool operator()(const std::vector<nlohmann::json>& a,
                  const std::vector<nlohmann::json>& b) const {
    for (size_t i = 0; i < std::min(a.size(), b.size()); ++i) {
      if (LessJson(a[i], b[i])) return true;
      if (LessJson(b[i], a[i])) return false;
    }
    return a.size() < b.size();
  }
};

using Key = std::vector<nlohmann::json>;

absl::Status CheckColumns(const std::vector<std::string>& names,
                          const char* flag,
                          const std::set<std::string>& known) {
  const std::vector<std::string> candidates(known.begin(), known.end());
  for (const auto& n : names) {
    if (known.count(n)) continue;
    const std::string guess = ClosestMatch(n, candidates);
    return absl::InvalidArgumentError(
        std::string(flag) + ": unknown field '" + n + "'" +
        (guess.empty() ? "" : " (did you mean '" + guess + "'?)") +
        "; fields: " + absl::StrJoin(candidates, ", "));
  }
  return absl::OkStatus();
}

Table RawTable(const std::vector<const EvalRow*>& rows) {
  std::set<std::string> param_names;
  for (const EvalRow* r : rows) {
    for (const auto& [k, v] : r->params) param_names.insert(k);
  }
  Table t;
  t.columns = {"sweep", "job", "train_job", "env", "algo"};
  for (const auto& p : param_names) t.columns.push_back(p);
  for (const char* c : {"seed", "task", "split", "episodes", "return",
                        "return_std", "normalized", "checkpoint", "commit"}) {
    t.columns.push_back(c);
  }
  for (const EvalRow* r : rows) {
    std::vector<nlohmann::json> row = {r->sweep, r->job, r->train_job, r->env,
                                       r->algo};
    for (const auto& p : param_names) {
      auto it = r->params.find(p);
      row.push_back(it == r->params.end() ? nlohmann::json()
                                          : Scalar(it->second));
    }
    row.insert(row.end(), {r->seed, r->task, r->split, r->episodes,
                           r->mean_return, r->std_return, r->normalized,
                           r->checkpoint, *RowField(*r, "commit")});
    t.AddRow(std::move(row));
  }
  return t;
}

nlohmann::json NumberOrNull(double v) {
  return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json();
}

}  // namespace

absl::Status ParsePivot(const std::string& spec, std::vector<std::string>* rows,
                        std::vector<std::string>* cols) {
  rows->clear();
  cols->clear();
  std::vector<std::string>* current = nullptr;
  for (absl::string_view part :
       absl::StrSplit(spec, absl::ByAnyChar(",; "), absl::SkipEmpty())) {
    std::string item(part);
    if (absl::StartsWith(item, "rows=")) {
      current = rows;
      item = item.substr(5);
    } else if (absl::StartsWith(item, "cols=")) {
      current = cols;
      item = item.substr(5);
    }
    if (current == nullptr) {
      return absl::InvalidArgumentError(
          "--pivot: expected rows=FIELD[,FIELD] and cols=FIELD[,FIELD], got '" +
          spec + "'");
    }
    if (!item.empty()) current->push_back(item);
  }
  if (rows->empty() || cols->empty()) {
    return absl::InvalidArgumentError(
        "--pivot: give both rows= and cols=, e.g. --pivot "
        "rows=train_tasks,cols=algo");
  }
  return absl::OkStatus();
}

std::optional<nlohmann::json> RowField(const EvalRow& row,
                                       const std::string& field) {
  if (field == "algo" || field == "algorithm") return nlohmann::json(row.algo);
  if (field == "seed") return nlohmann::json(row.seed);
  if (field == "task") return nlohmann::json(row.task);
  if (field == "split") return nlohmann::json(row.split);
  if (field == "env") return nlohmann::json(row.env);
  if (field == "sweep") return nlohmann::json(row.sweep);
  if (field == "job") return nlohmann::json(row.job);
  if (field == "train_job") return nlohmann::json(row.train_job);
  if (field == "checkpoint") return nlohmann::json(row.checkpoint);
  if (field == "episodes") return nlohmann::json(row.episodes);
  if (field == "normalized") return nlohmann::json(row.normalized);
  if (field == "return") return nlohmann::json(row.mean_return);
  if (field == "commit") {
    const std::string commit = row.provenance.value("commit", "");
    if (commit.empty() || commit == "unknown") return nlohmann::json("unknown");
    return nlohmann::json(
        commit.substr(0, 12) +
        (row.provenance.value("dirty", false) ? "-dirty" : ""));
  }
  for (const char* p : {"host", "device", "build_type"}) {
    if (field == p) return nlohmann::json(row.provenance.value(p, ""));
  }
  std::string name = field;
  if (absl::StartsWith(name, "param.")) name = name.substr(6);
  auto it = row.params.find(name);
  if (it != row.params.end()) return Scalar(it->second);
  return std::nullopt;
}

std::set<std::string> KnownFields(const std::vector<EvalRow>& rows) {
  std::set<std::string> known = {
      "algo",     "algorithm",  "seed",   "task",      "split",
      "env",      "sweep",      "job",    "train_job", "checkpoint",
      "episodes", "normalized", "return", "commit",    "host",
      "device",   "build_type"};
  for (const auto& r : rows) {
    for (const auto& [k, v] : r.params) {
      known.insert(k);
      known.insert("param." + k);
    }
  }
  return known;
}

absl::StatusOr<Table> ComputeResults(const std::vector<EvalRow>& rows,
                                     const ResultsOptions& options) {
  if (options.split != "test" && options.split != "train" &&
      options.split != "all") {
    return absl::InvalidArgumentError(
        "--split: expected test, train or all, got '" + options.split + "'");
  }
  if (options.metric != "normalized" && options.metric != "return") {
    return absl::InvalidArgumentError(
        "--metric: expected normalized or return, got '" + options.metric +
        "'");
  }
  auto where = WhereExpr::Parse(options.where);
  if (!where.ok()) return where.status();
  const std::set<std::string> known = KnownFields(rows);
  if (!rows.empty()) {
    absl::Status s = where->CheckFields(known);
    if (!s.ok()) return s;
  }

  std::vector<const EvalRow*> selected;
  for (const auto& r : rows) {
    if (options.env && r.env != *options.env) continue;
    if (options.sweep && r.sweep != *options.sweep) continue;
    if (options.algo && r.algo != *options.algo) continue;
    if (options.split != "all" && r.split != options.split) continue;
    if (!where->Matches([&](const std::string& f) { return RowField(r, f); }))
      continue;
    selected.push_back(&r);
  }
  if (selected.empty()) {
    return absl::NotFoundError(
        "no evaluation results match the filters" +
        std::string(rows.empty() ? " (no eval job has finished yet)" : ""));
  }
  if (options.raw) return RawTable(selected);

  // Group-by fields.
  std::vector<std::string> group_by = options.group_by;
  if (!options.pivot_rows.empty()) {
    group_by = options.pivot_rows;
    group_by.insert(group_by.end(), options.pivot_cols.begin(),
                    options.pivot_cols.end());
  }
  if (group_by.empty()) {
    std::set<std::string> envs, sweeps;
    for (const EvalRow* r : selected) {
      envs.insert(r->env);
      sweeps.insert(r->sweep);
    }
    if (sweeps.size() > 1) group_by.push_back("sweep");
    if (envs.size() > 1) group_by.push_back("env");
    group_by.push_back("algo");
    std::map<std::string, std::set<std::string>> values;
    for (const EvalRow* r : selected) {
      for (const auto& [k, v] : r->params) values[k].insert(Scalar(v).dump());
    }
    for (const auto& [k, vs] : values) {
      if (vs.size() > 1) group_by.push_back(k);
    }
  }
  for (const auto& f : group_by) {
    if (f == "seed") {
      return absl::InvalidArgumentError(
          "--group-by: 'seed' is what results aggregate over; use --raw for "
          "per-seed rows");
    }
  }
  {
    absl::Status s = CheckColumns(
        group_by, options.pivot_rows.empty() ? "--group-by" : "--pivot", known);
    if (!s.ok()) return s;
  }
  bool has_split =
      std::find(group_by.begin(), group_by.end(), "split") != group_by.end();
  if (!has_split && options.split == "all") {
    group_by.push_back("split");
    has_split = true;
  }
  if (options.by_task &&
      std::find(group_by.begin(), group_by.end(), "task") == group_by.end()) {
    group_by.push_back("task");
  }

  // (group key) -> seed -> task values.
  struct SeedCell {
    std::vector<double> values;
  };
  std::map<Key, std::map<int64_t, SeedCell>, KeyLess> groups;
  std::map<Key, std::string, KeyLess> group_sweep;
  std::map<Key, std::set<std::string>, KeyLess> group_commits;
  std::map<std::string, std::set<int64_t>> seen_seeds;
  for (const EvalRow* r : selected) {
    Key key;
    for (const auto& f : group_by)
      key.push_back(RowField(*r, f).value_or(nlohmann::json()));
    const double v =
        options.metric == "normalized" ? r->normalized : r->mean_return;
    groups[key][r->seed].values.push_back(v);
    group_sweep[key] = r->sweep;
    group_commits[key].insert(RowField(*r, "commit")->get<std::string>());
    seen_seeds[r->sweep].insert(r->seed);
  }

  struct GroupStat {
    Summary summary;
    int tasks = 0;
    std::vector<int64_t> missing;
    bool uneven_tasks = false;
    std::set<std::string> commits;
  };
  std::map<Key, GroupStat, KeyLess> stats;
  for (const auto& [key, seeds] : groups) {
    GroupStat g;
    std::vector<double> per_seed;
    size_t max_tasks = 0, min_tasks = SIZE_MAX;
    for (const auto& [seed, cell] : seeds) {
      double sum = 0;
      for (double v : cell.values) sum += v;
      per_seed.push_back(sum / cell.values.size());
      max_tasks = std::max(max_tasks, cell.values.size());
      min_tasks = std::min(min_tasks, cell.values.size());
    }
    g.summary = Summarize(per_seed);
    g.tasks = static_cast<int>(max_tasks);
    g.uneven_tasks = min_tasks != max_tasks;
    const std::string& sweep = group_sweep[key];
    auto exp = options.expected_seeds.find(sweep);
    const std::set<int64_t>& expected =
        exp != options.expected_seeds.end() ? exp->second : seen_seeds[sweep];
    for (int64_t s : expected) {
      if (!seeds.count(s)) g.missing.push_back(s);
    }
    g.commits = group_commits[key];
    stats[key] = std::move(g);
  }

  auto flags_of = [](const GroupStat& g) {
    std::vector<std::string> flags;
    if (!g.missing.empty())
      flags.push_back("missing seeds " + absl::StrJoin(g.missing, ","));
    if (g.uneven_tasks) flags.push_back("some seeds lack tasks");
    // Rows from different code: the comparison may be confounded.
    if (g.commits.size() > 1)
      flags.push_back("mixed commits " + absl::StrJoin(g.commits, ","));
    return absl::StrJoin(flags, "; ");
  };

  Table t;
  if (options.pivot_rows.empty()) {
    t.columns = group_by;
    for (const char* c : {"tasks", "n", "mean", "std", "stderr", "ci95_low",
                          "ci95_high", "flags"}) {
      t.columns.push_back(c);
    }
    for (const auto& [key, g] : stats) {
      std::vector<nlohmann::json> row(key.begin(), key.end());
      row.insert(row.end(),
                 {g.tasks, g.summary.n, NumberOrNull(g.summary.mean),
                  NumberOrNull(g.summary.std), NumberOrNull(g.summary.stderr_),
                  NumberOrNull(g.summary.ci95_low),
                  NumberOrNull(g.summary.ci95_high), flags_of(g)});
      t.AddRow(std::move(row));
    }
    return t;
  }

  // Pivot: row key = the rows fields (+ split/task when added), column key =
  // the cols fields. Each column value gets mean, stderr and n columns.
  const size_t nrow = options.pivot_rows.size();
  const size_t ncol = options.pivot_cols.size();
  std::vector<std::string> row_fields(group_by.begin(),
                                      group_by.begin() + nrow);
  for (size_t i = nrow + ncol; i < group_by.size(); ++i)
    row_fields.push_back(group_by[i]);
  std::map<Key, std::map<Key, const GroupStat*, KeyLess>, KeyLess> grid;
  std::set<Key, KeyLess> col_keys;
  for (const auto& [key, g] : stats) {
    Key rk(key.begin(), key.begin() + nrow),
        ck(key.begin() + nrow, key.begin() + nrow + ncol);
    rk.insert(rk.end(), key.begin() + nrow + ncol, key.end());
    grid[rk][ck] = &g;
    col_keys.insert(ck);
  }
  t.columns = row_fields;
  std::vector<std::string> col_labels;
  for (const Key& ck : col_keys) {
    std::vector<std::string> parts;
    for (size_t i = 0; i < ck.size(); ++i) {
      const std::string v =
          ck[i].is_string() ? ck[i].get<std::string>() : ck[i].dump();
      parts.push_back(ncol > 1 ? options.pivot_cols[i] + "=" + v : v);
    }
    col_labels.push_back(absl::StrJoin(parts, ","));
  }
  for (const auto& label : col_labels) {
    t.columns.push_back(label + " mean");
    t.columns.push_back(label + " stderr");
    t.columns.push_back(label + " n");
  }
  t.columns.push_back("flags");
  for (const auto& [rk, cells] : grid) {
    std::vector<nlohmann::json> row(rk.begin(), rk.end());
    std::vector<std::string> flags;
    size_t ci = 0;
    for (const Key& ck : col_keys) {
      auto it = cells.find(ck);
      if (it == cells.end()) {
        row.insert(row.end(), {nlohmann::json(), nlohmann::json(), 0});
      } else {
        const GroupStat& g = *it->second;
        row.insert(row.end(), {NumberOrNull(g.summary.mean),
                               NumberOrNull(g.summary.stderr_), g.summary.n});
        const std::string f = flags_of(g);
        if (!f.empty()) flags.push_back(col_labels[ci] + ": " + f);
      }
      ++ci;
    }
    row.push_back(absl::StrJoin(flags, "; "));
    t.AddRow(std::move(row));
  }
  return t;
}

std::vector<std::string> CellsWithoutResults(
    const std::string& sweep, const std::vector<EvalJobState>& eval_jobs) {
  // Cell (axes without seed, as JSON text) -> (succeeded, ended for good).
  std::map<std::string, std::pair<int, int>> by_cell;
  for (const auto& j : eval_jobs) {
    nlohmann::json axes =
        j.axes.is_object() ? j.axes : nlohmann::json::object();
    axes.erase("seed");
    auto& [ok, ended] = by_cell[axes.dump()];
    if (j.state == "SUCCEEDED") ++ok;
    if (j.state == "FAILED" || j.state == "UPSTREAM_FAILED" ||
        j.state == "CANCELLED") {
      ++ended;
    }
  }
  std::vector<std::string> out;
  for (const auto& [cell, counts] : by_cell) {
    if (counts.first > 0 || counts.second == 0) continue;
    std::vector<std::string> parts;
    const nlohmann::json axes = nlohmann::json::parse(cell);
    for (auto it = axes.begin(); it != axes.end(); ++it) {
      parts.push_back(it.key() + "=" +
                      (it.value().is_string() ? it.value().get<std::string>()
                                              : it.value().dump()));
    }
    out.push_back(absl::StrCat(
        "warning: sweep ", sweep, ": cell ", absl::StrJoin(parts, " "),
        " has no results: ", counts.second,
        " eval job(s) ended FAILED, UPSTREAM_FAILED or CANCELLED (mtctl jobs "
        "--sweep ",
        sweep, " --state failed)"));
  }
  return out;
}

}  // namespace mtmarl::ctl
