#include "worker/process/worker.h"

#include <dirent.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <cstdlib>
#include <fstream>
#include <random>
#include <thread>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "common/dir_archive.h"
#include "common/file_util.h"
#include "common/logging.h"
#include "common/provenance.h"
#include "rpc/artifacts.h"

namespace mtmarl::worker {
namespace v1 = ::mtmarl::v1;
using json = nlohmann::json;

namespace {

int64_t NowMs() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

bool IsDir(const std::string& path) {
  struct stat st;
  return ::stat(path.c_str(), &st) == 0 && S_ISDIR(st.st_mode);
}

}  // namespace

JobOutcome JobOutcome::Failed(const absl::Status& status, bool retryable) {
  JobOutcome o;
  o.outcome = v1::ReportResultRequest::FAILED;
  o.retryable = retryable;
  o.message = std::string(status.message());
  return o;
}

// ------------------------------------------------------------------ context

JobContext::JobContext(const v1::Assignment& assignment, json payload,
                       std::string work_dir, std::string device, int threads,
                       ArtifactCache* cache, std::shared_ptr<rpc::Client> conn)
    : assignment_(assignment),
      payload_(std::move(payload)),
      work_dir_(std::move(work_dir)),
      device_(std::move(device)),
      threads_(threads),
      cache_(cache),
      conn_(std::move(conn)) {}

void JobContext::RequestStop(StopReason r) {
  int expected = 0;
  // The first reason wins, except that losing the lease overrides all.
  if (!stop_.compare_exchange_strong(expected, static_cast<int>(r)) &&
      r == StopReason::kLeaseLost) {
    stop_.store(static_cast<int>(r));
  }
}

void JobContext::SetProgress(int64_t step, int64_t total,
                             const std::string& phase,
                             const std::string& message) {
  std::lock_guard<std::mutex> lock(mu_);
  progress_.set_step(step);
  progress_.set_total_steps(total);
  progress_.set_phase(phase);
  progress_.set_message(message);
}

v1::JobProgress JobContext::Progress() const {
  std::lock_guard<std::mutex> lock(mu_);
  return progress_;
}

void JobContext::Log(const std::string& line) {
  MT_LOG(INFO) << assignment_.lease().job_id() << ": " << line;
  std::lock_guard<std::mutex> lock(mu_);
  if (logs_.size() < 100000) logs_.push_back(line);
}

void JobContext::Metric(const std::string& key, int64_t step, double value) {
  v1::Metric m;
  m.set_key(key);
  m.set_step(step);
  m.set_value(value);
  m.set_time_ms(NowMs());
  std::lock_guard<std::mutex> lock(mu_);
  metrics_.push_back(std::move(m));
}

std::vector<v1::Metric> JobContext::TakeMetrics() {
  std::lock_guard<std::mutex> lock(mu_);
  std::vector<v1::Metric> out;
  out.swap(metrics_);
  return out;
}

std::vector<std::string> JobContext::TakeLogs() {
  std::lock_guard<std::mutex> lock(mu_);
  std::vector<std::string> out;
  out.swap(logs_);
  return out;
}

absl::StatusOr<std::string> JobContext::FetchFile(const v1::ArtifactRef& ref) {
  return cache_->Fetch(ref.digest());
}

absl::StatusOr<std::string> JobContext::FetchDir(const v1::ArtifactRef& ref) {
  return cache_->FetchDir(ref.digest());
}

absl::StatusOr<v1::ArtifactRef> JobContext::Upload(const std::string& path,
                                                   const std::string& name,
                                                   const std::string& kind) {
  std::string file = path;
  if (IsDir(path)) {
    file = work_dir_ + "/" + name.substr(name.rfind('/') + 1) + ".tar";
    absl::Status s = PackDir(path, file);
    if (!s.ok()) return s;
  }
  const v1::Lease& lease = assignment_.lease();
  // A coordinator that is restarting, out of disk or on a read-only data dir
  // answers UNAVAILABLE / RESOURCE_EXHAUSTED: keep the finished work and
  // retry with backoff (about 7 minutes in all) while the lease is held.
  absl::StatusOr<std::string> digest;
  for (int attempt = 0;; ++attempt) {
    digest = rpc::UploadFile(*conn_, file, kind, &lease);
    if (digest.ok() || !rpc::IsTransient(digest.status()) ||
        attempt >= rpc::kTransferRetries || ShouldStop()) {
      break;
    }
    const int ms = static_cast<int>(rpc::kTransfer.Delay(attempt) * 1000);
    Log(absl::StrCat("upload of ", name, " failed (", digest.status().message(),
                     "); retrying in ", ms / 1000.0, " s"));
    for (int waited = 0; waited < ms && !ShouldStop(); waited += 100)
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  if (!digest.ok()) return digest.status();
  struct stat st;
  ::stat(file.c_str(), &st);
  v1::ArtifactRef ref;
  ref.set_name(name);
  ref.set_digest(*digest);
  ref.set_size_bytes(st.st_size);
  return ref;
}

absl::StatusOr<std::string> JobContext::CommitCheckpoint(
    const std::string& path, int64_t step, const json& metrics, double score,
    bool has_score) {
  auto ref = Upload(path, "checkpoint", "checkpoint");
  if (!ref.ok()) return ref.status();
  v1::CommitCheckpointRequest req;
  *req.mutable_lease() = assignment_.lease();
  req.set_step(step);
  *req.mutable_artifact() = *ref;
  req.set_metrics_json(metrics.dump());
  req.set_score(score);
  req.set_has_score(has_score);
  for (int attempt = 0;; ++attempt) {
    v1::CommitCheckpointResponse resp;
    auto ctx = conn_->Context();
    grpc::Status s = conn_->worker().CommitCheckpoint(ctx.get(), req, &resp);
    if (s.ok()) return resp.checkpoint_id();
    if (IsStaleLease(s)) {
      RequestStop(StopReason::kLeaseLost);
      return absl::FailedPreconditionError("lease lost: " + s.error_message());
    }
    if (!rpc::IsTransient(s) || attempt >= rpc::kTransferRetries)
      return conn_->Convert(s, "CommitCheckpoint");
    std::this_thread::sleep_for(
        std::chrono::duration<double>(rpc::kTransfer.Delay(attempt)));
  }
}

// ------------------------------------------------------------------ worker

absl::StatusOr<std::unique_ptr<Worker>> Worker::Create(
    const WorkerConfig& config, std::map<v1::JobKind, JobRunner> runners) {
  if (config.coordinator.empty())
    return absl::InvalidArgumentError("--coordinator is required");
  if (config.cache_dir.empty())
    return absl::InvalidArgumentError("--cache-dir is required");
  if (config.queues.empty())
    return absl::InvalidArgumentError("--queue is required (gpu or cpu)");
  for (const auto& q : config.queues) {
    if (q != "gpu" && q != "cpu") {
      return absl::InvalidArgumentError("--queue: expected gpu or cpu, got '" +
                                        q + "'");
    }
  }
  if (config.slots < 1)
    return absl::InvalidArgumentError("--slots must be >= 1");
  auto w = std::unique_ptr<Worker>(new Worker());
  w->config_ = config;
  w->runners_ = std::move(runners);
  rpc::Config rc;
  rc.address = config.coordinator;
  rc.token = config.token;
  rc.tls_ca_file = config.tls_ca_file;
  rc.deadline_s = 30;
  auto conn = rpc::Client::Create(rc);
  if (!conn.ok()) return conn.status();
  w->conn_ = *conn;
  for (const char* sub : {"", "/work", "/journal"}) {
    absl::Status s = MakeDirs(config.cache_dir + sub);
    if (!s.ok()) return s;
  }
  w->cache_ = std::make_unique<ArtifactCache>(config.cache_dir, w->conn_);
  char host[256] = {0};
  ::gethostname(host, sizeof(host) - 1);
  w->hostname_ = host;
  if (w->config_.name.empty())
    w->config_.name = absl::StrCat(host, "-", ::getpid());
  std::random_device entropy;
  w->instance_id_ =
      absl::StrCat(absl::Hex(entropy(), absl::kZeroPad8),
                   absl::Hex(entropy(), absl::kZeroPad8), "-", ::getpid());
  return w;
}

Worker::~Worker() = default;

void Worker::SetDevices(std::vector<v1::Device> devices,
                        std::string effective) {
  devices_ = std::move(devices);
  device_ = std::move(effective);
}

v1::WorkerInfo Worker::Info(int slot) const {
  v1::WorkerInfo info;
  info.set_worker_id(slot == 0 ? config_.name
                               : absl::StrCat(config_.name, ".", slot));
  info.set_hostname(hostname_);
  for (const auto& q : config_.queues) info.add_queues(q);
  for (const auto& d : devices_) *info.add_devices() = d;
  const long pages = ::sysconf(_SC_PHYS_PAGES), page = ::sysconf(_SC_PAGE_SIZE);
  info.set_memory_bytes(static_cast<int64_t>(pages) * page);
  info.set_cpu_cores(static_cast<int>(std::thread::hardware_concurrency()));
  info.set_version("0.1.0");
  info.set_instance_id(instance_id_);
  for (const auto& [kind, runner] : runners_) info.add_kinds(kind);
  return info;
}

double Worker::Backoff(int failures) const {
  rpc::Backoff backoff = rpc::kReconnect;
  backoff.max_s = config_.max_backoff_s;
  return backoff.Delay(failures);
}

bool Worker::SleepInterruptible(double seconds) {
  std::unique_lock<std::mutex> lock(mu_);
  cv_.wait_for(lock, std::chrono::duration<double>(seconds),
               [&] { return shutdown_.load(); });
  return !shutdown_.load();
}

void Worker::RequestShutdown() {
  shutdown_.store(true);
  std::lock_guard<std::mutex> lock(mu_);
  for (JobContext* ctx : running_) ctx->RequestStop(StopReason::kPreempt);
  cv_.notify_all();
}

absl::Status Worker::Run() {
  MT_LOG(INFO) << "mtworker " << config_.name << " serving queue(s) "
               << absl::StrJoin(config_.queues, ",") << " with "
               << config_.slots << " slot(s) on device " << device_
               << " against " << config_.coordinator;
  ResendJournal();
  std::vector<std::thread> slots;
  for (int i = 0; i < config_.slots; ++i)
    slots.emplace_back([this, i] { SlotLoop(i); });
  for (auto& t : slots) t.join();
  MT_LOG(INFO) << "mtworker " << config_.name << " stopped";
  return absl::OkStatus();
}

void Worker::SlotLoop(int slot) {
  int failures = 0;
  bool warned = false;
  while (!shutdown_.load()) {
    v1::SynchronizeRequest req;
    *req.mutable_worker() = Info(slot);
    req.set_max_wait_ms(config_.idle_wait_ms);
    v1::SynchronizeResponse resp;
    auto ctx = conn_->Context(config_.idle_wait_ms / 1000.0 + 15);
    grpc::Status s = conn_->worker().Synchronize(ctx.get(), req, &resp);
    if (!s.ok()) {
      if (!warned || failures % 10 == 0) {
        MT_LOG(WARNING) << "coordinator " << config_.coordinator
                        << " unavailable (" << s.error_message()
                        << "); retrying with backoff";
        warned = true;
      }
      if (s.error_code() == grpc::StatusCode::UNAUTHENTICATED ||
          s.error_code() == grpc::StatusCode::PERMISSION_DENIED) {
        MT_LOG(ERROR) << "the coordinator rejected this worker's credentials: "
                      << s.error_message() << " (pass --token-file)";
      }
      SleepInterruptible(Backoff(failures++));
      continue;
    }
    if (warned)
      MT_LOG(INFO) << "connected to the coordinator " << config_.coordinator;
    failures = 0;
    warned = false;
    if (resp.has_assignment()) {
      Execute(slot, resp.assignment());
      continue;
    }
    // Idle: call again at next_sync_at (the server already held the call).
    const double wait_s =
        resp.next_sync_at_ms() > 0
            ? std::max(0.0, (resp.next_sync_at_ms() - NowMs()) / 1000.0)
            : 1.0;
    SleepInterruptible(std::min(wait_s, 30.0));
  }
}

void Worker::Execute(int slot, const v1::Assignment& a) {
  const v1::Lease& lease = a.lease();
  const std::string job = lease.job_id();
  json payload;
  try {
    payload = json::parse(a.payload_json().empty() ? "{}" : a.payload_json());
  } catch (const std::exception& e) {
    v1::ReportResultRequest r;
    *r.mutable_lease() = lease;
    r.set_outcome(v1::ReportResultRequest::FAILED);
    r.set_retryable(false);
    r.set_message(std::string("the job payload is not JSON: ") + e.what());
    DeliverResult(r);
    return;
  }
  // A job that demands a device this worker lacks is refused (handed back
  // without consuming a budget, and this slot pauses before pulling again).
  std::string need = payload.value("device", "");
  if (need.empty() && payload.contains("extra") &&
      payload["extra"].is_object()) {
    need = payload["extra"].value("device", "");
  }
  if (need == "cuda" && device_ != "cuda") {
    MT_LOG(WARNING) << "refusing " << job
                    << ": it requires device cuda, this worker has " << device_;
    v1::ReportResultRequest r;
    *r.mutable_lease() = lease;
    r.set_outcome(v1::ReportResultRequest::PREEMPTED);
    r.set_message("refused by " + Info(slot).worker_id() +
                  ": job requires device cuda, worker has " + device_);
    DeliverResult(r);
    SleepInterruptible(30);
    return;
  }
  auto runner = runners_.find(a.kind());
  const std::string work_dir = absl::StrCat(
      config_.cache_dir, "/work/", job);  // per job: resumable across attempts
  (void)MakeDirs(work_dir);
  JobContext ctx(a, payload, work_dir, device_, config_.threads, cache_.get(),
                 conn_);
  if (shutdown_.load()) ctx.RequestStop(StopReason::kPreempt);
  {
    std::lock_guard<std::mutex> lock(mu_);
    running_.push_back(&ctx);
  }
  MT_LOG(INFO) << "slot " << slot << ": running " << v1::JobKind_Name(a.kind())
               << " job " << job << " attempt " << lease.attempt();
  std::atomic<bool> done{false};
  JobOutcome outcome;
  std::thread runner_thread([&] {
    if (runner == runners_.end()) {
      outcome = JobOutcome::Failed(
          absl::UnimplementedError("this mtworker cannot run " +
                                   v1::JobKind_Name(a.kind()) +
                                   " jobs (built without that component)"),
          false);
    } else {
      try {
        outcome = runner->second(ctx);
      } catch (const std::exception& e) {
        outcome = JobOutcome::Failed(
            absl::InternalError(std::string("job crashed: ") + e.what()), true);
      }
    }
    done.store(true);
    std::lock_guard<std::mutex> lock(mu_);
    cv_.notify_all();
  });

  // Heartbeats until the runner ends.
  const double interval_s =
      a.heartbeat_interval_ms() > 0 ? a.heartbeat_interval_ms() / 1000.0 : 10.0;
  int failures = 0;
  auto shutdown_at = std::chrono::steady_clock::time_point::max();
  while (!done.load()) {
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv_.wait_for(lock,
                   std::chrono::duration<double>(failures ? Backoff(failures)
                                                          : interval_s),
                   [&] { return done.load(); });
    }
    if (shutdown_.load() &&
        shutdown_at == std::chrono::steady_clock::time_point::max()) {
      shutdown_at = std::chrono::steady_clock::now() +
                    std::chrono::milliseconds(
                        static_cast<int64_t>(config_.preempt_window_s * 1000));
    }
    if (done.load()) break;
    if (ctx.stop_reason() == StopReason::kLeaseLost)
      continue;  // waiting for the runner
    if (std::chrono::steady_clock::now() > shutdown_at) {
      MT_LOG(WARNING) << job << " did not stop within the preemption window ("
                      << config_.preempt_window_s
                      << " s); reporting PREEMPTED without it";
      break;
    }
    v1::SynchronizeRequest req;
    *req.mutable_worker() = Info(slot);
    *req.mutable_lease() = lease;
    *req.mutable_progress() = ctx.Progress();
    req.set_draining(shutdown_.load());
    v1::SynchronizeResponse resp;
    auto cctx = conn_->Context(15);
    grpc::Status s = conn_->worker().Synchronize(cctx.get(), req, &resp);
    if (IsStaleLease(s)) {
      MT_LOG(WARNING) << "lease on " << job << " lost (" << s.error_message()
                      << "): stopping the job, reporting nothing";
      ctx.RequestStop(StopReason::kLeaseLost);
      continue;
    }
    if (!s.ok()) {
      ++failures;
      MT_LOG(WARNING) << "heartbeat for " << job << " failed ("
                      << s.error_message() << "); the job continues";
      continue;
    }
    failures = 0;
    if (resp.has_stop()) {
      ctx.RequestStop(resp.stop().reason() == v1::Stop::PREEMPT
                          ? StopReason::kPreempt
                          : StopReason::kCancelled);
      ctx.Log("stop requested by the coordinator: " + resp.stop().message());
    }
    // Metrics and logs ride along with the heartbeat.
    auto metrics = ctx.TakeMetrics();
    for (size_t i = 0; i < metrics.size(); i += 5000) {
      v1::ReportMetricsRequest mreq;
      *mreq.mutable_lease() = lease;
      for (size_t j = i; j < std::min(metrics.size(), i + 5000); ++j)
        *mreq.add_metrics() = metrics[j];
      v1::ReportMetricsResponse mresp;
      auto mctx = conn_->Context(15);
      grpc::Status ms = conn_->worker().ReportMetrics(mctx.get(), mreq, &mresp);
      if (IsStaleLease(ms)) ctx.RequestStop(StopReason::kLeaseLost);
    }
    auto logs = ctx.TakeLogs();
    if (!logs.empty()) {
      v1::AppendLogsRequest lreq;
      *lreq.mutable_lease() = lease;
      for (auto& l : logs) lreq.add_lines(std::move(l));
      v1::AppendLogsResponse lresp;
      auto lctx = conn_->Context(15);
      (void)conn_->worker().AppendLogs(lctx.get(), lreq, &lresp);
    }
  }
  const bool runner_finished = done.load();
  if (!runner_finished) {
    runner_thread.detach();  // preemption window over: the process exits soon
  } else {
    runner_thread.join();
  }
  {
    std::lock_guard<std::mutex> lock(mu_);
    running_.erase(std::remove(running_.begin(), running_.end(), &ctx),
                   running_.end());
  }
  if (ctx.stop_reason() == StopReason::kLeaseLost) {
    MT_LOG(WARNING) << job << " attempt " << lease.attempt()
                    << " abandoned (lease no longer ours)";
    return;
  }
  if (!runner_finished) {
    outcome = JobOutcome();
    outcome.outcome = v1::ReportResultRequest::PREEMPTED;
    outcome.message =
        "worker shutting down; no checkpoint within the preemption window";
  }
  // Flush what is left of metrics/logs before the result.
  auto metrics = ctx.TakeMetrics();
  if (!metrics.empty()) {
    v1::ReportMetricsRequest mreq;
    *mreq.mutable_lease() = lease;
    for (auto& m : metrics) *mreq.add_metrics() = m;
    v1::ReportMetricsResponse mresp;
    auto mctx = conn_->Context(15);
    (void)conn_->worker().ReportMetrics(mctx.get(), mreq, &mresp);
  }
  auto logs = ctx.TakeLogs();
  logs.push_back("attempt ended: " +
                 v1::ReportResultRequest::Outcome_Name(outcome.outcome) +
                 (outcome.message.empty() ? "" : ": " + outcome.message));
  {
    v1::AppendLogsRequest lreq;
    *lreq.mutable_lease() = lease;
    for (auto& l : logs) lreq.add_lines(std::move(l));
    v1::AppendLogsResponse lresp;
    auto lctx = conn_->Context(15);
    (void)conn_->worker().AppendLogs(lctx.get(), lreq, &lresp);
  }
  v1::ReportResultRequest r;
  *r.mutable_lease() = lease;
  r.set_outcome(outcome.outcome);
  r.set_retryable(outcome.retryable);
  r.set_message(outcome.message);
  for (const auto& o : outcome.outputs) *r.add_outputs() = o;
  for (const auto& v : outcome.results) *r.add_results() = v;
  r.set_summary_json(outcome.summary.dump());
  json provenance = BuildProvenance().ToJson();
  provenance["device"] = device_;
  provenance["job_threads"] = config_.threads;
  r.set_provenance_json(provenance.dump());
  DeliverResult(r);
  MT_LOG(INFO) << "slot " << slot << ": " << job << " attempt "
               << lease.attempt() << " -> "
               << v1::ReportResultRequest::Outcome_Name(outcome.outcome)
               << (outcome.message.empty() ? "" : ": " + outcome.message);
  if (outcome.outcome == v1::ReportResultRequest::SUCCEEDED)
    (void)RemoveAll(work_dir);
}

void Worker::DeliverResult(const v1::ReportResultRequest& req) {
  const std::string path =
      absl::StrCat(config_.cache_dir, "/journal/", req.lease().job_id(), ".",
                   req.lease().attempt(), ".result");
  std::string wire;
  req.SerializeToString(&wire);
  (void)WriteFileAtomic(path, wire);
  // During shutdown keep trying for a while (the coordinator may be the one
  // restarting), then leave the journal for the next start.
  const auto give_up =
      std::chrono::steady_clock::now() + std::chrono::seconds(60);
  for (int attempt = 0;; ++attempt) {
    v1::ReportResultResponse resp;
    auto ctx = conn_->Context(30);
    grpc::Status s = conn_->worker().ReportResult(ctx.get(), req, &resp);
    if (s.ok()) {
      ::unlink(path.c_str());
      return;
    }
    if (IsStaleLease(s) || s.error_code() == grpc::StatusCode::NOT_FOUND ||
        s.error_code() == grpc::StatusCode::INVALID_ARGUMENT) {
      MT_LOG(WARNING) << "result of " << req.lease().job_id() << " attempt "
                      << req.lease().attempt()
                      << " rejected: " << s.error_message();
      ::unlink(path.c_str());
      return;
    }
    if (shutdown_.load() && std::chrono::steady_clock::now() > give_up) {
      MT_LOG(WARNING) << "result of " << req.lease().job_id()
                      << " not acknowledged; kept in " << path
                      << " for the next start";
      return;
    }
    const double wait = Backoff(attempt);
    if (attempt % 5 == 0) {
      MT_LOG(WARNING) << "reporting " << req.lease().job_id() << " failed ("
                      << s.error_message() << "); retrying in " << wait << " s";
    }
    std::this_thread::sleep_for(std::chrono::duration<double>(wait));
  }
}

void Worker::ResendJournal() {
  const std::string dir = config_.cache_dir + "/journal";
  DIR* d = ::opendir(dir.c_str());
  if (d == nullptr) return;
  std::vector<std::string> files;
  while (dirent* e = ::readdir(d)) {
    const std::string n = e->d_name;
    if (absl::EndsWith(n, ".result")) files.push_back(dir + "/" + n);
  }
  ::closedir(d);
  for (const auto& f : files) {
    auto wire = ReadFile(f);
    v1::ReportResultRequest req;
    if (!wire.ok() || !req.ParseFromString(*wire)) {
      ::unlink(f.c_str());
      continue;
    }
    MT_LOG(INFO) << "re-sending the journalled result of "
                 << req.lease().job_id();
    DeliverResult(req);
  }
}

}  // namespace mtmarl::worker
