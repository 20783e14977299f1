// mtctl submit and status, and the progress they draw (commands.h).
#include <chrono>
#include <map>
#include <ostream>
#include <thread>

#include "absl/strings/ascii.h"
#include "absl/strings/str_join.h"
#include "client/ctl/commands/commands.h"
#include "common/file_util.h"
#include "common/status_macros.h"
#include "fmt/format.h"
#include "nlohmann/json.hpp"
#include "rpc/retry.h"
#include "server/sweep/sweep.h"

namespace mtmarl::ctl {
namespace {

using json = nlohmann::json;

// Waits for every job of `sweep` to end, drawing progress on err. Returns
// the final jobs.
absl::StatusOr<std::vector<v1::Job>> WaitForSweep(Session& session,
                                                  const std::string& sweep,
                                                  bool draw) {
  const bool tty = session.err_is_tty();
  std::ostream& err = session.err();
  const auto start = std::chrono::steady_clock::now();
  int drawn = 0;
  std::string last_plain;
  auto last_plain_time = start - std::chrono::hours(1);
  int unreachable = 0;
  while (true) {
    auto jobs = AllJobs(session, sweep);
    if (!jobs.ok()) {
      // A coordinator restart should not end the wait: retry for a while.
      if (rpc::IsConnectionError(jobs.status()) &&
          ++unreachable < rpc::kFollowRetries) {
        std::this_thread::sleep_for(
            std::chrono::duration<double>(rpc::kFollow.Delay(unreachable)));
        continue;
      }
      return jobs.status();
    }
    unreachable = 0;
    const auto p = ProgressByKind(*jobs);
    double total = 0, units = 0;
    bool all_done = !jobs->empty();
    for (const auto& j : *jobs) all_done = all_done && IsTerminal(j.state());
    for (const auto& [k, kp] : p) {
      total += kp.total;
      units += kp.units;
    }
    const double elapsed =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start)
            .count();
    const double frac = total > 0 ? units / total : 0;
    const double eta =
        frac > 0.02 && elapsed > 5 ? elapsed * (1 - frac) / frac : -1;
    if (draw) {
      auto lines = ProgressLines(p, all_done ? -1 : eta);
      lines.insert(lines.begin(),
                   fmt::format("sweep {}  {:.0f}%  elapsed {}", sweep,
                               100 * frac, FormatDuration(elapsed)));
      if (tty) {
        std::string out;
        for (int i = 0; i < drawn; ++i) out += "\x1b[1A\x1b[2K";
        for (const auto& l : lines) out += l + "\n";
        err << out << std::flush;
        drawn = static_cast<int>(lines.size());
      } else {
        // Plain logs: a block when the counts change, at most every 15 s.
        std::string key;
        for (const auto& [k, kp] : p) {
          key += fmt::format("{}:{}/{}/{}/{} ", k, kp.done, kp.running,
                             kp.failed, kp.total);
        }
        const auto now = std::chrono::steady_clock::now();
        if ((key != last_plain &&
             now - last_plain_time > std::chrono::seconds(15)) ||
            all_done) {
          for (const auto& l : lines) err << l << "\n";
          err << std::flush;
          last_plain = key;
          last_plain_time = now;
        }
      }
    }
    if (all_done) return jobs;
    std::this_thread::sleep_for(std::chrono::milliseconds(tty ? 1000 : 2000));
  }
}

// The dry run's dataset table: per collect job, the episodes and transitions
// the datasets will hold (expanded here from the same text the coordinator
// validated; the coordinator does not return payloads).
void PrintDatasetPlan(Session& session, const std::string& text,
                      const std::string& file) {
  auto catalog = sweep::RegistryTaskCatalog();
  if (!catalog.ok()) return;
  auto expanded = sweep::ParseAndExpandSweep(text, file, **catalog);
  if (!expanded.ok()) return;
  const std::vector<sweep::DatasetPlan> plans =
      sweep::PlanDatasets(*expanded, **catalog);
  if (plans.empty()) return;  // every dataset is imported
  Table t;
  t.columns = {"dataset",       "rollouts", "episodes/rollout",
               "steps/rollout", "episodes", "transitions (est.)"};
  for (const sweep::DatasetPlan& d : plans) {
    t.AddRow({d.task, d.rollouts, d.episodes_per_rollout,
              d.steps_per_rollout > 0 ? json(d.steps_per_rollout) : json("-"),
              d.episodes > 0 ? json(d.episodes)
                             : json(">= " + std::to_string(d.min_episodes)),
              (d.transitions_upper_bound ? "<= " : ">= ") +
                  std::to_string(d.transitions)});
  }
  session.out() << "\n";
  session.Print(t);
  session.err() << "transitions: '<=' = episodes x the task's time limit (an "
                   "upper bound); '>=' = rollouts x the step budget\n";
}

}  // namespace

