// End to end through the whole pipeline with real processes: collect → train
// → eval → results on a tiny LBF sweep; `mtctl results --format json` checked
// against the raw eval rows; and a gpu worker SIGKILLed mid-train whose job
// finishes on another worker from the committed checkpoint. Label
// integration; each test < ~3 min on 2 cores.
#include <signal.h>
#include <unistd.h>

#include <cmath>
#include <fstream>
#include <map>

#include "client/ctl/local_cluster.h"
#include "common/file_util.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/e2e/e2e_util.h"

namespace mtmarl::e2e {
namespace {

using ::testing::HasSubstr;
using json = nlohmann::json;

std::string TinySweep(const std::string& name, int updates,
                      int checkpoint_every, int eval_every) {
  return "name: " + name + R"(
env: lbf
algorithms: [bc]
seeds: [0, 1]
train_tasks: [8x8-2p-2f]
test_tasks: [12x12-4p-5f]
dataset: {rollouts: 3, quality: all}
collect: {episodes_per_rollout: 2}
model: {embed_dim: 16, heads: 1, blocks: 1}
train: {updates: )" +
         std::to_string(updates) +
         ", batch_size: 8, seq_len: 10, eval_every: " +
         std::to_string(eval_every) +
         R"(, eval_episodes: 2, checkpoint_every: )" +
         std::to_string(checkpoint_every) + R"(}
eval: {episodes: 16, checkpoint: best, on: [train, test]}
)";
}

class PipelineE2eTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = MakeIsolatedHome("e2e-pipeline");
    ASSERT_FALSE(root_.empty());
    data_ = root_ + "/data";
  }
  void TearDown() override {
    Ctl(data_, {"down", "--grace", "10"});
    if (extra_pid_ > 0) (void)ctl::StopProcess(extra_pid_, "mtworker", 10);
    (void)RemoveAll(root_);
  }
  void Up(int cpu, int gpu) {
    RunResult r =
        Ctl(data_, {"up", "--cpu-workers", std::to_string(cpu), "--gpu-workers",
                    std::to_string(gpu), "--coordinator-arg=--heartbeat-ms=500",
                    "--coordinator-arg=--lease-ttl-ms=3000",
                    "--coordinator-arg=--reaper-ms=500",
                    "--coordinator-arg=--long-poll-ms=2000",
                    "--coordinator-arg=--backoff-base-ms=200",
                    "--worker-arg=--idle-wait-ms=1000"});
    ASSERT_EQ(r.exit_code, 0) << r.err << r.out;
  }
  std::string WriteSweep(const std::string& text) {
    const std::string path = root_ + "/sweep.yaml";
    std::ofstream(path) << text;
    return path;
  }
  std::string root_, data_;
  int extra_pid_ = 0;
};

TEST_F(PipelineE2eTest, TinySweepThroughResults) {
  Up(1, 1);
  const std::string sweep_file =
      WriteSweep(TinySweep("e2e-pipeline", 40, 20, 20));
  RunResult run = Ctl(data_, {"submit", sweep_file, "--wait"}, 280);
  ASSERT_EQ(run.exit_code, 0)
      << run.err << "\n"
      << ReadFile(data_ + "/logs/mtworker-gpu-0.log").value_or("");
  EXPECT_THAT(run.err, HasSubstr("all 5 jobs succeeded"));

  // Raw rows: one per (eval job, task), with the normalised return.
  RunResult raw_run;
  json raw = CtlJson(data_, {"results", "--raw", "--split", "all"}, &raw_run);
  ASSERT_TRUE(raw.is_array()) << raw_run.err;
  ASSERT_EQ(raw.size(), 4u);  // 2 seeds x (1 train + 1 test task)
  std::map<int, double> test_by_seed;
  for (const auto& r : raw) {
    EXPECT_EQ(r["episodes"], 16);
    EXPECT_TRUE(r["normalized"].is_number());
    if (r["split"] == "test")
      test_by_seed[r["seed"].get<int>()] = r["normalized"];
  }
  ASSERT_EQ(test_by_seed.size(), 2u);
  const double a = test_by_seed[0], b = test_by_seed[1];
  const double mean = (a + b) / 2, sd = std::fabs(a - b) / std::sqrt(2.0);

  // Aggregated: one group (bc), n = 2 seeds, numbers match the raw rows.
  json agg = CtlJson(data_, {"results"});
  ASSERT_TRUE(agg.is_array());
  ASSERT_EQ(agg.size(), 1u);
  EXPECT_EQ(agg[0]["algo"], "bc");
  EXPECT_EQ(agg[0]["n"], 2);
  EXPECT_EQ(agg[0]["tasks"], 1);
  EXPECT_NEAR(agg[0]["mean"].get<double>(), mean, 1e-9);
  EXPECT_NEAR(agg[0]["std"].get<double>(), sd, 1e-9);
  EXPECT_NEAR(agg[0]["stderr"].get<double>(), sd / std::sqrt(2.0), 1e-9);
  EXPECT_NEAR(agg[0]["ci95_high"].get<double>(),
              mean + 12.7062 * sd / std::sqrt(2.0), 1e-3);
  EXPECT_EQ(agg[0]["flags"], "");

  // The CSV form carries the same numbers.
  RunResult csv = Ctl(data_, {"--format", "csv", "results"});
  EXPECT_EQ(csv.exit_code, 0);
  EXPECT_THAT(
      csv.out,
      HasSubstr("algo,tasks,n,mean,std,stderr,ci95_low,ci95_high,flags"));
}

