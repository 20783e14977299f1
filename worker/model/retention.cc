#include "worker/model/retention.h"

#include <cmath>

namespace mtmarl::model {

namespace F = torch::nn::functional;

torch::Tensor HeadDecays(int num_heads, double decay_scaling) {
  auto opts = torch::TensorOptions().dtype(torch::kFloat64);
  torch::Tensor ell =
      num_heads == 1 ? torch::full({1}, std::log(1.0 / 32.0), opts)
                     : torch::linspace(std::log(1.0 / 32.0),
                                       std::log(1.0 / 512.0), num_heads, opts);
  return decay_scaling * (1.0 - torch::exp(ell));
}

namespace {

// Per-step decay matrix Gamma [B, H, T, T] (docs/models.md, 'Network') and the
// episode counter e = cumsum(resets) [B, T].
struct StepDecay {
  torch::Tensor gamma;
  torch::Tensor episode;
  torch::Tensor kappa;  // [H], q's dtype/device
};

StepDecay MakeStepDecay(const torch::Tensor& resets, const torch::Tensor& decay,
                        const torch::TensorOptions& opts) {
  const int64_t t_len = resets.size(1);
  StepDecay d;
  d.kappa = decay.to(opts);
  auto steps = torch::arange(t_len, opts);
  auto diff = steps.unsqueeze(1) - steps.unsqueeze(0);  // n - m
  auto lower = diff.ge(0);
  auto powers = torch::pow(d.kappa.view({-1, 1, 1}), diff.clamp_min(0)) *
                lower.to(opts);                   // [H, T, T]
  d.episode = torch::cumsum(resets.to(opts), 1);  // [B, T]
  auto same = d.episode.unsqueeze(2).eq(d.episode.unsqueeze(1)).to(opts);
  d.gamma = powers.unsqueeze(0) * same.unsqueeze(1);  // [B, H, T, T]
  return d;
}

}  // namespace

RetentionOut ParallelRetention(const torch::Tensor& q, const torch::Tensor& k,
                               const torch::Tensor& v,
                               const torch::Tensor& resets,
                               const torch::Tensor& decay, int64_t num_agents,
                               bool causal, const torch::Tensor& state_in) {
  const int64_t b = q.size(0), h = q.size(1), c = q.size(2);
  const int64_t n = num_agents, t_len = c / num_agents;
  TORCH_CHECK(t_len * n == c, "token count ", c, " is not T*N with N=", n);
  TORCH_CHECK(resets.size(0) == b && resets.size(1) == t_len,
              "resets must be [B, T]");
  const auto opts = q.options();
  StepDecay d = MakeStepDecay(resets, decay, opts);

  auto scores = torch::matmul(q, k.transpose(-1, -2));  // [B, H, C, C]
  scores = (scores.view({b, h, t_len, n, t_len, n}) *
            d.gamma.view({b, h, t_len, 1, t_len, 1}))
               .view({b, h, c, c});
  if (causal) {
    scores = scores * torch::ones({c, c}, opts).tril();
  }
  RetentionOut result;
  result.out = torch::matmul(scores, v);  // [B, H, C, hs]

  // Last row of the token decay matrix: Gamma[T-1, t(l)], expanded to tokens.
  auto last_row = d.gamma
                      .select(2, t_len - 1)  // [B, H, T]
                      .unsqueeze(-1)
                      .expand({b, h, t_len, n})
                      .reshape({b, h, c, 1});
  result.state = torch::matmul((k * last_row).transpose(-1, -2), v);

  if (state_in.defined()) {
    // Carry-in: xi_t = kappa^(t+1) while no reset has happened yet.
    auto steps = torch::arange(1, t_len + 1, opts);
    auto xi = torch::pow(d.kappa.view({1, h, 1}), steps.view({1, 1, t_len})) *
              d.episode.eq(0).to(opts).unsqueeze(1);  // [B, H, T]
    xi = xi.unsqueeze(-1).expand({b, h, t_len, n}).reshape({b, h, c, 1});
    result.out = result.out + xi * torch::matmul(q, state_in);
    auto keep =
        d.episode.select(1, t_len - 1).eq(0).to(opts).view({b, 1, 1, 1}) *
        torch::pow(d.kappa, static_cast<double>(t_len)).view({1, h, 1, 1});
    result.state = result.state + keep * state_in;
  }
  return result;
}

RetentionOut ChunkwiseRetention(const torch::Tensor& q, const torch::Tensor& k,
                                const torch::Tensor& v,
                                const torch::Tensor& resets,
                                const torch::Tensor& decay, int64_t num_agents,
                                bool causal, const torch::Tensor& state_in,
                                int64_t chunk_steps) {
  const int64_t t_len = resets.size(1);
  if (chunk_steps <= 0 || chunk_steps >= t_len) {
    return ParallelRetention(q, k, v, resets, decay, num_agents, causal,
                             state_in);
  }
  std::vector<torch::Tensor> outs;
  torch::Tensor state = state_in;
  for (int64_t t0 = 0; t0 < t_len; t0 += chunk_steps) {
    const int64_t t1 = std::min(t_len, t0 + chunk_steps);
    const int64_t j0 = t0 * num_agents, j1 = t1 * num_agents;
    RetentionOut part = ParallelRetention(
        q.slice(2, j0, j1), k.slice(2, j0, j1), v.slice(2, j0, j1),
        resets.slice(1, t0, t1), decay, num_agents, causal, state);
    outs.push_back(part.out);
    state = part.state;
  }
  return {torch::cat(outs, 2), state};
}

void DecayStates(torch::Tensor& state, const torch::Tensor& decay,
                 const torch::Tensor& reset) {
  const int64_t h = state.size(1);
  auto factor = decay.to(state.options()).view({1, h, 1, 1});
  if (reset.defined()) {
    factor = factor * (1.0 - reset.to(state.options())).view({-1, 1, 1, 1});
  }
  state = state * factor;
}

torch::Tensor RecurrentStepAll(const torch::Tensor& q, const torch::Tensor& k,
                               const torch::Tensor& v, torch::Tensor& state) {
  state = state + torch::matmul(k.transpose(-1, -2), v);
  return torch::matmul(q, state);
}

torch::Tensor RecurrentStepOne(const torch::Tensor& q, const torch::Tensor& k,
                               const torch::Tensor& v, torch::Tensor& state) {
  if (torch::GradMode::is_enabled() &&
      (state.requires_grad() || k.requires_grad())) {
    state = state + k.unsqueeze(-1) * v.unsqueeze(-2);
  } else {
    state.addcmul_(k.unsqueeze(-1), v.unsqueeze(-2));  // execution: in place
  }
  // q S as a broadcast multiply-reduce: faster on CPU than E*H tiny
  // 1 x hs x hs matrix products (batched GEMM overhead per matrix).
  return (q.unsqueeze(-1) * state).sum(-2);
}

RMSNormImpl::RMSNormImpl(int64_t dim) {
  scale = register_parameter("scale", torch::ones({dim}));
}

torch::Tensor RMSNormImpl::forward(const torch::Tensor& x) {
  return x * torch::rsqrt(x.square().mean(-1, /*keepdim=*/true) + 1e-6) * scale;
}

MultiScaleRetentionImpl::MultiScaleRetentionImpl(int64_t embed_dim,
                                                 int64_t num_heads,
                                                 double decay_scaling)
    : embed_dim_(embed_dim),
      num_heads_(num_heads),
      head_size_(embed_dim / num_heads) {
  auto lin = [&](const char* name) {
    return register_module(
        name, torch::nn::Linear(
                  torch::nn::LinearOptions(embed_dim, embed_dim).bias(false)));
  };
  w_q = lin("w_q");
  w_k = lin("w_k");
  w_v = lin("w_v");
  w_g = lin("w_g");
  w_o = lin("w_o");
  gn_scale = register_parameter("gn_scale", torch::ones({head_size_}));
  gn_bias = register_parameter("gn_bias", torch::zeros({head_size_}));
  decay_ = register_buffer(
      "decay", HeadDecays(num_heads, decay_scaling).to(torch::kFloat32));
}

torch::Tensor MultiScaleRetentionImpl::GroupNormHeads(const torch::Tensor& r) {
  auto sizes = r.sizes().vec();  // [..., H, hs]
  std::vector<int64_t> grouped(sizes.begin(), sizes.end() - 1);
  grouped.push_back(num_heads_);
  grouped.push_back(head_size_ / num_heads_);
  auto g = r.reshape(grouped);
  auto mean = g.mean(-1, /*keepdim=*/true);
  auto centred = g - mean;
  auto var = centred.square().mean(-1, /*keepdim=*/true);
  auto normed = (centred * torch::rsqrt(var + 1e-6)).reshape(sizes);
  normed = normed * gn_scale + gn_bias;
  std::vector<int64_t> flat(sizes.begin(), sizes.end() - 2);
  flat.push_back(embed_dim_);
  return normed.reshape(flat);
}

torch::Tensor MultiScaleRetentionImpl::Finish(const torch::Tensor& gate_pre,
                                              const torch::Tensor& r) {
  return w_o(torch::silu(gate_pre) * GroupNormHeads(r));
}

torch::Tensor MultiScaleRetentionImpl::ProjectQuery(const torch::Tensor& xq) {
  auto sizes = xq.sizes().vec();
  sizes.back() = num_heads_;
  sizes.push_back(head_size_);
  return w_q(xq).view(sizes);
}

torch::Tensor MultiScaleRetentionImpl::Forward(const torch::Tensor& xk,
                                               const torch::Tensor& xq,
                                               const torch::Tensor& xv,
                                               const torch::Tensor& resets,
                                               int64_t num_agents, bool causal,
                                               int64_t chunk_steps) {
  const int64_t b = xk.size(0), c = xk.size(1);
  torch::Tensor q, k, v, g;
  if (xk.is_same(xq) && xk.is_same(xv)) {
    auto w = torch::cat({w_q->weight, w_k->weight, w_v->weight, w_g->weight});
    auto parts = F::linear(xk, w).chunk(4, -1);
    q = parts[0], k = parts[1], v = parts[2], g = parts[3];
  } else {
    TORCH_CHECK(xk.is_same(xv), "retention: key and value inputs must match");
    auto w = torch::cat({w_k->weight, w_v->weight, w_g->weight});
    auto parts = F::linear(xk, w).chunk(3, -1);
    k = parts[0], v = parts[1], g = parts[2];
    q = w_q(xq);
  }
  auto heads = [&](const torch::Tensor& x) {
    return x.view({b, c, num_heads_, head_size_}).permute({0, 2, 1, 3});
  };
  RetentionOut r =
      ChunkwiseRetention(heads(q), heads(k), heads(v), resets, decay_,
                         num_agents, causal, torch::Tensor(), chunk_steps);
  return Finish(g, r.out.permute({0, 2, 1, 3}));  // [B, C, H, hs]
}

torch::Tensor MultiScaleRetentionImpl::StepAll(const torch::Tensor& x,
                                               torch::Tensor& state) {
  const int64_t e = x.size(0), n = x.size(1);
  auto w = torch::cat({w_q->weight, w_k->weight, w_v->weight, w_g->weight});
  auto parts = F::linear(x, w).chunk(4, -1);
  auto heads = [&](const torch::Tensor& t) {
    return t.view({e, n, num_heads_, head_size_}).permute({0, 2, 1, 3});
  };
  auto r = RecurrentStepAll(heads(parts[0]), heads(parts[1]), heads(parts[2]),
                            state);                  // [E, H, N, hs]
  return Finish(parts[3], r.permute({0, 2, 1, 3}));  // [E, N, D]
}

torch::Tensor MultiScaleRetentionImpl::StepOne(const torch::Tensor& kv,
                                               const torch::Tensor& q_proj,
                                               torch::Tensor& state) {
  const int64_t e = kv.size(0);
  auto w = torch::cat({w_k->weight, w_v->weight, w_g->weight});
  auto parts = F::linear(kv, w).chunk(3, -1);
  auto r = RecurrentStepOne(q_proj, parts[0].view({e, num_heads_, head_size_}),
                            parts[1].view({e, num_heads_, head_size_}), state);
  return Finish(parts[2], r);  // r: [E, H, hs] -> [E, D]
}

torch::Tensor MultiScaleRetentionImpl::StepOneSelf(const torch::Tensor& x,
                                                   torch::Tensor& state) {
  const int64_t e = x.size(0);
  auto w = torch::cat({w_q->weight, w_k->weight, w_v->weight, w_g->weight});
  auto parts = F::linear(x, w).chunk(4, -1);
  auto heads = [&](const torch::Tensor& t) {
    return t.view({e, num_heads_, head_size_});
  };
  auto r = RecurrentStepOne(heads(parts[0]), heads(parts[1]), heads(parts[2]),
                            state);
  return Finish(parts[3], r);
}

}  // namespace mtmarl::model
