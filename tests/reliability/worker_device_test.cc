// mtworker on a machine without a usable CUDA device (docs/reliability.md
// "Wrong device"): `--device cuda` is refused at start with a clear message
// (exit 2); a gpu-queue worker with `--device auto` says it runs on the CPU
// and refuses a job whose payload demands CUDA: the attempt is handed back
// PREEMPTED with the reason (no error budget spent, the job re-queued, never
// FAILED), the worker stays up and its slot pauses before pulling again.
// Real mtcoord / mtworker / mtctl processes on 127.0.0.1. Skips itself where
// this mtworker does find a CUDA device.
#include <signal.h>

#include <fstream>
#include <thread>

#include "common/file_util.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/reliability/rel_fixture.h"
#include "tests/reliability/rel_util.h"

namespace mtmarl::rel {
namespace {

using json = nlohmann::json;
using ::testing::AllOf;
using ::testing::HasSubstr;

class WorkerDeviceTest : public CoordinatorTest {
 protected:
  void SetUp() override {
    ASSERT_NO_FATAL_FAILURE(MakeRoot("rel-device"));
    ASSERT_NO_FATAL_FAILURE(StartCoordinator());
  }
  void TearDown() override {
    worker_.Signal(SIGKILL);
    CoordinatorTest::TearDown();
  }
  std::string WorkerLog() { return ReadFile(root_ + "/w0.log").value_or(""); }

  // Starts a gpu,cpu worker with --device auto; false when it found CUDA.
  bool StartCpuOnlyGpuWorker() {
    EXPECT_TRUE(StartWorker(&worker_, addr_, "w0", root_ + "/cache-w0",
                            root_ + "/w0.log", "gpu,cpu",
                            {"--device", "auto"}));
    EXPECT_TRUE(e2e::WaitFor(
        [&] {
          const std::string log = WorkerLog();
          return log.find("no CUDA device") != std::string::npos ||
                 log.find("lease") != std::string::npos ||
                 log.find("running") != std::string::npos;
        },
        30))
        << WorkerLog();
    return WorkerLog().find(
               "no CUDA device (or CPU-only LibTorch): jobs run on the CPU") !=
           std::string::npos;
  }

  Child worker_;
};

TEST_F(WorkerDeviceTest, DeviceCudaWithoutCudaIsRefusedAtStart) {
  if (!StartCpuOnlyGpuWorker())
    GTEST_SKIP() << "this mtworker finds a CUDA device";
  worker_.Signal(SIGKILL);
  e2e::RunResult r = e2e::RunProgram(
      {e2e::Bin("mtworker"), "--coordinator", addr_, "--queue", "gpu",
       "--device", "cuda", "--cache-dir", root_ + "/cache-cuda"},
      30);
  EXPECT_EQ(r.exit_code, 2) << r.out << r.err;
  EXPECT_THAT(r.err, AllOf(HasSubstr("mtworker: --device cuda"),
                           HasSubstr("no CUDA device is usable"),
                           HasSubstr("--device auto")))
      << r.err;
  std::printf("--device cuda: exit %d: %s", r.exit_code, r.err.c_str());
}

TEST_F(WorkerDeviceTest, GpuQueueWorkerWithoutCudaRefusesJobsThatDemandCuda) {
  const std::string file = root_ + "/cuda.yaml";
  std::ofstream(file)
      << "name: needs-cuda\nenv: lbf\nalgorithms: [bc]\nseeds: [0]\n"
         "train_tasks: [8x8-2p-2f]\ntest_tasks: [12x12-4p-5f]\n"
         "dataset: {rollouts: 20, quality: all}\n"
         "collect: {episodes_per_rollout: 2}\n"
         "model: {embed_dim: 16, heads: 1, blocks: 1}\n"
         "train: {updates: 10, batch_size: 8, seq_len: 10}\n"
         "extra: {device: cuda}\n";
  e2e::RunResult raw;
  json sub = CtlAt(addr_, {"submit", file}, &raw);
  ASSERT_TRUE(sub.is_object()) << raw.err;
  const std::string sweep = sub["sweep_id"];
  if (!StartCpuOnlyGpuWorker())
    GTEST_SKIP() << "this mtworker finds a CUDA device";
  json trains = CtlAt(addr_, {"jobs", "--sweep", sweep, "--kind", "train"});
  ASSERT_TRUE(trains.is_array() && trains.size() == 1) << trains.dump();
  const std::string train = trains[0]["job"];
  // The collect job (no device demand) runs on the CPU; then the train job
  // is leased and refused.
  json refused;
  ASSERT_TRUE(e2e::WaitFor(
      [&] {
        json d = CtlAt(addr_, {"job", train});
        if (!d.is_object()) return false;
        for (const auto& a : d["attempts"]) {
          if (a["outcome"] == "PREEMPTED") {
            refused = a;
            return true;
          }
        }
        return false;
      },
      120))
      << CtlAt(addr_, {"jobs", "--sweep", sweep}).dump() << WorkerLog();
  EXPECT_THAT(refused.value("message", ""),
              AllOf(HasSubstr("refused by w0"),
                    HasSubstr("job requires device cuda, worker has cpu")))
      << refused.dump();
  EXPECT_THAT(WorkerLog(),
              HasSubstr("refusing " + train + ": it requires device cuda"));
  json collect = CtlAt(addr_, {"jobs", "--sweep", sweep, "--kind", "collect"});
  ASSERT_TRUE(collect.is_array() && collect.size() == 1);
  EXPECT_EQ(collect[0]["state"], "SUCCEEDED");
  // Handed back: queued again, no error budget spent, not re-pulled by the
  // pausing slot (30 s), the worker alive.
  std::this_thread::sleep_for(std::chrono::seconds(4));
  json d = CtlAt(addr_, {"job", train});
  ASSERT_TRUE(d.is_object());
  EXPECT_EQ(d["job"]["state"], "QUEUED") << d.dump();
  EXPECT_EQ(d["job"].value("error_count", 0), 0) << d.dump();
  EXPECT_EQ(d["attempts"].size(), 1u) << d["attempts"].dump();
  EXPECT_TRUE(worker_.Alive()) << WorkerLog();
  json evals = CtlAt(addr_, {"jobs", "--sweep", sweep, "--kind", "eval"});
  ASSERT_TRUE(evals.is_array());
  for (const auto& e : evals) EXPECT_NE(e["state"], "FAILED") << e.dump();
}

}  // namespace
}  // namespace mtmarl::rel
