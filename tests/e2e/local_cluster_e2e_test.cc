// End to end through real processes: `mtctl up` starts the real mtcoord and
// mtworker on 127.0.0.1; a sweep is submitted with mtctl; the cpu worker
// collects the dataset; the artifact is downloaded and verified; bad input
// and a stopped coordinator give the documented exit codes. Label
// integration; ~30 s on 2 cores.
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <fstream>

#include "client/ctl/local_cluster.h"
#include "common/file_util.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/e2e/e2e_util.h"

namespace mtmarl::e2e {
namespace {

using ::testing::HasSubstr;
using json = nlohmann::json;

constexpr char kSweep[] = R"(name: e2e-collect
env: lbf
algorithms: [bc]
seeds: [0]
train_tasks: [8x8-2p-2f]
test_tasks: [12x12-4p-5f]
dataset: {rollouts: 3, quality: all}
collect: {episodes_per_rollout: 2}
model: {embed_dim: 16, heads: 1, blocks: 1}
train: {updates: 20, batch_size: 8, seq_len: 10, eval_every: 10, eval_episodes: 2, checkpoint_every: 10}
eval: {episodes: 8, checkpoint: best, on: [test]}
)";

class LocalClusterE2eTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = MakeIsolatedHome("e2e-cluster");
    ASSERT_FALSE(root_.empty());
    data_ = root_ + "/data";
    sweep_ = root_ + "/sweep.yaml";
    std::ofstream(sweep_) << kSweep;
  }
  void TearDown() override {
    Ctl(data_, {"down", "--grace", "10"});
    (void)RemoveAll(root_);
  }

  void Up(int cpu, int gpu) {
    RunResult r =
        Ctl(data_, {"up", "--cpu-workers", std::to_string(cpu), "--gpu-workers",
                    std::to_string(gpu), "--coordinator-arg=--heartbeat-ms=500",
                    "--coordinator-arg=--lease-ttl-ms=4000",
                    "--coordinator-arg=--reaper-ms=500",
                    "--coordinator-arg=--long-poll-ms=2000",
                    "--worker-arg=--idle-wait-ms=1000"});
    ASSERT_EQ(r.exit_code, 0) << r.err << r.out;
  }

  json Jobs(const std::string& sweep, const std::string& kind) {
    return CtlJson(data_, {"jobs", "--sweep", sweep, "--kind", kind});
  }

  std::string root_, data_, sweep_;
};

