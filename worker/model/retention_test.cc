// Retention: the parallel, chunkwise and recurrent forms agree (docs/models.md,
// 'Network' item 5), with episode resets inside the window and a carried-in
// state.
#include "worker/model/retention.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace mtmarl::model {
namespace {

double MaxAbsDiff(const torch::Tensor& a, const torch::Tensor& b) {
  return (a - b).abs().max().item<double>();
}

TEST(RetentionTest, HeadDecaysMatchSpecTable) {
  auto k = HeadDecays(4, 0.8);
  const double expected[] = {0.775, 0.790079, 0.796063, 0.798438};
  for (int h = 0; h < 4; ++h) {
    EXPECT_NEAR(k[h].item<double>(), expected[h], 1e-6) << "head " << h;
  }
  EXPECT_NEAR(HeadDecays(1, 1.0)[0].item<double>(), 1.0 - 1.0 / 32, 1e-12);
}

struct Inputs {
  torch::Tensor q, k, v, resets, decay, state;
};

Inputs RandomInputs(int64_t b, int64_t h, int64_t t, int64_t n, int64_t hs,
                    uint64_t seed) {
  torch::manual_seed(seed);
  Inputs in;
  in.q = torch::randn({b, h, t * n, hs});
  in.k = torch::randn({b, h, t * n, hs});
  in.v = torch::randn({b, h, t * n, hs});
  in.resets = torch::zeros({b, t});
  // Resets at steps 2 and 5 for sequence 0, at step 0 and 3 for sequence 1,
  // none for the others.
  in.resets[0][2] = 1;
  in.resets[0][5] = 1;
  if (b > 1) {
    in.resets[1][0] = 1;
    in.resets[1][3] = 1;
  }
  in.decay = HeadDecays(h, 0.8).to(torch::kFloat32);
  in.state = torch::randn({b, h, hs, hs});
  return in;
}

// The recurrent form (docs/models.md, 'Network'): per step decay/reset, then
// the encoder adds all agents of the step at once; the decoder one token at a
// time.
RetentionOut Recurrent(const Inputs& in, int64_t n, bool causal) {
  const int64_t t_len = in.resets.size(1);
  torch::Tensor state = in.state.clone();
  std::vector<torch::Tensor> outs;
  for (int64_t t = 0; t < t_len; ++t) {
    DecayStates(state, in.decay, in.resets.select(1, t));
    auto sl = [&](const torch::Tensor& x) {
      return x.slice(2, t * n, (t + 1) * n);
    };
    if (!causal) {
      outs.push_back(RecurrentStepAll(sl(in.q), sl(in.k), sl(in.v), state));
    } else {
      for (int64_t i = 0; i < n; ++i) {
        const int64_t j = t * n + i;
        outs.push_back(RecurrentStepOne(in.q.select(2, j), in.k.select(2, j),
                                        in.v.select(2, j), state)
                           .unsqueeze(2));
      }
    }
  }
  return {torch::cat(outs, 2), state};
}

// A direct double-precision evaluation of the definition of docs/models.md,
// 'Network' (explicit decay matrix entries, loops over tokens).
torch::Tensor Definition(const Inputs& in, int64_t n, bool causal) {
  const int64_t b = in.q.size(0), h = in.q.size(1), c = in.q.size(2),
                hs = in.q.size(3), t_len = c / n;
  auto q = in.q.to(torch::kFloat64), k = in.k.to(torch::kFloat64),
       v = in.v.to(torch::kFloat64), s = in.state.to(torch::kFloat64);
  auto out = torch::zeros({b, h, c, hs}, torch::kFloat64);
  auto r = in.resets.accessor<float, 2>();
  for (int64_t bi = 0; bi < b; ++bi) {
    for (int64_t hi = 0; hi < h; ++hi) {
      const double kappa = in.decay[hi].item<double>();
      for (int64_t j = 0; j < c; ++j) {
        const int64_t tj = j / n;
        auto acc = torch::zeros({hs}, torch::kFloat64);
        for (int64_t l = 0; l < c; ++l) {
          const int64_t tl = l / n;
          if (tl > tj || (causal && l > j)) continue;
          bool cut = false;
          for (int64_t u = tl + 1; u <= tj; ++u) cut |= r[bi][u] > 0;
          if (cut) continue;
          const double m = std::pow(kappa, tj - tl);
          acc += m * (q[bi][hi][j] * k[bi][hi][l]).sum() * v[bi][hi][l];
        }
        bool reset_before = false;
        for (int64_t u = 0; u <= tj; ++u) reset_before |= r[bi][u] > 0;
        if (!reset_before) {
          acc += std::pow(kappa, tj + 1) *
                 torch::matmul(q[bi][hi][j].unsqueeze(0), s[bi][hi]).squeeze(0);
        }
        out[bi][hi][j] = acc;
      }
    }
  }
  return out;
}

class RetentionFormsTest : public ::testing::TestWithParam<bool> {};

TEST_P(RetentionFormsTest, ParallelMatchesDefinitionAndRecurrent) {
  const bool causal = GetParam();
  const int64_t n = 3;
  Inputs in = RandomInputs(/*b=*/3, /*h=*/2, /*t=*/6, n, /*hs=*/4, 7);
  RetentionOut par = ParallelRetention(in.q, in.k, in.v, in.resets, in.decay, n,
                                       causal, in.state);
  RetentionOut rec = Recurrent(in, n, causal);
  EXPECT_LT(MaxAbsDiff(par.out, rec.out), 1e-5);
  EXPECT_LT(MaxAbsDiff(par.state, rec.state), 1e-5);
  EXPECT_LT(MaxAbsDiff(par.out.to(torch::kFloat64), Definition(in, n, causal)),
            1e-5);
  // The resets matter: without them the outputs differ.
  Inputs no_reset = in;
  no_reset.resets = torch::zeros_like(in.resets);
  RetentionOut other =
      ParallelRetention(no_reset.q, no_reset.k, no_reset.v, no_reset.resets,
                        no_reset.decay, n, causal, no_reset.state);
  EXPECT_GT(MaxAbsDiff(par.out, other.out), 1e-2);
}

TEST_P(RetentionFormsTest, ChunkwiseMatchesParallelForEveryChunkSize) {
  const bool causal = GetParam();
  const int64_t n = 4, t_len = 7;
  Inputs in = RandomInputs(/*b=*/2, /*h=*/4, t_len, n, /*hs=*/8, 11);
  RetentionOut par = ParallelRetention(in.q, in.k, in.v, in.resets, in.decay, n,
                                       causal, in.state);
  for (int64_t chunk : {1, 2, 3, 5, 7}) {
    RetentionOut ch = ChunkwiseRetention(in.q, in.k, in.v, in.resets, in.decay,
                                         n, causal, in.state, chunk);
    EXPECT_LT(MaxAbsDiff(par.out, ch.out), 1e-5) << "chunk " << chunk;
    EXPECT_LT(MaxAbsDiff(par.state, ch.state), 1e-5) << "chunk " << chunk;
  }
  // Zero initial state (the training case) through the undefined tensor.
  RetentionOut zero = ChunkwiseRetention(in.q, in.k, in.v, in.resets, in.decay,
                                         n, causal, torch::Tensor(), 2);
  Inputs zin = in;
  zin.state = torch::zeros_like(in.state);
  EXPECT_LT(MaxAbsDiff(zero.out, Recurrent(zin, n, causal).out), 1e-5);
}

INSTANTIATE_TEST_SUITE_P(EncoderAndDecoder, RetentionFormsTest,
                         ::testing::Values(false, true), [](const auto& info) {
                           return info.param ? "Causal" : "Full";
                         });

TEST(MultiScaleRetentionTest, WindowFormMatchesRecurrentSteps) {
  torch::manual_seed(3);
  const int64_t b = 2, t_len = 5, n = 3, d = 32, h = 4;
  MultiScaleRetention msr(d, h, 0.8);
  auto x = torch::randn({b, t_len * n, d});
  auto obs = torch::randn({b, t_len * n, d});
  auto resets = torch::zeros({b, t_len});
  resets[1][2] = 1;
  torch::NoGradGuard guard;
  // Encoder (full), decoder self (causal), decoder cross (causal, query obs).
  auto enc = msr->Forward(x, x, x, resets, n, false, 0);
  auto dec = msr->Forward(x, x, x, resets, n, true, 2);
  auto cross = msr->Forward(x, obs, x, resets, n, true, 0);
  auto s_enc = torch::zeros({b, h, d / h, d / h});
  auto s_dec = s_enc.clone(), s_cross = s_enc.clone();
  std::vector<torch::Tensor> enc_r, dec_r, cross_r;
  for (int64_t t = 0; t < t_len; ++t) {
    auto reset = resets.select(1, t);
    DecayStates(s_enc, msr->decay(), reset);
    DecayStates(s_dec, msr->decay(), reset);
    DecayStates(s_cross, msr->decay(), reset);
    enc_r.push_back(msr->StepAll(x.slice(1, t * n, (t + 1) * n), s_enc));
    for (int64_t i = 0; i < n; ++i) {
      auto xi = x.select(1, t * n + i);
      dec_r.push_back(msr->StepOneSelf(xi, s_dec).unsqueeze(1));
      cross_r.push_back(
          msr->StepOne(xi, msr->ProjectQuery(obs.select(1, t * n + i)), s_cross)
              .unsqueeze(1));
    }
  }
  // After the per-head GroupNorm (groups of h_s/H = 2 features here, which
  // amplifies float32 rounding of the retention sums) the forms agree to
  // ~1e-5 relative; the raw retention forms above meet 1e-5 absolute.
  EXPECT_LT(MaxAbsDiff(enc, torch::cat(enc_r, 1)), 1e-4);
  EXPECT_LT(MaxAbsDiff(dec, torch::cat(dec_r, 1)), 1e-4);
  EXPECT_LT(MaxAbsDiff(cross, torch::cat(cross_r, 1)), 1e-4);
}

}  // namespace
}  // namespace mtmarl::model
