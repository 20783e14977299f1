// Slurm proven live (issue 8, docs/reliability.md "Slurm"): the test starts a
// throw-away single-node Slurm cluster under a temp dir
// (deploy/slurm/single-node.sh: munged, slurmctld -D, slurmd -D), runs mtcoord
// on 127.0.0.1, submits mtworker jobs through `sbatch` (the deploy/slurm
// worker scripts, MTMARL_SHARED / MTMARL_BIN / MTMARL_COORDINATOR set), runs a
// tiny sweep to completion with mtctl, and `scancel`s a worker while it holds
// a job to show the job finishes on another worker. Every daemon it started
// is stopped by pid at the end, also on failure. Skipped when the Slurm
// daemons are not installed or the test is not root.
#include <signal.h>
#include <unistd.h>

#include <cstdlib>
#include <fstream>
#include <functional>
#include <set>
#include <sstream>
#include <thread>

#include "common/file_util.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/reliability/rel_util.h"

namespace mtmarl::rel {
namespace {

using json = nlohmann::json;

bool Have(const std::string& prog) {
  for (const char* d : {"/usr/sbin/", "/usr/bin/", "/sbin/", "/bin/"})
    if (::access((std::string(d) + prog).c_str(), X_OK) == 0) return true;
  return false;
}

std::string Dirname(const std::string& p) {
  return p.substr(0, p.find_last_of('/'));
}

// SLURM_JOB_ID of a live process (from its environment), "" if none.
std::string SlurmJobOf(const std::string& pid) {
  std::string env = ReadFile("/proc/" + pid + "/environ").value_or("");
  const std::string key = std::string("SLURM_JOB_ID=");
  size_t at = 0;
  while (at < env.size()) {
    size_t end = env.find('\0', at);
    if (end == std::string::npos) end = env.size();
    if (env.compare(at, key.size(), key) == 0)
      return env.substr(at + key.size(), end - at - key.size());
    at = end + 1;
  }
  return "";
}

class SlurmLiveTest : public ::testing::Test {
 protected:
  void SetUp() override {
    for (const char* p :
         {"slurmctld", "slurmd", "munged", "sbatch", "squeue", "scancel"}) {
      if (!Have(p)) GTEST_SKIP() << p << " is not installed";
    }
    if (::geteuid() != 0) GTEST_SKIP() << "slurmd needs root here";
    auto dir = MakeTempDir("slurm-live");
    ASSERT_TRUE(dir.ok());
    root_ = *dir;
    ::setenv("HOME", root_.c_str(), 1);
    script_ = e2e::SourceDir() + "/deploy/slurm/single-node.sh";
    e2e::RunResult up =
        e2e::RunProgram({"/bin/bash", script_, "start", root_ + "/slurm"}, 90);
    started_ = true;
    ASSERT_EQ(up.exit_code, 0) << up.out << up.err;
    const std::string key = "export SLURM_CONF=";
    const size_t at = up.out.find(key);
    ASSERT_NE(at, std::string::npos) << up.out;
    conf_ = up.out.substr(at + key.size());
    conf_ = conf_.substr(0, conf_.find('\n'));
    ::setenv("SLURM_CONF", conf_.c_str(), 1);
    shared_ = root_ + "/shared";
    ASSERT_TRUE(MakeDirs(shared_).ok());
    addr_ = StartCoord(&coord_, root_ + "/coord", "127.0.0.1:0",
                       root_ + "/coord.log",
                       {"--heartbeat-ms", "500", "--lease-ttl-ms", "4000",
                        "--reaper-ms", "200", "--backoff-base-ms", "100",
                        "--backoff-max-ms", "400", "--long-poll-ms", "1000"});
    ASSERT_FALSE(addr_.empty()) << Tail(root_ + "/coord.log");
    std::ofstream(shared_ + "/coordinator.addr") << addr_ << "\n";
    ::setenv("MTMARL_SHARED", shared_.c_str(), 1);
    ::setenv("MTMARL_BIN", Dirname(e2e::Bin("mtworker")).c_str(), 1);
    ::setenv("MTMARL_COORDINATOR", addr_.c_str(), 1);
  }

