// coord_bench: load benchmark of mtcoord against a real in-process server
// (real gRPC on 127.0.0.1, real SQLite file in a temp dir).
//
//   coord_bench [--workers 200] [--seconds 10] [--channels 8] [--results
//   100000] [--phases submit,ping,heartbeat,paced,query] [--rate 5000]
//
// 1. Submit of a ~10k-job sweep (5400 cells: 5400 train + 5400 eval + 15
// collect).
// 2. Raw gRPC floor ("ping"): the same N client threads over the same
//    channels call an empty unary RPC (bench/coord/ping.proto, a bench-only
//    service) on a trivial sync server of this process built with the
//    coordinator's thread settings (ConfigureServerThreads).
// 3. N simulated workers each hold a lease and heartbeat (Synchronize with the
//    lease) in a closed loop: RPC/s, p50/p99/max latency, CPU per RPC, and
//    the ratio to the floor. "paced": the same two at a fixed offered rate
//    (--rate, open loop, latency from the scheduled send time), the reading
//    of "p99 at >= 5k RPC/s": a closed loop of 200 clients cannot have a p99
//    under 20 ms below 10k RPC/s (Little's law), a paced one can.
// 4. QueryResults over --results result rows (seeded directly into the index
//    with the server stopped), default group-by and by-task.
// Targets (issue): >= 5k RPC/s with p99 < 20 ms on 2 cores; submit < 2 s;
// query < 200 ms. Note that the simulated workers run on the same cores.
#include <sqlite3.h>
#include <sys/resource.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <string>
#include <thread>
#include <vector>

#include "CLI/CLI.hpp"
#include "absl/synchronization/mutex.h"
#include "common/file_util.h"
#include "common/logging.h"
#include "grpcpp/grpcpp.h"
#include "ping.grpc.pb.h"
#include "rpc/client.h"
#include "server/service/server.h"
#include "server/sweep/sweep.h"
#include "server/sweep/task_catalog.h"

namespace {

using Clock = std::chrono::steady_clock;

const mtmarl::sweep::TaskCatalog& Catalog() {
  static const mtmarl::sweep::StaticTaskCatalog catalog({
      {"lbf/8x8-2p-2f", "train"},
      {"lbf/10x10-3p-3f", "train"},
      {"lbf/15x15-3p-5f", "train"},
      {"lbf/15x15-4p-5f", "train"},
      {"lbf/16x16-5p-6f", "train"},
      {"lbf/12x12-4p-5f", "test"},
      {"lbf/14x14-3p-3f", "test"},
      {"lbf/17x17-6p-8f", "test"},
      {"lbf/17x17-8p-10f", "test"},
  });
  return catalog;
}

const char* kBigSweep = R"(name: bench-10k
env: lbf
algorithms: [oryx, cql, bc]
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
train_tasks:
  pool: [8x8-2p-2f, 10x10-3p-3f, 15x15-3p-5f, 15x15-4p-5f, 16x16-5p-6f]
  counts: [1, 2, 3, 4, 5]
dataset: {rollouts: [122, 244, 610], quality: all}
model: {embed_dim: [64, 128, 256, 512], heads: 4, blocks: 1}
grid: {train.lr: [1e-3, 3e-4, 1e-4]}
)";

std::string LoadSweep(int n) {
  std::string s =
      "name: bench-load\nenv: lbf\nalgorithms: [oryx]\ntrain_tasks: "
      "[8x8-2p-2f]\n"
      "dataset:\n  rollouts: [";
  for (int i = 1; i <= n; ++i) s += (i > 1 ? ", " : "") + std::to_string(i);
  return s + "]\n";
}

double Percentile(std::vector<double>& v, double p) {
  if (v.empty()) return 0;
  size_t k = static_cast<size_t>(p * (v.size() - 1));
  std::nth_element(v.begin(), v.begin() + k, v.end());
  return v[k];
}

double CpuSeconds() {
  return static_cast<double>(std::clock()) / CLOCKS_PER_SEC;
}

// Result of one closed-loop load phase.
struct LoadStats {
  size_t rpcs = 0;
  double elapsed_s = 0, cpu_s = 0;
  double p50 = 0, p99 = 0, max = 0;
  int64_t errors = 0;
  double rps() const { return rpcs / std::max(1e-9, elapsed_s); }
  double cpu_us() const { return 1e6 * cpu_s / std::max<size_t>(1, rpcs); }
};

