// mtctl jobs, job, logs, metrics, cancel/pause/resume, retry, workers and
// checkpoints (commands.h).
#include <chrono>
#include <cstdlib>
#include <fstream>
#include <map>
#include <ostream>
#include <thread>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_replace.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"
#include "client/ctl/commands/commands.h"
#include "client/ctl/local_cluster.h"
#include "common/file_util.h"
#include "common/provenance.h"
#include "common/status_macros.h"
#include "fmt/format.h"
#include "nlohmann/json.hpp"

namespace mtmarl::ctl {
namespace {

using json = nlohmann::json;

// Writes the series of `resp` as a gnuplot figure (.png or .svg).
absl::Status PlotMetrics(Session& session, const std::string& job,
                         const v1::GetJobMetricsResponse& resp,
                         const std::string& plot) {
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
  session.err() << "wrote " << plot << " (" << order.size() << " metric(s))\n";
  return absl::OkStatus();
}

}  // namespace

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
                                        "' (collect, train, eval, import)");
    }
    out.push_back(k);
  }
  return out;
}

Table JobsTable(const std::vector<v1::Job>& jobs, bool only_lost) {
  Table t;
  t.columns = {"job",      "kind", "state",  "queue", "attempt", "worker",
               "progress", "lost", "errors", "axes",  "message"};
  for (const auto& j : jobs) {
    if (only_lost && j.lost_count() == 0) continue;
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
  return t;
}

absl::Status CmdJobs(Session& session, const JobsOptions& o) {
  ASSIGN_OR_RETURN(const auto states, ParseStates(o.states));
  ASSIGN_OR_RETURN(const auto kinds, ParseKinds(o.kinds));
  ASSIGN_OR_RETURN(const auto jobs, AllJobs(session, o.sweep, states, kinds));
  const bool want_lost =
      absl::StrContains(absl::AsciiStrToLower(o.states), "lost");
  session.Print(JobsTable(jobs, want_lost));
  return absl::OkStatus();
}

absl::Status CmdJob(Session& session, const std::string& job) {
  v1::GetJobRequest req;
  req.set_job_id(job);
  v1::JobDetail d;
  RETURN_IF_ERROR(
      session.Call(&v1::Coordinator::Stub::GetJob, req, &d, "job " + job));
  std::ostream& out = session.out();
  if (session.Json()) {
    out << ProtoJson(d) << "\n";
    return absl::OkStatus();
  }
  const v1::Job& j = d.job();
  out << fmt::format("job {}  {}  {}  queue {}  attempt {}  worker {}\n",
                     j.id(), KindName(j.kind()), StateName(j.state()),
                     j.queue(), j.attempt(),
                     j.worker_id().empty() ? "-" : j.worker_id());
  if (!j.axes_json().empty())
    out << "axes: " << AxesText(j.axes_json()) << "\n";
  // Separate budgets: worker deaths (lost) never spend the error budget.
  out << fmt::format("retries: errors {}/{}, lost {}/{}, preempted {} (free)\n",
                     j.error_count(), j.max_error_retries(), j.lost_count(),
                     j.max_lost_retries(), j.preempt_count());
  if (!j.message().empty()) out << "message: " << j.message() << "\n";
  if (j.depends_on_size())
    out << "depends on: " << absl::StrJoin(j.depends_on(), " ") << "\n";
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
  out << "\n";
  session.Print(at);
  if (!provenance.empty()) out << "\n" << provenance;
  if (d.outputs_size()) {
    Table ot;
    ot.columns = {"output", "digest", "size"};
    for (const auto& o : d.outputs())
      ot.AddRow({o.name(), o.digest(), o.size_bytes()});
    out << "\n";
    session.Print(ot);
  }
  return absl::OkStatus();
}

absl::Status CmdLogs(Session& session, const LogsOptions& o) {
  std::ostream& out = session.out();
  int64_t after = 0;
  while (true) {
    v1::GetJobLogsRequest req;
    req.set_job_id(o.job);
    req.set_attempt(o.attempt);
    req.set_after_seq(after);
    v1::GetJobLogsResponse resp;
    RETURN_IF_ERROR(session.Call(&v1::Coordinator::Stub::GetJobLogs, req, &resp,
                                 "logs of " + o.job));
    for (const auto& l : resp.lines()) {
      if (session.Json()) {
        out << json{{"attempt", l.attempt()},
                    {"seq", l.seq()},
                    {"time_ms", l.time_ms()},
                    {"line", l.line()}}
                   .dump()
            << "\n";
      } else {
        out << "[" << l.attempt() << "] " << l.line() << "\n";
      }
    }
    out << std::flush;
    if (resp.last_seq() > after) after = resp.last_seq();
    if (!o.follow) break;
    v1::GetJobRequest jreq;
    jreq.set_job_id(o.job);
    v1::JobDetail detail;
    RETURN_IF_ERROR(session.Call(&v1::Coordinator::Stub::GetJob, jreq, &detail,
                                 "job " + o.job));
    if (IsTerminal(detail.job().state()) && resp.lines_size() == 0) break;
    std::this_thread::sleep_for(std::chrono::seconds(1));
  }
  return absl::OkStatus();
}

absl::Status CmdMetrics(Session& session, const MetricsOptions& o) {
  v1::GetJobMetricsRequest req;
  req.set_job_id(o.job);
  for (absl::string_view k : absl::StrSplit(o.keys, ',', absl::SkipEmpty())) {
    req.add_keys(std::string(k));
  }
  v1::GetJobMetricsResponse resp;
  RETURN_IF_ERROR(session.Call(&v1::Coordinator::Stub::GetJobMetrics, req,
                               &resp, "metrics of " + o.job));
  if (resp.points_size() == 0)
    return absl::NotFoundError("job " + o.job + " has no metrics yet");
  if (!o.plot.empty()) return PlotMetrics(session, o.job, resp, o.plot);
  Table t;
  t.columns = {"key", "step", "value", "attempt"};
  for (const auto& p : resp.points())
    t.AddRow({p.key(), p.step(), p.value(), p.attempt()});
  session.Print(t);
  return absl::OkStatus();
}

absl::Status CmdControl(Session& session, const ControlOptions& o) {
  v1::ControlRequest req;
  if (o.targets.size() == 1 && !LooksLikeJobId(o.targets[0])) {
    req.set_sweep(o.targets[0]);
  } else {
    for (const auto& t : o.targets) req.add_job_ids(t);
  }
  req.set_mode(o.force  ? v1::CANCEL_MODE_FORCE
               : o.stop ? v1::CANCEL_MODE_STOP
                        : v1::CANCEL_MODE_DEFAULT);
  req.set_reason(o.reason.empty() ? "mtctl " + o.verb : o.reason);
  v1::ControlResponse resp;
  auto method = o.verb == "cancel"  ? &v1::Coordinator::Stub::Cancel
                : o.verb == "pause" ? &v1::Coordinator::Stub::Pause
                                    : &v1::Coordinator::Stub::Resume;
  RETURN_IF_ERROR(session.Call(method, req, &resp, o.verb));
  if (session.Json()) {
    session.out() << ProtoJson(resp) << "\n";
  } else {
    session.out() << o.verb << ": " << resp.affected() << " job(s) affected\n";
  }
  return absl::OkStatus();
}

absl::Status CmdRetry(Session& session, const RetryOptions& o) {
  v1::RetryRequest req;
  if (o.targets.size() == 1 && !LooksLikeJobId(o.targets[0])) {
    req.set_sweep(o.targets[0]);
  } else {
    for (const auto& t : o.targets) req.add_job_ids(t);
  }
  req.set_failed_only(o.failed);
  req.set_from_scratch(o.from_scratch);
  v1::ControlResponse resp;
  RETURN_IF_ERROR(
      session.Call(&v1::Coordinator::Stub::Retry, req, &resp, "retry"));
  if (session.Json()) {
    session.out() << ProtoJson(resp) << "\n";
  } else {
    session.out()
        << "retry: " << resp.affected() << " job(s) re-queued"
        << (o.from_scratch
                ? " (train jobs restart from step 0)"
                : " (train jobs resume from their latest committed checkpoint)")
        << "\n";
  }
  return absl::OkStatus();
}

Table WorkersTable(const v1::ListWorkersResponse& resp, int64_t now_ms) {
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
              FormatDuration((now_ms - w.last_seen_ms()) / 1000.0) + " ago",
              w.leased_jobs_size(), absl::StrJoin(w.leased_jobs(), ","),
              devices, w.version()});
  }
  return t;
}