TEST_F(LocalClusterE2eTest, SubmitCollectDownloadAndShutDown) {
  Up(1, 0);
  auto cluster = json::parse(ReadFile(data_ + "/cluster.json").value_or("{}"),
                             nullptr, false);
  ASSERT_TRUE(cluster.is_object());
  ASSERT_EQ(cluster["processes"].size(), 2u);

  // Dry run: the expansion, nothing created.
  RunResult raw;
  json dry = CtlJson(data_, {"submit", sweep_, "--dry-run"}, &raw);
  ASSERT_TRUE(dry.is_object()) << raw.err;
  EXPECT_EQ(dry["num_collect_jobs"], 1);
  EXPECT_EQ(dry["num_train_jobs"], 1);
  EXPECT_EQ(dry["num_eval_jobs"], 1);
  EXPECT_EQ(dry["new_jobs"], 0);

  json sub = CtlJson(data_, {"submit", sweep_}, &raw);
  ASSERT_TRUE(sub.is_object()) << raw.err;
  const std::string sweep = sub["sweep_id"];
  EXPECT_EQ(sub["new_jobs"], 3);
  // Idempotent re-submit.
  json again = CtlJson(data_, {"submit", sweep_});
  EXPECT_EQ(again["sweep_id"], sweep);
  EXPECT_EQ(again["new_jobs"], 0);

  // The cpu worker collects the dataset.
  std::string collect_id;
  ASSERT_TRUE(WaitFor(
      [&] {
        json jobs = Jobs(sweep, "collect");
        if (!jobs.is_array() || jobs.size() != 1) return false;
        collect_id = jobs[0]["job"];
        return jobs[0]["state"] == "SUCCEEDED";
      },
      120))
      << Jobs(sweep, "collect").dump()
      << ReadFile(data_ + "/logs/mtworker-cpu-0.log").value_or("");

  json detail = CtlJson(data_, {"job", collect_id});
  ASSERT_TRUE(detail.is_object());
  ASSERT_EQ(detail["outputs"].size(), 1u);
  EXPECT_EQ(detail["outputs"][0]["name"], "dataset");
  const std::string digest = detail["outputs"][0]["digest"];
  ASSERT_EQ(detail["attempts"].size(), 1u);
  EXPECT_EQ(detail["attempts"][0]["outcome"], "EXITED_OK");

  // Download and verify the artifact: a tar holding the dataset manifest.
  const std::string tar = root_ + "/dataset.tar";
  RunResult get = Ctl(data_, {"artifacts", "get", digest, "-o", tar});
  ASSERT_EQ(get.exit_code, 0) << get.err;
  EXPECT_EQ(Sha256OfFile(tar), digest);
  RunResult list = RunProgram({"/usr/bin/tar", "-tf", tar});
  EXPECT_THAT(list.out, HasSubstr("manifest.json"));

  // The worker's log lines reached the coordinator.
  RunResult logs = Ctl(data_, {"logs", collect_id});
  EXPECT_EQ(logs.exit_code, 0);
  EXPECT_THAT(logs.out, HasSubstr("collecting lbf/8x8-2p-2f"));

  // The train job waits (no worker serves the gpu queue / train kind here).
  json train = Jobs(sweep, "train");
  ASSERT_EQ(train.size(), 1u);
  EXPECT_EQ(train[0]["state"], "QUEUED");

  json workers = CtlJson(data_, {"workers"});
  ASSERT_EQ(workers.size(), 1u);
  EXPECT_EQ(workers[0]["worker"], "mtworker-cpu-0");

  // Bad input: an artifact that does not exist is named in one line, exit 1.
  const std::string missing = "sha256:" + std::string(64, '0');
  RunResult bad = Ctl(data_, {"artifacts", "get", missing, "-o", root_ + "/x"});
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_THAT(bad.err, HasSubstr(missing));
  // No results yet: exit 1 with a reason.
  RunResult none = Ctl(data_, {"results"});
  EXPECT_EQ(none.exit_code, 1);
  EXPECT_THAT(none.err, HasSubstr("no evaluation results"));

  // Down stops every process; afterwards mtctl exits 2 with one readable line.
  std::vector<int> pids;
  for (const auto& p : cluster["processes"]) pids.push_back(p["pid"]);
  RunResult down = Ctl(data_, {"down", "--grace", "20"});
  ASSERT_EQ(down.exit_code, 0) << down.err;
  // Zombies count as gone (the sandbox's init may reap late).
  for (int pid : pids) {
    EXPECT_FALSE(ctl::ProcessAlive(pid, "")) << "pid " << pid << " still alive";
  }
  RunResult gone = Ctl(data_, {"status"});
  EXPECT_EQ(gone.exit_code, 2);
  EXPECT_EQ(std::count(gone.err.begin(), gone.err.end(), '\n'), 1) << gone.err;
  EXPECT_THAT(gone.err, HasSubstr("mtctl up"));
}

TEST_F(LocalClusterE2eTest, UnreachableAndUnauthenticatedCoordinatorExitTwo) {
  // Nothing listens on this port.
  RunResult r =
      RunProgram({Bin("mtctl"), "--coordinator", "127.0.0.1:1", "jobs"});
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_THAT(r.err, HasSubstr("cannot reach the coordinator at 127.0.0.1:1"));
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  // A coordinator that requires a token, asked without one.
  const std::string token = root_ + "/token";
  std::ofstream(token) << "s3cret-token-for-test\n";
  ::chmod(token.c_str(), 0600);
  RunResult up = Ctl(data_, {"up", "--cpu-workers", "0", "--gpu-workers", "0",
                             "--coordinator-arg=--token-file=" + token});
  ASSERT_EQ(up.exit_code, 0) << up.err;
  // `up` prints the web console's URL; the console wants the same token.
  EXPECT_THAT(up.err, HasSubstr("web console at http://127.0.0.1:"));
  auto cluster = ctl::ReadLocalCluster(data_);
  ASSERT_TRUE(cluster.ok()) << cluster.status();
  ASSERT_FALSE(cluster->console_url.empty());
  const std::string get =
      "import sys, urllib.request as u\n"
      "r = u.Request(sys.argv[1] + 'api/sweeps')\n"
      "if len(sys.argv) > 2: r.add_header('Authorization', 'Bearer ' + "
      "sys.argv[2])\n"
      "try: print(u.urlopen(r).status)\n"
      "except Exception as e: print(e.code)\n";
  EXPECT_EQ(
      RunProgram({"/usr/bin/python3", "-c", get, cluster->console_url}).out,
      "401\n");
  EXPECT_EQ(RunProgram({"/usr/bin/python3", "-c", get, cluster->console_url,
                        "s3cret-token-for-test"})
                .out,
            "200\n");
  RunResult noauth = Ctl(data_, {"jobs"});
  EXPECT_EQ(noauth.exit_code, 2);
  EXPECT_THAT(noauth.err, HasSubstr("rejected"));
  EXPECT_EQ(std::count(noauth.err.begin(), noauth.err.end(), '\n'), 1)
      << noauth.err;
  RunResult authed = Ctl(data_, {"--token-file", token, "jobs"});
  EXPECT_EQ(authed.exit_code, 0) << authed.err;
}

}  // namespace
}  // namespace mtmarl::e2e