// The statistics of one load phase that began at `start` (CPU clock `cpu0`),
// from every worker's latencies in ms.
LoadStats Collect(Clock::time_point start, double cpu0,
                  const std::vector<std::vector<double>>& lat, int64_t errors) {
  LoadStats st;
  st.elapsed_s = std::chrono::duration<double>(Clock::now() - start).count();
  st.cpu_s = CpuSeconds() - cpu0;
  std::vector<double> all;
  for (const auto& v : lat) all.insert(all.end(), v.begin(), v.end());
  st.rpcs = all.size();
  st.p50 = Percentile(all, 0.50);
  st.p99 = Percentile(all, 0.99);
  st.max = all.empty() ? 0 : *std::max_element(all.begin(), all.end());
  st.errors = errors;
  return st;
}

// `workers` threads each call `call(i)` (true = OK) in a closed loop for
// `seconds`.
template <typename F>
LoadStats RunClosedLoop(int workers, int seconds, F call) {
  std::atomic<bool> stop{false};
  std::atomic<int64_t> errors{0};
  std::vector<std::vector<double>> lat(workers);
  std::vector<std::thread> threads;
  const auto start = Clock::now();
  const double cpu0 = CpuSeconds();
  for (int i = 0; i < workers; ++i) {
    threads.emplace_back([&, i] {
      lat[i].reserve(100000);
      while (!stop.load(std::memory_order_relaxed)) {
        auto c0 = Clock::now();
        const bool ok = call(i);
        lat[i].push_back(
            std::chrono::duration<double, std::milli>(Clock::now() - c0)
                .count());
        if (!ok) errors.fetch_add(1);
      }
    });
  }
  std::this_thread::sleep_for(std::chrono::seconds(seconds));
  stop = true;
  for (auto& t : threads) t.join();
  return Collect(start, cpu0, lat, errors.load());
}

// Open loop: `workers` threads each call `call(i)` on a fixed schedule so
// that all of them together offer `rate` calls/s for `seconds`. Latency is
// measured from the scheduled start (a late call counts its wait: no
// coordinated omission).
template <typename F>
LoadStats RunPaced(int workers, int seconds, double rate, F call) {
  std::atomic<int64_t> errors{0};
  std::vector<std::vector<double>> lat(workers);
  std::vector<std::thread> threads;
  const auto start = Clock::now() + std::chrono::milliseconds(50);
  const auto end = start + std::chrono::seconds(seconds);
  const auto interval = std::chrono::duration_cast<Clock::duration>(
      std::chrono::duration<double>(workers / rate));
  const double cpu0 = CpuSeconds();
  for (int i = 0; i < workers; ++i) {
    threads.emplace_back([&, i] {
      lat[i].reserve(static_cast<size_t>(rate * seconds / workers) + 16);
      auto next = start + interval * i / workers;
      while (next < end) {
        std::this_thread::sleep_until(next);
        const bool ok = call(i);
        lat[i].push_back(
            std::chrono::duration<double, std::milli>(Clock::now() - next)
                .count());
        if (!ok) errors.fetch_add(1);
        next += interval;
      }
    });
  }
  for (auto& t : threads) t.join();
  return Collect(start, cpu0, lat, errors.load());
}

void PrintStats(const char* what, int workers, const LoadStats& st) {
  std::printf(
      "%s: %d workers, %zu RPCs in %.1f s = %.0f RPC/s; p50 %.2f ms, "
      "p99 %.2f ms, max %.1f ms; errors %lld; %.0f us CPU per RPC\n",
      what, workers, st.rpcs, st.elapsed_s, st.rps(), st.p50, st.p99, st.max,
      static_cast<long long>(st.errors), st.cpu_us());
}

// The bench-only empty unary RPC.
class PingService final : public mtmarl::bench::Ping::Service {
  grpc::Status Ping(grpc::ServerContext*, const mtmarl::bench::Empty*,
                    mtmarl::bench::Empty*) override {
    return grpc::Status::OK;
  }
};