std::map<std::string, KindProgress> ProgressByKind(
    const std::vector<v1::Job>& jobs) {
  std::map<std::string, KindProgress> out;
  for (const auto& j : jobs) {
    KindProgress& k = out[KindName(j.kind())];
    ++k.total;
    if (j.state() == v1::SUCCEEDED) {
      ++k.done;
      k.units += 1;
    } else if (IsTerminal(j.state())) {
      ++k.failed;
      k.units += 1;
    } else if (j.state() == v1::RUNNING || j.state() == v1::LEASED ||
               j.state() == v1::CANCELLING) {
      ++k.running;
      if (j.progress().total_steps() > 0) {
        k.units += std::min(1.0, static_cast<double>(j.progress().step()) /
                                     j.progress().total_steps());
      }
    } else {
      ++k.queued;
    }
  }
  return out;
}

std::vector<std::string> ProgressLines(
    const std::map<std::string, KindProgress>& p, double eta_s) {
  std::vector<std::string> lines;
  for (const char* kind : {"import", "collect", "train", "eval"}) {
    auto it = p.find(kind);
    if (it == p.end()) continue;
    const KindProgress& k = it->second;
    lines.push_back(fmt::format(
        "  {:<8} {} {:3d}/{:<3d} done  {} running  {} waiting{}", kind,
        Bar(k.total ? k.units / k.total : 0, 30), k.done, k.total, k.running,
        k.queued, k.failed ? fmt::format("  {} FAILED", k.failed) : ""));
  }
  if (eta_s >= 0) lines.push_back("  eta " + FormatDuration(eta_s));
  return lines;
}

void PrintSubmitResponse(Session& session, const v1::SubmitResponse& resp,
                         bool dry_run) {
  session.err() << fmt::format(
      "{} {} ({}): {} cells; jobs: {}{} collect, {} train, {} eval{}\n",
      dry_run ? "dry run of sweep" : "sweep", resp.sweep_id(), resp.name(),
      resp.num_cells(),
      resp.num_import_jobs() > 0
          ? fmt::format("{} import, ", resp.num_import_jobs())
          : "",
      resp.num_collect_jobs(), resp.num_train_jobs(), resp.num_eval_jobs(),
      dry_run
          ? " (nothing created)"
          : fmt::format("; new: {} cells, {} jobs{}", resp.new_cells(),
                        resp.new_jobs(),
                        resp.new_jobs() == 0 ? " (already submitted)" : ""));
  // The expansion: one row per cell with its axes, then jobs by kind and
  // queue.
  std::vector<std::string> axes(resp.axes().begin(), resp.axes().end());
  Table cells;
  cells.columns = {"cell"};
  for (const auto& a : axes) cells.columns.push_back(a);
  // A dry run does not look at the index, so it cannot say what is new.
  if (!dry_run) cells.columns.push_back("new");
  for (const auto& c : resp.cells()) {
    std::vector<json> row = {c.id()};
    json ax = json::object();
    try {
      ax = json::parse(c.axes_json().empty() ? "{}" : c.axes_json());
    } catch (const std::exception&) {
    }
    for (const auto& a : axes) {
      json v = ax.contains(a) ? ax[a] : json();
      if (v.is_array() || v.is_object()) v = v.dump();
      row.push_back(v);
    }
    if (!dry_run) row.push_back(!c.existed());
    cells.AddRow(std::move(row));
  }
  session.Print(cells);
  std::map<std::pair<std::string, std::string>, int> by_kind;
  for (const auto& j : resp.jobs()) ++by_kind[{KindName(j.kind()), j.queue()}];
  Table kinds;
  kinds.columns = {"kind", "queue", "jobs"};
  for (const auto& [k, n] : by_kind) kinds.AddRow({k.first, k.second, n});
  session.out() << "\n";
  session.Print(kinds);
  if (resp.cells_size() < resp.num_cells()) {
    session.err() << fmt::format("({} of {} cells listed)\n", resp.cells_size(),
                                 resp.num_cells());
  }
}

