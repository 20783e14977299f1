#include <algorithm>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/str_join.h"
#include "common/sha256.h"
#include "jobspec/collect_spec.h"
#include "jobspec/eval_spec.h"
#include "jobspec/key_error.h"
#include "jobspec/train_config.h"
#include "server/sweep/sweep_parse.h"

// The expander: the cartesian product of a parsed sweep's axes, minus its
// exclusions, as cells (content-addressed), collect and import jobs
// (deduplicated), train and eval jobs with their payloads in the job
// vocabulary.
namespace mtmarl::sweep::internal {

namespace {

// Sets config[path...] = value.
void ApplyAssign(json& config, const Assign& a) {
  json* cur = &config;
  for (size_t i = 0; i + 1 < a.path.size(); ++i) {
    json& next = (*cur)[a.path[i]];
    if (!next.is_object()) next = json::object();
    cur = &next;
  }
  (*cur)[a.path.back()] = a.value;
}

bool LabelMatches(const json& label, const json& candidates) {
  for (const auto& c : candidates) {
    if (c == label) return true;
    if (c.is_number() && label.is_number() &&
        c.get<double>() == label.get<double>())
      return true;
    if (c.is_string() && !label.is_string() &&
        c.get<std::string>() == label.dump())
      return true;
  }
  return false;
}

}  // namespace

absl::StatusOr<ExpandedSweep> ExpandSweep(const ParsedSweep& parsed,
                                          const ExpandOptions& options,
                                          Problems* problems) {
  ExpandedSweep out;
  out.name = parsed.name;
  out.id = SweepIdForName(parsed.name);
  out.env = parsed.env;
  out.axes = parsed.axis_names;

  // Count first (before materialising).
  double total = 1;
  for (const auto& g : parsed.groups)
    total *= static_cast<double>(g.points.size());
  const double jobs_per_cell = 2;  // train + eval
  if (total * jobs_per_cell > static_cast<double>(options.max_jobs)) {
    problems->Error(Loc{1, 1},
                    "the sweep expands to " +
                        std::to_string(static_cast<long long>(total)) +
                        " cells (" +
                        std::to_string(static_cast<long long>(total * 2)) +
                        "+ jobs), more than the limit of " +
                        std::to_string(options.max_jobs) +
                        " jobs; split it or shrink an axis");
    return absl::InvalidArgumentError("too large");
  }
  const json& res = parsed.base.at("resources");
  const std::string train_queue = res.value("train", "gpu");
  const std::string eval_queue = res.value("eval", "cpu");
  const std::string collect_queue = res.value("collect", "cpu");
  const int max_errors = parsed.base.at("retries").value("errors", 3);
  const int max_lost = parsed.base.at("retries").value("lost", 5);

  std::map<std::string, size_t> job_index;   // id -> index (collect, import)
  std::map<std::string, size_t> cell_index;  // id -> index in out.cells
  std::vector<ExpandedJob> imports, collects, trains, evals;
  // dataset.import: the train tasks of the cells (an entry for another task
  // is a mistake) and the problems reported once.
  std::set<std::string> cell_train_tasks;
  std::set<std::string> import_errors_reported;
  auto import_error = [&](Loc loc, const std::string& message) {
    if (import_errors_reported.insert(message).second)
      problems->Error(loc, message);
  };
  // The job that provides one task's dataset (its id: `prefix` + hash of
  // the payload), shared by every cell and sweep that needs it.
  auto dataset_job = [&](JobKind kind, const char* prefix, json payload,
                         std::vector<ExpandedJob>* list) {
    std::string id = prefix + ShortHash(payload.dump());
    if (!job_index.count(id)) {
      ExpandedJob job;
      job.id = id;
      job.kind = kind;
      job.queue = collect_queue;
      job.axes = json::object();
      job.payload = std::move(payload);
      job.payload["job_id"] = id;
      job.priority = parsed.priority;
      job.max_error_retries = max_errors;
      job.max_lost_retries = max_lost;
      job_index[id] = list->size();
      list->push_back(std::move(job));
    }
    return id;
  };
  std::vector<size_t> exclude_hits(parsed.excludes.size(), 0);
  std::set<std::pair<int, int>> batch_errors_reported;
  std::set<std::string> cell_errors_reported;

  const size_t n_groups = parsed.groups.size();
  std::vector<size_t> idx(n_groups, 0);
  const long long n_total = static_cast<long long>(total);
  // At most one train and one eval job per combination (capped: excludes may
  // drop most of a huge product).
  const size_t expected = static_cast<size_t>(std::min(n_total, 1LL << 16));
  trains.reserve(expected);
  evals.reserve(expected);
  out.cells.reserve(expected);
  for (long long c = 0; c < n_total; ++c) {
    // Decode combination c (last axis fastest).
    long long rem = c;
    for (size_t g = n_groups; g-- > 0;) {
      idx[g] = rem % parsed.groups[g].points.size();
      rem /= parsed.groups[g].points.size();
    }
    json config = parsed.base;
    json labels = json::object();
    std::map<std::string, Loc> locs;
    for (size_t g = 0; g < n_groups; ++g) {
      const Point& p = parsed.groups[g].points[idx[g]];
      for (const auto& a : p.assigns) {
        ApplyAssign(config, a);
        std::string path = a.path[0];
        for (size_t i = 1; i < a.path.size(); ++i) path += "." + a.path[i];
        locs[path] = a.loc;
      }
      for (auto it = p.labels.begin(); it != p.labels.end(); ++it)
        labels[it.key()] = it.value();
    }
    bool excluded = false;
    for (size_t e = 0; e < parsed.excludes.size(); ++e) {
      const json& rule = parsed.excludes[e].second;
      bool all = true;
      for (auto it = rule.begin(); it != rule.end(); ++it) {
        if (!labels.contains(it.key()) ||
            !LabelMatches(labels[it.key()], it.value())) {
          all = false;
          break;
        }
      }
      if (all) {
        ++exclude_hits[e];
        excluded = true;
      }
    }
    if (excluded) continue;

    // Per-cell checks.
    const auto& train_tasks = config["train_tasks"];
    for (const auto& t : train_tasks)
      cell_train_tasks.insert(t.get<std::string>());
    const long long batch = config["train"].value("batch_size", 0LL);
    if (batch < static_cast<long long>(train_tasks.size())) {
      Loc loc = locs.count("train.batch_size") ? locs["train.batch_size"]
                : parsed.base_locs.count("train.batch_size")
                    ? parsed.base_locs.at("train.batch_size")
                    : Loc{};
      if (batch_errors_reported
              .insert({static_cast<int>(batch),
                       static_cast<int>(train_tasks.size())})
              .second) {
        problems->Error(
            loc, "train.batch_size " + std::to_string(batch) +
                     " is smaller than the " +
                     std::to_string(train_tasks.size()) +
                     " train tasks of a cell; every task needs at least one "
                     "sequence per "
                     "batch (raise batch_size or use fewer tasks)");
      }
      continue;
    }

    // The cell's imported datasets (task -> digest), written into its
    // `dataset` so that the cell id covers the data it trains on; cells
    // without imports keep their ids.
    json cell_imports = json::object();
    bool imports_ok = true;
    for (const auto& task_json : train_tasks) {
      const std::string task = task_json.get<std::string>();
      for (const DatasetImport& imp : parsed.imports) {
        if (!imp.task.empty() && imp.task != task) continue;
        if (imp.task.empty() && train_tasks.size() != 1) {
          import_error(imp.loc,
                       "dataset.import: one PATH is the dataset of a cell's "
                       "one train task, but a cell trains on " +
                           std::to_string(train_tasks.size()) +
                           " tasks; give a mapping task: PATH");
          imports_ok = false;
          break;
        }
        if (!IsValidDigest(imp.ref)) {
          import_error(
              imp.loc,
              "dataset.import" + (imp.task.empty() ? "" : "." + imp.task) +
                  ": '" + imp.ref +
                  "' is a path on the submitting machine; `mtctl submit` "
                  "uploads it and sends its digest (or give sha256:<64 "
                  "hex> of a dataset on the coordinator)");
          imports_ok = false;
          break;
        }
        cell_imports[task] = imp.ref;
        break;
      }
    }
    if (!imports_ok) continue;
    if (!cell_imports.empty()) config["dataset"]["import"] = cell_imports;

    // Every cell is parsed by the code the worker runs on its payload, so a
    // cell a worker would refuse fails here, at the line of its key.
    // Reports a job parser's error at the line of the key it names; false
    // when there was one.
    auto spec_ok = [&](const absl::Status& status) {
      if (status.ok()) return true;
      const std::string key = jobspec::KeyErrorPath(status);
      const Loc loc = locs.count(key)               ? locs[key]
                      : parsed.base_locs.count(key) ? parsed.base_locs.at(key)
                                                    : Loc{1, 1};
      const std::string message(status.message());
      if (cell_errors_reported.insert(message).second)
        problems->Error(loc, message);
      return false;
    };
    if (!spec_ok(train::TrainJobConfigFromJson(config, /*for_submit=*/true)
                     .status())) {
      continue;
    }

    json eval_cfg = config["eval"];
    config.erase("eval");
    config.erase("resources");
    config.erase("retries");
    config["schema"] = kSchemaVersion;
    const std::string cell_id = ShortHash(config.dump());
    json cell_axes = json::object();
    json eval_axes = json::object();
    for (auto it = labels.begin(); it != labels.end(); ++it) {
      (it.key().rfind("eval.", 0) == 0 ? eval_axes : cell_axes)[it.key()] =
          it.value();
    }

    auto cit = cell_index.find(cell_id);
    if (cit == cell_index.end()) {
      ExpandedCell cell;
      cell.id = cell_id;
      cell.axes = cell_axes;
      cell.params = config;
      cell.train_job_id = "t-" + cell_id;
      // Collect jobs, one per train task x dataset variant; an imported
      // task's import job instead.
      json datasets = json::array();
      std::vector<std::string> deps;
      // The collect jobs' `dataset` never names imports, so adding an
      // import for one task keeps the other tasks' collect ids.
      json collect_dataset = config["dataset"];
      collect_dataset.erase("import");
      for (const auto& task_json : train_tasks) {
        const std::string task = task_json.get<std::string>();
        if (cell_imports.contains(task)) {
          json payload = {
              {"schema", kSchemaVersion}, {"kind", "import"},
              {"env", parsed.env},        {"task", task},
              {"split", "train"},         {"artifact", cell_imports[task]}};
          // On the collect queue but never leased: created SUCCEEDED.
          const std::string id =
              dataset_job(JobKind::kImport, "i-", std::move(payload), &imports);
          deps.push_back(id);
          datasets.push_back({{"task", task},
                              {"import_job", id},
                              {"input", "dataset/" + task}});
          continue;
        }
        if (!collect_dataset.contains("rollouts")) {
          import_error(parsed.dataset_loc,
                       "'dataset.rollouts' is required: task '" + task +
                           "' is collected (it has no entry in "
                           "dataset.import)");
          continue;
        }
        json payload = {{"schema", kSchemaVersion},
                        {"kind", "collect"},
                        {"env", parsed.env},
                        {"task", task},
                        {"split", "train"},
                        {"dataset", collect_dataset},
                        {"collect", config["collect"]}};
        if (!spec_ok(jobspec::CollectSpecFromPayload(payload).status())) {
          continue;
        }
        const std::string id =
            dataset_job(JobKind::kCollect, "c-", std::move(payload), &collects);
        deps.push_back(id);
        datasets.push_back({{"task", task},
                            {"collect_job", id},
                            {"input", "dataset/" + task}});
      }
      ExpandedJob train;
      train.id = cell.train_job_id;
      train.kind = JobKind::kTrain;
      train.queue = train_queue;
      train.depends_on = deps;
      train.cell_id = cell_id;
      train.axes = cell_axes;
      train.payload = config;
      train.payload["kind"] = "train";
      train.payload["cell_id"] = cell_id;
      train.payload["job_id"] = train.id;
      train.payload["datasets"] = datasets;
      train.priority = parsed.priority;
      train.max_error_retries = max_errors;
      train.max_lost_retries = max_lost;
      trains.push_back(std::move(train));
      cell_index[cell_id] = out.cells.size();
      out.cells.push_back(std::move(cell));
      cit = cell_index.find(cell_id);
    }
    ExpandedCell& cell = out.cells[cit->second];
    // The eval job of this (cell, eval config).
    json tasks = json::array();
    for (const auto& split : parsed.eval_on) {
      const json& list =
          split == "train" ? config["train_tasks"] : config["test_tasks"];
      for (const auto& t : list)
        tasks.push_back({{"task", t}, {"split", split}});
    }
    eval_cfg.erase("env");
    json eval_payload = {{"schema", kSchemaVersion},
                         {"kind", "eval"},
                         {"env", parsed.env},
                         {"cell_id", cell_id},
                         {"train_job", cell.train_job_id},
                         {"algorithm", config["algorithm"]},
                         {"seed", config["seed"]},
                         {"model", config["model"]},
                         {"ablations", config["ablations"]},
                         {"train_tasks", config["train_tasks"]},
                         {"tasks", tasks},
                         {"episodes", eval_cfg["episodes"]},
                         {"checkpoint", eval_cfg["checkpoint"]},
                         {"eval_seed", eval_cfg["seed"]}};
    if (config.contains("extra")) eval_payload["extra"] = config["extra"];
    if (!spec_ok(jobspec::EvalSpecFromPayload(eval_payload).status())) {
      continue;
    }
    const std::string eval_id = "e-" + ShortHash(eval_payload.dump());
    if (std::find(cell.eval_job_ids.begin(), cell.eval_job_ids.end(),
                  eval_id) == cell.eval_job_ids.end()) {
      cell.eval_job_ids.push_back(eval_id);
      ExpandedJob ev;
      ev.id = eval_id;
      ev.kind = JobKind::kEval;
      ev.queue = eval_queue;
      ev.depends_on = {cell.train_job_id};
      ev.cell_id = cell_id;
      ev.axes = cell_axes;
      for (auto it = eval_axes.begin(); it != eval_axes.end(); ++it)
        ev.axes[it.key()] = it.value();
      ev.payload = std::move(eval_payload);  // not used below
      ev.payload["job_id"] = eval_id;
      ev.priority = parsed.priority;
      ev.max_error_retries = max_errors;
      ev.max_lost_retries = max_lost;
      evals.push_back(std::move(ev));
    }
  }
  for (const DatasetImport& imp : parsed.imports) {
    if (!imp.task.empty() && !cell_train_tasks.count(imp.task)) {
      std::vector<std::string> tasks(cell_train_tasks.begin(),
                                     cell_train_tasks.end());
      problems->Error(imp.key_loc,
                      "dataset.import: '" + imp.task +
                          "' is not a train task of any cell (they train "
                          "on: " +
                          absl::StrJoin(tasks, ", ") + ")");
    }
  }
  for (size_t e = 0; e < parsed.excludes.size(); ++e) {
    if (exclude_hits[e] == 0) {
      problems->Error(parsed.excludes[e].first,
                      "exclude: this rule matches no cell (check the values)");
    }
  }
  if (!problems->empty()) return absl::InvalidArgumentError("problems");
  if (out.cells.empty()) {
    problems->Error(Loc{1, 1},
                    "the sweep expands to no cells (every cell was excluded)");
    return absl::InvalidArgumentError("problems");
  }
  out.num_import = static_cast<int>(imports.size());
  out.num_collect = static_cast<int>(collects.size());
  out.num_train = static_cast<int>(trains.size());
  out.num_eval = static_cast<int>(evals.size());
  out.jobs.reserve(imports.size() + collects.size() + trains.size() +
                   evals.size());
  for (auto* v : {&imports, &collects, &trains, &evals}) {
    for (auto& j : *v) out.jobs.push_back(std::move(j));
  }
  std::vector<std::string> ids;
  ids.reserve(out.jobs.size());
  for (const auto& j : out.jobs) ids.push_back(j.id);
  std::sort(ids.begin(), ids.end());
  out.spec_hash = Sha256Hex(parsed.name + "\n" + absl::StrJoin(ids, "\n"));
  return out;
}

}  // namespace mtmarl::sweep::internal
