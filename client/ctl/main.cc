// mtctl: the researcher's command line for mtmarl (docs/cli.md).
//
// Exit codes: 0 success; 1 an error (bad input, unknown id, failed jobs with
// --wait, no results); 2 the coordinator is unreachable or rejected the
// credentials (one readable line, never gRPC internals).
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <map>
#include <set>
#include <thread>

#include "CLI/CLI.hpp"
#include "absl/strings/match.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_replace.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"
#include "client/ctl/local_cluster.h"
#include "client/ctl/output.h"
#include "client/ctl/results.h"
#include "client/report/report.h"
#include "common/file_util.h"
#include "common/provenance.h"
#include "common/status_macros.h"
#include "envs/coverage/coverage.h"
#include "envs/registry/registry.h"
#include "fmt/format.h"
#include "google/protobuf/stubs/common.h"
#include "google/protobuf/util/json_util.h"
#include "grpcpp/grpcpp.h"
#include "mtmarl/v1/coordinator.grpc.pb.h"
#include "nlohmann/json.hpp"
#include "rpc/artifacts.h"
#include "rpc/client.h"
#include "rpc/resolve.h"
#include "rpc/retry.h"
#include "server/sweep/sweep.h"

namespace mtmarl::ctl {
namespace {

namespace v1 = ::mtmarl::v1;
using json = nlohmann::json;

struct Globals {
  std::string coordinator;
  std::string data_dir;
  std::string token_file;
  std::string tls_ca;
  std::string format = "table";
  double timeout_s = rpc::kDefaultDeadlineS;
  int precision = 3;
};

int ExitCodeFor(const absl::Status& s) {
  if (s.ok()) return 0;
  return rpc::IsConnectionError(s) ? 2 : 1;
}

class Cli {
 public:
  explicit Cli(Globals* g) : g_(g) {}

  absl::Status Connect() {
    if (client_) return absl::OkStatus();
    auto address =
        rpc::ResolveCoordinatorAddress(g_->coordinator, g_->data_dir);
    if (!address.ok()) {
      return rpc::MakeConnectionError(
          absl::UnavailableError(address.status().message()));
    }
    auto token = rpc::ResolveToken(g_->token_file);
    if (!token.ok()) return token.status();
    rpc::Config o;
    o.address = *address;
    o.token = *token;
    o.tls_ca_file = g_->tls_ca;
    o.deadline_s = g_->timeout_s;
    auto client = rpc::Client::Create(o);
    if (!client.ok()) return client.status();
    client_ = *client;
    return absl::OkStatus();
  }

  absl::StatusOr<Format> OutFormat() const { return ParseFormat(g_->format); }

  void Print(const Table& t) const {
    RenderOptions ro;
    ro.precision = g_->precision;
    std::cout << Render(t, *ParseFormat(g_->format), ro) << std::flush;
  }

  bool Json() const { return absl::AsciiStrToLower(g_->format) == "json"; }

  template <typename Req, typename Resp>
  absl::Status Call(grpc::Status (v1::Coordinator::Stub::*method)(
                        grpc::ClientContext*, const Req&, Resp*),
                    const Req& req, Resp* resp, const std::string& what,
                    double timeout = 0) {
    absl::Status connected = Connect();
    if (!connected.ok()) return connected;
    return client_->Call(method, req, resp, what, timeout);
  }

  rpc::Client& client() { return *client_; }
  Globals& g() { return *g_; }

