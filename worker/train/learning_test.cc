// Tiny learning tests (CppRl-style "learns basic pattern"): each algorithm
// trains a small Sable model through the real Trainer on the two-agent
// coordination toy and must reach the expected joint behaviour.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "common/status_matchers.h"
#include "worker/algos/algorithm.h"
#include "worker/model/sable.h"
#include "worker/train/toy_source.h"
#include "worker/train/trainer.h"

namespace mtmarl::train {
namespace {

using Toy = CoordinationToySource;

TrainerOptions Options(algos::AlgorithmKind kind) {
  TrainerOptions o;
  o.model.obs_width = 2;
  o.model.num_actions = 2;
  o.model.embed_dim = 16;
  o.model.heads = 2;
  o.model.q_head = kind == algos::AlgorithmKind::kBc
                       ? model::QHeadKind::kNone
                       : model::QHeadKind::kHlGauss;
  o.model.hl_gauss_bins = 21;
  o.model.value_min = -1;
  o.model.value_max = 1;
  o.algorithm.kind = kind;
  o.train.updates = 300;
  o.train.batch_size = 64;
  o.train.seq_len = 2;
  o.train.eval_every = 0;
  o.train.checkpoint_every = 0;
  o.train.device = "cpu";
  o.train.seed = 5;
  return o;
}

struct Joint {
  double p_11 = 0;    // fraction of (1, 1)
  double p_same = 0;  // fraction a0 == a1
};

// Acts on E fresh one-step episodes with the recurrent API: agent 0 from the
// start token, agent 1 from agent 0's chosen action.
Joint Act(model::SableNetImpl& net, algos::ActionRule rule, int episodes) {
  torch::NoGradGuard guard;
  torch::manual_seed(1);
  auto obs = torch::eye(2).unsqueeze(0).expand({episodes, 2, 2}).contiguous();
  auto state = net.InitialState(episodes, torch::kCPU);
  net.BeginStep(&state, torch::Tensor());
  auto rep = net.EncodeStep(obs, &state);
  auto cq = net.CrossQueries(rep);
  torch::Tensor token = torch::zeros({episodes}, torch::kInt64);
  std::vector<torch::Tensor> acts;
  for (int i = 0; i < 2; ++i) {
    auto u = net.DecodeAgent(token, rep.select(1, i), cq, i, &state);
    torch::Tensor a;
    if (rule == algos::ActionRule::kGreedyQ) {
      a = net.QValues(u, nullptr).argmax(-1);
    } else if (rule == algos::ActionRule::kGreedyPolicy) {
      a = net.PolicyLogits(u).argmax(-1);
    } else {
      a = torch::multinomial(torch::softmax(net.PolicyLogits(u), -1), 1)
              .squeeze(-1);
    }
    acts.push_back(a);
    token = a + 1;
  }
  Joint j;
  j.p_11 =
      (acts[0].eq(1) & acts[1].eq(1)).to(torch::kFloat64).mean().item<double>();
  j.p_same = acts[0].eq(acts[1]).to(torch::kFloat64).mean().item<double>();
  return j;
}

TEST(LearningTest, BcLearnsToCopyThePreviousAgent) {
  TrainerOptions o = Options(algos::AlgorithmKind::kBc);
  Toy src(Toy::Behaviour::kCopy, o.train.batch_size, o.train.seq_len, 1);
  ASSERT_OK_AND_ASSIGN(auto trainer, Trainer::Create(o, &src));
  const Joint before =
      Act(trainer->model(), algos::ActionRule::kSamplePolicy, 2000);
  ASSERT_OK_AND_ASSIGN(TrainResult r,
                       trainer->Run(StopToken(), nullptr, nullptr));
  const Joint after =
      Act(trainer->model(), algos::ActionRule::kSamplePolicy, 2000);
  EXPECT_LT(before.p_same, 0.7);
  EXPECT_GT(after.p_same, 0.97) << "the expert always copies agent 0";
  EXPECT_NEAR(after.p_11, 0.5, 0.1) << "agent 0 is random in the data";
}

TEST(LearningTest, OryxLearnsTheBestJointActionFromRandomData) {
  TrainerOptions o = Options(algos::AlgorithmKind::kOryx);
  Toy src(Toy::Behaviour::kRandom, o.train.batch_size, o.train.seq_len, 2);
  ASSERT_OK_AND_ASSIGN(auto trainer, Trainer::Create(o, &src));
  ASSERT_OK_AND_ASSIGN(TrainResult r,
                       trainer->Run(StopToken(), nullptr, nullptr));
  const Joint after =
      Act(trainer->model(), algos::ActionRule::kSamplePolicy, 2000);
  // Behaviour cloning of this data would give p_11 = 0.25.
  EXPECT_GT(after.p_11, 0.8);
}

TEST(LearningTest, CqlLearnsTheBestJointActionFromRandomData) {
  TrainerOptions o = Options(algos::AlgorithmKind::kCql);
  // Uniform behaviour data is CQL's worst case: the regulariser
  // lse(Q) - E_data Q(a) is minimised by equal Q values, so the paper's
  // alpha = 10 shrinks agent 0's true gap (0.5 vs 0.25) towards zero within
  // a short run; alpha = 1 keeps the ordering learnable in 300 updates.
  o.algorithm.cql_alpha = 1.0;
  Toy src(Toy::Behaviour::kRandom, o.train.batch_size, o.train.seq_len, 3);
  ASSERT_OK_AND_ASSIGN(auto trainer, Trainer::Create(o, &src));
  ASSERT_OK_AND_ASSIGN(TrainResult r,
                       trainer->Run(StopToken(), nullptr, nullptr));
  const Joint after = Act(trainer->model(), algos::ActionRule::kGreedyQ, 200);
  EXPECT_GT(after.p_11, 0.99);
  // Q of agent 0's actions orders as the data says: 0.5 for 1, 0.25 for 0.
  torch::NoGradGuard g;
  auto& net = trainer->model();
  auto obs = torch::eye(2).unsqueeze(0);
  auto state = net.InitialState(1, torch::kCPU);
  auto rep = net.EncodeStep(obs, &state);
  auto cq = net.CrossQueries(rep);
  auto q0 = net.QValues(net.DecodeAgent(torch::zeros({1}, torch::kInt64),
                                        rep.select(1, 0), cq, 0, &state),
                        nullptr);
  EXPECT_GT(q0[0][1].item<double>(), q0[0][0].item<double>());
}

}  // namespace
}  // namespace mtmarl::train
