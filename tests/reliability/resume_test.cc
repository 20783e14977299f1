// Resume is total (docs/reliability.md R1): a train job whose worker is
// killed after its best checkpoint was committed, and that is resumed on a
// worker with a fresh cache, ends with the same best checkpoint (step and
// score), the same summary and the same evaluation result as an undisturbed
// run of the same cell. Before the best checkpoint travelled with the resume
// assignment, such a job failed for good ("cannot open .../best.pt") whenever
// the resumed run did not beat the best it restored. Real mtcoord, mtworker
// and mtctl over 127.0.0.1, real SQLite.
#include <signal.h>

#include <chrono>
#include <fstream>
#include <thread>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/reliability/rel_fixture.h"
#include "tests/reliability/rel_util.h"

namespace mtmarl::rel {
namespace {

using json = nlohmann::json;

// One LBF cell; `run` only changes the cell id (extra: is not read by
// training), so both sweeps share their collect job and train identically.
// Evaluations every 20 of 400 updates make a best before the end likely.
std::string Sweep(const std::string& run) {
  return "name: resume-" + run +
         "\nenv: lbf\nalgorithms: [bc]\nseeds: [0]\n"
         "train_tasks: [8x8-2p-2f]\ntest_tasks: [12x12-4p-5f]\n"
         "dataset: {rollouts: [40], quality: all}\n"
         "collect: {episodes_per_rollout: 2}\n"
         "model: {embed_dim: 32, heads: 1, blocks: 1}\n"
         "train: {updates: 400, batch_size: 32, seq_len: 20, eval_every: 20, "
         "eval_episodes: 4, checkpoint_every: 20}\n"
         "eval: {episodes: 16, checkpoint: best, on: [test]}\n"
         "resources: {train: cpu, eval: cpu, collect: cpu}\n"
         "extra: {run: " +
         run + "}\n";
}

class ResumeTest : public CoordinatorTest {
 protected:
  void SetUp() override {
    ASSERT_NO_FATAL_FAILURE(MakeRoot("rel-resume"));
    ASSERT_NO_FATAL_FAILURE(StartCoordinator());
  }
  void TearDown() override {
    for (auto* w : {&w0_, &w1_, &w2_}) w->Signal(SIGKILL);
    CoordinatorTest::TearDown();
  }

  std::string Submit(const std::string& yaml) {
    const std::string file = root_ + "/sweep.yaml";
    std::ofstream(file) << yaml;
    json sub = CtlAt(addr_, {"submit", file});
    return sub.is_object() ? sub.value("sweep_id", "") : "";
  }
  std::string TrainJob(const std::string& sweep) {
    json t = CtlAt(addr_, {"jobs", "--sweep", sweep, "--kind", "train"});
    return t.is_array() && t.size() == 1 ? t[0].value("job", "") : "";
  }
  bool AllSucceeded(const std::string& sweep) {
    auto states = JobStates(addr_, sweep);
    if (states.empty()) return false;
    for (const auto& [id, state] : states)
      if (state != "SUCCEEDED") return false;
    return true;
  }
  // The committed checkpoint the coordinator calls best.
  json Best(const json& detail) {
    for (const auto& c : detail.value("checkpoints", json::array()))
      if (c.value("is_best", false)) return c;
    return json();
  }
  // The digest of the job's output checkpoint (what it hands on).
  std::string Output(const json& detail) {
    for (const auto& o : detail.value("outputs", json::array()))
      if (o.value("name", "") == "checkpoint") return o.value("digest", "");
    return "";
  }
  double Result(const std::string& sweep) {
    json raw = CtlAt(
        addr_, {"results", "--sweep", sweep, "--raw", "--metric", "return"});
    // Every row names the commit of the binary that evaluated it.
    if (raw.is_array() && raw.size() == 1) {
      const std::string commit = raw[0].value("commit", "unknown");
      EXPECT_EQ(commit.substr(0, 12).find_first_not_of("0123456789abcdef"),
                std::string::npos)
          << raw.dump();
      EXPECT_GE(commit.size(), 12u) << raw.dump();
    }
    return raw.is_array() && raw.size() == 1 ? raw[0].value("return", NAN)
                                             : NAN;
  }

