#include "worker/model/sable.h"

#include <algorithm>
#include <cmath>

#include "common/rng.h"

namespace mtmarl::model {

namespace F = torch::nn::functional;

namespace {

torch::Tensor Gelu(const torch::Tensor& x) { return torch::gelu(x, "tanh"); }

torch::nn::Linear MakeLinear(int64_t in, int64_t out, bool bias) {
  return torch::nn::Linear(torch::nn::LinearOptions(in, out).bias(bias));
}

// Standard normal draws from the project RNG, as a CPU float64 tensor.
torch::Tensor NormalTensor(Rng& rng, int64_t rows, int64_t cols) {
  auto t = torch::empty({rows, cols}, torch::kFloat64);
  double* p = t.data_ptr<double>();
  for (int64_t i = 0; i < rows * cols; ++i) p[i] = rng.Normal();
  return t;
}

// flax orthogonal(gain) for a kernel of shape (in, out), returned as a torch
// Linear weight (out, in).
void OrthogonalInit(Rng& rng, torch::Tensor weight, double gain) {
  const int64_t out = weight.size(0), in = weight.size(1);
  const int64_t big = std::max(in, out), small = std::min(in, out);
  auto a = NormalTensor(rng, big, small);
  auto [q, r] = torch::linalg_qr(a, "reduced");  // q: [big, small]
  q = q * torch::sign(torch::diagonal(r)).unsqueeze(0);
  torch::Tensor kernel = in < out ? q.t() : q;  // (in, out)
  weight.copy_((gain * kernel).t().to(torch::kFloat32));
}

void NormalInit(Rng& rng, torch::Tensor weight, double std) {
  weight.copy_((std * NormalTensor(rng, weight.size(0), weight.size(1)))
                   .to(torch::kFloat32));
}

void InitRetention(Rng& rng, MultiScaleRetention& m) {
  const double std = 1.0 / static_cast<double>(m->embed_dim());
  for (auto* lin : {&m->w_q, &m->w_k, &m->w_v, &m->w_g, &m->w_o}) {
    NormalInit(rng, (*lin)->weight, std);
  }
  m->gn_scale.fill_(1.0);
  m->gn_bias.zero_();
}

void InitFfn(Rng& rng, SwiGLU& f, bool zero) {
  for (auto* lin : {&f->w_gate, &f->w_lin, &f->w_out}) {
    if (zero) {
      (*lin)->weight.zero_();
    } else {
      const double fan = (*lin)->weight.size(0) + (*lin)->weight.size(1);
      NormalInit(rng, (*lin)->weight, std::sqrt(2.0 / fan));
    }
  }
}

void InitHead(Rng& rng, Head& h) {
  OrthogonalInit(rng, h->hidden->weight, std::sqrt(2.0));
  h->hidden->bias.zero_();
  h->norm->scale.fill_(1.0);
  OrthogonalInit(rng, h->out->weight, 0.01);
  h->out->bias.zero_();
}

}  // namespace

SwiGLUImpl::SwiGLUImpl(int64_t dim) {
  w_gate = register_module("w_gate", MakeLinear(dim, dim, false));
  w_lin = register_module("w_lin", MakeLinear(dim, dim, false));
  w_out = register_module("w_out", MakeLinear(dim, dim, false));
}

torch::Tensor SwiGLUImpl::forward(const torch::Tensor& x) {
  return w_out(torch::silu(w_gate(x)) * w_lin(x));
}

HeadImpl::HeadImpl(int64_t dim, int64_t out_dim) {
  hidden = register_module("hidden", MakeLinear(dim, dim, true));
  norm = register_module("norm", RMSNorm(dim));
  out = register_module("out", MakeLinear(dim, out_dim, true));
}

torch::Tensor HeadImpl::forward(const torch::Tensor& x) {
  return out(norm(Gelu(hidden(x))));
}

EncodeBlockImpl::EncodeBlockImpl(int64_t dim, int64_t heads,
                                 double decay_scaling) {
  retention = register_module("retention",
                              MultiScaleRetention(dim, heads, decay_scaling));
  norm1 = register_module("norm1", RMSNorm(dim));
  norm2 = register_module("norm2", RMSNorm(dim));
  ffn = register_module("ffn", SwiGLU(dim));
}

DecodeBlockImpl::DecodeBlockImpl(int64_t dim, int64_t heads,
                                 double decay_scaling) {
  self_retention = register_module(
      "self_retention", MultiScaleRetention(dim, heads, decay_scaling));
  cross_retention = register_module(
      "cross_retention", MultiScaleRetention(dim, heads, decay_scaling));
  norm1 = register_module("norm1", RMSNorm(dim));
  norm2 = register_module("norm2", RMSNorm(dim));
  norm3 = register_module("norm3", RMSNorm(dim));
  ffn = register_module("ffn", SwiGLU(dim));
}

SableNetImpl::SableNetImpl(const ModelConfig& config) : config_(config) {
  const int64_t d = config.embed_dim;
  obs_norm = register_module("obs_norm", RMSNorm(config.obs_width));
  obs_proj =
      register_module("obs_proj", MakeLinear(config.obs_width, d, false));
  enc_norm = register_module("enc_norm", RMSNorm(d));
  enc_blocks = register_module("enc_blocks", torch::nn::ModuleList());
  dec_blocks = register_module("dec_blocks", torch::nn::ModuleList());
  for (int b = 0; b < config.blocks; ++b) {
    enc_blocks->push_back(
        EncodeBlock(d, config.heads, config.decay_scaling));
    dec_blocks->push_back(
        DecodeBlock(d, config.heads, config.decay_scaling));
  }
  act_proj =
      register_module("act_proj", MakeLinear(config.num_actions + 1, d, false));
  dec_norm = register_module("dec_norm", RMSNorm(d));
  if (config.policy_head) {
    policy_head = register_module("policy_head", Head(d, config.num_actions));
  }
  if (config.q_head != QHeadKind::kNone) {
    q_head = register_module("q_head", Head(d, QHeadOutputs(config)));
  }
  if (config.q_head == QHeadKind::kHlGauss) {
    const double w =
        (config.value_max - config.value_min) / config.hl_gauss_bins;
    bin_centres_ = register_buffer(
        "bin_centres",
        (config.value_min +
         (torch::arange(config.hl_gauss_bins, torch::kFloat64) + 0.5) * w)
            .to(torch::kFloat32));
  }
}

int64_t SableNetImpl::NumParameters() const {
  int64_t total = 0;
  for (const auto& p : parameters()) total += p.numel();
  return total;
}

void SableNetImpl::Initialize(uint64_t seed) {
  torch::NoGradGuard no_grad;
  Rng rng(seed, /*stream=*/0x5ab1e);
  obs_norm->scale.fill_(1.0);
  enc_norm->scale.fill_(1.0);
  dec_norm->scale.fill_(1.0);
  OrthogonalInit(rng, obs_proj->weight, std::sqrt(2.0));
  OrthogonalInit(rng, act_proj->weight, std::sqrt(2.0));
  for (size_t b = 0; b < enc_blocks->size(); ++b) {
    EncodeBlock e(enc_blocks->ptr<EncodeBlockImpl>(b));
    InitRetention(rng, e->retention);
    e->norm1->scale.fill_(1.0);
    e->norm2->scale.fill_(1.0);
    InitFfn(rng, e->ffn, config_.ffn_zero_init);
  }
  for (size_t b = 0; b < dec_blocks->size(); ++b) {
    DecodeBlock e(dec_blocks->ptr<DecodeBlockImpl>(b));
    InitRetention(rng, e->self_retention);
    InitRetention(rng, e->cross_retention);
    e->norm1->scale.fill_(1.0);
    e->norm2->scale.fill_(1.0);
    e->norm3->scale.fill_(1.0);
    InitFfn(rng, e->ffn, config_.ffn_zero_init);
  }
  if (!policy_head.is_empty()) InitHead(rng, policy_head);
  if (!q_head.is_empty()) InitHead(rng, q_head);
}

int64_t SableNetImpl::ChunkSteps(int64_t t_len, int64_t num_agents) const {
  if (config_.chunk_steps > 0)
    return std::min<int64_t>(config_.chunk_steps, t_len);
  constexpr int64_t kMaxChunkTokens = 256;
  if (t_len * num_agents <= kMaxChunkTokens) return t_len;
  for (int64_t c = t_len; c >= 1; --c) {
    if (t_len % c == 0 && c * num_agents <= kMaxChunkTokens) return c;
  }
  return 1;
}

torch::Tensor SableNetImpl::Ffn(SwiGLU& ffn, const torch::Tensor& x) {
  // Zero-initialised SwiGLU: output and gradients are exactly zero forever
  // (docs/models.md, 'Network'), so skipping it is bit-identical.
  if (config_.ffn_zero_init) return x;
  return x + ffn(x);
}

torch::Tensor SableNetImpl::EmbedTokens(const torch::Tensor& token,
                                        const torch::Tensor& valid) {
  // Row `token` of W_act (= one-hot(token) @ W_act), zeroed where !valid.
  auto emb = F::embedding(token, act_proj->weight.t());
  if (valid.defined()) emb = emb * valid.unsqueeze(-1);
  return emb;
}

torch::Tensor SableNetImpl::PolicyLogits(const torch::Tensor& u) {
  return policy_head(u);
}

torch::Tensor SableNetImpl::QValues(const torch::Tensor& u,
                                    torch::Tensor* q_logits) {
  auto out = q_head(u);
  if (config_.q_head != QHeadKind::kHlGauss) return out;
  auto sizes = out.sizes().vec();
  sizes.back() = config_.num_actions;
  sizes.push_back(config_.hl_gauss_bins);
  auto logits = out.view(sizes);
  if (q_logits != nullptr) *q_logits = logits;
  return torch::matmul(torch::softmax(logits, -1), bin_centres_);
}

torch::Tensor ShiftedActionTokens(const torch::Tensor& actions,
                                  const torch::Tensor& agent_mask,
                                  torch::Tensor* valid, bool zero_after_pad) {
  const int64_t b = actions.size(0), t_len = actions.size(1),
                n = actions.size(2);
  auto real = agent_mask > 0;
  if (zero_after_pad) {
    // Plain shift, zeroed where the slot or the slot before it is a pad.
    auto prev = torch::cat({torch::full({b, t_len, 1}, -1, actions.options()),
                            actions.slice(2, 0, n - 1)},
                           2);
    auto prev_real = torch::cat(
        {torch::ones({b, t_len, 1}, real.options()), real.slice(2, 0, n - 1)},
        2);
    auto ok = real.logical_and(prev_real);
    if (valid != nullptr) *valid = ok.to(agent_mask.dtype());
    return (prev + 1).clamp_min(0).masked_fill(ok.logical_not(), 0);
  }
  auto slot = torch::arange(n, actions.options()).view({1, 1, n});
  // The last real slot <= i, then shifted: the last real slot < i (-1: none).
  auto last = std::get<0>(torch::cummax(
      torch::where(real, slot, torch::full_like(actions, -1)), 2));
  auto prev = torch::cat({torch::full({b, t_len, 1}, -1, actions.options()),
                          last.slice(2, 0, n - 1)},
                         2);
  auto prev_action = actions.gather(2, prev.clamp_min(0));
  auto token =
      torch::where(prev >= 0, prev_action + 1, torch::zeros_like(actions));
  token = token.masked_fill(real.logical_not(), 0);
  if (valid != nullptr) *valid = real.to(agent_mask.dtype());
  return token;
}

SableOutput SableNetImpl::Forward(const SableInputs& in, bool need_policy,
                                  bool need_q) {
  const int64_t b = in.obs.size(0), t_len = in.obs.size(1), n = in.obs.size(2),
                o = in.obs.size(3);
  const int64_t c = t_len * n, d = config_.embed_dim;
  TORCH_CHECK(o == config_.obs_width, "observation width ", o,
              " does not match the model's obs_width ", config_.obs_width);
  const int64_t chunk = ChunkSteps(t_len, n);
  auto resets = in.resets.to(in.obs.options());

  // Encoder.
  auto e = Gelu(obs_proj(obs_norm(in.obs.reshape({b, c, o}))));
  for (size_t blk = 0; blk < enc_blocks->size(); ++blk) {
    EncodeBlock eb(enc_blocks->ptr<EncodeBlockImpl>(blk));
    auto x = enc_norm(e);
    auto x1 = eb->norm1(x + eb->retention->Forward(x, x, x, resets, n,
                                                   /*causal=*/false, chunk));
    e = eb->norm2(Ffn(eb->ffn, x1));
  }
  const auto& obs_rep = e;

  // Shifted action tokens (see ShiftedActionTokens): real agents get the
  // previous real agent's action whatever pads lie between them.
  torch::Tensor valid;
  auto token =
      ShiftedActionTokens(in.actions, in.agent_mask.to(in.obs.options()),
                          &valid, config_.zero_token_after_pad)
          .reshape({b, c});
  valid = valid.reshape({b, c});

  auto u = dec_norm(Gelu(EmbedTokens(token, valid)));
  for (size_t blk = 0; blk < dec_blocks->size(); ++blk) {
    DecodeBlock db(dec_blocks->ptr<DecodeBlockImpl>(blk));
    auto r = db->norm1(u + db->self_retention->Forward(u, u, u, resets, n,
                                                       /*causal=*/true, chunk));
    auto cr = db->cross_retention->Forward(r, obs_rep, r, resets, n,
                                           /*causal=*/true, chunk);
    auto y = db->norm2(obs_rep + cr);
    u = db->norm3(Ffn(db->ffn, y));
  }
  u = u.view({b, t_len, n, d});

  SableOutput out;
  const auto illegal = in.legal.logical_not();
  if (need_policy && !policy_head.is_empty()) {
    out.logits = PolicyLogits(u).masked_fill(illegal, kMaskedValue);
  }
  if (need_q && !q_head.is_empty()) {
    out.q_raw = QValues(u, &out.q_logits);
    out.q = out.q_raw.masked_fill(illegal, kMaskedValue);
  }
  return out;
}

SableState SableNetImpl::InitialState(int64_t batch,
                                      const torch::Device& device) const {
  const int64_t h = config_.heads, hs = config_.embed_dim / h;
  auto zeros = [&] {
    return torch::zeros({batch, h, hs, hs},
                        torch::TensorOptions().device(device));
  };
  SableState s;
  for (int blk = 0; blk < config_.blocks; ++blk) {
    s.enc.push_back(zeros());
    s.dec_self.push_back(zeros());
    s.dec_cross.push_back(zeros());
  }
  return s;
}

void SableNetImpl::BeginStep(SableState* state, const torch::Tensor& reset) {
  for (size_t blk = 0; blk < state->enc.size(); ++blk) {
    EncodeBlock eb(enc_blocks->ptr<EncodeBlockImpl>(blk));
    DecodeBlock db(dec_blocks->ptr<DecodeBlockImpl>(blk));
    DecayStates(state->enc[blk], eb->retention->decay(), reset);
    DecayStates(state->dec_self[blk], db->self_retention->decay(), reset);
    DecayStates(state->dec_cross[blk], db->cross_retention->decay(), reset);
  }
}

torch::Tensor SableNetImpl::EncodeStep(const torch::Tensor& obs,
                                       SableState* state) {
  auto e = Gelu(obs_proj(obs_norm(obs)));
  for (size_t blk = 0; blk < enc_blocks->size(); ++blk) {
    EncodeBlock eb(enc_blocks->ptr<EncodeBlockImpl>(blk));
    auto x = enc_norm(e);
    auto x1 = eb->norm1(x + eb->retention->StepAll(x, state->enc[blk]));
    e = eb->norm2(Ffn(eb->ffn, x1));
  }
  return e;
}

std::vector<torch::Tensor> SableNetImpl::CrossQueries(
    const torch::Tensor& obs_rep) {
  std::vector<torch::Tensor> qs;
  for (size_t blk = 0; blk < dec_blocks->size(); ++blk) {
    DecodeBlock db(dec_blocks->ptr<DecodeBlockImpl>(blk));
    qs.push_back(db->cross_retention->ProjectQuery(obs_rep));
  }
  return qs;
}

torch::Tensor SableNetImpl::DecodeAgent(
    const torch::Tensor& token, const torch::Tensor& obs_rep_i,
    const std::vector<torch::Tensor>& cross_q, int64_t agent,
    SableState* state) {
  auto u = dec_norm(Gelu(EmbedTokens(token, torch::Tensor())));
  for (size_t blk = 0; blk < dec_blocks->size(); ++blk) {
    DecodeBlock db(dec_blocks->ptr<DecodeBlockImpl>(blk));
    auto r =
        db->norm1(u + db->self_retention->StepOneSelf(u, state->dec_self[blk]));
    auto cr = db->cross_retention->StepOne(r, cross_q[blk].select(1, agent),
                                           state->dec_cross[blk]);
    auto y = db->norm2(obs_rep_i + cr);
    u = db->norm3(Ffn(db->ffn, y));
  }
  return u;
}

}  // namespace mtmarl::model