TEST_F(PipelineE2eTest, WorkerKilledMidTrainFinishesElsewhereFromCheckpoint) {
  Up(1, 1);
  const std::string sweep_file =
      WriteSweep(TinySweep("e2e-kill", 4000, 50, 1000));
  json sub = CtlJson(data_, {"submit", sweep_file});
  ASSERT_TRUE(sub.is_object());
  const std::string sweep = sub["sweep_id"];
  // Wait until the first train job has a committed checkpoint.
  std::string train_job;
  ASSERT_TRUE(WaitFor(
      [&] {
        json jobs = CtlJson(data_, {"jobs", "--sweep", sweep, "--kind", "train",
                                    "--state", "running"});
        if (!jobs.is_array() || jobs.empty()) return false;
        train_job = jobs[0]["job"];
        json ck = CtlJson(data_, {"checkpoints", train_job});
        return ck.is_array() && !ck.empty();
      },
      180))
      << ReadFile(data_ + "/logs/mtworker-gpu-0.log").value_or("");
  auto cluster = json::parse(ReadFile(data_ + "/cluster.json").value_or("{}"),
                             nullptr, false);
  int gpu_pid = 0;
  std::vector<std::string> worker_argv;
  for (const auto& p : cluster["processes"]) {
    if (p["name"] == "mtworker-gpu-0") {
      gpu_pid = p["pid"];
      worker_argv = p["argv"].get<std::vector<std::string>>();
    }
  }
  ASSERT_GT(gpu_pid, 0);
  ASSERT_EQ(::kill(gpu_pid, SIGKILL), 0);
  // A second gpu worker with its own name and an empty cache.
  for (size_t i = 0; i + 1 < worker_argv.size(); ++i) {
    if (worker_argv[i] == "--name") worker_argv[i + 1] = "mtworker-gpu-1";
    if (worker_argv[i] == "--cache-dir")
      worker_argv[i + 1] = root_ + "/cache-gpu-1";
  }
  auto pid = ctl::SpawnDaemon(worker_argv, root_ + "/gpu-1.log");
  ASSERT_TRUE(pid.ok()) << pid.status();
  extra_pid_ = *pid;

  ASSERT_TRUE(WaitFor(
      [&] {
        json d = CtlJson(data_, {"job", train_job});
        return d.is_object() && d["job"]["state"] == "SUCCEEDED";
      },
      240))
      << ReadFile(root_ + "/gpu-1.log").value_or("");
  json d = CtlJson(data_, {"job", train_job});
  ASSERT_GE(d["attempts"].size(), 2u);
  EXPECT_EQ(d["attempts"][0]["outcome"], "LOST");
  EXPECT_EQ(d["attempts"][0]["worker_id"], "mtworker-gpu-0");
  const json& last = d["attempts"][d["attempts"].size() - 1];
  EXPECT_EQ(last["outcome"], "EXITED_OK");
  EXPECT_EQ(last["worker_id"], "mtworker-gpu-1");
  // The second attempt resumed from the committed checkpoint, not step 0.
  RunResult logs =
      Ctl(data_, {"logs", train_job, "--attempt", last["attempt"].dump()});
  EXPECT_THAT(logs.out,
              HasSubstr("resuming from committed checkpoint at step"));
  EXPECT_THAT(logs.out, ::testing::Not(HasSubstr("starting from step 0")));
}

}  // namespace
}  // namespace mtmarl::e2e
