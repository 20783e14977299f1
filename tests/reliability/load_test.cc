// R7 (docs/reliability.md): load on a real mtcoord process. W simulated
// workers (threads of this test, a bounded loop each, 127.0.0.1 only, sharing
// a few gRPC channels) run every job of a sweep of J tiny jobs (collect ->
// train -> eval per cell) through the real worker protocol: claim, heartbeat,
// upload the output blob, ReportResult. Afterwards every job SUCCEEDED with
// exactly one attempt, no heartbeat lost its lease, no report was stale, and
// the coordinator's peak RSS stayed under a bound. CI: 50 workers x ~600
// jobs; MTMARL_REL_SCALE=slow: 200 workers x ~10k jobs.
#include <signal.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <mutex>
#include <thread>
#include <unordered_map>

#include "common/file_util.h"
#include "gtest/gtest.h"
#include "rpc/artifacts.h"
#include "rpc/client.h"
#include "tests/reliability/rel_util.h"

namespace mtmarl::rel {
namespace {

using json = nlohmann::json;

bool Slow() {
  const char* s = std::getenv("MTMARL_REL_SCALE");
  return s != nullptr && std::string(s) == "slow";
}

std::string LoadSweep(int cells) {
  std::string s =
      "name: r7-load\nenv: lbf\nalgorithms: [bc]\nseeds: [0]\n"
      "train_tasks: [8x8-2p-2f]\ntest_tasks: [12x12-4p-5f]\n"
      "eval: {episodes: 4, on: [test]}\n"
      "retries: {errors: 0, lost: 0}\n"
      "dataset:\n  rollouts: [";
  for (int i = 1; i <= cells; ++i) s += (i > 1 ? ", " : "") + std::to_string(i);
  return s + "]\n";
}

struct Counters {
  std::atomic<int64_t> succeeded{0}, rpcs{0}, lost_heartbeats{0},
      stale_reports{0}, duplicate_reports{0}, rpc_errors{0}, idle{0};
};

TEST(LoadTest, ManyWorkersManyJobsEachSucceedsOnce) {
  const int workers = Slow() ? 200 : 50;
  const int cells = Slow() ? 3334 : 200;  // 3 jobs per cell
  const int64_t rss_bound_kib = 512 * 1024;
  auto dir = MakeTempDir("rel-r7");
  ASSERT_TRUE(dir.ok());
  const std::string root = *dir;
  Child coord;
  const std::string addr = StartCoord(
      &coord, root + "/coord", "127.0.0.1:0", root + "/coord.log",
      {"--heartbeat-ms", "1000", "--lease-ttl-ms", "20000", "--reaper-ms",
       "500", "--long-poll-ms", "500", "--backoff-base-ms", "100"});
  ASSERT_FALSE(addr.empty()) << Tail(root + "/coord.log");

  std::vector<std::shared_ptr<rpc::Client>> pool;
  for (int i = 0; i < 8; ++i) {
    rpc::Config cc;
    cc.address = addr;
    cc.deadline_s = 60;
    auto c = rpc::Client::Create(cc);
    ASSERT_TRUE(c.ok()) << c.status();
    pool.push_back(std::move(*c));
  }
  v1::SubmitRequest req;
  req.set_spec_yaml(LoadSweep(cells));
  req.set_max_listed(5);
  auto sub = pool[0]->Submit(req);
  ASSERT_TRUE(sub.ok()) << sub.status();
  const int64_t total = sub->new_jobs();
  ASSERT_EQ(total, 3 * cells);
  const int64_t rss_after_submit = RssKib(coord.pid());

  Counters n;
  std::mutex mu;
  std::unordered_map<std::string, int> successes;
  const auto deadline = std::chrono::steady_clock::now() +
                        std::chrono::seconds(Slow() ? 1200 : 240);
  std::atomic<int64_t> max_rss{0};
  std::atomic<bool> stop{false};
  std::thread sampler([&] {
    while (!stop) {
      const int64_t r = RssKib(coord.pid());
      if (r > max_rss) max_rss = r;
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
  });
  auto worker_loop = [&](int i) {
    rpc::Client& c = *pool[i % pool.size()];
    v1::WorkerInfo info;
    info.set_worker_id("sim-" + std::to_string(i));
    info.add_queues("gpu");
    info.add_queues("cpu");
    while (n.succeeded < total && std::chrono::steady_clock::now() < deadline) {
      v1::SynchronizeRequest s;
      *s.mutable_worker() = info;
      s.set_max_wait_ms(300);
      auto r = c.Synchronize(s);
      ++n.rpcs;
      if (!r.ok()) {
        ++n.rpc_errors;
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
        continue;
      }
      if (!r->has_assignment()) {
        ++n.idle;
        continue;
      }
      const v1::Assignment& a = r->assignment();
      // One heartbeat (LEASED -> RUNNING) with progress.
      v1::SynchronizeRequest hb;
      *hb.mutable_worker() = info;
      *hb.mutable_lease() = a.lease();
      hb.mutable_progress()->set_step(1);
      hb.mutable_progress()->set_total_steps(1);
      auto h = c.Synchronize(hb);
      ++n.rpcs;
      if (!h.ok() || !h->has_continue_()) {
        ++n.lost_heartbeats;
        continue;
      }
      v1::ReportResultRequest rep;
      *rep.mutable_lease() = a.lease();
      rep.set_outcome(v1::ReportResultRequest::SUCCEEDED);
      const std::string job = a.lease().job_id();
      if (a.kind() == v1::COLLECT || a.kind() == v1::TRAIN) {
        auto d = rpc::UploadBytes(
            c, "r7 output of " + job,
            a.kind() == v1::COLLECT ? "dataset" : "checkpoint", &a.lease());
        ++n.rpcs;
        if (!d.ok()) {
          ++n.rpc_errors;
          continue;  // the lease then expires: visible as attempts > 1
        }
        auto* o = rep.add_outputs();
        o->set_name(a.kind() == v1::COLLECT ? "dataset" : "checkpoint");
        o->set_digest(*d);
      } else {
        json p = json::parse(a.payload_json(), nullptr, false);
        if (p.is_object() && p.contains("tasks")) {
          for (const auto& t : p["tasks"]) {
            auto* v = rep.add_results();
            v->set_task(t.value("task", ""));
            v->set_split(t.value("split", ""));
            v->set_metric("return");
            v->set_value(0.5);
            v->set_episodes(4);
          }
        }
      }
      auto done = c.ReportResult(rep);
      ++n.rpcs;
      if (!done.ok()) {
        if (done.status().code() == absl::StatusCode::kFailedPrecondition)
          ++n.stale_reports;
        else
          ++n.rpc_errors;
        continue;
      }
      if (done->duplicate()) ++n.duplicate_reports;
      {
        std::lock_guard<std::mutex> l(mu);
        ++successes[job];
      }
      ++n.succeeded;
    }
  };
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<std::thread> threads;
  for (int i = 0; i < workers; ++i) threads.emplace_back(worker_loop, i);
  for (auto& t : threads) t.join();
  const double secs =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0)
          .count();
  stop = true;
  sampler.join();
  const int64_t peak = PeakRssKib(coord.pid());

  EXPECT_EQ(n.succeeded.load(), total);
  EXPECT_EQ(static_cast<int64_t>(successes.size()), total);
  for (const auto& [job, k] : successes) EXPECT_EQ(k, 1) << job;
  EXPECT_EQ(n.lost_heartbeats.load(), 0);
  EXPECT_EQ(n.stale_reports.load(), 0);
  EXPECT_EQ(n.duplicate_reports.load(), 0);
  // The coordinator's view: every job SUCCEEDED on its first attempt, no
  // lease expired.
  e2e::RunResult raw;
  json jobs = CtlAt(addr, {"jobs", "--sweep", sub->sweep_id()}, &raw);
  ASSERT_TRUE(jobs.is_array()) << raw.err;
  EXPECT_EQ(static_cast<int64_t>(jobs.size()), total);
  int64_t not_once = 0;
  for (const auto& j : jobs) {
    if (j["state"] != "SUCCEEDED" || j["attempt"] != 1 || j["lost"] != 0)
      ++not_once;
  }
  EXPECT_EQ(not_once, 0);
  EXPECT_GT(peak, 0);
  EXPECT_LT(peak, rss_bound_kib) << "coordinator peak RSS " << peak << " KiB";
  std::printf(
      "R7: %d workers, %lld jobs in %.1f s (%.0f jobs/s, %lld RPCs, %lld idle "
      "polls, %lld transient RPC errors); lost heartbeats %lld, stale reports "
      "%lld; coordinator RSS after submit %lld KiB, sampled max %lld KiB, "
      "peak (VmHWM) %lld KiB\n",
      workers, static_cast<long long>(total), secs, total / secs,
      static_cast<long long>(n.rpcs.load()),
      static_cast<long long>(n.idle.load()),
      static_cast<long long>(n.rpc_errors.load()),
      static_cast<long long>(n.lost_heartbeats.load()),
      static_cast<long long>(n.stale_reports.load()),
      static_cast<long long>(rss_after_submit),
      static_cast<long long>(max_rss.load()), static_cast<long long>(peak));
  RecordProperty("jobs", static_cast<int>(total));
  RecordProperty("peak_rss_kib", static_cast<int>(peak));
  coord.Signal(SIGTERM);
  EXPECT_EQ(coord.Wait(30), 0);
  if (!::testing::Test::HasFailure()) (void)RemoveAll(root);
}

}  // namespace
}  // namespace mtmarl::rel
