// Evaluator: protocol on real registered tasks (episode counts, lengths,
// per-family counters), determinism, batched == one-at-a-time for greedy
// actions, EvaluateCheckpoint end to end and its bad-input errors.
#include "worker/eval/evaluator.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "common/file_util.h"
#include "common/status_matchers.h"
#include "envs/registry/registry.h"
#include "worker/algos/algorithm.h"
#include "worker/checkpoint/checkpoint.h"
#include "worker/model/sable.h"
#include "worker/train/run_training.h"
#include "worker/train/trainer.h"

namespace mtmarl::eval {
namespace {

using ::mtmarl::testing::StatusIs;
using ::testing::HasSubstr;

model::ModelConfig ConfigFor(const envs::FamilyLayout& layout) {
  model::ModelConfig c;
  c.obs_width = layout.obs_width();
  c.num_actions = layout.max_actions();
  c.embed_dim = 16;
  c.heads = 2;
  c.hl_gauss_bins = 11;
  return c;
}

TEST(EvaluatorTest, RunsTheProtocolOnLbf) {
  ASSERT_OK_AND_ASSIGN(envs::FamilyLayout layout,
                       train::FamilyLayoutFor("lbf", true));
  ASSERT_OK_AND_ASSIGN(const envs::Task* task, envs::FindTask("lbf/8x8-2p-2f"));
  model::SableNet net(ConfigFor(layout));
  net->Initialize(1);
  EvalOptions opts;
  opts.episodes = 24;
  opts.seed = 5;
  int progress_calls = 0;
  ASSERT_OK_AND_ASSIGN(
      TaskEvalResult r,
      EvaluateTask(*net, algos::ActionRule::kSamplePolicy, layout, *task, opts,
                   0.5, [&](const std::string& name, int done, int total) {
                     EXPECT_EQ(name, "lbf/8x8-2p-2f");
                     EXPECT_EQ(total, 24);
                     ++progress_calls;
                   }));
  EXPECT_EQ(r.episodes, 24);
  EXPECT_EQ(progress_calls, 1);
  ASSERT_EQ(r.lengths.size(), 24u);
  for (int len : r.lengths) {
    EXPECT_GE(len, 1);
    EXPECT_LE(len, task->spec.time_limit);
  }
  EXPECT_LE(r.min_return, r.mean_return);
  EXPECT_GE(r.max_return, r.mean_return);
  EXPECT_NEAR(r.normalised_return, r.mean_return / 0.5, 1e-12);
  EXPECT_TRUE(std::isfinite(r.mean_percent_eaten));
  EXPECT_TRUE(std::isnan(r.win_rate));
  // Same seed, same episodes and returns; waves of 5 sample differently but
  // still play 24 episodes.
  ASSERT_OK_AND_ASSIGN(TaskEvalResult again,
                       EvaluateTask(*net, algos::ActionRule::kSamplePolicy,
                                    layout, *task, opts));
  EXPECT_EQ(again.returns, r.returns);
  opts.max_parallel = 5;
  ASSERT_OK_AND_ASSIGN(TaskEvalResult waves,
                       EvaluateTask(*net, algos::ActionRule::kSamplePolicy,
                                    layout, *task, opts));
  EXPECT_EQ(waves.episodes, 24);
}

// Greedy actions: stepping all episodes together or one at a time gives the
// same episodes (the batch changes nothing but speed).
TEST(EvaluatorTest, BatchedEqualsOneAtATimeForGreedy) {
  ASSERT_OK_AND_ASSIGN(envs::FamilyLayout layout,
                       train::FamilyLayoutFor("rware", true));
  ASSERT_OK_AND_ASSIGN(const envs::Task* task,
                       envs::FindTask(envs::TasksOf("rware")[0]->name));
  model::SableNet net(ConfigFor(layout));
  net->Initialize(2);
  {
    // Larger logits so greedy choices are not decided by rounding.
    torch::NoGradGuard g;
    net->policy_head->out->weight.mul_(300);
  }
  EvalOptions opts;
  opts.episodes = 4;
  ASSERT_OK_AND_ASSIGN(TaskEvalResult batched,
                       EvaluateTask(*net, algos::ActionRule::kGreedyPolicy,
                                    layout, *task, opts));
  opts.max_parallel = 1;
  ASSERT_OK_AND_ASSIGN(TaskEvalResult single,
                       EvaluateTask(*net, algos::ActionRule::kGreedyPolicy,
                                    layout, *task, opts));
  EXPECT_EQ(batched.returns, single.returns);
  EXPECT_EQ(batched.lengths, single.lengths);
  EXPECT_TRUE(std::isfinite(batched.mean_deliveries));
}

TEST(EvaluatorTest, EvaluateCheckpointEndToEndAndBadInput) {
  ASSERT_OK_AND_ASSIGN(std::string dir, MakeTempDir("evaluator_test"));
  ASSERT_OK_AND_ASSIGN(envs::FamilyLayout layout,
                       train::FamilyLayoutFor("lbf", true));
  train::TrainerOptions opts;
  opts.model = ConfigFor(layout);
  opts.algorithm.kind = algos::AlgorithmKind::kCql;
  opts.train.device = "cpu";
  opts.out_dir = dir;
  nlohmann::json names = nlohmann::json::array();
  for (const auto* t : layout.tasks()) names.push_back(t->name);
  opts.meta = {{checkpoint::kMetaFamily, "lbf"},
               {checkpoint::kMetaLayoutTasks, names},
               {checkpoint::kMetaWithAgentId, true},
               {checkpoint::kMetaTrainTasks, {"lbf/8x8-2p-2f"}},
               {checkpoint::kMetaReferenceReturns, {{"lbf/8x8-2p-2f", 0.25}}}};
  ASSERT_OK_AND_ASSIGN(auto trainer, train::Trainer::Create(opts, nullptr));
  ASSERT_OK(trainer->SaveCheckpoint(dir + "/best.pt"));

  EvalJobConfig cfg;
  cfg.checkpoint = dir + "/best.pt";
  cfg.device = "cpu";
  cfg.options.episodes = 8;
  cfg.tasks = {"lbf/8x8-2p-2f", "lbf/12x12-4p-5f"};  // a train and a test task
  ASSERT_OK_AND_ASSIGN(EvalReport report, EvaluateCheckpoint(cfg));
  ASSERT_EQ(report.tasks.size(), 2u);
  EXPECT_EQ(report.algorithm, "cql");
  EXPECT_EQ(report.tasks[0].action_rule, "greedy_q");  // CQL default
  EXPECT_NEAR(report.tasks[0].reference_return, 0.25, 1e-12);
  EXPECT_TRUE(std::isnan(report.tasks[1].normalised_return));
  auto json = EvalReportToJson(report, true);
  EXPECT_EQ(json["tasks"][1]["returns"].size(), 8u);

  // Sampling a CQL model is refused; a task of another env names the issue.
  cfg.options.selection = ActionSelection::kSample;
  EXPECT_THAT(
      EvaluateCheckpoint(cfg).status(),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("greedy")));
  cfg.options.selection = ActionSelection::kAuto;
  cfg.tasks = {envs::TasksOf("rware")[0]->name};
  EXPECT_THAT(
      EvaluateCheckpoint(cfg).status(),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("family layout")));
  cfg.tasks = {"lbf/no-such-task"};
  EXPECT_FALSE(EvaluateCheckpoint(cfg).ok());
  cfg.checkpoint = dir + "/missing.pt";
  EXPECT_FALSE(EvaluateCheckpoint(cfg).ok());
}

