// coord_bench: load benchmark of mtcoord against a real in-process server
// (real gRPC on 127.0.0.1, real SQLite file in a temp dir).
//
//   coord_bench [--workers 200] [--seconds 10] [--channels 8] [--results
//   100000]
//
// 1. Submit of a ~10k-job sweep (5400 cells: 5400 train + 5400 eval + 15
// collect).
// 2. N simulated workers each hold a lease and heartbeat (Synchronize with the
//    lease) in a closed loop: RPC/s, p50/p99/max latency.
// 3. QueryResults over --results result rows (seeded directly into the index
//    with the server stopped), default group-by and by-task.
// Targets (issue): >= 5k RPC/s with p99 < 20 ms on 2 cores; submit < 2 s;
// query < 200 ms. Note that the simulated workers run on the same cores.
#include <sqlite3.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <string>
#include <thread>
#include <vector>

#include "CLI/CLI.hpp"
#include "envs/common/file_util.h"
#include "envs/common/logging.h"
#include "server/client/coord_client.h"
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

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"coord_bench: mtcoord load benchmark"};
  int workers = 200, seconds = 10, channels = 8, results = 100000;
  app.add_option("--workers", workers,
                 "simulated workers (each holds one lease)");
  app.add_option("--seconds", seconds, "heartbeat phase duration");
  app.add_option("--channels", channels, "gRPC channels shared by the workers");
  app.add_option("--results", results, "result rows for the query phase");
  CLI11_PARSE(app, argc, argv);
  mtmarl::SetMinLogLevel(mtmarl::LogLevel::kWarning);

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
  auto server = mtmarl::service::CoordServer::Start(config);
  if (!server.ok()) {
    std::fprintf(stderr, "start: %s\n",
                 std::string(server.status().message()).c_str());
    return 1;
  }
  auto make_client = [&](const std::string& addr) {
    mtmarl::coord::ClientConfig cc;
    cc.address = addr;
    cc.deadline_ms = 60000;
    return std::move(*mtmarl::coord::CoordClient::Create(cc));
  };
  std::string addr = (*server)->address();
  auto client = make_client(addr);

  // ---- 1. submit a ~10k-job sweep (expansion alone first, as mtctl --dry-run
  // does)
  auto e0 = Clock::now();
  auto expanded =
      mtmarl::sweep::ParseAndExpandSweep(kBigSweep, "bench.yaml", Catalog());
  const double expand_s =
      std::chrono::duration<double>(Clock::now() - e0).count();
  std::printf("expand (client-side): %zu jobs in %.3f s\n",
              expanded.ok() ? expanded->jobs.size() : 0, expand_s);
  mtmarl::v1::SubmitRequest req;
  req.set_spec_yaml(kBigSweep);
  req.set_max_listed(10);
  auto t0 = Clock::now();
  const std::clock_t cpu0 = std::clock();
  auto sub = client->Submit(req);
  const double submit_cpu =
      static_cast<double>(std::clock() - cpu0) / CLOCKS_PER_SEC;
  const double submit_s =
      std::chrono::duration<double>(Clock::now() - t0).count();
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
      "submit: %d jobs (%d cells) in %.3f s wall, %.3f s CPU (client+server); "
      "idempotent re-submit (%d new) in %.3f s\n",
      submit_jobs, sub->num_cells(), submit_s, submit_cpu,
      resub.ok() ? resub->new_jobs() : -1, resubmit_s);

  // ---- 2. heartbeat load
  mtmarl::v1::SubmitRequest load;
  load.set_spec_yaml(LoadSweep(workers));
  if (auto r = client->Submit(load); !r.ok()) {
    std::fprintf(stderr, "load submit: %s\n",
                 std::string(r.status().message()).c_str());
    return 1;
  }
  std::vector<std::unique_ptr<mtmarl::coord::CoordClient>> pool;
  for (int i = 0; i < channels; ++i) pool.push_back(make_client(addr));
  // Each worker claims one lease first (collect jobs of bench-load and
  // bench-10k).
  std::vector<mtmarl::v1::Lease> leases(workers);
  std::vector<double> claim_ms;
  for (int i = 0; i < workers; ++i) {
    mtmarl::v1::SynchronizeRequest s;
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
    leases[i] = r->assignment().lease();
  }
  std::atomic<bool> stop{false};
  std::atomic<int64_t> errors{0};
  std::vector<std::vector<double>> lat(workers);
  std::vector<std::thread> threads;
  const auto start = Clock::now();
  const std::clock_t hb_cpu0 = std::clock();
  for (int i = 0; i < workers; ++i) {
    threads.emplace_back([&, i] {
      mtmarl::v1::SynchronizeRequest s;
      s.mutable_worker()->set_worker_id("bench-" + std::to_string(i));
      s.mutable_worker()->add_queues("cpu");
      *s.mutable_lease() = leases[i];
      int64_t step = 0;
      lat[i].reserve(100000);
      while (!stop.load(std::memory_order_relaxed)) {
        s.mutable_progress()->set_step(++step);
        auto c0 = Clock::now();
        auto r = pool[i % channels]->Synchronize(s);
        lat[i].push_back(
            std::chrono::duration<double, std::milli>(Clock::now() - c0)
                .count());
        if (!r.ok() || !r->has_continue_()) errors.fetch_add(1);
      }
    });
  }
  std::this_thread::sleep_for(std::chrono::seconds(seconds));
  stop = true;
  for (auto& t : threads) t.join();
  const double elapsed =
      std::chrono::duration<double>(Clock::now() - start).count();
  const double hb_cpu =
      static_cast<double>(std::clock() - hb_cpu0) / CLOCKS_PER_SEC;
  std::vector<double> all;
  for (auto& v : lat) all.insert(all.end(), v.begin(), v.end());
  const double rps = all.size() / elapsed;
  const double p50 = Percentile(all, 0.50), p99 = Percentile(all, 0.99);
  const double pmax =
      all.empty() ? 0 : *std::max_element(all.begin(), all.end());
  std::printf(
      "heartbeats: %d workers, %zu RPCs in %.1f s = %.0f RPC/s; p50 %.2f ms, "
      "p99 %.2f ms, "
      "max %.1f ms; errors %lld; claim p50 %.2f ms\n",
      workers, all.size(), elapsed, rps, p50, p99, pmax,
      static_cast<long long>(errors.load()), Percentile(claim_ms, 0.5));
  // Load-independent view: CPU seconds per RPC of this process (server and
  // simulated clients together) and the rate two dedicated cores would
  // sustain at that cost.
  std::printf(
      "heartbeats: %.0f us CPU per RPC (client+server) -> ~%.0f RPC/s on 2 "
      "dedicated "
      "cores\n",
      1e6 * hb_cpu / std::max<size_t>(1, all.size()),
      2.0 * all.size() / std::max(1e-9, hb_cpu));

  // ---- 3. results query over `results` rows (seeded with the server stopped)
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
      const std::clock_t q0 = std::clock();
      auto st =
          client->Call(&mtmarl::v1::Coordinator::Stub::QueryResults,
                       client->coordinator(), q, &resp, "QueryResults", 60000);
      ms.push_back(
          std::chrono::duration<double, std::milli>(Clock::now() - c0).count());
      cpu.push_back(1e3 * static_cast<double>(std::clock() - q0) /
                    CLOCKS_PER_SEC);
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
