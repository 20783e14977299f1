// File: server/store/store_results.cc
//
// Store::QueryResults: eval results per run, filtered by sweep, metric,
// split, env and axis values, then either raw rows (with where each comes
// from) or aggregated over runs (mean, std, stderr, min, max) by the grouping
// axes.

#include <algorithm>
#include <cmath>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"
#include "nlohmann/json.hpp"
#include "server/store/store.h"
#include "server/store/store_internal.h"

namespace mtmarl::store {

using json = nlohmann::json;

absl::StatusOr<v1::QueryResultsResponse> Store::QueryResults(
    const v1::QueryResultsRequest& request) {
  ReadConn db = Reader();
  std::string sweep_id;
  std::vector<std::string> group_by(request.group_by().begin(),
                                    request.group_by().end());
  if (!request.sweep().empty()) {
    ASSIGN_OR_RETURN(sweep_id, ResolveSweepId(db.get(), request.sweep()));
    if (group_by.empty() && !request.raw()) {
      ASSIGN_OR_RETURN(Stmt s,
                       db->Prepare("SELECT axes FROM sweeps WHERE id=?1"));
      s.Bind(1, sweep_id);
      ASSIGN_OR_RETURN(bool r, s.Step());
      json axes = r ? json::parse(s.Text(0), nullptr, false) : json();
      if (axes.is_array()) {
        for (const auto& a : axes) {
          if (a != "seed") group_by.push_back(a.get<std::string>());
        }
      }
    }
  }
  // Axis filters, parsed once.
  std::vector<std::pair<std::string, json>> wheres;
  for (const auto& w : request.where()) {
    json v = json::parse(w.second, nullptr, false);
    if (v.is_discarded()) {
      return absl::InvalidArgumentError(
          absl::StrCat("where['", w.first, "'] = '", w.second,
                       "' is not a JSON value (quote strings)"));
    }
    wheres.emplace_back(w.first, v);
  }
  // Per-run values: one row per (eval job, metric[, task]), averaged over
  // tasks unless by_task. Aggregation over runs happens below, parsing each
  // job's axes once.
  const bool by_task = request.by_task() || request.raw();
  std::string where = " WHERE 1=1";
  if (!sweep_id.empty()) {
    where +=
        " AND r.job_id IN (SELECT job_id FROM sweep_jobs WHERE sweep_id=?1)";
  }
  if (!request.metric().empty()) where += " AND r.metric = ?2";
  if (!request.split().empty()) where += " AND r.split = ?3";
  // The env filter needs the payload; skip parsing it otherwise.
  const char* env_col =
      request.env().empty() ? "''" : "json_extract(j.payload, '$.env')";
  // Averaged over tasks: from the per-run summary (run_values: sum and count
  // per job, metric and split), a few rows per run instead of one per task.
  std::string sql =
      by_task
          ? absl::StrCat(
                "SELECT a.job_id, a.metric, a.task, a.split, a.v, j.axes, ",
                env_col,
                " FROM (SELECT r.job_id AS job_id, r.metric AS metric, r.task "
                "AS task, r.split AS split, AVG(r.value) AS v FROM results r",
                where,
                " GROUP BY r.job_id, r.metric, r.task) a JOIN jobs j ON j.id "
                "= a.job_id ORDER BY a.job_id")
          : absl::StrCat(
                "SELECT a.job_id, a.metric, '', '', a.v, j.axes, ", env_col,
                " FROM (SELECT r.job_id AS job_id, r.metric AS metric, "
                "SUM(r.total) / SUM(r.n) AS v FROM run_values r",
                where,
                " GROUP BY r.job_id, r.metric) a JOIN jobs j ON j.id = "
                "a.job_id ORDER BY a.job_id");
  ASSIGN_OR_RETURN(Stmt s, db->Prepare(sql));
  if (!sweep_id.empty()) s.Bind(1, sweep_id);
  if (!request.metric().empty()) s.Bind(2, request.metric());
  if (!request.split().empty()) s.Bind(3, request.split());

  struct Acc {
    std::vector<std::string> keys;
    std::string metric, task, split;
    int64_t n = 0;
    double mean = 0, m2 = 0, min = 0, max = 0;
  };
  std::map<std::string, Acc> groups;
  v1::QueryResultsResponse out;
  for (const auto& g : group_by) out.add_group_by(g);
  const int limit = request.limit() <= 0 ? 10000 : request.limit();
  std::string last_job;
  bool job_ok = false;
  json axes;
  std::vector<std::string> key_values;
  // Raw rows: the job's axes as (name, JSON text), dumped once per job.
  std::vector<std::pair<std::string, std::string>> axes_text;
  // Raw rows also say where they come from: the sweep (the requested one,
  // else the first by name that holds the job), the train job and the
  // checkpoint the eval's successful attempt read.
  static constexpr const char* kContextSql =
      "SELECT COALESCE((SELECT name FROM sweeps WHERE id=?2), (SELECT "
      "MIN(s.name) FROM sweep_jobs sj JOIN sweeps s ON s.id = sj.sweep_id "
      "WHERE sj.job_id=?1), ''), "
      "COALESCE(json_extract(j.payload, '$.train_job'), ''), "
      "COALESCE((SELECT c.id FROM attempts a, json_each(a.inputs) d "
      "JOIN checkpoints c ON c.digest = d.value AND c.job_id = "
      "json_extract(j.payload, '$.train_job') WHERE a.job_id = j.id AND "
      "a.outcome = 'EXITED_OK' ORDER BY a.attempt DESC LIMIT 1), ''), "
      "COALESCE((SELECT a.provenance FROM attempts a WHERE a.job_id = j.id "
      "AND a.outcome = 'EXITED_OK' ORDER BY a.attempt DESC LIMIT 1), '{}') "
      "FROM jobs j WHERE j.id=?1";
  int64_t scanned = 0;
  while (true) {
    ASSIGN_OR_RETURN(bool r, s.Step());
    if (!r) break;
    const std::string job = s.Text(0);
    if (job != last_job) {
      last_job = job;
      axes = json::parse(s.Text(5), nullptr, false);
      if (!axes.is_object()) axes = json::object();
      job_ok = request.env().empty() || s.Text(6) == request.env();
      for (const auto& w : wheres) {
        auto it = axes.find(w.first);
        if (it == axes.end() || !(*it == w.second)) {
          job_ok = false;
          break;
        }
      }
      axes_text.clear();
      if (request.raw()) {
        for (auto it = axes.begin(); it != axes.end(); ++it)
          axes_text.emplace_back(it.key(), it.value().dump());
        ASSIGN_OR_RETURN(Stmt context, db->Prepare(kContextSql));
        context.Bind(1, job).Bind(2, sweep_id);
        ASSIGN_OR_RETURN(bool found, context.Step());
        for (int i = 0; found && i < 3; ++i) {
          static const char* const kNames[] = {"sweep", "train_job",
                                               "checkpoint"};
          axes_text.emplace_back(kNames[i], json(context.Text(i)).dump());
        }
        // Already JSON (an object): the eval attempt's provenance.
        if (found) axes_text.emplace_back("provenance", context.Text(3));
      }
      key_values.clear();
      for (const auto& g : group_by) {
        auto it = axes.find(g);
        key_values.push_back(it == axes.end() ? "null" : it->dump());
      }
    }
    if (!job_ok) continue;
    const double v = s.Double(4);
    ++scanned;
    if (request.raw()) {
      if (out.rows_size() >= limit) continue;
      auto* row = out.add_rows();
      row->set_job_id(job);
      row->set_metric(s.Text(1));
      auto& key = *row->mutable_key();
      key["task"] = json(s.Text(2)).dump();
      key["split"] = json(s.Text(3)).dump();
      for (const auto& [name, text] : axes_text) key[name] = text;
      row->set_n(1);
      row->set_mean(v);
      row->set_min(v);
      row->set_max(v);
      continue;
    }
    std::string gk;
    for (const auto& k : key_values) absl::StrAppend(&gk, k, "\x1f");
    absl::StrAppend(&gk, s.Text(1), "\x1f", s.Text(2), "\x1f", s.Text(3));
    Acc& acc = groups[gk];
    if (acc.n == 0) {
      acc.keys = key_values;
      acc.metric = s.Text(1);
      acc.task = s.Text(2);
      acc.split = s.Text(3);
      acc.min = acc.max = v;
    }
    // Welford.
    ++acc.n;
    const double delta = v - acc.mean;
    acc.mean += delta / acc.n;
    acc.m2 += delta * (v - acc.mean);
    acc.min = std::min(acc.min, v);
    acc.max = std::max(acc.max, v);
  }
  for (const auto& kv : groups) {
    if (out.rows_size() >= limit) break;
    const Acc& acc = kv.second;
    auto* row = out.add_rows();
    for (size_t i = 0; i < group_by.size(); ++i)
      (*row->mutable_key())[group_by[i]] = acc.keys[i];
    if (by_task) {
      (*row->mutable_key())["task"] = json(acc.task).dump();
      (*row->mutable_key())["split"] = json(acc.split).dump();
    }
    row->set_metric(acc.metric);
    row->set_n(static_cast<int32_t>(acc.n));
    row->set_mean(acc.mean);
    const double sd =
        acc.n > 1 ? std::sqrt(std::max(0.0, acc.m2 / (acc.n - 1))) : 0.0;
    row->set_std(sd);
    row->set_stderr(acc.n > 0 ? sd / std::sqrt(static_cast<double>(acc.n)) : 0);
    row->set_min(acc.min);
    row->set_max(acc.max);
  }
  out.set_values_scanned(scanned);
  return out;
}

}  // namespace mtmarl::store
