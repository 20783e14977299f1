// The console's JSON endpoints (/api/...): each reads the Store's query API
// (the same calls the gRPC queries make, on the store's read connections) and
// writes protobuf JSON (proto field names, every field present; int64 values
// are JSON strings, as protobuf's mapping has it).
#include <cstring>
#include <string>
#include <vector>

#include "CivetServer.h"
#include "absl/status/statusor.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "civetweb.h"
#include "google/protobuf/util/json_util.h"
#include "server/console/console_internal.h"
#include "server/store/store.h"

namespace mtmarl::console {
namespace {

// Log lines a sweep page shows per failed or lost job.
constexpr int kFailureTailLines = 5;
// The most jobs a sweep page lists (the store pages by 1000).
constexpr int kMaxJobs = 100000;

std::string Json(const google::protobuf::Message& m) {
  google::protobuf::util::JsonPrintOptions o;
  o.preserve_proto_field_names = true;
  o.always_print_primitive_fields = true;
  std::string out;
  (void)google::protobuf::util::MessageToJsonString(m, &out, o);
  return out;
}

std::string Quote(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    switch (c) {
      case '"':
        out += "\\\"";
        break;
      case '\\':
        out += "\\\\";
        break;
      case '\n':
        out += "\\n";
        break;
      default:
        if (static_cast<unsigned char>(c) < 0x20) {
          char buf[8];
          snprintf(buf, sizeof(buf), "\\u%04x", c);
          out += buf;
        } else {
          out.push_back(c);
        }
    }
  }
  return out + "\"";
}

std::string Param(mg_connection* conn, const char* name) {
  std::string v;
  CivetServer::getParam(conn, name, v);
  return v;
}

int HttpStatus(const absl::Status& s) {
  switch (s.code()) {
    case absl::StatusCode::kNotFound:
      return 404;
    case absl::StatusCode::kInvalidArgument:
      return 400;
    case absl::StatusCode::kFailedPrecondition:
      return 409;
    default:
      return 500;
  }
}

// Every job of a sweep (optionally of one kind), paged through.
absl::StatusOr<std::vector<v1::Job>> AllJobs(store::Store* store,
                                             const std::string& sweep,
                                             v1::JobKind kind) {
  std::vector<v1::Job> jobs;
  v1::ListJobsRequest req;
  req.set_sweep(sweep);
  req.set_page_size(1000);
  if (kind != v1::JOB_KIND_UNSPECIFIED) req.add_kinds(kind);
  while (static_cast<int>(jobs.size()) < kMaxJobs) {
    auto page = store->ListJobs(req);
    if (!page.ok()) return page.status();
    for (auto& j : *page->mutable_jobs()) {
      j.clear_payload_json();  // the worker payload: large, not shown
      jobs.push_back(std::move(j));
    }
    if (page->next_page_token().empty()) break;
    req.set_page_token(page->next_page_token());
  }
  return jobs;
}

absl::StatusOr<v1::GetJobLogsResponse> Logs(store::Store* store,
                                            const std::string& job,
                                            int64_t after_seq) {
  v1::GetJobLogsRequest req;
  req.set_job_id(job);
  req.set_after_seq(after_seq);
  return store->GetJobLogs(req);
}

// {"COLLECT": {"total": n, "done": m}, ...}: done = in a final state.
absl::StatusOr<std::string> KindProgress(store::Store* store,
                                         const std::string& sweep_id) {
  std::string out = "{";
  for (v1::JobKind kind : {v1::COLLECT, v1::TRAIN, v1::EVAL}) {
    v1::ListJobsRequest req;
    req.set_sweep(sweep_id);
    req.add_kinds(kind);
    req.set_page_size(1);
    auto all = store->ListJobs(req);
    if (!all.ok()) return all.status();
    for (v1::JobState s :
         {v1::SUCCEEDED, v1::FAILED, v1::CANCELLED, v1::UPSTREAM_FAILED})
      req.add_states(s);
    auto done = store->ListJobs(req);
    if (!done.ok()) return done.status();
    absl::StrAppend(&out, kind == v1::COLLECT ? "" : ",", "\"",
                    v1::JobKind_Name(kind), "\":{\"total\":", all->total(),
                    ",\"done\":", done->total(), "}");
  }
  return out + "}";
}

absl::StatusOr<std::string> Sweeps(store::Store* store) {
  std::string out = "{\"sweeps\":[";
  v1::ListSweepsRequest req;
  req.set_page_size(1000);
  bool first = true;
  while (true) {
    auto page = store->ListSweeps(req);
    if (!page.ok()) return page.status();
    for (const auto& s : page->sweeps()) {
      auto kinds = KindProgress(store, s.id());
      if (!kinds.ok()) return kinds.status();
      absl::StrAppend(&out, first ? "" : ",", "{\"sweep\":", Json(s),
                      ",\"kinds\":", *kinds, "}");
      first = false;
    }
    if (page->next_page_token().empty()) break;
    req.set_page_token(page->next_page_token());
  }
  return absl::StrCat(out, "],\"now_ms\":", store->Now(), "}");
}

// The sweep, its jobs, and for each failed or lost job its last log lines.
absl::StatusOr<std::string> Sweep(store::Store* store, const std::string& id) {
  auto sweep = store->GetSweep(id);
  if (!sweep.ok()) return sweep.status();
  sweep->clear_spec_yaml();
  auto jobs = AllJobs(store, sweep->id(), v1::JOB_KIND_UNSPECIFIED);
  if (!jobs.ok()) return jobs.status();
  std::string out = absl::StrCat("{\"sweep\":", Json(*sweep), ",\"jobs\":[");
  std::string failures;
  for (size_t i = 0; i < jobs->size(); ++i) {
    const v1::Job& j = (*jobs)[i];
    absl::StrAppend(&out, i ? "," : "", Json(j));
    if (j.state() != v1::FAILED && j.lost_count() == 0) continue;
    auto logs = Logs(store, j.id(), 0);
    if (!logs.ok()) return logs.status();
    std::string tail;
    const int n = logs->lines_size();
    for (int k = std::max(0, n - kFailureTailLines); k < n; ++k)
      absl::StrAppend(&tail, tail.empty() ? "" : ",",
                      Quote(logs->lines(k).line()));
    absl::StrAppend(&failures, failures.empty() ? "" : ",",
                    "{\"job\":", Quote(j.id()), ",\"log_tail\":[", tail, "]}");
  }
  return absl::StrCat(out, "],\"failures\":[", failures,
                      "],\"now_ms\":", store->Now(), "}");
}

absl::StatusOr<std::string> Job(store::Store* store, const std::string& id) {
  auto detail = store->GetJob(id);
  if (!detail.ok()) return detail.status();
  detail->mutable_job()->clear_payload_json();
  return absl::StrCat("{\"detail\":", Json(*detail), "}");
}

// Every metric point of every train job of a sweep (the curves page).
absl::StatusOr<std::string> SweepMetrics(store::Store* store,
                                         const std::string& id) {
  auto sweep = store->GetSweep(id);
  if (!sweep.ok()) return sweep.status();
  auto jobs = AllJobs(store, sweep->id(), v1::TRAIN);
  if (!jobs.ok()) return jobs.status();
  std::string out = "{\"jobs\":[";
  for (size_t i = 0; i < jobs->size(); ++i) {
    const v1::Job& j = (*jobs)[i];
    v1::GetJobMetricsRequest req;
    req.set_job_id(j.id());
    auto m = store->GetJobMetrics(req);
    if (!m.ok()) return m.status();
    absl::StrAppend(&out, i ? "," : "", "{\"id\":", Quote(j.id()),
                    ",\"state\":", Quote(store::JobStateName(j.state())),
                    ",\"axes_json\":", Quote(j.axes_json()),
                    ",\"metrics\":", Json(*m), "}");
  }
  return absl::StrCat(out, "]}");
}

absl::StatusOr<std::string> Results(mg_connection* conn, store::Store* store) {
  v1::QueryResultsRequest req;
  req.set_sweep(Param(conn, "sweep"));
  req.set_metric(Param(conn, "metric"));
  req.set_split(Param(conn, "split"));
  req.set_by_task(Param(conn, "by_task") == "1");
  const std::string group_by = Param(conn, "group_by");
  for (absl::string_view g : absl::StrSplit(group_by, ',', absl::SkipEmpty()))
    req.add_group_by(std::string(g));
  auto r = store->QueryResults(req);
  if (!r.ok()) return r.status();
  return Json(*r);
}

}  // namespace

void ConsoleServer::Impl::Api(mg_connection* conn, const std::string& what) {
  absl::StatusOr<std::string> body =
      absl::NotFoundError(absl::StrCat("no endpoint /api/", what));
  if (what == "sweeps") {
    body = Sweeps(store);
  } else if (what == "sweep") {
    body = Sweep(store, Param(conn, "id"));
  } else if (what == "job") {
    body = Job(store, Param(conn, "id"));
  } else if (what == "logs") {
    int64_t after = 0;
    (void)absl::SimpleAtoi(Param(conn, "after"), &after);
    auto logs = Logs(store, Param(conn, "job"), after);
    body = logs.ok() ? absl::StatusOr<std::string>(Json(*logs))
                     : absl::StatusOr<std::string>(logs.status());
  } else if (what == "sweep_metrics") {
    body = SweepMetrics(store, Param(conn, "id"));
  } else if (what == "results") {
    body = Results(conn, store);
  }
  if (!body.ok()) {
    return SendJsonError(conn, HttpStatus(body.status()),
                         std::string(body.status().message()));
  }
  Send(conn, 200, "application/json", *body);
}

}  // namespace mtmarl::console
