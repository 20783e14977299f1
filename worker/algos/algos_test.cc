// Losses: HL-Gauss projection, ICQ weights, CQL and Oryx hand cases,
// termination/truncation handling, masking and padding neutrality, agent
// permutation, batch validation.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>

#include "common/status_matchers.h"
#include "worker/algos/algorithm.h"
#include "worker/algos/hl_gauss.h"

namespace mtmarl::algos {
namespace {

using model::ModelConfig;
using model::QHeadKind;
using model::SableNet;
using model::SableNetImpl;
using ::mtmarl::testing::StatusIs;

TEST(HlGaussTest, MassSumsToOneAndMeanMatchesTarget) {
  HlGaussSupport s{-1.0, 1.0, 51, 0.75};
  auto centres = HlGaussCentres(s, torch::kFloat64);
  auto y = torch::linspace(-0.9, 0.9, 37, torch::kFloat64);
  auto p = HlGaussProject(y, s);
  ASSERT_EQ(p.sizes(), (std::vector<int64_t>{37, 51}));
  EXPECT_LT((p.sum(-1) - 1).abs().max().item<double>(), 1e-12);
  EXPECT_GE(p.min().item<double>(), 0.0);
  const double width = 2.0 / 51;
  auto mean = (p * centres).sum(-1);
  EXPECT_LT((mean - y).abs().max().item<double>(), 0.02 * width);
  // Most of the mass sits within a few bins of the target.
  auto near = (p * ((centres - y.unsqueeze(-1)).abs() < 2.5 * width)).sum(-1);
  EXPECT_GT(near.min().item<double>(), 0.99);
}

TEST(HlGaussTest, TargetsOutsideTheSupportAreClipped) {
  HlGaussSupport s{-20.0, 20.0, 51, 0.75};
  auto p_hi =
      HlGaussProject(torch::tensor({20.0, 35.0, 1e6}, torch::kFloat64), s);
  EXPECT_TRUE(torch::allclose(p_hi[0], p_hi[1]));
  EXPECT_TRUE(torch::allclose(p_hi[0], p_hi[2]));
  EXPECT_FALSE(torch::isnan(p_hi).any().item<bool>());
  auto p_lo = HlGaussProject(torch::tensor({-1e9}, torch::kFloat32), s);
  EXPECT_FALSE(torch::isnan(p_lo).any().item<bool>());
  EXPECT_NEAR(p_lo.sum().item<double>(), 1.0, 1e-5);
  // The edge bin holds the most mass; the mean stays inside the support.
  EXPECT_EQ(p_hi[0].argmax().item<int64_t>(), 50);
  auto c = HlGaussCentres(s, torch::kFloat64);
  const double mean = (p_hi[0] * c).sum().item<double>();
  EXPECT_LT(mean, 20.0);
  EXPECT_GT(mean, 19.0);
}

TEST(HlGaussTest, CrossEntropyIsMinimalAtTheTarget) {
  HlGaussSupport s;
  auto p = HlGaussProject(torch::tensor({0.3}, torch::kFloat64), s);
  auto ce_self =
      HlGaussCrossEntropy(p.clamp_min(1e-30).log(), p).item<double>();
  auto ce_other = HlGaussCrossEntropy(
                      HlGaussProject(torch::tensor({-0.3}, torch::kFloat64), s)
                          .clamp_min(1e-30)
                          .log(),
                      p)
                      .item<double>();
  EXPECT_LT(ce_self, ce_other);
}

TEST(IcqWeightsTest, HandCase) {
  auto x = torch::tensor({0.0, std::log(3.0)}, torch::kFloat64).view({2, 1});
  auto w = BatchSoftmaxWeights(x, torch::ones({2, 1}, torch::kFloat64));
  EXPECT_NEAR(w[0][0].item<double>(), 0.5, 1e-12);
  EXPECT_NEAR(w[1][0].item<double>(), 1.5, 1e-12);
  // An invalid entry gets 0 and the rest are rescaled to mean 1.
  auto x3 = torch::tensor({0.0, 5.0, 1.0}, torch::kFloat64).view({3, 1});
  auto m3 = torch::tensor({1.0, 0.0, 1.0}, torch::kFloat64).view({3, 1});
  auto w3 = BatchSoftmaxWeights(x3, m3);
  const double e = std::exp(1.0);
  EXPECT_NEAR(w3[0][0].item<double>(), 2.0 / (1 + e), 1e-12);
  EXPECT_EQ(w3[1][0].item<double>(), 0.0);
  EXPECT_NEAR(w3[2][0].item<double>(), 2.0 * e / (1 + e), 1e-12);
  // A position with no valid entry gets all-zero weights, not NaN.
  auto w0 = BatchSoftmaxWeights(x3, torch::zeros({3, 1}, torch::kFloat64));
  EXPECT_EQ(w0.abs().sum().item<double>(), 0.0);
}

// Per-task softmax: a group's weights depend only on its own entries and
// have mean 1 over its valid entries.
TEST(IcqWeightsTest, PerTaskGroupsDoNotCompete) {
  auto x = torch::tensor({0.0, std::log(3.0), 100.0, 7.0}, torch::kFloat64)
               .view({4, 1});
  auto m = torch::ones({4, 1}, torch::kFloat64);
  auto groups =
      torch::tensor({1.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 1.0}, torch::kFloat64)
          .view({4, 2});
  auto w = BatchSoftmaxWeights(x, m, groups);
  EXPECT_NEAR(w[0][0].item<double>(), 0.5, 1e-12);  // task 0: 2 softmax(0, ln3)
  EXPECT_NEAR(w[1][0].item<double>(), 1.5, 1e-12);
  const double e = std::exp(-93.0);
  EXPECT_NEAR(w[2][0].item<double>(), 2.0 / (1 + e), 1e-12);
  EXPECT_NEAR(w[3][0].item<double>(), 2.0 * e / (1 + e), 1e-12);
  // One group equals the plain batch softmax; invalid entries stay 0.
  auto m2 = torch::tensor({1.0, 1.0, 0.0, 1.0}, torch::kFloat64).view({4, 1});
  auto one = torch::ones({4, 1}, torch::kFloat64);
  EXPECT_TRUE(torch::allclose(BatchSoftmaxWeights(x, m2, one),
                              BatchSoftmaxWeights(x, m2)));
  auto w2 = BatchSoftmaxWeights(x, m2, groups);
  EXPECT_EQ(w2[2][0].item<double>(), 0.0);
  EXPECT_NEAR(w2[3][0].item<double>(), 1.0, 1e-12);  // alone in its task
}

ModelConfig TinyConfig(QHeadKind q) {
  ModelConfig c;
  c.obs_width = 3;
  c.num_actions = 2;
  c.embed_dim = 16;
  c.heads = 2;
  c.q_head = q;
  c.hl_gauss_bins = 21;
  c.value_min = -5;
  c.value_max = 5;
  return c;
}

// Makes the heads constant: Q(j, a) = q_bias[a], logits = logit_bias[a].
void MakeHeadsConstant(SableNet& net, std::vector<float> q_bias,
                       std::vector<float> logit_bias) {
  torch::NoGradGuard g;
  net->q_head->out->weight.zero_();
  net->q_head->out->bias.copy_(torch::tensor(q_bias));
  if (!net->policy_head.is_empty()) {
    net->policy_head->out->weight.zero_();
    net->policy_head->out->bias.copy_(torch::tensor(logit_bias));
  }
}

data::Batch HandBatch(int b, int t, int n, int o, int a) {
  data::Batch batch;
  batch.Resize(b, t, n, o, a);
  for (size_t i = 0; i < batch.obs.size(); ++i) batch.obs[i] = 0.1f * (i % 7);
  std::fill(batch.legal.begin(), batch.legal.end(), 1);
  std::fill(batch.agent_mask.begin(), batch.agent_mask.end(), 1);
  std::fill(batch.num_valid_agents.begin(), batch.num_valid_agents.end(), n);
  return batch;
}

double Metric(const LossResult& r, const std::string& name) {
  for (const auto& [k, v] : r.metrics) {
    if (k == name) return v.item<double>();
  }
  ADD_FAILURE() << "no metric " << name;
  return NAN;
}

TEST(CqlTest, HandCaseSignAndMagnitude) {
  ModelConfig mc = TinyConfig(QHeadKind::kScalar);
  mc.policy_head = false;
  SableNet online(mc), target(mc);
  online->Initialize(1);
  target->Initialize(1);
  MakeHeadsConstant(online, {1.f, 3.f}, {});
  MakeHeadsConstant(target, {1.f, 3.f}, {});
  AlgoConfig ac;
  ac.kind = AlgorithmKind::kCql;
  ASSERT_OK_AND_ASSIGN(auto algo, MakeAlgorithm(ac, mc));
  data::Batch batch = HandBatch(1, 2, 1, 3, 2);
  batch.actions = {0, 0};
  batch.rewards = {0.5f, 0.f};
  ASSERT_OK_AND_ASSIGN(LossBatch lb, MakeLossBatch(batch, torch::kCPU));
  LossResult r = algo->Loss(*online, target.get(), lb);
  const double gap = std::log(std::exp(1.0) + std::exp(3.0)) - 1.0;  // 2.1269
  const double td =
      0.5 * std::pow(0.5 + 0.99 * 3.0 - 1.0, 2);  // double-Q: a* = 1
  EXPECT_NEAR(Metric(r, "cql_term"), gap, 1e-5);
  EXPECT_NEAR(Metric(r, "critic_loss"), td, 1e-4);
  EXPECT_NEAR(r.loss.item<double>(), td + 10.0 * gap, 1e-3);
  // Sign: the regulariser's gradient raises the data action's Q and lowers
  // the other one (checked on the constant head bias, alpha dominating).
  online->zero_grad();
  (ac.cql_alpha *
   MaskedMean(
       torch::logsumexp(online->Forward(lb.inputs(), false, true).q, -1) -
           online->Forward(lb.inputs(), false, true).q_raw.select(-1, 0),
       lb.agent_mask))
      .backward();
  auto grad = online->q_head->out->bias.grad();
  EXPECT_LT(grad[0].item<double>(), 0.0);
  EXPECT_GT(grad[1].item<double>(), 0.0);

  // An illegal action drops out of the logsumexp.
  batch.legal = {1, 0, 1, 1};
  ASSERT_OK_AND_ASSIGN(LossBatch lb2, MakeLossBatch(batch, torch::kCPU));
  EXPECT_NEAR(Metric(algo->Loss(*online, target.get(), lb2), "cql_term"),
              (0.0 + gap) / 2, 1e-5);

  // Terminal step: no bootstrap. Truncated step: no TD term at all.
  batch.legal = {1, 1, 1, 1};
  batch.terminated = {1, 0};
  ASSERT_OK_AND_ASSIGN(LossBatch lb3, MakeLossBatch(batch, torch::kCPU));
  EXPECT_NEAR(Metric(algo->Loss(*online, target.get(), lb3), "critic_loss"),
              0.5 * 0.25, 1e-5);
  batch.terminated = {0, 0};
  batch.truncated = {1, 0};
  ASSERT_OK_AND_ASSIGN(LossBatch lb4, MakeLossBatch(batch, torch::kCPU));
  EXPECT_EQ(Metric(algo->Loss(*online, target.get(), lb4), "critic_loss"), 0.0);
  EXPECT_EQ(lb4.resets[0][1].item<float>(), 1.f);  // memory still resets
}

TEST(OryxTest, HandCase) {
  ModelConfig mc = TinyConfig(QHeadKind::kScalar);
  SableNet online(mc), target(mc);
  online->Initialize(2);
  target->Initialize(2);
  MakeHeadsConstant(online, {1.f, 3.f}, {0.f, 0.f});
  MakeHeadsConstant(target, {1.f, 3.f}, {0.f, 0.f});
  AlgoConfig ac;  // paper defaults: beta_v 1000, beta_p 0.1, gamma 0.99
  ASSERT_OK_AND_ASSIGN(auto algo, MakeAlgorithm(ac, mc));
  data::Batch batch = HandBatch(2, 2, 1, 3, 2);
  batch.actions = {0, 0, 1, 1};  // seq 0 takes action 0, seq 1 action 1
  batch.rewards = {0.3f, 0.f, 0.7f, 0.f};
  ASSERT_OK_AND_ASSIGN(LossBatch lb, MakeLossBatch(batch, torch::kCPU));
  online->zero_grad();
  LossResult r = algo->Loss(*online, target.get(), lb);
  // Value weights at t = 1 over the batch: 2 softmax([1, 3] / 1000).
  const double e0 = std::exp(1.0 / 1000), e1 = std::exp(3.0 / 1000);
  const double w0 = 2 * e0 / (e0 + e1), w1 = 2 * e1 / (e0 + e1);
  const double y0 = 0.3 + 0.99 * w0 * 1.0, y1 = 0.7 + 0.99 * w1 * 3.0;
  const double critic =
      0.5 * (std::pow(y0 - 1.0, 2) + std::pow(y1 - 3.0, 2)) / 2;
  EXPECT_NEAR(Metric(r, "critic_loss"), critic, 1e-4);
  // Advantages -1 / +1 (baseline 2); policy weights 2 softmax([-1, 1] / 0.1)
  // sum to 2 per position, so L_pi = log 2 with a uniform policy.
  EXPECT_NEAR(Metric(r, "policy_loss"), std::log(2.0), 1e-5);
  EXPECT_NEAR(r.loss.item<double>(), critic + std::log(2.0), 1e-4);
  EXPECT_NEAR(Metric(r, "policy_weight_max"), 2.0 / (1 + std::exp(-20.0)),
              1e-6);
  // The policy gradient favours the positive-advantage data action (1).
  r.loss.backward();
  auto g = online->policy_head->out->bias.grad();
  const double u1 = 2.0 / (1 + std::exp(-20.0)), u0 = 2.0 - u1;
  EXPECT_NEAR(g[0].item<double>(), 0.25 * (u1 - u0), 1e-5);
  EXPECT_NEAR(g[1].item<double>(), -0.25 * (u1 - u0), 1e-5);
}

// The sequences of `batch` listed in `keep`, in that order.
data::Batch SelectSequences(const data::Batch& in,
                            const std::vector<int>& keep) {
  data::Batch out;
  const int t = in.seq_len, n = in.num_agents, o = in.obs_width,
            a = in.num_actions;
  out.Resize(static_cast<int>(keep.size()), t, n, o, a);
  const size_t tn = static_cast<size_t>(t) * n;
  for (size_t r = 0; r < keep.size(); ++r) {
    const size_t s = keep[r];
    std::copy_n(&in.obs[s * tn * o], tn * o, &out.obs[r * tn * o]);
    std::copy_n(&in.legal[s * tn * a], tn * a, &out.legal[r * tn * a]);
    std::copy_n(&in.actions[s * tn], tn, &out.actions[r * tn]);
    std::copy_n(&in.rewards[s * tn], tn, &out.rewards[r * tn]);
    std::copy_n(&in.agent_mask[s * tn], tn, &out.agent_mask[r * tn]);
    std::copy_n(&in.terminated[s * t], t, &out.terminated[r * t]);
    std::copy_n(&in.truncated[s * t], t, &out.truncated[r * t]);
    out.task_index[r] = in.task_index[s];
    out.num_valid_agents[r] = in.num_valid_agents[s];
  }
  return out;
}

// Random full batch helper for invariance tests.
data::Batch RandomBatch(int b, int t, int n, int real, int o, int a,
                        uint64_t seed) {
  Rng rng(seed);
  data::Batch batch;
  batch.Resize(b, t, n, o, a);
  for (int s = 0; s < b; ++s) {
    for (int k = 0; k < t; ++k) {
      batch.terminated[s * t + k] = rng.Bernoulli(0.15);
      batch.truncated[s * t + k] =
          !batch.terminated[s * t + k] && rng.Bernoulli(0.05);
      const float reward = rng.UniformFloat(-1, 1);
      for (int i = 0; i < n; ++i) {
        const size_t j = (static_cast<size_t>(s) * t + k) * n + i;
        const bool is_real = i < real;
        batch.agent_mask[j] = is_real;
        batch.rewards[j] = is_real ? reward : 0.f;
        for (int f = 0; f < o; ++f) {
          batch.obs[j * o + f] = is_real ? rng.UniformFloat(-1, 1) : 0.f;
        }
        for (int x = 0; x < a; ++x) {
          batch.legal[j * a + x] =
              is_real ? (x == 0 || rng.Bernoulli(0.7)) : x == 0;
        }
        int act = 0;
        if (is_real) {
          do act = rng.Below(a);
          while (!batch.legal[j * a + act]);
        }
        batch.actions[j] = act;
      }
    }
    batch.num_valid_agents[s] = real;
  }
  return batch;
}

data::Batch DropPads(const data::Batch& in, int real) {
  data::Batch out;
  const int b = in.batch_size, t = in.seq_len, n = in.num_agents,
            o = in.obs_width, a = in.num_actions;
  out.Resize(b, t, real, o, a);
  for (int s = 0; s < b * t; ++s) {
    for (int i = 0; i < real; ++i) {
      const size_t src = static_cast<size_t>(s) * n + i,
                   dst = static_cast<size_t>(s) * real + i;
      out.actions[dst] = in.actions[src];
      out.rewards[dst] = in.rewards[src];
      out.agent_mask[dst] = in.agent_mask[src];
      std::copy_n(&in.obs[src * o], o, &out.obs[dst * o]);
      std::copy_n(&in.legal[src * a], a, &out.legal[dst * a]);
    }
  }
  out.terminated = in.terminated;
  out.truncated = in.truncated;
  out.num_valid_agents = in.num_valid_agents;
  return out;
}

class AllAlgorithmsTest : public ::testing::TestWithParam<AlgorithmKind> {
 protected:
  ModelConfig Model() const {
    ModelConfig mc =
        TinyConfig(GetParam() == AlgorithmKind::kBc ? QHeadKind::kNone
                                                    : QHeadKind::kHlGauss);
    mc.obs_width = 5;
    mc.num_actions = 4;
    mc.blocks = 2;
    return mc;
  }
  // head_scale multiplies the heads' output weights (their 0.01 init makes
  // logits and Q values ~1e-2, which hides small differences in the trunk).
  double LossOf(const data::Batch& batch, const ModelConfig& mc,
                float head_scale = 1.f) {
    SableNet online(mc), target(mc);
    online->Initialize(5);
    target->Initialize(6);
    if (head_scale != 1.f) {
      torch::NoGradGuard g;
      for (SableNet* net : {&online, &target}) {
        if (!(*net)->policy_head.is_empty())
          (*net)->policy_head->out->weight.mul_(head_scale);
        if (!(*net)->q_head.is_empty())
          (*net)->q_head->out->weight.mul_(head_scale);
      }
    }
    AlgoConfig ac;
    ac.kind = GetParam();
    auto algo = MakeAlgorithm(ac, mc);
    EXPECT_TRUE(algo.ok());
    auto lb = MakeLossBatch(batch, torch::kCPU);
    EXPECT_TRUE(lb.ok()) << lb.status();
    torch::NoGradGuard g;
    LossResult r = (*algo)->Loss(
        *online, (*algo)->needs_target() ? target.get() : nullptr, *lb);
    EXPECT_TRUE(std::isfinite(r.loss.item<double>()));
    return r.loss.item<double>();
  }
};

// Zero-padded agents after the real ones do not change the loss
// (docs/models.md, 'Network' and 'Losses'): the masked means and
// ICQ batch softmaxes ignore them exactly.
TEST_P(AllAlgorithmsTest, PaddingIsNeutral) {
  const ModelConfig mc = Model();
  data::Batch padded = RandomBatch(6, 5, 5, 3, mc.obs_width, mc.num_actions, 1);
  const double with_pads = LossOf(padded, mc);
  const double without = LossOf(DropPads(padded, 3), mc);
  EXPECT_NEAR(with_pads, without, 1e-5 * std::max(1.0, std::abs(without)));
}

// `in`'s agents (all real) spread over the slots of `pattern` (true = the
// next real agent, false = a zero pad with only action 0 legal).
data::Batch InterleavePads(const data::Batch& in,
                           const std::vector<bool>& pattern) {
  data::Batch out;
  const int b = in.batch_size, t = in.seq_len, n = in.num_agents,
            o = in.obs_width, a = in.num_actions;
  const int slots = static_cast<int>(pattern.size());
  out.Resize(b, t, slots, o, a);
  for (int s = 0; s < b * t; ++s) {
    for (int k = 0, i = 0; k < slots; ++k) {
      const size_t dst = static_cast<size_t>(s) * slots + k;
      out.legal[dst * a] = 1;  // a pad: only action 0, zero obs, mask 0
      if (!pattern[k]) continue;
      const size_t src = static_cast<size_t>(s) * n + i++;
      out.actions[dst] = in.actions[src];
      out.rewards[dst] = in.rewards[src];
      out.agent_mask[dst] = in.agent_mask[src];
      std::copy_n(&in.obs[src * o], o, &out.obs[dst * o]);
      std::copy_n(&in.legal[src * a], a, &out.legal[dst * a]);
    }
  }
  out.terminated = in.terminated;
  out.truncated = in.truncated;
  out.num_valid_agents = in.num_valid_agents;
  out.task_index = in.task_index;
  return out;
}

// Pads anywhere among the real agents, as the per-update shuffle of all
// N_max slots puts them, do not change the loss: it equals the loss of the
// real agents alone in the same order.
TEST_P(AllAlgorithmsTest, PaddingIsNeutralWhereverThePadsAre) {
  const ModelConfig mc = Model();
  data::Batch compact =
      RandomBatch(6, 5, 3, 3, mc.obs_width, mc.num_actions, 31);
  const double without = LossOf(compact, mc, 100.f);
  for (const std::vector<bool>& pattern : std::vector<std::vector<bool>>{
           {false, true, false, true, true, false},
           {true, false, false, true, false, true},
           {false, false, false, true, true, true}}) {
    EXPECT_NEAR(LossOf(InterleavePads(compact, pattern), mc, 100.f), without,
                1e-5 * std::max(1.0, std::abs(without)));
  }
}

// Reordering the sequences of a batch does not change the loss (batch-axis
// softmaxes and masked means are symmetric in b).
TEST_P(AllAlgorithmsTest, InvariantToSequenceOrder) {
  const ModelConfig mc = Model();
  data::Batch batch = RandomBatch(5, 4, 3, 3, mc.obs_width, mc.num_actions, 2);
  data::Batch rev = batch;
  const int b = 5;
  const size_t per = batch.obs.size() / b, pa = batch.actions.size() / b,
               pl = batch.legal.size() / b, pt = batch.terminated.size() / b;
  for (int s = 0; s < b; ++s) {
    const int r = b - 1 - s;
    std::copy_n(&batch.obs[s * per], per, &rev.obs[r * per]);
    std::copy_n(&batch.actions[s * pa], pa, &rev.actions[r * pa]);
    std::copy_n(&batch.rewards[s * pa], pa, &rev.rewards[r * pa]);
    std::copy_n(&batch.agent_mask[s * pa], pa, &rev.agent_mask[r * pa]);
    std::copy_n(&batch.legal[s * pl], pl, &rev.legal[r * pl]);
    std::copy_n(&batch.terminated[s * pt], pt, &rev.terminated[r * pt]);
    std::copy_n(&batch.truncated[s * pt], pt, &rev.truncated[r * pt]);
  }
  EXPECT_NEAR(LossOf(batch, mc), LossOf(rev, mc), 1e-5);
}

// MT Oryx's ICQ softmaxes run within each task: on a batch of two tasks of
// equal size, the loss is the mean of the losses of each task's sequences
// alone, even when one task's Q values (hence advantages) are on a much
// larger scale. A softmax over the whole batch gives that task most of the
// policy weight and breaks the equality.
TEST(OryxTest, IcqSoftmaxIsPerTask) {
  ModelConfig mc = TinyConfig(QHeadKind::kScalar);
  mc.obs_width = 5;
  mc.num_actions = 4;
  SableNet online(mc), target(mc);
  online->Initialize(11);
  target->Initialize(12);
  {
    // Large, input-dependent Q values: advantages of order 1-10, so the
    // softmax over adv / 0.1 is far from uniform.
    torch::NoGradGuard g;
    online->q_head->out->weight.mul_(2000);
    target->q_head->out->weight.mul_(2000);
  }
  AlgoConfig ac;
  ASSERT_OK_AND_ASSIGN(auto algo, MakeAlgorithm(ac, mc));
  data::Batch batch = RandomBatch(8, 4, 3, 3, mc.obs_width, mc.num_actions, 9);
  for (int s = 0; s < 8; ++s) batch.task_index[s] = s % 2;
  // Equal critic counts in both tasks (a truncated step leaves the TD term),
  // so how tasks are weighted in the means does not matter here.
  std::fill(batch.truncated.begin(), batch.truncated.end(), 0);
  // Task 1's observations on another scale: other Q values, other advantages.
  const size_t per = batch.obs.size() / 8;
  for (int s = 1; s < 8; s += 2) {
    for (size_t k = 0; k < per; ++k) batch.obs[s * per + k] *= 6.f;
  }
  auto loss = [&](const data::Batch& b) {
    auto lb = MakeLossBatch(b, torch::kCPU);
    EXPECT_TRUE(lb.ok()) << lb.status();
    torch::NoGradGuard g;
    LossResult r = algo->Loss(*online, target.get(), *lb);
    return std::make_pair(r.loss.item<double>(), Metric(r, "policy_loss"));
  };
  const auto mixed = loss(batch);
  const auto t0 = loss(SelectSequences(batch, {0, 2, 4, 6}));
  const auto t1 = loss(SelectSequences(batch, {1, 3, 5, 7}));
  EXPECT_NEAR(mixed.second, 0.5 * (t0.second + t1.second),
              1e-4 * std::max(1.0, std::abs(mixed.second)));
  EXPECT_NEAR(mixed.first, 0.5 * (t0.first + t1.first),
              1e-4 * std::max(1.0, std::abs(mixed.first)));
}

// Each task weighs the same, whatever its number of agents: on a batch of a
// 1-agent task and a 4-agent task (padded to 4 slots), the loss is the mean
// of the two tasks' losses, not a mean over all real tokens (which would
// weigh the 4-agent task 4x). The 4-agent task has a single legal action,
// so its policy and CQL terms are 0 and a token mean would be far off.
TEST_P(AllAlgorithmsTest, TasksWeighEquallyWhateverTheirAgentCount) {
  const ModelConfig mc = Model();
  data::Batch one = RandomBatch(4, 4, 4, 1, mc.obs_width, mc.num_actions, 21);
  data::Batch four = RandomBatch(4, 4, 4, 4, mc.obs_width, mc.num_actions, 22);
  for (size_t j = 0; j < four.actions.size(); ++j) {
    four.actions[j] = 0;
    for (int x = 0; x < mc.num_actions; ++x) {
      four.legal[j * mc.num_actions + x] = x == 0;
    }
  }
  // Interleave: sequences 0, 2, 4, 6 of task 0 and 1, 3, 5, 7 of task 1.
  data::Batch mixed;
  mixed.Resize(8, 4, 4, mc.obs_width, mc.num_actions);
  const size_t tn = 4 * 4, o = mc.obs_width, a = mc.num_actions;
  for (int s = 0; s < 8; ++s) {
    const data::Batch& src = s % 2 == 0 ? one : four;
    const size_t k = s / 2;
    std::copy_n(&src.obs[k * tn * o], tn * o, &mixed.obs[s * tn * o]);
    std::copy_n(&src.legal[k * tn * a], tn * a, &mixed.legal[s * tn * a]);
    std::copy_n(&src.actions[k * tn], tn, &mixed.actions[s * tn]);
    std::copy_n(&src.rewards[k * tn], tn, &mixed.rewards[s * tn]);
    std::copy_n(&src.agent_mask[k * tn], tn, &mixed.agent_mask[s * tn]);
    std::copy_n(&src.terminated[k * 4], 4, &mixed.terminated[s * 4]);
    std::copy_n(&src.truncated[k * 4], 4, &mixed.truncated[s * 4]);
    mixed.task_index[s] = s % 2;
    mixed.num_valid_agents[s] = src.num_valid_agents[k];
  }
  for (data::Batch* b : {&one, &four}) {
    std::fill(b->task_index.begin(), b->task_index.end(), 0);
  }
  const double l_one = LossOf(one, mc), l_four = LossOf(four, mc);
  const double l_mixed = LossOf(mixed, mc);
  EXPECT_NEAR(l_mixed, 0.5 * (l_one + l_four),
              1e-5 * std::max(1.0, std::abs(l_mixed)))
      << "one-agent task " << l_one << ", four-agent task " << l_four;
}

// Packed execution (docs/models.md, 'Training') equals padded-and-masked
// execution: a batch of three tasks with 2, 4 and 3 real agents, padded to 8
// slots and shuffled with one permutation of all slots (the sampler's
// default, so pads sit between real agents), with episode ends and
// truncations inside the windows. PackByTask runs each task at its own agent
// count; the loss, every metric and every parameter's gradient match the
// padded batch's to < 1e-5.
TEST_P(AllAlgorithmsTest, PackedEqualsPadded) {
  ModelConfig mc = Model();
  const int b = 9, t = 6, n = 8;
  data::Batch batch = RandomBatch(b, t, n, n, mc.obs_width, mc.num_actions, 41);
  const int real_of_task[3] = {2, 4, 3};
  const std::vector<int> perm = {5, 0, 7, 2, 1, 6, 3, 4};  // slot k <- perm[k]
  data::Batch shuffled = batch;
  for (int s = 0; s < b; ++s) {
    const int task = s / 3, real = real_of_task[task];
    shuffled.task_index[s] = task;
    shuffled.num_valid_agents[s] = real;
    for (int k = 0; k < t; ++k) {
      for (int slot = 0; slot < n; ++slot) {
        const int src = perm[slot];
        const size_t d = (static_cast<size_t>(s) * t + k) * n + slot,
                     j = (static_cast<size_t>(s) * t + k) * n + src;
        const bool is_real = src < real;
        shuffled.agent_mask[d] = is_real;
        shuffled.actions[d] = is_real ? batch.actions[j] : 0;
        shuffled.rewards[d] = is_real ? batch.rewards[j] : 0.f;
        for (int f = 0; f < mc.obs_width; ++f) {
          shuffled.obs[d * mc.obs_width + f] =
              is_real ? batch.obs[j * mc.obs_width + f] : 0.f;
        }
        for (int x = 0; x < mc.num_actions; ++x) {
          shuffled.legal[d * mc.num_actions + x] =
              is_real ? batch.legal[j * mc.num_actions + x] : x == 0;
        }
      }
    }
  }
  ASSERT_OK_AND_ASSIGN(LossBatch lb, MakeLossBatch(shuffled, torch::kCPU));
  const std::vector<LossBatch> parts = PackByTask(lb);
  ASSERT_EQ(parts.size(), 3u);
  std::vector<int64_t> widths;
  for (const LossBatch& p : parts) {
    EXPECT_EQ(p.obs.size(0), 3);
    widths.push_back(p.obs.size(2));
  }
  std::sort(widths.begin(), widths.end());
  EXPECT_EQ(widths, (std::vector<int64_t>{2, 3, 4}));  // no pad computed

  SableNet online(mc), target(mc);
  online->Initialize(5);
  target->Initialize(6);
  {
    // Larger heads, so that the trunk's contribution is not hidden by the
    // 0.01 output init.
    torch::NoGradGuard g;
    for (SableNet* net : {&online, &target}) {
      if (!(*net)->policy_head.is_empty())
        (*net)->policy_head->out->weight.mul_(10.f);
      if (!(*net)->q_head.is_empty()) (*net)->q_head->out->weight.mul_(10.f);
    }
  }
  AlgoConfig ac;
  ac.kind = GetParam();
  ASSERT_OK_AND_ASSIGN(auto algo, MakeAlgorithm(ac, mc));
  SableNetImpl* tgt = algo->needs_target() ? target.get() : nullptr;
  auto run = [&](const std::vector<LossBatch>& in,
                 std::map<std::string, torch::Tensor>* grads) {
    online->zero_grad();
    LossResult r = algo->LossOfParts(*online, tgt, in);
    r.loss.backward();
    for (const auto& p : online->named_parameters()) {
      if (p.value().grad().defined())
        (*grads)[p.key()] = p.value().grad().clone();
    }
    return r;
  };
  std::map<std::string, torch::Tensor> g_padded, g_packed;
  const LossResult padded = run({lb}, &g_padded);
  const LossResult packed = run(parts, &g_packed);
  EXPECT_NEAR(packed.loss.item<double>(), padded.loss.item<double>(), 1e-5);
  ASSERT_EQ(packed.metrics.size(), padded.metrics.size());
  for (size_t i = 0; i < padded.metrics.size(); ++i) {
    const double want = padded.metrics[i].second.item<double>();
    EXPECT_NEAR(packed.metrics[i].second.item<double>(), want,
                1e-5 * std::max(1.0, std::abs(want)))
        << padded.metrics[i].first;
  }
  ASSERT_EQ(g_packed.size(), g_padded.size());
  double largest = 0, worst = 0;
  for (const auto& [name, g] : g_padded) {
    ASSERT_TRUE(g_packed.count(name)) << name;
    const double diff = (g_packed[name] - g).abs().max().item<double>();
    EXPECT_LT(diff, 1e-5) << name;
    largest = std::max(largest, g.abs().max().item<double>());
    worst = std::max(worst, diff);
  }
  EXPECT_GT(largest, 1e-3);  // the gradients are not all ~0
  std::printf(
      "packed vs padded: loss %.9g vs %.9g, max |grad diff| %.3g "
      "(largest |grad| %.3g)\n",
      packed.loss.item<double>(), padded.loss.item<double>(), worst, largest);
}

// A batch without pads is its own single part; mask_padding false (pads
// count as agents, agent_mask 1) packs to the full width too.
TEST(PackByTaskTest, NothingToDropKeepsTheBatch) {
  data::Batch batch = RandomBatch(4, 3, 3, 3, 5, 4, 8);
  for (int s = 0; s < 4; ++s) batch.task_index[s] = s % 2;
  ASSERT_OK_AND_ASSIGN(LossBatch lb, MakeLossBatch(batch, torch::kCPU));
  const std::vector<LossBatch> parts = PackByTask(lb);
  ASSERT_EQ(parts.size(), 1u);
  EXPECT_TRUE(parts[0].obs.is_same(lb.obs));
}

INSTANTIATE_TEST_SUITE_P(Algorithms, AllAlgorithmsTest,
                         ::testing::Values(AlgorithmKind::kOryx,
                                           AlgorithmKind::kCql,
                                           AlgorithmKind::kBc),
                         [](const auto& info) {
                           return std::string(AlgorithmName(info.param));
                         });

// The per-update permutation moves every per-agent field of an agent
// together, identically at every step; the loss on the permuted batch equals
// the loss of the same data laid out in that agent order.
TEST(PermutationTest, MovesAgentsConsistently) {
  data::Batch batch = RandomBatch(4, 3, 5, 3, 2, 3, 3);
  // Tag agents: obs feature 0 = agent slot id for real agents.
  for (size_t j = 0; j < batch.actions.size(); ++j) {
    if (batch.agent_mask[j]) batch.obs[j * 2] = static_cast<float>(j % 5);
  }
  ASSERT_OK_AND_ASSIGN(LossBatch orig, MakeLossBatch(batch, torch::kCPU));
  for (PermutationMode mode :
       {PermutationMode::kAllSlots, PermutationMode::kPadsLast}) {
    LossBatch lb = orig;
    Rng rng(7);
    PermuteAgents(mode, rng, &lb);
    bool moved = false;
    for (int s = 0; s < 4; ++s) {
      for (int i = 0; i < 5; ++i) {
        // Find where slot i came from: by comparing full rows at t = 0.
        int src = -1;
        for (int k = 0; k < 5 && src < 0; ++k) {
          if (torch::equal(lb.obs[s][0][i], orig.obs[s][0][k]) &&
              lb.agent_mask[s][0][i].item<float>() ==
                  orig.agent_mask[s][0][k].item<float>()) {
            src = k;
          }
        }
        ASSERT_GE(src, 0);
        moved |= src != i;
        for (int t = 0; t < 3; ++t) {  // same source at every step, all fields
          EXPECT_TRUE(torch::equal(lb.obs[s][t][i], orig.obs[s][t][src]));
          EXPECT_TRUE(torch::equal(lb.legal[s][t][i], orig.legal[s][t][src]));
          EXPECT_EQ(lb.actions[s][t][i].item<int64_t>(),
                    orig.actions[s][t][src].item<int64_t>());
          EXPECT_EQ(lb.rewards[s][t][i].item<float>(),
                    orig.rewards[s][t][src].item<float>());
        }
        if (mode == PermutationMode::kPadsLast) {
          EXPECT_EQ(lb.agent_mask[s][0][i].item<float>() > 0, i < 3)
              << "pads last";
        }
      }
    }
    EXPECT_TRUE(moved) << PermutationName(mode);
    // Dones are per step, untouched.
    EXPECT_TRUE(torch::equal(lb.resets, orig.resets));
  }
  LossBatch same = orig;
  Rng rng(1);
  PermuteAgents(PermutationMode::kNone, rng, &same);
  EXPECT_TRUE(torch::equal(same.obs, orig.obs));
}

TEST(LossBatchTest, RejectsBadBatches) {
  data::Batch batch = RandomBatch(2, 3, 2, 2, 2, 3, 4);
  data::Batch bad = batch;
  bad.actions[3] = 7;
  EXPECT_THAT(MakeLossBatch(bad, torch::kCPU).status(),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       ::testing::HasSubstr("outside [0, 3)")));
  bad = batch;
  bad.legal[bad.actions[1] + 3 * 1] = 0;
  EXPECT_THAT(MakeLossBatch(bad, torch::kCPU).status(),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       ::testing::HasSubstr("illegal")));
  bad = batch;
  bad.obs.pop_back();
  EXPECT_THAT(MakeLossBatch(bad, torch::kCPU).status(),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       ::testing::HasSubstr("'obs'")));
  ModelConfig no_q = TinyConfig(QHeadKind::kNone);
  AlgoConfig ac;
  EXPECT_FALSE(MakeAlgorithm(ac, no_q).ok());
  EXPECT_FALSE(ParseAlgorithm("ppo").ok());
}

}  // namespace
}  // namespace mtmarl::algos