 private:
  Globals* g_;
  std::shared_ptr<rpc::Client> client_;
};

std::string StateName(v1::JobState s) { return v1::JobState_Name(s); }
std::string KindName(v1::JobKind k) {
  return absl::AsciiStrToLower(v1::JobKind_Name(k));
}

bool IsTerminal(v1::JobState s) {
  return s == v1::SUCCEEDED || s == v1::FAILED || s == v1::CANCELLED ||
         s == v1::UPSTREAM_FAILED;
}

std::string ProtoJson(const google::protobuf::Message& m) {
  std::string out;
  google::protobuf::util::JsonPrintOptions o;
  o.add_whitespace = true;
  o.preserve_proto_field_names = true;
  o.always_print_primitive_fields = true;
  (void)google::protobuf::util::MessageToJsonString(m, &out, o);
  return out;
}

std::string AxesText(const std::string& axes_json) {
  if (axes_json.empty()) return "";
  try {
    const json j = json::parse(axes_json);
    std::vector<std::string> parts;
    for (auto it = j.begin(); it != j.end(); ++it) {
      parts.push_back(it.key() + "=" +
                      (it.value().is_string() ? it.value().get<std::string>()
                                              : it.value().dump()));
    }
    return absl::StrJoin(parts, " ");
  } catch (const std::exception&) {
    return axes_json;
  }
}

std::string FormatDuration(double s) {
  if (!std::isfinite(s) || s < 0) return "?";
  const int64_t t = static_cast<int64_t>(s + 0.5);
  if (t >= 3600) return fmt::format("{}h{:02d}m", t / 3600, (t % 3600) / 60);
  if (t >= 60) return fmt::format("{}m{:02d}s", t / 60, t % 60);
  return fmt::format("{}s", t);
}

std::string Bar(double fraction, int width) {
  fraction = std::max(0.0, std::min(1.0, fraction));
  const int full = static_cast<int>(fraction * width + 0.5);
  return "[" + std::string(full, '#') + std::string(width - full, '.') + "]";
}

bool LooksLikeJobId(const std::string& id) {
  return id.size() > 2 && (id[0] == 'c' || id[0] == 't' || id[0] == 'e') &&
         id[1] == '-';
}

absl::StatusOr<std::vector<v1::Job>> AllJobs(
    Cli& cli, const std::string& sweep,
    const std::vector<v1::JobState>& states = {},
    const std::vector<v1::JobKind>& kinds = {}) {
  std::vector<v1::Job> out;
  v1::ListJobsRequest req;
  req.set_sweep(sweep);
  for (auto s : states) req.add_states(s);
  for (auto k : kinds) req.add_kinds(k);
  req.set_page_size(1000);
  while (true) {
    v1::ListJobsResponse resp;
    RETURN_IF_ERROR(
        cli.Call(&v1::Coordinator::Stub::ListJobs, req, &resp, "listing jobs"));
    for (const auto& j : resp.jobs()) out.push_back(j);
    if (resp.next_page_token().empty()) break;
    req.set_page_token(resp.next_page_token());
  }
  return out;
}

// ------------------------------------------------------------------ progress

struct KindProgress {
  int total = 0, done = 0, failed = 0, running = 0, queued = 0;
  double units = 0;  // sum of per-job fractions
};

std::map<std::string, KindProgress> Progress(const std::vector<v1::Job>& jobs) {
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
  for (const char* kind : {"collect", "train", "eval"}) {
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

// Waits for every job of `sweep` to end, drawing progress. Returns the final
// jobs.
absl::StatusOr<std::vector<v1::Job>> WaitForSweep(Cli& cli,
                                                  const std::string& sweep,
                                                  bool draw) {
  const bool tty = ::isatty(2);
  const auto start = std::chrono::steady_clock::now();
  int drawn = 0;
  std::string last_plain;
  auto last_plain_time = start - std::chrono::hours(1);
  int unreachable = 0;
  while (true) {
    auto jobs = AllJobs(cli, sweep);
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
    const auto p = Progress(*jobs);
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
        std::cerr << out << std::flush;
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
          for (const auto& l : lines) std::cerr << l << "\n";
          std::cerr << std::flush;
          last_plain = key;
          last_plain_time = now;
        }
      }
    }
    if (all_done) return jobs;
    std::this_thread::sleep_for(std::chrono::milliseconds(tty ? 1000 : 2000));
  }
}

// ------------------------------------------------------------------ commands

// The dry run's dataset table: per collect job, the episodes and transitions
// the datasets will hold (expanded here from the same text the coordinator
// validated; the coordinator does not return payloads).
void PrintDatasetPlan(Cli& cli, const std::string& text,
                      const std::string& file) {
  auto catalog = sweep::RegistryTaskCatalog();
  if (!catalog.ok()) return;
  auto expanded = sweep::ParseAndExpandSweep(text, file, **catalog);
  if (!expanded.ok()) return;
  Table t;
  t.columns = {"dataset",       "rollouts", "episodes/rollout",
               "steps/rollout", "episodes", "transitions (est.)"};
  for (const sweep::DatasetPlan& d :
       sweep::PlanDatasets(*expanded, **catalog)) {
    t.AddRow({d.task, d.rollouts, d.episodes_per_rollout,
              d.steps_per_rollout > 0 ? json(d.steps_per_rollout) : json("-"),
              d.episodes > 0 ? json(d.episodes)
                             : json(">= " + std::to_string(d.min_episodes)),
              (d.transitions_upper_bound ? "<= " : ">= ") +
                  std::to_string(d.transitions)});
  }
  std::cout << "\n";
  cli.Print(t);
  std::cerr << "transitions: '<=' = episodes x the task's time limit (an "
               "upper bound); '>=' = rollouts x the step budget\n";
}

absl::Status CmdSubmit(Cli& cli, const std::string& file, bool dry_run,
                       bool wait, const std::string& request_id, bool extend,
                       const std::string& scale) {
  auto text = ReadFile(file);
  if (!text.ok())
    return absl::NotFoundError("cannot read the sweep file " + file);
  // The coordinator applies the same limits; checking here says why at once
  // (a UTF-16 file would otherwise fail inside protobuf with no reason).
  RETURN_IF_ERROR(sweep::CheckYamlLimits(*text, file));
  if (!scale.empty()) {
    // --scale NAME: the file's `scales: {NAME: {...}}` override set.
    auto scaled = sweep::ApplySweepScale(*text, scale, file);
    if (!scaled.ok()) return scaled.status();
    *text = *std::move(scaled);
  }
  v1::SubmitRequest req;
  req.set_spec_yaml(*text);
  req.set_file_name(file);
  req.set_dry_run(dry_run);
  req.set_request_id(request_id);
  req.set_extend(extend);
  v1::SubmitResponse resp;
  RETURN_IF_ERROR(cli.Call(&v1::Coordinator::Stub::Submit, req, &resp, "submit",
                           rpc::kSubmitDeadlineS));
  if (cli.Json()) {
    std::cout << ProtoJson(resp) << "\n";
  } else {
    std::cerr << fmt::format(
        "{} {} ({}): {} cells; jobs: {} collect, {} train, {} eval{}\n",
        dry_run ? "dry run of sweep" : "sweep", resp.sweep_id(), resp.name(),
        resp.num_cells(), resp.num_collect_jobs(), resp.num_train_jobs(),
        resp.num_eval_jobs(),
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
    cli.Print(cells);
    std::map<std::pair<std::string, std::string>, int> by_kind;
    for (const auto& j : resp.jobs())
      ++by_kind[{KindName(j.kind()), j.queue()}];
    Table kinds;
    kinds.columns = {"kind", "queue", "jobs"};
    for (const auto& [k, n] : by_kind) kinds.AddRow({k.first, k.second, n});
    std::cout << "\n";
    cli.Print(kinds);
    if (resp.cells_size() < resp.num_cells()) {
      std::cerr << fmt::format("({} of {} cells listed)\n", resp.cells_size(),
                               resp.num_cells());
    }
    if (dry_run) PrintDatasetPlan(cli, *text, file);
  }
  if (wait && !dry_run) {
    auto jobs = WaitForSweep(cli, resp.sweep_id(), true);
    if (!jobs.ok()) return jobs.status();
    std::vector<std::string> bad;
    for (const auto& j : *jobs) {
      if (j.state() != v1::SUCCEEDED) {
        bad.push_back(fmt::format("  {} {} {}: {}", KindName(j.kind()), j.id(),
                                  StateName(j.state()), j.message()));
      }
    }
    if (!bad.empty()) {
      std::cerr << bad.size() << " job(s) did not succeed:\n"
                << absl::StrJoin(bad, "\n") << "\n";
      return absl::AbortedError(
          fmt::format("sweep {} finished with {} unsuccessful job(s); see "
                      "`mtctl jobs --sweep {} --state "
                      "failed,upstream_failed` and `mtctl logs JOB`",
                      resp.sweep_id(), bad.size(), resp.sweep_id()));
    }
    std::cerr << "sweep " << resp.sweep_id() << ": all " << jobs->size()
              << " jobs succeeded\n";
  }
  return absl::OkStatus();
}

absl::Status CmdStatus(Cli& cli, const std::string& sweep, bool watch) {
  if (sweep.empty()) {
    v1::ListSweepsRequest req;
    v1::ListSweepsResponse resp;
    RETURN_IF_ERROR(cli.Call(&v1::Coordinator::Stub::ListSweeps, req, &resp,
                             "listing sweeps"));
    if (cli.Json()) {
      std::cout << ProtoJson(resp) << "\n";
      return absl::OkStatus();
    }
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
    cli.Print(t);
    return absl::OkStatus();
  }
  do {
    v1::GetSweepRequest req;
    req.set_sweep(sweep);
    v1::Sweep s;
    RETURN_IF_ERROR(
        cli.Call(&v1::Coordinator::Stub::GetSweep, req, &s, "sweep " + sweep));
    auto jobs = AllJobs(cli, s.id());
    if (!jobs.ok()) return jobs.status();
    if (cli.Json()) {
      json j = json::parse(ProtoJson(s));
      j.erase("spec_yaml");
      for (const auto& [k, kp] : Progress(*jobs)) {
        j["progress_by_kind"][k] = {{"total", kp.total},
                                    {"succeeded", kp.done},
                                    {"running", kp.running},
                                    {"waiting", kp.queued},
                                    {"failed", kp.failed}};
      }
      std::cout << j.dump(2) << "\n";
      return absl::OkStatus();
    }
    if (watch && ::isatty(1)) std::cout << "\x1b[2J\x1b[H";
    std::cout << fmt::format(
        "sweep {} ({})  env {}  {}{}  {:.0f}% done  {} cells\n", s.id(),
        s.name(), s.env(), s.status(), s.paused() ? " (paused)" : "",
        100 * s.progress(), s.num_cells());
    // Elapsed since creation gives a crude ETA.
    const double elapsed =
        (std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::system_clock::now().time_since_epoch())
             .count() -
         s.created_at_ms()) /
        1000.0;
    const double eta = s.progress() > 0.02 && s.progress() < 1
                           ? elapsed * (1 - s.progress()) / s.progress()
                           : -1;
    for (const auto& l : ProgressLines(Progress(*jobs), eta))
      std::cout << l << "\n";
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
    for (const char* kind : {"collect", "train", "eval"}) {
      if (!counts.count(kind)) continue;
      std::vector<json> row = {kind};
      for (auto st : states) row.push_back(counts[kind][st]);
      t.AddRow(std::move(row));
    }
    std::cout << "\n";
    cli.Print(t);
    std::vector<std::string> failures;
    for (const auto& j : *jobs) {
      if (j.state() == v1::FAILED || j.state() == v1::UPSTREAM_FAILED) {
        failures.push_back(fmt::format("  {} {} (attempt {}): {}",
                                       StateName(j.state()), j.id(),
                                       j.attempt(), j.message()));
      }
    }
    if (!failures.empty()) {
      std::cout << "\nfailures:\n"
                << absl::StrJoin(
                       failures.begin(),
                       failures.begin() + std::min<size_t>(failures.size(), 20),
                       "\n")
                << "\n";
    }
    if (!watch) break;
    bool all_done = !jobs->empty();
    for (const auto& j : *jobs) all_done = all_done && IsTerminal(j.state());
    if (all_done) break;
    std::this_thread::sleep_for(std::chrono::seconds(2));
  } while (true);
  return absl::OkStatus();
}

absl::StatusOr<std::vector<v1::JobState>> ParseStates(const std::string& list) {
  std::vector<v1::JobState> out;
  for (absl::string_view part : absl::StrSplit(list, ',', absl::SkipEmpty())) {
    std::string name = absl::AsciiStrToUpper(std::string(part));
    if (name == "LOST") {
      // LOST is an attempt outcome; such jobs are back in QUEUED (or FAILED
      // when the budget ran out): show both.
      out.push_back(v1::QUEUED);
      out.push_back(v1::FAILED);
      continue;
    }
    v1::JobState st;
    if (!v1::JobState_Parse(name, &st) || st == v1::JOB_STATE_UNSPECIFIED) {
      return absl::InvalidArgumentError(
          "--state: unknown state '" + std::string(part) +
          "' (blocked, queued, leased, running, cancelling, succeeded, failed, "
          "cancelled, "
          "upstream_failed, lost)");
    }
    out.push_back(st);
  }
  return out;
}

absl::StatusOr<std::vector<v1::JobKind>> ParseKinds(const std::string& list) {
  std::vector<v1::JobKind> out;
  for (absl::string_view part : absl::StrSplit(list, ',', absl::SkipEmpty())) {
    v1::JobKind k;
    if (!v1::JobKind_Parse(absl::AsciiStrToUpper(std::string(part)), &k) ||
        k == v1::JOB_KIND_UNSPECIFIED) {
      return absl::InvalidArgumentError("--kind: unknown kind '" +
                                        std::string(part) +
                                        "' (collect, train, eval)");
    }
    out.push_back(k);
  }
  return out;
}

absl::Status CmdJobs(Cli& cli, const std::string& sweep,
                     const std::string& states, const std::string& kinds) {
  auto st = ParseStates(states);
  if (!st.ok()) return st.status();
  auto kd = ParseKinds(kinds);
  if (!kd.ok()) return kd.status();
  auto jobs = AllJobs(cli, sweep, *st, *kd);
  if (!jobs.ok()) return jobs.status();
  const bool want_lost =
      absl::StrContains(absl::AsciiStrToLower(states), "lost");
  Table t;
  t.columns = {"job",      "kind", "state",  "queue", "attempt", "worker",
               "progress", "lost", "errors", "axes",  "message"};
  for (const auto& j : *jobs) {
    if (want_lost && j.lost_count() == 0) continue;
    std::string progress;
    if (j.state() == v1::SUCCEEDED) {
      progress = "done";
    } else if (j.progress().total_steps() > 0) {
      progress =
          fmt::format("{}/{}", j.progress().step(), j.progress().total_steps());
    }
    t.AddRow({j.id(), KindName(j.kind()), StateName(j.state()), j.queue(),
              j.attempt(), j.worker_id(), progress, j.lost_count(),
              j.error_count(), AxesText(j.axes_json()), j.message()});
  }
  cli.Print(t);
  return absl::OkStatus();
}

absl::Status CmdJob(Cli& cli, const std::string& job) {
  v1::GetJobRequest req;
  req.set_job_id(job);
  v1::JobDetail d;
  RETURN_IF_ERROR(
      cli.Call(&v1::Coordinator::Stub::GetJob, req, &d, "job " + job));
  if (cli.Json()) {
    std::cout << ProtoJson(d) << "\n";
    return absl::OkStatus();
  }
  const v1::Job& j = d.job();
  std::cout << fmt::format("job {}  {}  {}  queue {}  attempt {}  worker {}\n",
                           j.id(), KindName(j.kind()), StateName(j.state()),
                           j.queue(), j.attempt(),
                           j.worker_id().empty() ? "-" : j.worker_id());
  if (!j.axes_json().empty())
    std::cout << "axes: " << AxesText(j.axes_json()) << "\n";
  // Separate budgets: worker deaths (lost) never spend the error budget.
  std::cout << fmt::format(
      "retries: errors {}/{}, lost {}/{}, preempted {} (free)\n",
      j.error_count(), j.max_error_retries(), j.lost_count(),
      j.max_lost_retries(), j.preempt_count());
  if (!j.message().empty()) std::cout << "message: " << j.message() << "\n";
  if (j.depends_on_size())
    std::cout << "depends on: " << absl::StrJoin(j.depends_on(), " ") << "\n";
  Table at;
  at.columns = {"attempt",  "worker", "outcome", "started_ms",
                "ended_ms", "commit", "message"};
  std::string provenance;  // of the last attempt that recorded one
  for (const auto& a : d.attempts()) {
    const Provenance p = Provenance::FromJson(
        json::parse(a.provenance_json().empty() ? "{}" : a.provenance_json(),
                    nullptr, false));
    at.AddRow({a.attempt(), a.worker_id(), v1::AttemptOutcome_Name(a.outcome()),
               a.started_at_ms(), a.ended_at_ms(),
               p.commit.empty() ? "-" : p.ShortCommit(), a.message()});
    if (!p.commit.empty()) {
      const json pj = json::parse(a.provenance_json(), nullptr, false);
      provenance = fmt::format(
          "provenance (attempt {}): {}\n  device {}, {} job thread(s)\n",
          a.attempt(),
          absl::StrReplaceAll(absl::StripTrailingAsciiWhitespace(p.ToText()),
                              {{"\n", "\n  "}}),
          pj.value("device", "?"), pj.value("job_threads", 0));
    }
  }
  std::cout << "\n";
  cli.Print(at);
  if (!provenance.empty()) std::cout << "\n" << provenance;
  if (d.outputs_size()) {
    Table ot;
    ot.columns = {"output", "digest", "size"};
    for (const auto& o : d.outputs())
      ot.AddRow({o.name(), o.digest(), o.size_bytes()});
    std::cout << "\n";
    cli.Print(ot);
  }
  return absl::OkStatus();
}

absl::Status CmdLogs(Cli& cli, const std::string& job, int attempt,
                     bool follow) {
  int64_t after = 0;
  while (true) {
    v1::GetJobLogsRequest req;
    req.set_job_id(job);
    req.set_attempt(attempt);
    req.set_after_seq(after);
    v1::GetJobLogsResponse resp;
    RETURN_IF_ERROR(cli.Call(&v1::Coordinator::Stub::GetJobLogs, req, &resp,
                             "logs of " + job));
    for (const auto& l : resp.lines()) {
      if (cli.Json()) {
        std::cout << json{{"attempt", l.attempt()},
                          {"seq", l.seq()},
                          {"time_ms", l.time_ms()},
                          {"line", l.line()}}
                         .dump()
                  << "\n";
      } else {
        std::cout << "[" << l.attempt() << "] " << l.line() << "\n";
      }
    }
    std::cout << std::flush;
    if (resp.last_seq() > after) after = resp.last_seq();
    if (!follow) break;
    v1::GetJobRequest jreq;
    jreq.set_job_id(job);
    v1::JobDetail detail;
    RETURN_IF_ERROR(
        cli.Call(&v1::Coordinator::Stub::GetJob, jreq, &detail, "job " + job));
    if (IsTerminal(detail.job().state()) && resp.lines_size() == 0) break;
    std::this_thread::sleep_for(std::chrono::seconds(1));
  }
  return absl::OkStatus();
}

absl::Status CmdMetrics(Cli& cli, const std::string& job,
                        const std::string& keys, const std::string& plot) {
  v1::GetJobMetricsRequest req;
  req.set_job_id(job);
  for (absl::string_view k : absl::StrSplit(keys, ',', absl::SkipEmpty())) {
    req.add_keys(std::string(k));
  }
  v1::GetJobMetricsResponse resp;
  RETURN_IF_ERROR(cli.Call(&v1::Coordinator::Stub::GetJobMetrics, req, &resp,
                           "metrics of " + job));
  if (resp.points_size() == 0)
    return absl::NotFoundError("job " + job + " has no metrics yet");
  if (!plot.empty()) {
    auto dir = MakeTempDir("mtctl-plot");
    if (!dir.ok()) return dir.status();
    std::map<std::string, std::ofstream> files;
    std::vector<std::string> order;
    for (const auto& p : resp.points()) {
      if (!files.count(p.key())) {
        files[p.key()].open(*dir + "/" + std::to_string(order.size()) + ".dat");
        order.push_back(p.key());
      }
      files[p.key()] << p.step() << " " << fmt::format("{}", p.value()) << "\n";
    }
    for (auto& [k, f] : files) f.close();
    const bool svg = absl::EndsWith(plot, ".svg");
    std::string script = svg ? "set terminal svg size 1000,400*"
                             : "set terminal pngcairo size 1000,400*";
    script += std::to_string(order.size()) + "\n";
    script += "set output '" + plot + "'\nset multiplot layout " +
              std::to_string(order.size()) + ",1 title 'job " + job +
              "'\nset grid\nset xlabel 'step'\n";
    for (size_t i = 0; i < order.size(); ++i) {
      script += "set title '" + order[i] + "' noenhanced\nplot '" + *dir + "/" +
                std::to_string(i) + ".dat' using 1:2 with lines notitle\n";
    }
    script += "unset multiplot\n";
    const std::string script_path = *dir + "/plot.gp";
    RETURN_IF_ERROR(WriteFileAtomic(script_path, script));
    const std::string cmd =
        "gnuplot '" + script_path + "' 2>'" + *dir + "/gnuplot.err'";
    const int rc = std::system(cmd.c_str());
    const std::string err = FileTail(*dir + "/gnuplot.err", 500);
    (void)RemoveAll(*dir);
    if (rc != 0) {
      return absl::InternalError("gnuplot failed (is it installed?): " + err);
    }
    std::cerr << "wrote " << plot << " (" << order.size() << " metric(s))\n";
    return absl::OkStatus();
  }
  Table t;
  t.columns = {"key", "step", "value", "attempt"};
  for (const auto& p : resp.points())
    t.AddRow({p.key(), p.step(), p.value(), p.attempt()});
  cli.Print(t);
  return absl::OkStatus();
}

absl::Status CmdControl(Cli& cli, const std::string& verb,
                        const std::vector<std::string>& targets, bool stop,
                        bool force, const std::string& reason) {
  v1::ControlRequest req;
  if (targets.size() == 1 && !LooksLikeJobId(targets[0])) {
    req.set_sweep(targets[0]);
  } else {
    for (const auto& t : targets) req.add_job_ids(t);
  }
  req.set_mode(force  ? v1::CANCEL_MODE_FORCE
               : stop ? v1::CANCEL_MODE_STOP
                      : v1::CANCEL_MODE_DEFAULT);
  req.set_reason(reason.empty() ? "mtctl " + verb : reason);
  v1::ControlResponse resp;
  auto method = verb == "cancel"  ? &v1::Coordinator::Stub::Cancel
                : verb == "pause" ? &v1::Coordinator::Stub::Pause
                                  : &v1::Coordinator::Stub::Resume;
  RETURN_IF_ERROR(cli.Call(method, req, &resp, verb));
  if (cli.Json()) {
    std::cout << ProtoJson(resp) << "\n";
  } else {
    std::cout << verb << ": " << resp.affected() << " job(s) affected\n";
  }
  return absl::OkStatus();
}

absl::Status CmdRetry(Cli& cli, const std::vector<std::string>& targets,
                      bool failed, bool from_scratch) {
  v1::RetryRequest req;
  if (targets.size() == 1 && !LooksLikeJobId(targets[0])) {
    req.set_sweep(targets[0]);
  } else {
    for (const auto& t : targets) req.add_job_ids(t);
  }
  req.set_failed_only(failed);
  req.set_from_scratch(from_scratch);
  v1::ControlResponse resp;
  RETURN_IF_ERROR(cli.Call(&v1::Coordinator::Stub::Retry, req, &resp, "retry"));
  if (cli.Json()) {
    std::cout << ProtoJson(resp) << "\n";
  } else {
    std::cout
        << "retry: " << resp.affected() << " job(s) re-queued"
        << (from_scratch
                ? " (train jobs restart from step 0)"
                : " (train jobs resume from their latest committed checkpoint)")
        << "\n";
  }
  return absl::OkStatus();
}

// Raw per-(eval job, task) rows from the coordinator, as EvalRows.
absl::StatusOr<std::vector<EvalRow>> FetchEvalRows(
    Cli& cli, const ResultsOptions& o,
    std::map<std::string, std::set<int64_t>>* seeds) {
  v1::QueryResultsRequest req;
  if (o.sweep) req.set_sweep(*o.sweep);
  if (o.env) req.set_env(*o.env);
  req.set_raw(true);
  req.set_by_task(true);
  req.set_limit(1000000);
  v1::QueryResultsResponse resp;
  RETURN_IF_ERROR(cli.Call(&v1::Coordinator::Stub::QueryResults, req, &resp,
                           "results", 120));
  // Rows come per (job, task, metric); join the metrics of one (job, task).
  std::map<std::pair<std::string, std::string>, EvalRow> joined;
  std::map<std::string, std::string> job_sweep;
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

// mtctl coverage: proxy coverage of the test set for each prefix of a
// training-task order (paper §"Proxy coverage").
absl::Status CmdCoverage(Cli& cli, const std::string& env,
                         const std::string& train, const std::string& test) {
  RETURN_IF_ERROR(CheckEnv(env));
  auto train_tasks = ResolveTasks(env, train, envs::Split::kTrain);
  if (!train_tasks.ok()) return train_tasks.status();
  auto test_tasks = ResolveTasks(env, test, envs::Split::kTest);
  if (!test_tasks.ok()) return test_tasks.status();
  std::vector<int> order(train_tasks->size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = static_cast<int>(i);
  auto curve = coverage::CoverageCurve(DescriptorsOf(*train_tasks),
                                       DescriptorsOf(*test_tasks), order);
  if (!curve.ok()) return curve.status();
  Table table;
  table.columns = {"N", "added task", "PC", "PC / PC(1)"};
  for (const auto& p : *curve) {
    table.AddRow({p.num_train_tasks, (*train_tasks)[p.added_task]->scenario,
                  p.coverage, p.normalized});
  }
  cli.Print(table);
  return absl::OkStatus();
}

// mtctl plan-coverage: the order in which to add training tasks to maximise
// the test set's proxy coverage (greedy; exact optimum for small pools).
absl::Status CmdPlanCoverage(Cli& cli, const std::string& env,
                             const std::string& pool, const std::string& test,
                             int budget) {
  RETURN_IF_ERROR(CheckEnv(env));
  auto pool_tasks = ResolveTasks(env, pool, envs::Split::kTrain);
  if (!pool_tasks.ok()) return pool_tasks.status();
  auto test_tasks = ResolveTasks(env, test, envs::Split::kTest);
  if (!test_tasks.ok()) return test_tasks.status();
  coverage::PlanConfig config;
  config.budget = budget;
  auto plan = coverage::PlanCoverage(DescriptorsOf(*pool_tasks),
                                     DescriptorsOf(*test_tasks), config);
  if (!plan.ok()) return plan.status();
  Table table;
  table.columns = {"N",          "add (greedy)", "PC greedy",
                   "PC / PC(1)", "PC optimum",   "optimal set"};
  for (size_t k = 0; k < plan->greedy_curve.size(); ++k) {
    const auto& p = plan->greedy_curve[k];
    nlohmann::json opt = nullptr, opt_set = nullptr;
    if (k < plan->optimal_coverage.size()) {
      opt = plan->optimal_coverage[k];
      std::vector<std::string> names;
      for (int i : plan->optimal_subsets[k])
        names.push_back((*pool_tasks)[i]->scenario);
      opt_set = absl::StrJoin(names, "+");
    }
    table.AddRow({p.num_train_tasks, (*pool_tasks)[p.added_task]->scenario,
                  p.coverage, p.normalized, opt, opt_set});
  }
  cli.Print(table);
  return absl::OkStatus();
}

// mtctl report: the paper's figures and tables for one sweep (client/report).
absl::Status CmdReport(Cli& cli, const std::string& sweep_id,
                       const std::string& out_dir) {
  ResultsOptions o;
  o.sweep = sweep_id;
  o.split = "all";
  std::map<std::string, std::set<int64_t>> seeds;
  auto rows = FetchEvalRows(cli, o, &seeds);
  if (!rows.ok()) return rows.status();
  if (rows->empty()) {
    return absl::NotFoundError("sweep " + sweep_id +
                               " has no evaluation results yet");
  }
  report::ReportConfig config;
  config.out_dir = out_dir;
  config.title = "mtmarl report: " + sweep_id;
  // Proxy coverage of each env's test split as its training tasks are added
  // in the paper's order.
  std::set<std::string> envs_seen;
  for (const auto& r : *rows) envs_seen.insert(r.env);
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
  auto files = report::WriteReport(*rows, config);
  if (!files.ok()) return files.status();
  for (const auto& f : files->files) std::cout << out_dir << "/" << f << "\n";
  std::cerr << "report: " << files->files.size() << " files from "
            << rows->size() << " result rows (" << report::ProvenanceLine(*rows)
            << "); open " << out_dir << "/index.html\n";
  return absl::OkStatus();
}

// Cells of `sweeps` none of whose eval jobs succeeded while some ended for
// good: they have no row in a results table, so they are named beside it.
std::vector<std::string> CellsWithoutResults(
    Cli& cli, const std::set<std::string>& sweeps) {
  std::vector<std::string> out;
  for (const auto& sw : sweeps) {
    auto jobs = AllJobs(cli, sw, {}, {v1::EVAL});
    if (!jobs.ok()) continue;
    std::vector<EvalJobState> evals;
    for (const auto& j : *jobs) {
      evals.push_back({json::parse(j.axes_json().empty() ? "{}" : j.axes_json(),
                                   nullptr, false),
                       v1::JobState_Name(j.state())});
    }
    for (auto& line : ctl::CellsWithoutResults(sw, evals))
      out.push_back(std::move(line));
  }
  return out;
}

absl::Status CmdResults(Cli& cli, ResultsOptions o, const std::string& pivot) {
  if (!pivot.empty())
    RETURN_IF_ERROR(ParsePivot(pivot, &o.pivot_rows, &o.pivot_cols));
  std::map<std::string, std::set<int64_t>> seeds;
  auto rows = FetchEvalRows(cli, o, &seeds);
  if (!rows.ok()) return rows.status();
  // The coordinator applied --sweep (an id or a name); the rows carry the
  // sweep's name, so filtering them again by an id would drop them all.
  const std::optional<std::string> sweep_filter = o.sweep;
  o.sweep.reset();
  // Expected seeds per sweep: the seeds of its train jobs (every cell exists
  // from submit on, finished or not).
  std::set<std::string> sweeps;
  for (const auto& r : *rows) sweeps.insert(r.sweep);
  if (sweeps.empty() && sweep_filter) sweeps.insert(*sweep_filter);
  for (const auto& sw : sweeps) {
    auto jobs = AllJobs(cli, sw, {}, {v1::TRAIN});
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
  const std::vector<std::string> missing_cells =
      CellsWithoutResults(cli, sweeps);
  auto table = ComputeResults(*rows, o);
  for (const auto& line : missing_cells) std::cerr << line << "\n";
  if (!table.ok()) return table.status();
  cli.Print(*table);
  if (!o.raw && !cli.Json() &&
      absl::AsciiStrToLower(cli.g().format) == "table") {
    std::cerr << "(" << o.metric << " return per seed = mean over the "
              << o.split << " tasks; n = seeds; 95% CI from Student's t)\n";
  }
  return absl::OkStatus();
}

absl::Status CmdWorkers(Cli& cli, bool all) {
  v1::ListWorkersRequest req;
  req.set_include_gone(all);
  v1::ListWorkersResponse resp;
  RETURN_IF_ERROR(cli.Call(&v1::Coordinator::Stub::ListWorkers, req, &resp,
                           "listing workers"));
  const int64_t now = std::chrono::duration_cast<std::chrono::milliseconds>(
                          std::chrono::system_clock::now().time_since_epoch())
                          .count();
  Table t;
  t.columns = {"worker", "host", "queues",  "status", "last_seen",
               "leases", "jobs", "devices", "version"};
  for (const auto& w : resp.workers()) {
    std::string devices;
    try {
      const json d =
          json::parse(w.devices_json().empty() ? "[]" : w.devices_json());
      std::vector<std::string> parts;
      for (const auto& x : d)
        parts.push_back(x.value("kind", "?") + ":" + x.value("name", ""));
      devices = absl::StrJoin(parts, ", ");
    } catch (const std::exception&) {
      devices = w.devices_json();
    }
    t.AddRow({w.worker_id(), w.hostname(), absl::StrJoin(w.queues(), ","),
              w.status(),
              FormatDuration((now - w.last_seen_ms()) / 1000.0) + " ago",
              w.leased_jobs_size(), absl::StrJoin(w.leased_jobs(), ","),
              devices, w.version()});
  }
  cli.Print(t);
  return absl::OkStatus();
}

absl::Status CmdCheckpoints(Cli& cli, const std::string& job) {
  v1::ListCheckpointsRequest req;
  req.set_job_id(job);
  v1::ListCheckpointsResponse resp;
  RETURN_IF_ERROR(cli.Call(&v1::Coordinator::Stub::ListCheckpoints, req, &resp,
                           "checkpoints of " + job));
  Table t;
  t.columns = {"checkpoint", "step",  "attempt", "score", "best",
               "latest",     "state", "size",    "digest"};
  for (const auto& c : resp.checkpoints()) {
    t.AddRow({c.id(), c.step(), c.attempt(),
              c.has_score() ? json(c.score()) : json(), c.is_best(),
              c.is_latest(), c.state(), c.artifact().size_bytes(),
              c.artifact().digest()});
  }
  cli.Print(t);
  return absl::OkStatus();
}

absl::Status CmdArtifactGet(Cli& cli, const std::string& id,
                            const std::string& out) {
  RETURN_IF_ERROR(cli.Connect());
  std::string digest = id;
  if (!absl::StartsWith(digest, "sha256:")) {
    if (absl::StartsWith(id, "ckpt-")) {
      // A checkpoint id: look its digest up via its job ("ckpt-<job>-<step>").
      const std::string rest = id.substr(5);
      const size_t dash = rest.rfind('-');
      v1::ListCheckpointsRequest req;
      req.set_job_id(rest.substr(0, dash));
      v1::ListCheckpointsResponse resp;
      RETURN_IF_ERROR(cli.Call(&v1::Coordinator::Stub::ListCheckpoints, req,
                               &resp, "checkpoint " + id));
      digest.clear();
      for (const auto& c : resp.checkpoints()) {
        if (c.id() == id) digest = c.artifact().digest();
      }
      if (digest.empty()) return absl::NotFoundError("no checkpoint " + id);
    } else if (id.size() == 64) {
      digest = "sha256:" + id;
    } else {
      return absl::InvalidArgumentError(
          "artifact id '" + id +
          "': expected sha256:<64 hex> or a checkpoint id");
    }
  }
  RETURN_IF_ERROR(rpc::DownloadFile(cli.client(), digest, out));
  std::cerr << "wrote " << out << " (" << digest << ")\n";
  return absl::OkStatus();
}

absl::Status CmdUp(Cli& cli, const std::string& data_dir, int cpu, int gpu,
                   const std::string& bin_dir,
                   const std::vector<std::string>& coord_args,
                   const std::vector<std::string>& worker_args) {
  LocalClusterConfig config;
  config.data_dir = data_dir;
  config.cpu_workers = cpu;
  config.gpu_workers = gpu;
  config.bin_dir = bin_dir;
  config.coordinator_args = coord_args;
  config.worker_args = worker_args;
  const double timeout = cli.g().timeout_s;
  auto probe = [timeout](const std::string& address) -> absl::Status {
    rpc::Config o;
    o.address = address;
    o.deadline_s = 1;
    auto conn = rpc::Client::Create(o);
    if (!conn.ok()) return conn.status();
    auto ctx = (*conn)->Context(1);
    ctx->set_wait_for_ready(true);
    v1::GetServerInfoRequest req;
    v1::ServerInfo info;
    const grpc::Status st =
        (*conn)->coordinator().GetServerInfo(ctx.get(), req, &info);
    // A coordinator that demands a token is up: later calls need the token.
    if (st.error_code() == grpc::StatusCode::UNAUTHENTICATED ||
        st.error_code() == grpc::StatusCode::PERMISSION_DENIED) {
      return absl::OkStatus();
    }
    return (*conn)->Convert(st, "probe");
  };
  (void)timeout;
  auto info = StartLocalCluster(config, probe);
  if (!info.ok()) return info.status();
  rpc::RememberLastCluster(data_dir);
  if (cli.Json()) {
    json j = {{"address", info->address},
              {"data_dir", info->data_dir},
              {"already_running", info->already_running},
              {"restarted", info->restarted}};
    for (const auto& p : info->processes) {
      j["processes"].push_back(
          {{"name", p.name}, {"pid", p.pid}, {"log", p.log}});
    }
    std::cout << j.dump(2) << "\n";
    return absl::OkStatus();
  }
  std::cerr << (info->already_running ? "local cluster already running at "
                                      : "local cluster up at ")
            << info->address << " (data dir " << info->data_dir << ")\n";
  if (!info->restarted.empty()) {
    std::cerr << "restarted the worker(s) that had died: "
              << absl::StrJoin(info->restarted, ", ") << "\n";
  }
  Table t;
  t.columns = {"process", "pid", "log"};
  for (const auto& p : info->processes) t.AddRow({p.name, p.pid, p.log});
  cli.Print(t);
  return absl::OkStatus();
}

absl::Status CmdDown(Cli& cli, const std::string& data_dir, double grace) {
  auto info = ReadLocalCluster(data_dir);
  if (!info.ok()) {
    if (absl::IsNotFound(info.status())) {
      std::cerr << "no local cluster running in " << data_dir << "\n";
      rpc::ForgetLastCluster(data_dir);
      return absl::OkStatus();
    }
    return info.status();
  }
  std::vector<int> by_hand;
  RETURN_IF_ERROR(StopLocalCluster(data_dir, grace, &by_hand));
  rpc::ForgetLastCluster(data_dir);
  std::cerr << "stopped " << info->processes.size()
            << " process(es) of the local cluster in " << data_dir
            << " (logs and data kept)";
  if (!by_hand.empty()) {
    std::cerr << " and " << by_hand.size()
              << " worker(s) started by hand against it (pid "
              << absl::StrJoin(by_hand, ", ") << ")";
  }
  std::cerr << "\n";
  return absl::OkStatus();
}

std::string DefaultDataDir() {
  const char* env = std::getenv("MTCTL_DATA_DIR");
  if (env != nullptr && *env) return env;
  const std::string last = rpc::LastClusterDir();
  if (!last.empty()) return last;
  const char* home = std::getenv("HOME");
  return std::string(home != nullptr ? home : "/tmp") + "/.mtmarl/local";
}

}  // namespace

int Main(int argc, char** argv) {
  Globals g;
  CLI::App app{
      "mtctl: run multi-task offline MARL sweeps on an mtmarl coordinator"};
  mtmarl::AddLibraryVersion("gRPC", grpc::Version());
  mtmarl::AddLibraryVersion(
      "protobuf",
      google::protobuf::internal::VersionString(GOOGLE_PROTOBUF_VERSION));
  app.set_version_flag("--version",
                       [] { return mtmarl::VersionText("mtctl"); });
  app.require_subcommand(1);
  app.fallthrough();
  app.footer(R"(Examples:
  mtctl up --cpu-workers 2 --gpu-workers 1           start a local cluster
  mtctl submit examples/quickstart.yaml --dry-run    show the expansion, create nothing
  mtctl submit examples/quickstart.yaml --wait       submit and follow progress
  mtctl status                                       all sweeps
  mtctl jobs --sweep quickstart --state failed,lost  what went wrong
  mtctl logs t-1234abcd -f                           follow a job's log
  mtctl results --env lbf --pivot rows=train_tasks,cols=algorithm
  mtctl results --format json > results.json
  mtctl retry quickstart --failed                    re-run only the failed cells
  mtctl down                                         stop the local cluster

The coordinator is --coordinator, else $MTCTL_COORDINATOR, else the local
cluster in --data-dir / $MTCTL_DATA_DIR, else the one `mtctl up` started last.
Exit codes: 0 ok, 1 error, 2 coordinator unreachable or credentials rejected.
See docs/cli.md.)");
  app.add_option("--coordinator", g.coordinator,
                 "coordinator address HOST:PORT")
      ->envname("MTCTL_COORDINATOR");
  app.add_option("--data-dir", g.data_dir,
                 "local cluster directory (mtctl up/down)")
      ->envname("MTCTL_DATA_DIR");
  app.add_option("--token-file", g.token_file,
                 "file holding the bearer token (or $MTCTL_TOKEN)")
      ->envname("MTCTL_TOKEN_FILE");
  app.add_option("--tls-ca", g.tls_ca,
                 "CA certificate (PEM) to verify the coordinator's TLS");
  app.add_option("--format", g.format, "output format: table, json or csv")
      ->check(CLI::IsMember({"table", "json", "csv"}, CLI::ignore_case));
  app.add_option("--timeout", g.timeout_s, "seconds per RPC (default 15)");
  app.add_option("--precision", g.precision,
                 "digits after the point in tables (default 3)");

  Cli cli(&g);
  absl::Status result = absl::OkStatus();
  auto run = [&](std::function<absl::Status()> f) {
    return [&result, f] { result = f(); };
  };

  // submit
  std::string file, request_id;
  bool dry_run = false, wait = false, extend = false;
  auto* submit = app.add_subcommand(
      "submit", "submit a sweep file (prints its id and expansion)");
  submit->add_option("file", file, "sweep file (YAML; docs/sweep-file.md)")
      ->required();
  submit->add_flag("--dry-run", dry_run,
                   "validate and expand only; create nothing");
  submit->add_flag("--wait", wait, "follow progress until every job has ended");
  submit->add_option("--request-id", request_id,
                     "client id making a retried submit safe");
  submit->add_flag("--extend", extend,
                   "add the new cells of a changed spec to its sweep");
  std::string scale;
  submit->add_option("--scale", scale,
                     "apply the file's `scales:` override set NAME (e.g. cpu)");
  submit->callback(run([&] {
    return CmdSubmit(cli, file, dry_run, wait, request_id, extend, scale);
  }));

  // status
  std::string sweep;
  bool watch = false;
  auto* status = app.add_subcommand(
      "status", "sweeps, or one sweep's jobs by state with ETA");
  status->add_option("sweep", sweep, "sweep id or name");
  status->add_flag("--watch,-w", watch,
                   "refresh every 2 s until the sweep ends");
  status->callback(run([&] { return CmdStatus(cli, sweep, watch); }));

  // jobs
  std::string states, kinds;
  auto* jobs = app.add_subcommand("jobs", "list jobs");
  jobs->add_option("--sweep", sweep, "sweep id or name");
  jobs->add_option("--state", states, "comma list, e.g. failed,lost,running");
  jobs->add_option("--kind", kinds, "comma list of collect, train, eval");
  jobs->callback(run([&] { return CmdJobs(cli, sweep, states, kinds); }));

  // job
  std::string job;
  auto* job_cmd =
      app.add_subcommand("job", "one job: state, attempts, outputs");
  job_cmd->add_option("id", job, "job id")->required();
  job_cmd->callback(run([&] { return CmdJob(cli, job); }));

  // logs
  int attempt = 0;
  bool follow = false;
  auto* logs = app.add_subcommand("logs", "a job's log lines");
  logs->add_option("job", job, "job id")->required();
  logs->add_option("--attempt", attempt, "only this attempt (default all)");
  logs->add_flag("-f,--follow", follow,
                 "keep printing new lines until the job ends");
  logs->callback(run([&] { return CmdLogs(cli, job, attempt, follow); }));

  // metrics
  std::string keys, plot;
  auto* metrics =
      app.add_subcommand("metrics", "a job's metric series (table or plot)");
  metrics->add_option("job", job, "job id")->required();
  metrics->add_option("--key", keys, "comma list of metric keys (default all)");
  metrics->add_option("--plot", plot,
                      "write a gnuplot figure (.png or .svg) instead");
  metrics->callback(run([&] { return CmdMetrics(cli, job, keys, plot); }));

  // cancel / pause / resume
  std::vector<std::string> targets;
  bool stop = false, force = false;
  std::string reason;
  for (const char* verb : {"cancel", "pause", "resume"}) {
    auto* c = app.add_subcommand(verb, std::string(verb) + " a sweep or jobs");
    c->add_option("target", targets, "sweep id/name, or job ids")->required();
    if (std::string(verb) == "cancel") {
      c->add_flag("--stop", stop,
                  "let running jobs finish; cancel only waiting ones");
      c->add_flag("--force", force, "revoke running leases now");
      c->add_option("--reason", reason, "text stored with the jobs");
    }
    const std::string v = verb;
    c->callback(run(
        [&, v] { return CmdControl(cli, v, targets, stop, force, reason); }));
  }

  // retry
  bool failed = false, from_scratch = false;
  auto* retry =
      app.add_subcommand("retry", "re-queue ended jobs (fresh budgets)");
  retry->add_option("target", targets, "sweep id/name, or job ids")->required();
  retry->add_flag("--failed", failed,
                  "only FAILED / UPSTREAM_FAILED jobs (not cancelled)");
  retry->add_flag("--from-scratch", from_scratch,
                  "train from step 0, not the latest checkpoint");
  retry->callback(
      run([&] { return CmdRetry(cli, targets, failed, from_scratch); }));

  // results
  ResultsOptions ro;
  std::string env, rsweep, algo, group_by, pivot;
  auto* results = app.add_subcommand(
      "results",
      "evaluation results: n, mean, std, stderr, 95% CI over seeds per group");
  results->add_option("--env", env,
                      "only this env (lbf, rware, connector, smax)");
  results->add_option("--sweep", rsweep, "only this sweep (id or name)");
  results->add_option("--algo", algo, "only this algorithm (oryx, cql, bc)");
  results->add_option("--split", ro.split, "test (default), train or all");
  results->add_option(
      "--group-by", group_by,
      "comma list of fields (default: every sweep axis except seed)");
  results->add_flag("--by-task", ro.by_task,
                    "one row per task instead of the mean over tasks");
  results->add_option("--pivot", pivot,
                      "rows=FIELD[,FIELD],cols=FIELD[,FIELD]");
  results->add_option("--where", ro.where,
                      "filter, e.g. \"train_tasks >= 3 and seed != 0\"");
  results->add_option("--metric", ro.metric, "normalized (default) or return");
  results->add_flag("--raw", ro.raw,
                    "per (eval job, task) rows, no aggregation");
  results->callback(run([&] {
    if (!env.empty()) ro.env = env;
    if (!rsweep.empty()) ro.sweep = rsweep;
    if (!algo.empty()) ro.algo = algo;
    for (absl::string_view f :
         absl::StrSplit(group_by, ',', absl::SkipEmpty())) {
      ro.group_by.push_back(std::string(f));
    }
    return CmdResults(cli, ro, pivot);
  }));

  // report
  std::string report_sweep, report_out;
  auto* report_cmd = app.add_subcommand(
      "report",
      "the paper's figures (PNG+SVG), tables (Markdown, LaTeX) and index.html");
  report_cmd->add_option("sweep", report_sweep, "sweep id or name")->required();
  report_cmd->add_option("--out,-o", report_out, "output directory")
      ->required();
  report_cmd->callback(
      run([&] { return CmdReport(cli, report_sweep, report_out); }));

  // coverage, plan-coverage (local: no coordinator needed)
  std::string cov_env, cov_train, cov_test, cov_pool;
  int cov_budget = 0;
  auto* coverage_cmd = app.add_subcommand(
      "coverage",
      "proxy coverage of the test set as training tasks are added in order");
  coverage_cmd->add_option("--env", cov_env, "lbf, rware, connector or smax")
      ->required();
  coverage_cmd->add_option(
      "--train", cov_train,
      "comma list of training tasks in order (default: the paper's)");
  coverage_cmd->add_option("--test", cov_test,
                           "comma list of test tasks (default: the paper's)");
  coverage_cmd->callback(
      run([&] { return CmdCoverage(cli, cov_env, cov_train, cov_test); }));
  auto* plan_cmd = app.add_subcommand(
      "plan-coverage",
      "the order of training tasks that maximises proxy coverage");
  plan_cmd->add_option("--env", cov_env, "lbf, rware, connector or smax")
      ->required();
  plan_cmd->add_option("--pool", cov_pool,
                       "candidate tasks (default: the env's training tasks)");
  plan_cmd->add_option("--test", cov_test,
                       "comma list of test tasks (default: the paper's)");
  plan_cmd->add_option("--budget", cov_budget,
                       "tasks to choose (default: the whole pool)");
  plan_cmd->callback(run([&] {
    return CmdPlanCoverage(cli, cov_env, cov_pool, cov_test, cov_budget);
  }));

  // workers
  bool all_workers = false;
  auto* workers =
      app.add_subcommand("workers", "workers, their queues and last heartbeat");
  workers->add_flag("--all", all_workers, "include workers that are gone");
  workers->callback(run([&] { return CmdWorkers(cli, all_workers); }));

  // checkpoints
  auto* ckpts = app.add_subcommand("checkpoints", "a train job's checkpoints");
  ckpts->add_option("job", job, "train job id")->required();
  ckpts->callback(run([&] { return CmdCheckpoints(cli, job); }));

  // artifacts get
  std::string artifact, out_path;
  auto* artifacts = app.add_subcommand("artifacts", "download artifacts");
  artifacts->require_subcommand(1);
  auto* get = artifacts->add_subcommand(
      "get", "download one artifact (verified by sha256)");
  get->add_option("id", artifact, "sha256:<hex> digest or checkpoint id")
      ->required();
  get->add_option("-o,--output", out_path, "where to write it")->required();
  get->callback(run([&] { return CmdArtifactGet(cli, artifact, out_path); }));

  // up / down
  int cpu_workers = 2, gpu_workers = 1;
  std::string bin_dir;
  std::vector<std::string> coord_args, worker_args;
  double grace = 30;
  auto* up = app.add_subcommand(
      "up", "start a local cluster (coordinator + workers) in the background");
  up->add_option("--cpu-workers", cpu_workers,
                 "workers on the cpu queue (default 2)");
  up->add_option(
      "--gpu-workers", gpu_workers,
      "workers on the gpu queue (default 1; CPU training when no GPU)");
  up->add_option("--bin-dir", bin_dir,
                 "where mtcoord and mtworker are (default: next to mtctl)");
  up->add_option("--coordinator-arg", coord_args,
                 "extra argument for mtcoord (repeatable)");
  up->add_option("--worker-arg", worker_args,
                 "extra argument for every mtworker (repeatable)");
  up->callback(run([&] {
    if (g.data_dir.empty()) g.data_dir = DefaultDataDir();
    return CmdUp(cli, g.data_dir, cpu_workers, gpu_workers, bin_dir, coord_args,
                 worker_args);
  }));
  auto* down = app.add_subcommand(
      "down", "stop the local cluster (workers checkpoint first)");
  down->add_option("--grace", grace, "seconds before SIGKILL (default 30)");
  down->callback(run([&] {
    if (g.data_dir.empty()) g.data_dir = DefaultDataDir();
    return CmdDown(cli, g.data_dir, grace);
  }));

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  if (!result.ok()) {
    std::cerr << "mtctl: " << result.message() << "\n";
    return ExitCodeFor(result);
  }
  return 0;
}

}  // namespace mtmarl::ctl

int main(int argc, char** argv) { return mtmarl::ctl::Main(argc, argv); }