// A reference return <= 0 would flip (or divide by zero) the normalised
// score: it is refused, naming the task, before any episode runs.
TEST(EvaluatorTest, NonPositiveReferenceReturnsAreRefusedNamingTheTask) {
  ASSERT_OK_AND_ASSIGN(envs::FamilyLayout layout,
                       train::FamilyLayoutFor("lbf", false));
  ASSERT_OK_AND_ASSIGN(const envs::Task* task, envs::FindTask("lbf/8x8-2p-2f"));
  model::SableNet net(ConfigFor(layout));
  net->Initialize(1);
  EvalOptions opts;
  opts.episodes = 2;
  for (double ref : {-2.0, 0.0, -1e-9, static_cast<double>(INFINITY)}) {
    int progress_calls = 0;
    EXPECT_THAT(
        EvaluateTask(*net, algos::ActionRule::kSamplePolicy, layout, *task,
                     opts, ref,
                     [&](const std::string&, int, int) { ++progress_calls; })
            .status(),
        StatusIs(absl::StatusCode::kInvalidArgument,
                 HasSubstr("lbf/8x8-2p-2f")))
        << "reference " << ref;
    EXPECT_EQ(progress_calls, 0) << "no episode runs with a bad reference";
  }
  EXPECT_OK(CheckReferenceReturn("lbf/8x8-2p-2f", NAN));  // none given
  EXPECT_OK(CheckReferenceReturn("lbf/8x8-2p-2f", 0.3));

  // Through a checkpoint: a bad override for the second task fails the whole
  // evaluation before the first task is played.
  ASSERT_OK_AND_ASSIGN(std::string dir, MakeTempDir("evaluator_ref_test"));
  train::TrainerOptions to;
  to.model = ConfigFor(layout);
  to.algorithm.kind = algos::AlgorithmKind::kBc;
  to.model.q_head = model::QHeadKind::kNone;
  to.train.device = "cpu";
  nlohmann::json names = nlohmann::json::array();
  for (const auto* t : layout.tasks()) names.push_back(t->name);
  to.meta = {{checkpoint::kMetaFamily, "lbf"},
             {checkpoint::kMetaLayoutTasks, names},
             {checkpoint::kMetaWithAgentId, false},
             {checkpoint::kMetaTrainTasks, {"lbf/8x8-2p-2f"}}};
  ASSERT_OK_AND_ASSIGN(auto trainer, train::Trainer::Create(to, nullptr));
  ASSERT_OK(trainer->SaveCheckpoint(dir + "/best.pt"));
  EvalJobConfig cfg;
  cfg.checkpoint = dir + "/best.pt";
  cfg.device = "cpu";
  cfg.options.episodes = 2;
  cfg.tasks = {"lbf/8x8-2p-2f", "lbf/12x12-4p-5f"};
  cfg.reference_returns = {{"lbf/8x8-2p-2f", 0.5}, {"lbf/12x12-4p-5f", -0.4}};
  int played = 0;
  EXPECT_THAT(
      EvaluateCheckpoint(cfg, [&](const std::string&, int, int) { ++played; })
          .status(),
      StatusIs(absl::StatusCode::kInvalidArgument,
               HasSubstr("lbf/12x12-4p-5f")));
  EXPECT_EQ(played, 0);
}

}  // namespace
}  // namespace mtmarl::eval