  Child w0_, w1_, w2_;
};

TEST_F(ResumeTest, TrainResumedOnAFreshCacheEndsWithTheUndisturbedBest) {
  // The undisturbed run.
  const std::string a = Submit(Sweep("a"));
  ASSERT_FALSE(a.empty());
  ASSERT_TRUE(
      StartWorker(&w0_, addr_, "w0", root_ + "/cache-w0", root_ + "/w0.log"));
  ASSERT_TRUE(e2e::WaitFor([&] { return AllSucceeded(a); }, 300))
      << CtlAt(addr_, {"jobs", "--sweep", a}).dump() << Tail(root_ + "/w0.log");
  w0_.Signal(SIGKILL);
  const json undisturbed = CtlAt(addr_, {"job", TrainJob(a)});
  const json best_a = Best(undisturbed);
  ASSERT_TRUE(best_a.is_object()) << undisturbed.dump();
  const int64_t best_step = std::stoll(best_a.value("step", "0"));
  EXPECT_EQ(Output(undisturbed), best_a["artifact"].value("digest", "?"));
  const double result_a = Result(a);
  ASSERT_TRUE(std::isfinite(result_a));

  // The same cell, killed once a checkpoint after its best is committed (the
  // resumed run then never beats the best it restores), and finished by a
  // worker with a fresh cache.
  const std::string b = Submit(Sweep("b"));
  ASSERT_FALSE(b.empty());
  const std::string train_b = TrainJob(b);
  ASSERT_FALSE(train_b.empty());
  ASSERT_TRUE(
      StartWorker(&w1_, addr_, "w1", root_ + "/cache-w1", root_ + "/w1.log"));
  int64_t killed_after = -1;
  ASSERT_TRUE(e2e::WaitFor(
      [&] {
        json d = CtlAt(addr_, {"job", train_b});
        if (!d.is_object()) return false;
        bool has_best = false;
        int64_t newest = -1;
        for (const auto& c : d.value("checkpoints", json::array())) {
          const int64_t step = std::stoll(c.value("step", "0"));
          has_best |= step == best_step;
          newest = std::max(newest, step);
        }
        if (has_best && newest > best_step) {
          w1_.Signal(SIGKILL);
          killed_after = newest;
          return true;
        }
        return d["job"].value("state", "") == "SUCCEEDED";
      },
      300))
      << Tail(root_ + "/w1.log");
  ASSERT_GE(killed_after, 0)
      << "the job finished before a checkpoint after its best (step "
      << best_step << ") was committed; the undisturbed run's best was its "
      << "last evaluation, so this seed cannot show a resume past the best";
  ASSERT_TRUE(
      StartWorker(&w2_, addr_, "w2", root_ + "/cache-w2", root_ + "/w2.log"));
  ASSERT_TRUE(e2e::WaitFor([&] { return AllSucceeded(b); }, 300))
      << CtlAt(addr_, {"jobs", "--sweep", b}).dump() << Tail(root_ + "/w2.log");

  const json resumed = CtlAt(addr_, {"job", train_b});
  int attempts_on_w2 = 0;
  for (const auto& at : resumed.value("attempts", json::array()))
    attempts_on_w2 += at.value("worker_id", "") == "w2";
  EXPECT_EQ(attempts_on_w2, 1) << resumed.dump();
  const json best_b = Best(resumed);
  ASSERT_TRUE(best_b.is_object()) << resumed.dump();
  EXPECT_EQ(best_b.value("step", ""), best_a.value("step", ""));
  EXPECT_EQ(best_b.value("score", 0.0), best_a.value("score", 0.0));
  // The resumed job hands on its best checkpoint, not its latest.
  EXPECT_EQ(Output(resumed), best_b["artifact"].value("digest", "?"));
  // "N updates in S s; best score X at update Y": all but the time.
  auto summary = [](const json& detail) {
    const std::string m = detail["job"].value("message", "");
    const size_t at = m.find("; best score");
    return at == std::string::npos ? m : m.substr(at);
  };
  EXPECT_EQ(summary(resumed), summary(undisturbed));
  EXPECT_NE(summary(resumed).find("best score"), std::string::npos);
  EXPECT_EQ(Result(b), result_a);
  std::printf("resume: best at step %lld, killed after step %lld, result %g\n",
              static_cast<long long>(best_step),
              static_cast<long long>(killed_after), result_a);
}

}  // namespace
}  // namespace mtmarl::rel