absl::Status CmdSubmit(Session& session, const SubmitOptions& o) {
  auto text = ReadFile(o.file);
  if (!text.ok())
    return absl::NotFoundError("cannot read the sweep file " + o.file);
  // The coordinator applies the same limits; checking here says why at once
  // (a UTF-16 file would otherwise fail inside protobuf with no reason).
  RETURN_IF_ERROR(sweep::CheckYamlLimits(*text, o.file));
  if (!o.scale.empty()) {
    // --scale NAME: the file's `scales: {NAME: {...}}` override set.
    auto scaled = sweep::ApplySweepScale(*text, o.scale, o.file);
    if (!scaled.ok()) return scaled.status();
    *text = *std::move(scaled);
  }
  // dataset.import: directories are checked, packed and (unless a dry run)
  // uploaded; the text sent names their digests.
  ASSIGN_OR_RETURN(std::vector<ImportedDataset> imports,
                   PrepareImports(session, o.file, o.dry_run, &*text));
  if (!imports.empty()) {
    RETURN_IF_ERROR(MatchImportsToCells(*text, o.file, &imports));
  }
  for (const ImportedDataset& d : imports) {
    if (!d.uploaded) continue;
    session.err() << fmt::format("dataset.import: {} from {}: {} ({} bytes)\n",
                                 d.task, d.source, d.digest, d.size_bytes);
  }
  v1::SubmitRequest req;
  req.set_spec_yaml(*text);
  req.set_file_name(o.file);
  req.set_dry_run(o.dry_run);
  req.set_request_id(o.request_id);
  req.set_extend(o.extend);
  v1::SubmitResponse resp;
  RETURN_IF_ERROR(session.Call(&v1::Coordinator::Stub::Submit, req, &resp,
                               "submit", rpc::kSubmitDeadlineS));
  if (session.Json()) {
    if (imports.empty()) {
      session.out() << ProtoJson(resp) << "\n";
    } else {
      json j = json::parse(ProtoJson(resp));
      for (const ImportedDataset& d : imports) {
        j["imported_datasets"].push_back({{"task", d.task},
                                          {"digest", d.digest},
                                          {"size_bytes", d.size_bytes},
                                          {"source", d.source},
                                          {"uploaded", d.uploaded}});
      }
      session.out() << j.dump(2) << "\n";
    }
  } else {
    PrintSubmitResponse(session, resp, o.dry_run);
    if (o.dry_run) PrintDatasetPlan(session, *text, o.file);
    if (o.dry_run && !imports.empty()) {
      session.out() << "\n";
      session.Print(ImportsTable(imports));
      session.err() << "imported datasets: digests computed here; nothing "
                       "was uploaded\n";
    }
  }
  if (!o.wait || o.dry_run) return absl::OkStatus();
  auto jobs = WaitForSweep(session, resp.sweep_id(), true);
  if (!jobs.ok()) return jobs.status();
  std::vector<std::string> bad;
  for (const auto& j : *jobs) {
    if (j.state() != v1::SUCCEEDED) {
      bad.push_back(fmt::format("  {} {} {}: {}", KindName(j.kind()), j.id(),
                                StateName(j.state()), j.message()));
    }
  }
  if (!bad.empty()) {
    session.err() << bad.size() << " job(s) did not succeed:\n"
                  << absl::StrJoin(bad, "\n") << "\n";
    return absl::AbortedError(
        fmt::format("sweep {} finished with {} unsuccessful job(s); see "
                    "`mtctl jobs --sweep {} --state "
                    "failed,upstream_failed` and `mtctl logs JOB`",
                    resp.sweep_id(), bad.size(), resp.sweep_id()));
  }
  session.err() << "sweep " << resp.sweep_id() << ": all " << jobs->size()
                << " jobs succeeded\n";
  return absl::OkStatus();
}

Table SweepsTable(const v1::ListSweepsResponse& resp) {
  Table t;
  t.columns = {"sweep", "name", "env",     "status", "progress",
               "cells", "jobs", "running", "failed"};
  for (const auto& s : resp.sweeps()) {
    int jobs = 0;
    for (const auto& [k, n] : s.jobs_by_kind()) jobs += n;
    auto count = [&](const char* st) {
      auto it = s.jobs_by_state().find(st);
      return it == s.jobs_by_state().end() ? 0 : it->second;
    };
    t.AddRow({s.id(), s.name(), s.env(), s.status(),
              fmt::format("{:.0f}%", 100 * s.progress()), s.num_cells(), jobs,
              count("RUNNING") + count("LEASED"),
              count("FAILED") + count("UPSTREAM_FAILED")});
  }
  return t;
}