// Raw gRPC floor: a trivial sync server with the coordinator's thread
// settings, `workers` client threads over `channels` channels; closed loop,
// or open loop at `rate` RPC/s when rate > 0.
LoadStats RunPingFloor(const mtmarl::service::ServerConfig& config, int workers,
                       int seconds, int channels, double rate = 0) {
  PingService service;
  grpc::ServerBuilder builder;
  int port = 0;
  builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(),
                           &port);
  mtmarl::service::ConfigureServerThreads(config, &builder);
  builder.RegisterService(&service);
  auto server = builder.BuildAndStart();
  if (!server || port == 0) {
    std::fprintf(stderr, "ping server did not start\n");
    return {};
  }
  std::vector<std::unique_ptr<mtmarl::bench::Ping::Stub>> stubs;
  for (int i = 0; i < channels; ++i) {
    // Same channel arguments as rpc::Client (one per channel).
    stubs.push_back(mtmarl::bench::Ping::NewStub(grpc::CreateCustomChannel(
        "127.0.0.1:" + std::to_string(port), grpc::InsecureChannelCredentials(),
        mtmarl::rpc::ChannelArgumentsFor(mtmarl::rpc::Config()))));
  }
  auto ping = [&](int i) {
    grpc::ClientContext ctx;
    ctx.set_deadline(std::chrono::system_clock::now() +
                     std::chrono::seconds(60));
    mtmarl::bench::Empty req, resp;
    return stubs[i % channels]->Ping(&ctx, req, &resp).ok();
  };
  LoadStats st = rate > 0 ? RunPaced(workers, seconds, rate, ping)
                          : RunClosedLoop(workers, seconds, ping);
  server->Shutdown();
  return st;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"coord_bench: mtcoord load benchmark"};
  int workers = 200, seconds = 10, channels = 8, results = 100000;
  app.add_option("--workers", workers,
                 "simulated workers (each holds one lease)");
  app.add_option("--seconds", seconds, "heartbeat phase duration");
  app.add_option("--channels", channels, "gRPC channels shared by the workers");
  app.add_option("--results", results, "result rows for the query phase");
  std::string phases = "submit,ping,heartbeat,paced,query";
  app.add_option("--phases", phases,
                 "comma-separated subset of submit,ping,heartbeat,paced,query "
                 "(query needs submit; paced runs ping and heartbeats open "
                 "loop at --rate)");
  double rate = 5000;
  app.add_option("--rate", rate,
                 "offered RPC/s of all workers together in the paced phase");
  mtmarl::service::ServerConfig defaults;
  int min_pollers = defaults.min_pollers, max_pollers = defaults.max_pollers;
  app.add_option("--min-pollers", min_pollers,
                 "gRPC sync-server min pollers (coordinator and ping floor)");
  app.add_option("--max-pollers", max_pollers,
                 "gRPC sync-server max pollers (coordinator and ping floor)");
  bool no_group_commit = false, deadlock_detection = false;
  app.add_flag("--no-group-commit", no_group_commit,
               "one SQLite transaction per heartbeat (the old behaviour)");
  app.add_flag("--absl-deadlock-detection", deadlock_detection,
               "keep Abseil's Mutex deadlock detection on (Debian default)");
  CLI11_PARSE(app, argc, argv);
  auto has = [&](const char* p) {
    return ("," + phases + ",").find(std::string(",") + p + ",") !=
           std::string::npos;
  };
  mtmarl::SetMinLogLevel(mtmarl::LogLevel::kWarning);
  // As mtcoord does: Debian's Abseil is built with Mutex deadlock detection
  // on, which takes a global lock around every absl::Mutex (gRPC's) lock.
  if (!deadlock_detection) {
    absl::SetMutexDeadlockDetectionMode(absl::OnDeadlockCycle::kIgnore);
  }

  auto dir = mtmarl::MakeTempDir("coord_bench");
  if (!dir.ok()) {
    std::fprintf(stderr, "%s\n", std::string(dir.status().message()).c_str());
    return 1;
  }
  mtmarl::service::ServerConfig config;
  config.data_dir = *dir + "/data";
  config.listen = "127.0.0.1:0";
  config.catalog = &Catalog();
  config.heartbeat_interval_ms = 10000;
  config.lease_ttl_ms = 600000;  // no expiries during the run
  config.long_poll_ms = 0;
  config.min_pollers = min_pollers;
  config.max_pollers = max_pollers;
  config.group_commit = !no_group_commit;
  auto server = mtmarl::service::CoordServer::Start(config);
  if (!server.ok()) {
    std::fprintf(stderr, "start: %s\n",
                 std::string(server.status().message()).c_str());
    return 1;
  }
  auto make_client = [&](const std::string& addr) {
    mtmarl::rpc::Config cc;
    cc.address = addr;
    cc.deadline_s = 60;
    return *mtmarl::rpc::Client::Create(cc);
  };
  std::string addr = (*server)->address();
  auto client = make_client(addr);

  // ---- 1. submit a ~10k-job sweep (expansion alone first, as mtctl --dry-run
  // does)
  if (has("submit")) {
    auto e0 = Clock::now();
    const double ecpu0 = CpuSeconds();
    auto expanded =
        mtmarl::sweep::ParseAndExpandSweep(kBigSweep, "bench.yaml", Catalog());
    const double expand_cpu = CpuSeconds() - ecpu0;
    const double expand_s =
        std::chrono::duration<double>(Clock::now() - e0).count();
    std::printf("expand (client-side): %zu jobs in %.3f s (%.3f s CPU)\n",
                expanded.ok() ? expanded->jobs.size() : 0, expand_s,
                expand_cpu);
    mtmarl::v1::SubmitRequest req;
    req.set_spec_yaml(kBigSweep);
    req.set_max_listed(10);
    auto t0 = Clock::now();
    const double cpu0 = CpuSeconds();
    struct rusage ru0, ru1;
    getrusage(RUSAGE_SELF, &ru0);
    auto sub = client->Submit(req);
    getrusage(RUSAGE_SELF, &ru1);
    const double submit_cpu = CpuSeconds() - cpu0;
    const double submit_s =
        std::chrono::duration<double>(Clock::now() - t0).count();
    // Where the wall time goes beyond CPU: waiting for a core (involuntary
    // switches: other load on the machine) or blocking (voluntary: I/O,
    // locks, the RPC itself), and the file blocks written.
    std::printf(
        "submit detail: CPU %.0f %% of wall; context switches %ld voluntary, "
        "%ld involuntary; %ld blocks written\n",
        100 * submit_cpu / std::max(1e-9, submit_s),
        ru1.ru_nvcsw - ru0.ru_nvcsw, ru1.ru_nivcsw - ru0.ru_nivcsw,
        ru1.ru_oublock - ru0.ru_oublock);
    if (!sub.ok()) {
      std::fprintf(stderr, "submit: %s\n",
                   std::string(sub.status().message()).c_str());
      return 1;
    }
    const int submit_jobs = sub->new_jobs();
    t0 = Clock::now();
    auto resub = client->Submit(req);
    const double resubmit_s =
        std::chrono::duration<double>(Clock::now() - t0).count();
    std::printf(
        "submit: %d jobs (%d cells) in %.3f s wall, %.3f s CPU "
        "(client+server); "
        "idempotent re-submit (%d new) in %.3f s\n",
        submit_jobs, sub->num_cells(), submit_s, submit_cpu,
        resub.ok() ? resub->new_jobs() : -1, resubmit_s);
  }

  // ---- 2. raw gRPC floor: empty unary RPC, same threads and channels
  LoadStats floor, floor_paced;
  if (has("ping")) {
    floor = RunPingFloor(config, workers, seconds, channels);
    PrintStats("ping floor", workers, floor);
  }
  if (has("paced")) {
    floor_paced = RunPingFloor(config, workers, seconds, channels, rate);
    PrintStats("ping floor paced", workers, floor_paced);
  }

  // ---- 3. heartbeat load
  if (has("heartbeat") || has("paced")) {
    mtmarl::v1::SubmitRequest load;
    load.set_spec_yaml(LoadSweep(workers));
    if (auto r = client->Submit(load); !r.ok()) {
      std::fprintf(stderr, "load submit: %s\n",
                   std::string(r.status().message()).c_str());
      return 1;
    }
    std::vector<std::shared_ptr<mtmarl::rpc::Client>> pool;
    for (int i = 0; i < channels; ++i) pool.push_back(make_client(addr));
    // Each worker claims one lease first (collect jobs of bench-load and
    // bench-10k).
    std::vector<mtmarl::v1::SynchronizeRequest> reqs(workers);
    std::vector<double> claim_ms;
    for (int i = 0; i < workers; ++i) {
      mtmarl::v1::SynchronizeRequest& s = reqs[i];
      s.mutable_worker()->set_worker_id("bench-" + std::to_string(i));
      s.mutable_worker()->add_queues("cpu");
      auto c0 = Clock::now();
      auto r = pool[i % channels]->Synchronize(s);
      claim_ms.push_back(
          std::chrono::duration<double, std::milli>(Clock::now() - c0).count());
      if (!r.ok() || !r->has_assignment()) {
        std::fprintf(stderr, "worker %d got no lease: %s\n", i,
                     r.ok() ? r->DebugString().c_str()
                            : std::string(r.status().message()).c_str());
        return 1;
      }
      *s.mutable_lease() = r->assignment().lease();
    }
    std::vector<int64_t> steps(workers, 0);
    auto beat = [&](int i) {
      mtmarl::v1::SynchronizeRequest& s = reqs[i];
      s.mutable_progress()->set_step(++steps[i]);
      auto r = pool[i % channels]->Synchronize(s);
      return r.ok() && r->has_continue_();
    };
    if (has("paced")) {
      LoadStats paced = RunPaced(workers, seconds, rate, beat);
      PrintStats("heartbeats paced", workers, paced);
      if (floor_paced.rpcs > 0) {
        std::printf(
            "paced at %.0f RPC/s offered: heartbeat p50 %.2f / p99 %.2f ms vs "
            "ping floor p50 %.2f / p99 %.2f ms; CPU %.0f vs %.0f us per RPC "
            "(ratio %.2f)\n",
            rate, paced.p50, paced.p99, floor_paced.p50, floor_paced.p99,
            paced.cpu_us(), floor_paced.cpu_us(),
            paced.cpu_us() / std::max(1e-9, floor_paced.cpu_us()));
      }
    }
    LoadStats hb;
    if (has("heartbeat")) hb = RunClosedLoop(workers, seconds, beat);
    if (hb.rpcs > 0) {
      std::printf(
          "heartbeats: %d workers, %zu RPCs in %.1f s = %.0f RPC/s; p50 %.2f "
          "ms, "
          "p99 %.2f ms, "
          "max %.1f ms; errors %lld; claim p50 %.2f ms\n",
          workers, hb.rpcs, hb.elapsed_s, hb.rps(), hb.p50, hb.p99, hb.max,
          static_cast<long long>(hb.errors), Percentile(claim_ms, 0.5));
      // Load-independent view: CPU seconds per RPC of this process (server and
      // simulated clients together) and the rate two dedicated cores would
      // sustain at that cost.
      std::printf(
          "heartbeats: %.0f us CPU per RPC (client+server) -> ~%.0f RPC/s on 2 "
          "dedicated "
          "cores\n",
          hb.cpu_us(), 2e6 / std::max(1e-9, hb.cpu_us()));
      if (floor.rpcs > 0) {
        std::printf(
            "heartbeat vs ping floor: %.0f vs %.0f RPC/s (ratio %.2f), p99 "
            "%.2f "
            "vs "
            "%.2f ms, CPU %.0f vs %.0f us per RPC (ratio %.2f)\n",
            hb.rps(), floor.rps(), hb.rps() / std::max(1e-9, floor.rps()),
            hb.p99, floor.p99, hb.cpu_us(), floor.cpu_us(),
            hb.cpu_us() / std::max(1e-9, floor.cpu_us()));
      }
    }
  }

  // ---- 4. results query over `results` rows (seeded with the server stopped)
  if (!has("query") || !has("submit")) {
    (*server)->Shutdown();
    mtmarl::RemoveAll(*dir).IgnoreError();
    return 0;
  }
  (*server)->Shutdown();
  server->reset();
  {
    sqlite3* db = nullptr;
    sqlite3_open((config.data_dir + "/index.db").c_str(), &db);
    sqlite3_exec(db, "BEGIN", nullptr, nullptr, nullptr);
    sqlite3_stmt* jobs = nullptr;
    sqlite3_prepare_v2(db, "SELECT id FROM jobs WHERE kind='eval' ORDER BY seq",
                       -1, &jobs, nullptr);
    std::vector<std::string> evals;
    while (sqlite3_step(jobs) == SQLITE_ROW) {
      evals.emplace_back(
          reinterpret_cast<const char*>(sqlite3_column_text(jobs, 0)));
    }
    sqlite3_finalize(jobs);
    sqlite3_stmt* ins = nullptr;
    sqlite3_prepare_v2(
        db,
        "INSERT INTO results(job_id, task, split, metric, value, episodes, "
        "attempt) VALUES (?1, ?2, ?3, ?4, ?5, 320, 1)",
        -1, &ins, nullptr);
    const char* tasks[] = {
        "lbf/8x8-2p-2f",   "lbf/10x10-3p-3f", "lbf/15x15-3p-5f",
        "lbf/15x15-4p-5f", "lbf/16x16-5p-6f", "lbf/12x12-4p-5f",
        "lbf/14x14-3p-3f", "lbf/17x17-6p-8f", "lbf/17x17-8p-10f"};
    const char* metrics[] = {"return", "return_std", "success"};
    int n = 0;
    uint64_t x = 12345;
    for (size_t e = 0; n < results && e < evals.size(); ++e) {
      for (int t = 0; t < 9 && n < results; ++t) {
        for (int m = 0; m < 3 && n < results; ++m, ++n) {
          x = x * 6364136223846793005ULL + 1442695040888963407ULL;
          sqlite3_bind_text(ins, 1, evals[e].c_str(), -1, SQLITE_TRANSIENT);
          sqlite3_bind_text(ins, 2, tasks[t], -1, SQLITE_STATIC);
          sqlite3_bind_text(ins, 3, t < 5 ? "train" : "test", -1,
                            SQLITE_STATIC);
          sqlite3_bind_text(ins, 4, metrics[m], -1, SQLITE_STATIC);
          sqlite3_bind_double(ins, 5, static_cast<double>(x >> 11) * 0x1.0p-53);
          sqlite3_step(ins);
          sqlite3_reset(ins);
        }
      }
    }
    sqlite3_finalize(ins);
    sqlite3_exec(db, "COMMIT", nullptr, nullptr, nullptr);
    sqlite3_close(db);
    std::printf("seeded %d result rows over %zu eval jobs\n", n, evals.size());
  }
  server = mtmarl::service::CoordServer::Start(config);
  if (!server.ok()) {
    std::fprintf(stderr, "restart: %s\n",
                 std::string(server.status().message()).c_str());
    return 1;
  }
  client = make_client((*server)->address());
  auto time_query = [&](const mtmarl::v1::QueryResultsRequest& q,
                        const char* what) {
    std::vector<double> ms, cpu;
    int rows = 0;
    int64_t scanned = 0;
    for (int i = 0; i < 5; ++i) {
      mtmarl::v1::QueryResultsResponse resp;
      auto c0 = Clock::now();
      const double q0 = CpuSeconds();
      auto st = client->Call(&mtmarl::v1::Coordinator::Stub::QueryResults, q,
                             &resp, "QueryResults", 60);
      ms.push_back(
          std::chrono::duration<double, std::milli>(Clock::now() - c0).count());
      cpu.push_back(1e3 * (CpuSeconds() - q0));
      if (!st.ok()) {
        std::fprintf(stderr, "query: %s\n", std::string(st.message()).c_str());
        return;
      }
      rows = resp.rows_size();
      scanned = resp.values_scanned();
    }
    std::printf(
        "query %-34s %6d groups from %7lld values: median %.1f ms wall "
        "(max %.1f), %.1f ms CPU\n",
        what, rows, static_cast<long long>(scanned), Percentile(ms, 0.5),
        *std::max_element(ms.begin(), ms.end()), Percentile(cpu, 0.5));
  };
  mtmarl::v1::QueryResultsRequest q;
  q.set_sweep("bench-10k");
  time_query(q, "(all metrics, group-by all but seed)");
  q.set_metric("return");
  q.set_split("test");
  time_query(q, "(return on test, group-by default)");
  q.set_by_task(true);
  time_query(q, "(return on test, by task)");
  q.Clear();
  q.set_sweep("bench-10k");
  q.set_raw(true);
  q.set_limit(200000);
  time_query(q, "(raw rows)");
  (*server)->Shutdown();
  mtmarl::RemoveAll(*dir).IgnoreError();
  return 0;
}
