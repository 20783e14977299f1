// SableExecutor: the fast CPU execution path gives the same decoder outputs
// and actions as the net's recurrent API (BeginStep / EncodeStep /
// CrossQueries / DecodeAgent + heads) over several env steps, for one and
// two blocks, the zero-init (skipped) and computed FFN, scalar and HL-Gauss
// Q heads, with rows dropped in between; its results do not depend on how
// many rows run together; sampling follows the inverse CDF of the masked
// policy; bad input is refused.
#include "worker/model/sable_exec.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <tuple>

#include "common/rng.h"
#include "worker/model/sable.h"

namespace mtmarl::model {
namespace {

ModelConfig SmallConfig(int blocks, bool ffn_zero, QHeadKind q) {
  ModelConfig c;
  c.obs_width = 7;
  c.num_actions = 4;
  c.embed_dim = 16;
  c.heads = 2;
  c.blocks = blocks;
  c.q_head = q;
  c.hl_gauss_bins = 11;
  c.value_min = -2;
  c.value_max = 3;
  c.ffn_zero_init = ffn_zero;
  return c;
}

struct StepData {
  std::vector<float> obs;      // [E, N, O]
  std::vector<uint8_t> legal;  // [E, N, A]
};

StepData RandomStep(Rng& rng, int64_t e, int64_t n, const ModelConfig& c) {
  StepData s;
  s.obs.resize(e * n * c.obs_width);
  for (float& x : s.obs) x = static_cast<float>(2.0 * rng.Uniform() - 1.0);
  s.legal.resize(e * n * c.num_actions);
  for (int64_t j = 0; j < e * n; ++j) {
    const int keep = static_cast<int>(rng.Below(c.num_actions));
    for (int a = 0; a < c.num_actions; ++a) {
      s.legal[j * c.num_actions + a] = a == keep || rng.Bernoulli(0.6);
    }
  }
  return s;
}

using Params = std::tuple<int, bool, QHeadKind, ExecActionRule>;

class ExecutorMatchesNetTest : public ::testing::TestWithParam<Params> {};

TEST_P(ExecutorMatchesNetTest, SameOutputsAndActions) {
  const auto [blocks, ffn_zero, qhead, rule] = GetParam();
  ModelConfig c = SmallConfig(blocks, ffn_zero, qhead);
  SableNet net(c);
  net->Initialize(5);
  {
    // The reference init keeps retention outputs tiny (N(0, 1/D^2)), which
    // would hide errors in the recurrent state; perturb every parameter so
    // that each term of the step matters.
    torch::NoGradGuard g;
    torch::manual_seed(17);
    for (auto& p : net->parameters()) p.add_(0.3 * torch::randn_like(p));
  }
  const int64_t n = 3, o = c.obs_width, a = c.num_actions;
  int64_t e = 5;
  auto ex_or = SableExecutor::Create(*net, n, e);
  ASSERT_TRUE(ex_or.ok()) << ex_or.status();
  auto& ex = *ex_or;
  ex->Reset(e);
  torch::NoGradGuard guard;
  SableState state = net->InitialState(e, torch::kCPU);
  Rng rng(9);
  std::vector<int> rows = {0, 1, 2, 3, 4};  // env instances still playing
  const int64_t total = 5;
  for (int t = 0; t < 5; ++t) {
    if (t == 3) {  // instances 1 and 3 finished
      ex->KeepRows({0, 2, 4});
      auto idx = torch::tensor(std::vector<int64_t>{0, 2, 4});
      for (auto* g : {&state.enc, &state.dec_self, &state.dec_cross})
        for (auto& s : *g) s = s.index_select(0, idx);
      rows = {0, 2, 4};
      e = 3;
    }
    StepData step = RandomStep(rng, total, n, c);
    std::vector<int32_t> actions(total * n, -1);
    std::vector<float> values(e * n * a);
    std::vector<float> uniforms(n * e);
    for (float& u : uniforms) u = static_cast<float>(1.0 - rng.Uniform());
    ExecStepIo io;
    io.obs = step.obs.data();
    io.obs_row_stride = n * o;
    io.legal = step.legal.data();
    io.legal_row_stride = n * a;
    io.source_rows = rows.data();
    io.uniforms = uniforms.data();
    io.actions = actions.data();
    io.action_row_stride = n;
    io.values = values.data();
    ex->Step(io, rule);

    // Reference: the net's recurrent API, fed the executor's actions.
    auto obs = torch::empty({e, n, o});
    for (int64_t k = 0; k < e; ++k) {
      std::memcpy(obs.data_ptr<float>() + k * n * o,
                  step.obs.data() + rows[k] * n * o, sizeof(float) * n * o);
    }
    net->BeginStep(&state, torch::Tensor());
    auto rep = net->EncodeStep(obs, &state);
    auto cross_q = net->CrossQueries(rep);
    auto token = torch::zeros({e}, torch::kInt64);
    for (int64_t i = 0; i < n; ++i) {
      auto u = net->DecodeAgent(token, rep.select(1, i), cross_q, i, &state);
      auto ref = rule == ExecActionRule::kGreedyQ ? net->QValues(u, nullptr)
                                                  : net->PolicyLogits(u);
      auto next = torch::empty({e}, torch::kInt64);
      for (int64_t k = 0; k < e; ++k) {
        for (int64_t j = 0; j < a; ++j) {
          const float want = ref[k][j].item<float>();
          EXPECT_NEAR(values[(k * n + i) * a + j], want,
                      2e-4 * std::max(1.0f, std::abs(want)))
              << "t " << t << " row " << k << " agent " << i << " action " << j;
        }
        const int32_t act = actions[rows[k] * n + i];
        ASSERT_GE(act, 0);
        ASSERT_LT(act, a);
        const uint8_t* legal = step.legal.data() + (rows[k] * n + i) * a;
        EXPECT_TRUE(legal[act]) << "illegal action chosen";
        // The choice follows the rule on the reference values.
        std::vector<double> v(a);
        for (int64_t j = 0; j < a; ++j) v[j] = ref[k][j].item<double>();
        if (rule == ExecActionRule::kSamplePolicy) {
          double m = -1e300, total_mass = 0;
          for (int64_t j = 0; j < a; ++j)
            if (legal[j]) m = std::max(m, v[j]);
          std::vector<double> cdf(a);
          for (int64_t j = 0; j < a; ++j) {
            total_mass += legal[j] ? std::exp(v[j] - m) : 0.0;
            cdf[j] = total_mass;
          }
          const double uu = uniforms[i * e + k] * total_mass;
          // act is the first index whose CDF reaches u (up to rounding).
          EXPECT_GE(cdf[act], uu - 1e-5);
          if (act > 0) {
            EXPECT_LT(cdf[act - 1], uu + 1e-5);
          }
        } else {
          int best = -1;
          for (int64_t j = 0; j < a; ++j)
            if (legal[j] && (best < 0 || v[j] > v[best])) best = j;
          EXPECT_NEAR(v[act], v[best], 1e-5);
        }
        next[k] = act + 1;
      }
      token = next;
    }
  }
}

INSTANTIATE_TEST_SUITE_P(
    Variants, ExecutorMatchesNetTest,
    ::testing::Values(
        Params{1, true, QHeadKind::kHlGauss, ExecActionRule::kGreedyPolicy},
        Params{1, true, QHeadKind::kHlGauss, ExecActionRule::kSamplePolicy},
        Params{1, true, QHeadKind::kHlGauss, ExecActionRule::kGreedyQ},
        Params{1, true, QHeadKind::kScalar, ExecActionRule::kGreedyQ},
        Params{2, true, QHeadKind::kNone, ExecActionRule::kSamplePolicy},
        Params{2, false, QHeadKind::kHlGauss, ExecActionRule::kGreedyQ},
        Params{1, false, QHeadKind::kScalar, ExecActionRule::kGreedyPolicy}));

// Row k's actions do not depend on which other rows run with it.
TEST(SableExecutorTest, RowsAreIndependent) {
  ModelConfig c = SmallConfig(1, true, QHeadKind::kHlGauss);
  SableNet net(c);
  net->Initialize(3);
  const int64_t n = 4, e = 6, o = c.obs_width, a = c.num_actions;
  auto all = SableExecutor::Create(*net, n, e);
  ASSERT_TRUE(all.ok());
  (*all)->Reset(e);
  std::vector<std::unique_ptr<SableExecutor>> singles;
  for (int64_t k = 0; k < e; ++k) {
    singles.push_back(std::move(*SableExecutor::Create(*net, n, 1)));
    singles.back()->Reset(1);
  }
  Rng rng(4);
  std::vector<int> rows(e);
  for (int64_t k = 0; k < e; ++k) rows[k] = static_cast<int>(k);
  for (int t = 0; t < 4; ++t) {
    StepData step = RandomStep(rng, e, n, c);
    std::vector<int32_t> batched(e * n), alone(e * n);
    std::vector<float> vb(e * n * a), va(n * a);
    ExecStepIo io;
    io.obs = step.obs.data();
    io.obs_row_stride = n * o;
    io.legal = step.legal.data();
    io.legal_row_stride = n * a;
    io.source_rows = rows.data();
    io.actions = batched.data();
    io.action_row_stride = n;
    io.values = vb.data();
    (*all)->Step(io, ExecActionRule::kGreedyQ);
    for (int64_t k = 0; k < e; ++k) {
      io.source_rows = rows.data() + k;
      io.actions = alone.data();
      io.values = va.data();
      singles[k]->Step(io, ExecActionRule::kGreedyQ);
      for (int64_t j = 0; j < n * a; ++j) {
        EXPECT_NEAR(va[j], vb[k * n * a + j], 1e-5);
      }
    }
    EXPECT_EQ(batched, alone) << "step " << t;
  }
}

TEST(SableExecutorTest, RefusesBadInput) {
  ModelConfig c = SmallConfig(1, true, QHeadKind::kNone);
  SableNet net(c);
  EXPECT_FALSE(SableExecutor::Create(*net, 0, 4).ok());
  EXPECT_FALSE(SableExecutor::Create(*net, 2, 0).ok());
  net->to(torch::kFloat64);
  EXPECT_FALSE(SableExecutor::Create(*net, 2, 4).ok());
}

}  // namespace
}  // namespace mtmarl::model