  void TearDown() override {
    if (!started_) return;
    // Cancel every Slurm job, then stop the daemons by pid (single-node.sh
    // stop), then the coordinator.
    for (const std::string& id : slurm_jobs_)
      e2e::RunProgram({"/usr/bin/scancel", "--signal=KILL", id}, 20);
    e2e::WaitFor([&] { return Squeue().empty(); }, 20);
    e2e::RunResult down =
        e2e::RunProgram({"/bin/bash", script_, "stop", root_ + "/slurm"}, 60);
    EXPECT_EQ(down.exit_code, 0) << down.err;
    for (const char* f : {"slurmd.bg.pid", "slurmctld.bg.pid", "munged.pid"})
      EXPECT_FALSE(FileExists(root_ + "/slurm/run/" + f)) << f;
    coord_.Signal(SIGTERM);
    coord_.Wait(10);
    if (!HasFailure()) (void)RemoveAll(root_);
  }

  static bool FileExists(const std::string& p) {
    return ::access(p.c_str(), F_OK) == 0;
  }

  // Live Slurm job ids.
  std::vector<std::string> Squeue() {
    e2e::RunResult q =
        e2e::RunProgram({"/usr/bin/squeue", "-h", "-o", "%i %T"});
    std::vector<std::string> ids;
    std::istringstream in(q.out);
    std::string id, state;
    while (in >> id >> state) ids.push_back(id);
    return ids;
  }

  // `sbatch --parsable ARGS` from the shared dir; returns the job id.
  std::string Sbatch(const std::vector<std::string>& args) {
    std::vector<std::string> argv = {"/usr/bin/sbatch", "--parsable",
                                     "--chdir=" + shared_, "--export=ALL",
                                     // Fit the one small node of the test.
                                     "--cpus-per-task=1", "--mem=256M"};
    argv.insert(argv.end(), args.begin(), args.end());
    e2e::RunResult r = e2e::RunProgram(argv, 30);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    std::string id = r.out.substr(0, r.out.find_first_of(";\n"));
    if (!id.empty()) slurm_jobs_.push_back(id);
    return id;
  }

  // True for a job's "step/total" progress under half, or none reported yet.
  static bool EarlyProgress(const std::string& progress) {
    const size_t slash = progress.find('/');
    if (slash == std::string::npos) return progress.empty();
    const double step = std::atof(progress.substr(0, slash).c_str());
    const double total = std::atof(progress.substr(slash + 1).c_str());
    return total > 0 && step < 0.5 * total;
  }

  std::map<std::string, std::string> Collect(const std::string& sweep) {
    std::map<std::string, std::string> out;
    for (const auto& [id, st] : JobStates(addr_, sweep))
      if (id.rfind("c-", 0) == 0) out[id] = st;
    return out;
  }

