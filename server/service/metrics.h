// File: server/service/metrics.h
//
// Prometheus metrics of mtcoord (prometheus-cpp), served on /metrics by an
// optional pull Exposer: queue depths, jobs by state, live workers, RPC
// latency histograms and error counts, leases expired. Thread-safe.
#ifndef MTMARL_SERVER_SERVICE_METRICS_H_
#define MTMARL_SERVER_SERVICE_METRICS_H_

#include <map>
#include <memory>
#include <mutex>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace prometheus {
class Registry;
class Exposer;
class Histogram;
class Counter;
class Gauge;
template <typename T>
class Family;
}  // namespace prometheus

namespace mtmarl::service {

class CoordMetrics {
 public:
  CoordMetrics();
  ~CoordMetrics();
  // Starts serving /metrics on `address` (host:port; port 0 picks a free
  // one). Empty = no exposer.
  absl::Status Expose(const std::string& address);
  // "host:port" /metrics is served on (the port picked for port 0); empty
  // when not exposed.
  const std::string& address() const { return address_; }
  void ObserveRpc(const std::string& method, int code, double seconds);
  void SetJobs(const std::map<std::string, int64_t>& by_state);
  void SetQueueDepth(const std::map<std::string, int64_t>& by_queue);
  void SetWorkersAlive(int64_t n);
  void AddLeasesExpired(int64_t n);
  // Text exposition of the registry (for tests and `mtcoord` debugging).
  std::string Render() const;

 private:
  std::shared_ptr<prometheus::Registry> registry_;
  std::unique_ptr<prometheus::Exposer> exposer_;
  std::string address_;
  prometheus::Family<prometheus::Histogram>* rpc_latency_;
  prometheus::Family<prometheus::Counter>* rpc_total_;
  prometheus::Family<prometheus::Gauge>* jobs_;
  prometheus::Family<prometheus::Gauge>* queue_depth_;
  prometheus::Gauge* workers_alive_;
  prometheus::Counter* leases_expired_;
  std::mutex mu_;
  std::map<std::string, prometheus::Histogram*> latency_by_method_;
  std::map<std::string, prometheus::Counter*> total_by_key_;
};

}  // namespace mtmarl::service

#endif  // MTMARL_SERVER_SERVICE_METRICS_H_