absl::Status CmdWorkers(Session& session, bool include_gone) {
  v1::ListWorkersRequest req;
  req.set_include_gone(include_gone);
  v1::ListWorkersResponse resp;
  RETURN_IF_ERROR(session.Call(&v1::Coordinator::Stub::ListWorkers, req, &resp,
                               "listing workers"));
  session.Print(WorkersTable(resp, NowMs()));
  return absl::OkStatus();
}

Table CheckpointsTable(const v1::ListCheckpointsResponse& resp) {
  Table t;
  t.columns = {"checkpoint", "step",  "attempt", "score", "best",
               "latest",     "state", "size",    "digest"};
  for (const auto& c : resp.checkpoints()) {
    t.AddRow({c.id(), c.step(), c.attempt(),
              c.has_score() ? json(c.score()) : json(), c.is_best(),
              c.is_latest(), c.state(), c.artifact().size_bytes(),
              c.artifact().digest()});
  }
  return t;
}

absl::Status CmdCheckpoints(Session& session, const std::string& job) {
  v1::ListCheckpointsRequest req;
  req.set_job_id(job);
  v1::ListCheckpointsResponse resp;
  RETURN_IF_ERROR(session.Call(&v1::Coordinator::Stub::ListCheckpoints, req,
                               &resp, "checkpoints of " + job));
  session.Print(CheckpointsTable(resp));
  return absl::OkStatus();
}

}  // namespace mtmarl::ctl
