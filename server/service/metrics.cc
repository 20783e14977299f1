#include "server/service/metrics.h"

#include <prometheus/counter.h>
#include <prometheus/exposer.h>
#include <prometheus/gauge.h>
#include <prometheus/histogram.h>
#include <prometheus/registry.h>
#include <prometheus/text_serializer.h>

#include "absl/strings/str_cat.h"

namespace mtmarl::service {

CoordMetrics::CoordMetrics()
    : registry_(std::make_shared<prometheus::Registry>()) {
  rpc_latency_ = &prometheus::BuildHistogram()
                      .Name("mtcoord_rpc_duration_seconds")
                      .Help("RPC handling time by method")
                      .Register(*registry_);
  rpc_total_ = &prometheus::BuildCounter()
                    .Name("mtcoord_rpcs_total")
                    .Help("RPCs handled by method and status code")
                    .Register(*registry_);
  jobs_ = &prometheus::BuildGauge()
               .Name("mtcoord_jobs")
               .Help("Jobs by state")
               .Register(*registry_);
  queue_depth_ = &prometheus::BuildGauge()
                      .Name("mtcoord_queue_depth")
                      .Help("Leasable (QUEUED, not paused) jobs by queue")
                      .Register(*registry_);
  workers_alive_ = &prometheus::BuildGauge()
                        .Name("mtcoord_workers_alive")
                        .Help("Workers seen within one lease TTL")
                        .Register(*registry_)
                        .Add({});
  leases_expired_ =
      &prometheus::BuildCounter()
           .Name("mtcoord_leases_expired_total")
           .Help("Leases that expired without heartbeat (attempt LOST)")
           .Register(*registry_)
           .Add({});
  for (const char* s :
       {"BLOCKED", "QUEUED", "LEASED", "RUNNING", "CANCELLING", "SUCCEEDED",
        "FAILED", "CANCELLED", "UPSTREAM_FAILED"}) {
    jobs_->Add({{"state", s}}).Set(0);
  }
  for (const char* q : {"gpu", "cpu"}) queue_depth_->Add({{"queue", q}}).Set(0);
}

CoordMetrics::~CoordMetrics() = default;

absl::Status CoordMetrics::Expose(const std::string& address) {
  if (address.empty()) return absl::OkStatus();
  try {
    exposer_ = std::make_unique<prometheus::Exposer>(address);
    exposer_->RegisterCollectable(registry_);
  } catch (const std::exception& e) {
    return absl::UnavailableError(
        absl::StrCat("cannot serve /metrics on ", address, ": ", e.what()));
  }
  // The bound port (the one picked when `address` asks for port 0).
  const std::vector<int> ports = exposer_->GetListeningPorts();
  const size_t colon = address.rfind(':');
  address_ = ports.empty() || colon == std::string::npos
                 ? address
                 : absl::StrCat(address.substr(0, colon + 1), ports.front());
  return absl::OkStatus();
}

void CoordMetrics::ObserveRpc(const std::string& method, int code,
                              double seconds) {
  prometheus::Histogram* h;
  prometheus::Counter* c;
  {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = latency_by_method_.find(method);
    if (it == latency_by_method_.end()) {
      static const prometheus::Histogram::BucketBoundaries kBuckets = {
          0.0005, 0.001, 0.0025, 0.005, 0.01, 0.02, 0.05, 0.1,
          0.25,   0.5,   1,      2.5,   5,    10,   30};
      it = latency_by_method_
               .emplace(method,
                        &rpc_latency_->Add({{"method", method}}, kBuckets))
               .first;
    }
    h = it->second;
    const std::string key = absl::StrCat(method, "/", code);
    auto ct = total_by_key_.find(key);
    if (ct == total_by_key_.end()) {
      ct = total_by_key_
               .emplace(key, &rpc_total_->Add({{"method", method},
                                               {"code", std::to_string(code)}}))
               .first;
    }
    c = ct->second;
  }
  h->Observe(seconds);
  c->Increment();
}

void CoordMetrics::SetJobs(const std::map<std::string, int64_t>& by_state) {
  for (const char* s :
       {"BLOCKED", "QUEUED", "LEASED", "RUNNING", "CANCELLING", "SUCCEEDED",
        "FAILED", "CANCELLED", "UPSTREAM_FAILED"}) {
    auto it = by_state.find(s);
    jobs_->Add({{"state", s}})
        .Set(it == by_state.end() ? 0 : static_cast<double>(it->second));
  }
}

void CoordMetrics::SetQueueDepth(
    const std::map<std::string, int64_t>& by_queue) {
  for (const char* q : {"gpu", "cpu"}) {
    auto it = by_queue.find(q);
    queue_depth_->Add({{"queue", q}})
        .Set(it == by_queue.end() ? 0 : static_cast<double>(it->second));
  }
}

void CoordMetrics::SetWorkersAlive(int64_t n) {
  workers_alive_->Set(static_cast<double>(n));
}

void CoordMetrics::AddLeasesExpired(int64_t n) {
  if (n > 0) leases_expired_->Increment(static_cast<double>(n));
}

std::string CoordMetrics::Render() const {
  prometheus::TextSerializer serializer;
  return serializer.Serialize(registry_->Collect());
}

}  // namespace mtmarl::service