absl::Status CmdStatus(Session& session, const StatusOptions& o) {
  std::ostream& out = session.out();
  if (o.sweep.empty()) {
    v1::ListSweepsRequest req;
    v1::ListSweepsResponse resp;
    RETURN_IF_ERROR(session.Call(&v1::Coordinator::Stub::ListSweeps, req, &resp,
                                 "listing sweeps"));
    if (session.Json()) {
      out << ProtoJson(resp) << "\n";
    } else {
      session.Print(SweepsTable(resp));
    }
    return absl::OkStatus();
  }
  do {
    v1::GetSweepRequest req;
    req.set_sweep(o.sweep);
    v1::Sweep s;
    RETURN_IF_ERROR(session.Call(&v1::Coordinator::Stub::GetSweep, req, &s,
                                 "sweep " + o.sweep));
    auto jobs = AllJobs(session, s.id());
    if (!jobs.ok()) return jobs.status();
    if (session.Json()) {
      json j = json::parse(ProtoJson(s));
      j.erase("spec_yaml");
      for (const auto& [k, kp] : ProgressByKind(*jobs)) {
        j["progress_by_kind"][k] = {{"total", kp.total},
                                    {"succeeded", kp.done},
                                    {"running", kp.running},
                                    {"waiting", kp.queued},
                                    {"failed", kp.failed}};
      }
      out << j.dump(2) << "\n";
      return absl::OkStatus();
    }
    if (o.watch && session.out_is_tty()) out << "\x1b[2J\x1b[H";
    out << fmt::format("sweep {} ({})  env {}  {}{}  {:.0f}% done  {} cells\n",
                       s.id(), s.name(), s.env(), s.status(),
                       s.paused() ? " (paused)" : "", 100 * s.progress(),
                       s.num_cells());
    // Elapsed since creation gives a crude ETA.
    const double elapsed = (NowMs() - s.created_at_ms()) / 1000.0;
    const double eta = s.progress() > 0.02 && s.progress() < 1
                           ? elapsed * (1 - s.progress()) / s.progress()
                           : -1;
    for (const auto& l : ProgressLines(ProgressByKind(*jobs), eta))
      out << l << "\n";
    Table t;
    t.columns = {"kind"};
    std::vector<v1::JobState> states = {
        v1::BLOCKED, v1::QUEUED,     v1::LEASED,
        v1::RUNNING, v1::CANCELLING, v1::SUCCEEDED,
        v1::FAILED,  v1::CANCELLED,  v1::UPSTREAM_FAILED};
    for (auto st : states)
      t.columns.push_back(absl::AsciiStrToLower(StateName(st)));
    std::map<std::string, std::map<v1::JobState, int>> counts;
    for (const auto& j : *jobs) ++counts[KindName(j.kind())][j.state()];
    for (const char* kind : {"import", "collect", "train", "eval"}) {
      if (!counts.count(kind)) continue;
      std::vector<json> row = {kind};
      for (auto st : states) row.push_back(counts[kind][st]);
      t.AddRow(std::move(row));
    }
    out << "\n";
    session.Print(t);
    std::vector<std::string> failures;
    for (const auto& j : *jobs) {
      if (j.state() == v1::FAILED || j.state() == v1::UPSTREAM_FAILED) {
        failures.push_back(fmt::format("  {} {} (attempt {}): {}",
                                       StateName(j.state()), j.id(),
                                       j.attempt(), j.message()));
      }
    }
    if (!failures.empty()) {
      out << "\nfailures:\n"
          << absl::StrJoin(
                 failures.begin(),
                 failures.begin() + std::min<size_t>(failures.size(), 20), "\n")
          << "\n";
    }
    if (!o.watch) break;
    bool all_done = !jobs->empty();
    for (const auto& j : *jobs) all_done = all_done && IsTerminal(j.state());
    if (all_done) break;
    std::this_thread::sleep_for(std::chrono::seconds(2));
  } while (true);
  return absl::OkStatus();
}

}  // namespace mtmarl::ctl