  // The sweep with `submit_worker` (called for each of the workers, cpu
  // then gpu) providing the workers; scancels the one that holds a job.
  void RunSweepThroughSlurm(
      const std::function<std::string(const std::string&)>& submit_worker) {
    const std::string file = root_ + "/sweep.yaml";
    std::ofstream(file)
        << "name: slurm-live\nenv: lbf\nalgorithms: [bc]\nseeds: [0]\n"
           "train_tasks: [8x8-2p-2f]\ntest_tasks: [12x12-4p-5f]\n"
           // Collect jobs of a few seconds each (~2500 episodes): long
           // enough that the cancel lands while the job runs, also on a
           // quiet machine (200-rollout jobs ended in 0.7 s there, before
           // scancel's SIGTERM).
           "dataset: {rollouts: [1200, 1250, 1300, 1350], quality: all}\n"
           "collect: {episodes_per_rollout: 2}\n"
           "retries: {errors: 3, lost: 10}\n";
    e2e::RunResult raw;
    json sub = CtlAt(addr_, {"submit", file}, &raw);
    ASSERT_TRUE(sub.is_object()) << raw.err;
    const std::string sweep = sub["sweep_id"];
    // Two cpu workers and a gpu one; all have registered.
    const std::string cpu0 = submit_worker("cpu");
    const std::string cpu1 = submit_worker("cpu");
    const std::string gpu = submit_worker("gpu");
    ASSERT_FALSE(cpu0.empty() || cpu1.empty() || gpu.empty());
    ASSERT_TRUE(e2e::WaitFor(
        [&] {
          json w = CtlAt(addr_, {"workers"});
          return w.is_array() && w.size() >= 3;
        },
        90))
        << CtlAt(addr_, {"workers"}).dump() << " slurm jobs " << Squeue().size()
        << ": "
        << ReadFile(shared_ + "/mtworker-cpu-" + cpu0 + ".out").value_or("")
        << Tail(root_ + "/slurm/log/slurmd.log");
    // A worker holding a collect job that is less than half done (so the
    // cancel lands before it ends): its id is <host>-<pid>, and that pid runs
    // under one of our Slurm jobs.
    std::string victim_worker, victim_job, victim_slurm;
    ASSERT_TRUE(e2e::WaitFor(
        [&] {
          json jobs =
              CtlAt(addr_, {"jobs", "--sweep", sweep, "--state", "running"});
          if (!jobs.is_array()) return false;
          for (const json& j : jobs) {
            const std::string id = j.value("job", "");
            if (id.rfind("c-", 0) != 0) continue;
            if (!EarlyProgress(j.value("progress", ""))) continue;
            victim_worker = j["worker"];
            victim_job = id;
            return true;
          }
          return false;
        },
        90))
        << CtlAt(addr_, {"jobs", "--sweep", sweep}).dump();
    const std::string pid = victim_worker.substr(victim_worker.rfind('-') + 1);
    victim_slurm = SlurmJobOf(pid);
    ASSERT_TRUE(victim_slurm == cpu0 || victim_slurm == cpu1)
        << victim_worker << " runs under slurm job '" << victim_slurm << "'";
    e2e::RunResult cancel =
        e2e::RunProgram({"/usr/bin/scancel", victim_slurm}, 20);
    ASSERT_EQ(cancel.exit_code, 0) << cancel.err;
    // Slurm ends it (SIGTERM, then SIGKILL after KillWait).
    EXPECT_TRUE(
        e2e::WaitFor([&] { return ::kill(std::stoi(pid), 0) != 0; }, 30));
    ASSERT_TRUE(e2e::WaitFor(
        [&] {
          for (const auto& [id, st] : Collect(sweep))
            if (st != "SUCCEEDED") return false;
          return true;
        },
        180))
        << CtlAt(addr_, {"jobs", "--sweep", sweep}).dump();
    // The cancelled worker's job finished elsewhere, after an attempt of the
    // cancelled one that did not succeed (PREEMPTED on SIGTERM, or LOST).
    json d = CtlAt(addr_, {"job", victim_job});
    ASSERT_TRUE(d.is_object());
    std::string first_outcome, ok_worker;
    int ok = 0;
    for (const auto& a : d["attempts"]) {
      if (a["worker_id"] == victim_worker && first_outcome.empty())
        first_outcome = a["outcome"];
      if (a["outcome"] == "EXITED_OK") {
        ++ok;
        ok_worker = a["worker_id"];
      }
    }
    EXPECT_EQ(ok, 1) << d["attempts"].dump();
    EXPECT_NE(ok_worker, victim_worker) << d["attempts"].dump();
    EXPECT_THAT(first_outcome, ::testing::AnyOf("PREEMPTED", "LOST"))
        << d["attempts"].dump();
    std::printf("slurm: job %s cancelled on %s (%s), finished on %s\n",
                victim_job.c_str(), victim_worker.c_str(),
                first_outcome.c_str(), ok_worker.c_str());
    // The gpu worker (pretend GPU, --gres=gpu:1) serves the gpu queue.
    json workers = CtlAt(addr_, {"workers"});
    bool gpu_queue = false;
    for (const auto& w : workers)
      if (w["queues"].get<std::string>().find("gpu") != std::string::npos)
        gpu_queue = true;
    EXPECT_TRUE(gpu_queue) << workers.dump();
  }

  std::string root_, script_, conf_, shared_, addr_;
  bool started_ = false;
  Child coord_;
  std::vector<std::string> slurm_jobs_;
};

// The worker body (deploy/slurm/worker.sh) submitted with the sbatch
// scripts' options on the command line.
TEST_F(SlurmLiveTest, SweepCompletesAndCancelledWorkersJobFinishesElsewhere) {
  const std::string body = e2e::SourceDir() + "/deploy/slurm/worker.sh";
  RunSweepThroughSlurm([&](const std::string& queue) {
    std::vector<std::string> args = {"--job-name=mtworker-" + queue,
                                     "--signal=B:TERM@90",
                                     "--output=%x-%j.out"};
    if (queue == "gpu") args.push_back("--gres=gpu:1");
    args.push_back("--wrap=exec " + body + " " + queue);
    return Sbatch(args);
  });
}

// The shipped sbatch scripts themselves. slurmd runs a spooled copy of the
// batch script, so the scripts find worker.sh through MTMARL_SLURM_DIR (or
// deploy/slurm under the submit directory).
TEST_F(SlurmLiveTest, SbatchScriptsAsShipped) {
  const std::string dir = e2e::SourceDir() + "/deploy/slurm/";
  ::setenv("MTMARL_SLURM_DIR", dir.c_str(), 1);
  RunSweepThroughSlurm([&](const std::string& queue) {
    return Sbatch({dir + "worker-" + queue + ".sbatch"});
  });
}

}  // namespace
}  // namespace mtmarl::rel
