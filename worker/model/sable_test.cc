// SableNet: parameter counts (docs/models.md, 'Network'), padding invisibility
// (docs/models.md, 'Network'), teacher-forced window == recurrent execution,
// init and masking.
#include "worker/model/sable.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>

#include "common/rng.h"

namespace mtmarl::model {
namespace {

ModelConfig RwareConfig(int embed) {
  ModelConfig c;
  c.obs_width = 66;  // Jumanji RWARE, sensor range 1
  c.num_actions = 5;
  c.embed_dim = embed;
  c.heads = 4;
  c.blocks = 1;
  c.q_head = QHeadKind::kHlGauss;
  c.hl_gauss_bins = 51;
  c.value_min = -20;
  c.value_max = 20;
  return c;
}

TEST(SableParamsTest, PaperParameterCountsOnRware) {
  const std::pair<int, int64_t> cases[] = {
      {64, 116582}, {512, 6206022}, {768, 13830854}};
  for (const auto& [embed, expected] : cases) {
    ModelConfig c = RwareConfig(embed);
    ASSERT_TRUE(ValidateModelConfig(c).ok());
    SableNet net(c);
    EXPECT_EQ(net->NumParameters(), expected) << "embed " << embed;
    EXPECT_EQ(ExpectedParameterCount(c), expected) << "embed " << embed;
  }
}

TEST(SableParamsTest, FormulaMatchesModuleForOtherShapes) {
  for (QHeadKind q :
       {QHeadKind::kNone, QHeadKind::kScalar, QHeadKind::kHlGauss}) {
    for (int blocks : {1, 2}) {
      for (bool policy : {true, false}) {
        if (!policy && q == QHeadKind::kNone) continue;
        ModelConfig c = RwareConfig(32);
        c.obs_width = 71;
        c.num_actions = 7;
        c.heads = 2;
        c.blocks = blocks;
        c.q_head = q;
        c.policy_head = policy;
        SableNet net(c);
        EXPECT_EQ(net->NumParameters(), ExpectedParameterCount(c))
            << QHeadKindName(q) << " blocks " << blocks << " policy " << policy;
      }
    }
  }
  ModelConfig scalar = RwareConfig(64);
  scalar.q_head = QHeadKind::kScalar;
  EXPECT_EQ(ExpectedParameterCount(scalar),
            100332);  // docs/models.md, 'Network'
}

TEST(SableParamsTest, RejectsBadConfigs) {
  ModelConfig c = RwareConfig(64);
  c.embed_dim = 40;  // not divisible by H^2 = 16
  EXPECT_FALSE(ValidateModelConfig(c).ok());
  c = RwareConfig(64);
  c.value_max = c.value_min;
  EXPECT_FALSE(ValidateModelConfig(c).ok());
  auto parsed = ModelConfigFromJson({{"embed_dims", 64}});
  EXPECT_FALSE(parsed.ok());
  auto round = ModelConfigFromJson(ModelConfigToJson(RwareConfig(128)));
  ASSERT_TRUE(round.ok());
  EXPECT_EQ(round->embed_dim, 128);
  EXPECT_EQ(round->q_head, QHeadKind::kHlGauss);
}

ModelConfig SmallConfig() {
  ModelConfig c;
  c.obs_width = 6;
  c.num_actions = 4;
  c.embed_dim = 16;
  c.heads = 2;
  c.blocks = 2;
  c.q_head = QHeadKind::kHlGauss;
  c.hl_gauss_bins = 11;
  return c;
}

SableInputs RandomWindow(int64_t b, int64_t t, int64_t n, const ModelConfig& c,
                         uint64_t seed) {
  torch::manual_seed(seed);
  SableInputs in;
  in.obs = torch::randn({b, t, n, c.obs_width});
  in.actions = torch::randint(0, c.num_actions, {b, t, n}, torch::kInt64);
  in.legal = torch::rand({b, t, n, c.num_actions}) > 0.3;
  // Every agent keeps its dataset action legal.
  in.legal.scatter_(3, in.actions.unsqueeze(-1), true);
  in.agent_mask = torch::ones({b, t, n});
  in.resets = torch::zeros({b, t});
  in.resets[0][2] = 1;
  return in;
}

TEST(SableNetTest, InitialisationFollowsReference) {
  ModelConfig c = SmallConfig();
  c.embed_dim = 64;
  c.heads = 4;
  SableNet net(c);
  net->Initialize(1);
  EncodeBlock eb(net->enc_blocks->ptr<EncodeBlockImpl>(0));
  EXPECT_EQ(eb->ffn->w_gate->weight.abs().max().item<float>(), 0.f);
  const double std = eb->retention->w_q->weight.std().item<double>();
  EXPECT_NEAR(std, 1.0 / 64, 0.1 / 64);
  // orthogonal(sqrt 2) on the (in=6, out=64) kernel: orthogonal rows of norm
  // sqrt(2), i.e. W^T W = 2 I for the torch weight [64, 6].
  auto w = net->obs_proj->weight;
  auto gram = torch::matmul(w.t(), w);
  EXPECT_LT((gram - 2 * torch::eye(6)).abs().max().item<double>(), 1e-4);
  // Same seed, same weights; other seed, other weights.
  SableNet again(c), other(c);
  again->Initialize(1);
  other->Initialize(2);
  EXPECT_TRUE(torch::equal(net->obs_proj->weight, again->obs_proj->weight));
  EXPECT_FALSE(torch::equal(net->obs_proj->weight, other->obs_proj->weight));
}

TEST(SableNetTest, IllegalActionsAreMasked) {
  ModelConfig c = SmallConfig();
  SableNet net(c);
  net->Initialize(3);
  SableInputs in = RandomWindow(2, 3, 3, c, 5);
  torch::NoGradGuard guard;
  SableOutput out = net->Forward(in);
  auto illegal = in.legal.logical_not();
  EXPECT_TRUE(
      out.logits.masked_select(illegal).eq(kMaskedValue).all().item<bool>());
  EXPECT_TRUE(out.q.masked_select(illegal).eq(kMaskedValue).all().item<bool>());
  auto probs = torch::softmax(out.logits, -1);
  EXPECT_EQ(probs.masked_select(illegal).abs().max().item<float>(), 0.f);
  EXPECT_FALSE(torch::isnan((probs * out.q).sum(-1)).any().item<bool>());
  // HL-Gauss expectation lies inside the support.
  auto legal_q = out.q_raw;
  EXPECT_LE(legal_q.max().item<double>(), c.value_max);
  EXPECT_GE(legal_q.min().item<double>(), c.value_min);
  EXPECT_EQ(out.q_logits.sizes(), (std::vector<int64_t>{2, 3, 3, 4, 11}));
}

// Padded agents (zero obs, zero token, appended after the real ones) change
// nothing for the real agents (docs/models.md, 'Network').
TEST(SableNetTest, PaddedAgentsAreInvisible) {
  for (int chunk : {0, 1}) {
    ModelConfig c = SmallConfig();
    c.chunk_steps = chunk;
    SableNet net(c);
    net->Initialize(9);
    const int64_t b = 3, t = 5, n = 3, pad = 2;
    SableInputs in = RandomWindow(b, t, n, c, 17);
    SableInputs padded = in;
    padded.obs =
        torch::cat({in.obs, torch::zeros({b, t, pad, c.obs_width})}, 2);
    padded.actions =
        torch::cat({in.actions, torch::zeros({b, t, pad}, torch::kInt64)}, 2);
    auto pad_legal = torch::zeros({b, t, pad, c.num_actions}, torch::kBool);
    pad_legal.select(3, 0).fill_(true);
    padded.legal = torch::cat({in.legal, pad_legal}, 2);
    padded.agent_mask =
        torch::cat({in.agent_mask, torch::zeros({b, t, pad})}, 2);
    torch::NoGradGuard guard;
    SableOutput a = net->Forward(in);
    SableOutput p = net->Forward(padded);
    auto real = [&](const torch::Tensor& x) { return x.slice(2, 0, n); };
    EXPECT_LT((a.logits - real(p.logits)).abs().max().item<double>(), 1e-5);
    EXPECT_LT((a.q_raw - real(p.q_raw)).abs().max().item<double>(), 1e-5);
    // A pad with a non-zero observation would not be invisible (the test can
    // fail).
    padded.obs.slice(2, n, n + pad).fill_(1.0);
    SableOutput bad = net->Forward(padded);
    EXPECT_GT((a.logits - real(bad.logits)).abs().max().item<double>(), 1e-4);
  }
}

// `in` (all agents real) spread over the slots of `pattern` (true = the next
// real agent, false = a zero pad with only action 0 legal).
SableInputs InterleavePads(const SableInputs& in,
                           const std::vector<bool>& pattern) {
  const int64_t b = in.obs.size(0), t = in.obs.size(1), o = in.obs.size(3),
                a = in.legal.size(3);
  const int64_t slots = static_cast<int64_t>(pattern.size());
  SableInputs out;
  out.obs = torch::zeros({b, t, slots, o});
  out.actions = torch::zeros({b, t, slots}, torch::kInt64);
  out.legal = torch::zeros({b, t, slots, a}, torch::kBool);
  out.legal.select(3, 0).fill_(true);
  out.agent_mask = torch::zeros({b, t, slots});
  out.resets = in.resets.clone();
  int64_t next = 0;
  for (int64_t k = 0; k < slots; ++k) {
    if (!pattern[k]) continue;
    out.obs.select(2, k).copy_(in.obs.select(2, next));
    out.actions.select(2, k).copy_(in.actions.select(2, next));
    out.legal.select(2, k).copy_(in.legal.select(2, next));
    out.agent_mask.select(2, k).fill_(1.0);
    ++next;
  }
  return out;
}

// The decoder input of every real agent is what execution feeds it when it
// runs the real agents in the same order: the start token for the first, the
// previous real agent's action + 1 for the others, whatever pads lie between
// them. (Before: an agent right after a pad got an all-zero token.)
TEST(SableNetTest, RealAgentsAfterPadsGetThePreviousRealAgentsAction) {
  const std::vector<bool> pattern = {false, true, false, false,
                                     true,  true, false, true};
  ModelConfig c = SmallConfig();
  SableInputs compact = RandomWindow(2, 3, 4, c, 31);
  SableInputs padded = InterleavePads(compact, pattern);
  torch::Tensor valid;
  auto tokens = ShiftedActionTokens(padded.actions, padded.agent_mask, &valid);
  for (int64_t s = 0; s < 2; ++s) {
    for (int64_t t = 0; t < 3; ++t) {
      int64_t rank = 0;  // position of the agent in execution order
      for (int64_t k = 0; k < static_cast<int64_t>(pattern.size()); ++k) {
        if (!pattern[k]) {
          EXPECT_EQ(valid[s][t][k].item<float>(), 0.f);
          EXPECT_EQ(tokens[s][t][k].item<int64_t>(), 0);
          continue;
        }
        // What execution feeds agent `rank` (worker/eval, DecodeAgent).
        const int64_t fed =
            rank == 0 ? 0 : compact.actions[s][t][rank - 1].item<int64_t>() + 1;
        EXPECT_EQ(tokens[s][t][k].item<int64_t>(), fed)
            << "seq " << s << " step " << t << " slot " << k;
        EXPECT_EQ(valid[s][t][k].item<float>(), 1.f);
        ++rank;
      }
    }
  }
  // The ablation switch restores the old rule: zero after a pad.
  auto old_rule =
      ShiftedActionTokens(padded.actions, padded.agent_mask, &valid, true);
  EXPECT_EQ(old_rule[0][0][1].item<int64_t>(), 0);  // slot 1 follows a pad
  EXPECT_EQ(valid[0][0][1].item<float>(), 0.f);
  EXPECT_EQ(old_rule[0][0][5].item<int64_t>(),  // slot 5 follows real slot 4
            padded.actions[0][0][4].item<int64_t>() + 1);
  // No pads: the plain og-marl shift.
  auto plain = ShiftedActionTokens(compact.actions, compact.agent_mask, &valid);
  EXPECT_TRUE(
      torch::equal(plain.select(2, 0), torch::zeros({2, 3}, torch::kInt64)));
  EXPECT_TRUE(
      torch::equal(plain.slice(2, 1, 4), compact.actions.slice(2, 0, 3) + 1));
}

// End to end: the training pass over a window with interleaved pads gives
// every real agent the logits and Q values that step-by-step execution of
// the real agents alone (the evaluator's loop) gives.
TEST(SableNetTest, InterleavedPadsTrainWhatExecutionRuns) {
  ModelConfig c = SmallConfig();
  SableNet net(c);
  net->Initialize(33);
  const int64_t b = 2, t_len = 4, n = 3;
  SableInputs compact = RandomWindow(b, t_len, n, c, 35);
  const std::vector<bool> pattern = {false, true, false, true, true, false};
  SableInputs padded = InterleavePads(compact, pattern);
  std::vector<int64_t> slot_of;
  for (int64_t k = 0; k < static_cast<int64_t>(pattern.size()); ++k) {
    if (pattern[k]) slot_of.push_back(k);
  }
  torch::NoGradGuard guard;
  SableOutput window = net->Forward(padded);
  SableState state = net->InitialState(b, torch::kCPU);
  for (int64_t t = 0; t < t_len; ++t) {
    net->BeginStep(&state, compact.resets.select(1, t));
    auto obs_rep = net->EncodeStep(compact.obs.select(1, t), &state);
    auto cross_q = net->CrossQueries(obs_rep);
    for (int64_t i = 0; i < n; ++i) {
      torch::Tensor token =
          i == 0 ? torch::zeros({b}, torch::kInt64)
                 : compact.actions.select(1, t).select(1, i - 1) + 1;
      auto u =
          net->DecodeAgent(token, obs_rep.select(1, i), cross_q, i, &state);
      auto q = net->QValues(u, nullptr);
      auto logits = net->PolicyLogits(u).masked_fill(
          compact.legal.select(1, t).select(1, i).logical_not(), kMaskedValue);
      const int64_t k = slot_of[i];
      EXPECT_LT((logits - window.logits.select(1, t).select(1, k))
                    .abs()
                    .max()
                    .item<double>(),
                1e-4)
          << "t " << t << " agent " << i << " slot " << k;
      EXPECT_LT((q - window.q_raw.select(1, t).select(1, k))
                    .abs()
                    .max()
                    .item<double>(),
                1e-5)
          << "t " << t << " agent " << i << " slot " << k;
    }
  }
}

// Pads never reach real agents: under any placement of the pads among the
// real agents (what the per-update shuffle of all N_max slots produces),
// every real agent's logits and Q values equal those of the same real agents
// without pads, in the same relative order: a pad's zero observation and
// zero token give it zero keys, values and gates in every retention (encoder,
// decoder self and cross), decay is per env step, and the next real agent's
// token skips it. Checked with 2 blocks, resets, whole-window and chunked
// retention. Negative control: a pad marked real (the "no masking"
// ablation) gets an action token and does change the real agents.
TEST(SableNetTest, PadsNeverReachRealAgentsWhereverTheShufflePutsThem) {
  ModelConfig c = SmallConfig();
  for (int chunk : {0, 1}) {
    c.chunk_steps = chunk;
    SableNet net(c);
    net->Initialize(41);
    {
      // Heads of order-1 outputs (the 0.01 init makes them ~1e-2), so the
      // tolerances below are strict relative to the values.
      torch::NoGradGuard g;
      net->policy_head->out->weight.mul_(100);
      net->q_head->out->weight.mul_(100);
    }
    const int64_t b = 3, t_len = 5, n = 3, slots = 7;
    SableInputs compact = RandomWindow(b, t_len, n, c, 43);
    compact.resets[1][3] = 1;
    torch::NoGradGuard guard;
    SableOutput ref = net->Forward(compact);
    Rng rng(45);
    for (int trial = 0; trial < 6; ++trial) {
      std::vector<bool> pattern(slots, false);
      std::fill(pattern.begin(), pattern.begin() + n, true);
      std::shuffle(pattern.begin(), pattern.end(), rng);
      SableInputs padded = InterleavePads(compact, pattern);
      SableOutput out = net->Forward(padded);
      int64_t i = 0;
      for (int64_t k = 0; k < slots; ++k) {
        if (!pattern[k]) continue;
        EXPECT_LT((out.logits.select(2, k) - ref.logits.select(2, i))
                      .abs()
                      .max()
                      .item<double>(),
                  1e-5)
            << "chunk " << chunk << " trial " << trial << " slot " << k;
        EXPECT_LT((out.q_raw.select(2, k) - ref.q_raw.select(2, i))
                      .abs()
                      .max()
                      .item<double>(),
                  1e-5);
        ++i;
      }
      if (trial == 0) {
        // A pad that is not masked is not invisible (the test can fail).
        SableInputs unmasked = padded;
        unmasked.agent_mask.fill_(1.0);
        SableOutput bad = net->Forward(unmasked);
        double diff = 0;
        for (int64_t k = 0, j = 0; k < slots; ++k) {
          if (!pattern[k]) continue;
          diff = std::max(diff,
                          (bad.logits.select(2, k) - ref.logits.select(2, j++))
                              .abs()
                              .max()
                              .item<double>());
        }
        EXPECT_GT(diff, 1e-3);  // 100x the tolerance of the checks above
      }
    }
  }
}

// The teacher-forced window pass and step-by-step recurrent execution fed the
// same actions give the same logits and Q values.
TEST(SableNetTest, WindowForwardMatchesRecurrentExecution) {
  ModelConfig c = SmallConfig();
  SableNet net(c);
  net->Initialize(21);
  const int64_t b = 2, t_len = 6, n = 3;
  SableInputs in = RandomWindow(b, t_len, n, c, 23);
  in.resets[1][4] = 1;
  torch::NoGradGuard guard;
  SableOutput window = net->Forward(in);
  SableState state = net->InitialState(b, torch::kCPU);
  for (int64_t t = 0; t < t_len; ++t) {
    net->BeginStep(&state, in.resets.select(1, t));
    auto obs_rep = net->EncodeStep(in.obs.select(1, t), &state);
    auto cross_q = net->CrossQueries(obs_rep);
    for (int64_t i = 0; i < n; ++i) {
      torch::Tensor token = i == 0
                                ? torch::zeros({b}, torch::kInt64)
                                : in.actions.select(1, t).select(1, i - 1) + 1;
      auto u =
          net->DecodeAgent(token, obs_rep.select(1, i), cross_q, i, &state);
      auto logits = net->PolicyLogits(u);
      auto q = net->QValues(u, nullptr);
      auto legal = in.legal.select(1, t).select(1, i);
      auto wl = window.logits.select(1, t).select(1, i);
      EXPECT_LT((logits.masked_fill(legal.logical_not(), kMaskedValue) - wl)
                    .abs()
                    .max()
                    .item<double>(),
                1e-4)
          << "t " << t << " agent " << i;
      EXPECT_LT((q - window.q_raw.select(1, t).select(1, i))
                    .abs()
                    .max()
                    .item<double>(),
                1e-5);
    }
  }
}

}  // namespace
}  // namespace mtmarl::model
