#include "worker/model/sable_exec.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>

#include "ATen/Parallel.h"
#include "absl/strings/str_cat.h"
#include "worker/model/sable.h"

namespace mtmarl::model {

namespace {

torch::Tensor Snapshot(const torch::Tensor& t) {
  return t.detach().to(torch::kCPU, torch::kFloat32).contiguous().clone();
}

std::vector<float> ToVector(const torch::Tensor& t) {
  auto c = t.detach().to(torch::kCPU, torch::kFloat32).contiguous();
  return std::vector<float>(c.data_ptr<float>(),
                            c.data_ptr<float>() + c.numel());
}

// out[rows, n] = x[rows, k] W^T (+ b), W [n, k].
void Gemm(const float* x, int64_t rows, const torch::Tensor& w,
          const torch::Tensor* bias, float* out) {
  const int64_t n = w.size(0), k = w.size(1);
  auto xt = torch::from_blob(const_cast<float*>(x), {rows, k});
  auto ot = torch::from_blob(out, {rows, n});
  if (bias != nullptr) {
    torch::addmm_out(ot, *bias, xt, w.t());
  } else {
    torch::mm_out(ot, xt, w.t());
  }
}

}  // namespace

// Element-wise kernels. On x86-64 GCC builds each gets an AVX2 clone next
// to the baseline one, picked at load time (ifunc), so the binary still runs
// on any x86-64 CPU. The file is compiled with -fno-trapping-math so that
// the clamps and selects below vectorise.
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define MTMARL_EXEC_CLONES __attribute__((target_clones("avx2", "default")))
#define MTMARL_EXEC_INLINE __attribute__((always_inline)) inline
#else
#define MTMARL_EXEC_CLONES
#define MTMARL_EXEC_INLINE inline
#endif

namespace exec_internal {

// exp(x) for x in float range: Cephes-style range reduction and a degree-6
// polynomial (relative error ~2e-7), written so that it vectorises.
MTMARL_EXEC_INLINE float FastExp(float x) {
  x = x < -87.0f ? -87.0f : x;
  x = x > 88.0f ? 88.0f : x;
  // k = round(x / ln 2); x + 128.5 > 0, so truncation is floor.
  const int32_t ki =
      static_cast<int32_t>(x * 1.44269504088896341f + 128.5f) - 128;
  const float k = static_cast<float>(ki);
  const float r = x - k * 0.693359375f + k * 2.12194440e-4f;
  float p = 1.9875691500e-4f;
  p = p * r + 1.3981999507e-3f;
  p = p * r + 8.3334519073e-3f;
  p = p * r + 4.1665795894e-2f;
  p = p * r + 1.6666665459e-1f;
  p = p * r + 5.0000001201e-1f;
  const float y = p * r * r + r + 1.0f;
  const int32_t bits = (ki + 127) << 23;
  float scale;
  std::memcpy(&scale, &bits, sizeof(scale));
  return y * scale;
}

// gelu (tanh form) = 0.5 x (1 + tanh(z)) = x * sigmoid(2 z),
// z = sqrt(2 / pi) (x + 0.044715 x^3).
MTMARL_EXEC_INLINE float GeluTanh(float x) {
  constexpr float kTwoBeta = 2.0f * 0.7978845608028654f;
  return x / (1.0f + FastExp(-kTwoBeta * (x + 0.044715f * x * x * x)));
}

MTMARL_EXEC_INLINE float Silu(float x) { return x / (1.0f + FastExp(-x)); }

MTMARL_EXEC_CLONES
void GeluSpan(float* __restrict x, int64_t count) {
  for (int64_t j = 0; j < count; ++j) x[j] = GeluTanh(x[j]);
}

// y = x / sqrt(mean(x^2) + 1e-6) * scale (y may alias x).
MTMARL_EXEC_CLONES
void RmsNormRow(const float* x, const float* __restrict scale, int64_t d,
                float* y) {
  float ss = 0.f;
  for (int64_t j = 0; j < d; ++j) ss += x[j] * x[j];
  const float inv = 1.0f / std::sqrt(ss / static_cast<float>(d) + 1e-6f);
  for (int64_t j = 0; j < d; ++j) y[j] = x[j] * inv * scale[j];
}

// y = RMSNorm(gelu(x)) in place (the heads' hidden layer).
MTMARL_EXEC_CLONES
void GeluRmsNormRow(float* __restrict x, const float* __restrict scale,
                    int64_t d) {
  float ss = 0.f;
  for (int64_t j = 0; j < d; ++j) {
    x[j] = GeluTanh(x[j]);
    ss += x[j] * x[j];
  }
  const float inv = 1.0f / std::sqrt(ss / static_cast<float>(d) + 1e-6f);
  for (int64_t j = 0; j < d; ++j) x[j] = x[j] * inv * scale[j];
}

// y = RMSNorm(a + b) (y may alias a or b).
MTMARL_EXEC_CLONES
void AddRmsNormRow(const float* a, const float* b,
                   const float* __restrict scale, int64_t d, float* y) {
  float ss = 0.f;
  for (int64_t j = 0; j < d; ++j) {
    const float s = a[j] + b[j];
    y[j] = s;
    ss += s * s;
  }
  const float inv = 1.0f / std::sqrt(ss / static_cast<float>(d) + 1e-6f);
  for (int64_t j = 0; j < d; ++j) y[j] = y[j] * inv * scale[j];
}

// Largest embed dim the executor supports (stack scratch per row).
constexpr int64_t kMaxEmbed = 4096;

// z = silu(g) * (GroupNorm(r) * scale + bias): r [H, hs] with H groups of
// hs / H features inside every head, affine of size hs shared by the heads
// (the reference quirk, MultiScaleRetentionImpl::GroupNormHeads);
// scale_d / bias_d are that affine tiled to [D]. z may alias r.
MTMARL_EXEC_CLONES
void GroupNormGateRow(const float* r, const float* __restrict g,
                      const float* __restrict scale_d,
                      const float* __restrict bias_d, int64_t h, int64_t hs,
                      int64_t d, float* z) {
  const int64_t gs = hs / h, groups = d / gs;
  float mean_d[kMaxEmbed], inv_d[kMaxEmbed];
  for (int64_t grp = 0; grp < groups; ++grp) {
    const float* x = r + grp * gs;
    float mean = 0.f;
    for (int64_t j = 0; j < gs; ++j) mean += x[j];
    mean /= static_cast<float>(gs);
    float var = 0.f;
    for (int64_t j = 0; j < gs; ++j) var += (x[j] - mean) * (x[j] - mean);
    var /= static_cast<float>(gs);
    const float inv = 1.0f / std::sqrt(var + 1e-6f);
    for (int64_t j = 0; j < gs; ++j) {
      mean_d[grp * gs + j] = mean;
      inv_d[grp * gs + j] = inv;
    }
  }
  for (int64_t j = 0; j < d; ++j) {
    z[j] =
        Silu(g[j]) * ((r[j] - mean_d[j]) * inv_d[j] * scale_d[j] + bias_d[j]);
  }
}

// One decoder token of one team, all heads: S_h = decay_h S_h + k_h v_h^T,
// r_h = q_h S_h. s [H, hs, hs] (row = key feature, column = value feature);
// q, k, v, r [H * hs]; decay null = no decay (not the first agent).
MTMARL_EXEC_CLONES
void RetentionTokenRow(float* __restrict s, const float* __restrict q,
                       const float* __restrict k, const float* __restrict v,
                       const float* decay, int64_t h, int64_t hs,
                       float* __restrict r) {
  for (int64_t head = 0; head < h; ++head) {
    float* __restrict sh = s + head * hs * hs;
    const float* __restrict qh = q + head * hs;
    const float* __restrict kh = k + head * hs;
    const float* __restrict vh = v + head * hs;
    float* __restrict rh = r + head * hs;
    const float dec = decay == nullptr ? 1.0f : decay[head];
    for (int64_t c = 0; c < hs; ++c) rh[c] = 0.f;
    for (int64_t a = 0; a < hs; ++a) {
      const float ka = kh[a], qa = qh[a];
      float* __restrict row = sh + a * hs;
      for (int64_t c = 0; c < hs; ++c) {
        const float sv = dec * row[c] + ka * vh[c];
        row[c] = sv;
        rh[c] += qa * sv;
      }
    }
  }
}

// One encoder step of one team: S_h = kappa_h S_h + sum_i k_ih^T v_ih, then
// r_ih = q_ih S_h. p [N, 4D] (Q|K|V|G per agent), r [N, D].
MTMARL_EXEC_CLONES
void EncoderRetentionRow(float* __restrict s, const float* __restrict p,
                         const float* __restrict kappa, int64_t n, int64_t d,
                         int64_t h, int64_t hs, float* __restrict r) {
  for (int64_t head = 0; head < h; ++head) {
    float* __restrict sh = s + head * hs * hs;
    for (int64_t x = 0; x < hs * hs; ++x) sh[x] *= kappa[head];
    for (int64_t i = 0; i < n; ++i) {
      const float* __restrict kk = p + i * 4 * d + d + head * hs;
      const float* __restrict vv = kk + d;
      for (int64_t a = 0; a < hs; ++a) {
        float* __restrict row = sh + a * hs;
        const float ka = kk[a];
        for (int64_t c = 0; c < hs; ++c) row[c] += ka * vv[c];
      }
    }
    for (int64_t i = 0; i < n; ++i) {
      const float* __restrict q = p + i * 4 * d + head * hs;
      float* __restrict ri = r + i * d + head * hs;
      for (int64_t c = 0; c < hs; ++c) ri[c] = 0.f;
      for (int64_t a = 0; a < hs; ++a) {
        const float qa = q[a];
        const float* __restrict row = sh + a * hs;
        for (int64_t c = 0; c < hs; ++c) ri[c] += qa * row[c];
      }
    }
  }
}

}  // namespace exec_internal

namespace {

using namespace exec_internal;  // NOLINT(build/namespaces)

// Runs fn(begin, end) over row ranges on LibTorch's intra-op threads (inline
// with one thread).
template <typename Fn>
void ForRows(int64_t rows, int64_t grain, const Fn& fn) {
  at::parallel_for(0, rows, grain, fn);
}

}  // namespace

absl::StatusOr<std::unique_ptr<SableExecutor>> SableExecutor::Create(
    SableNetImpl& net, int64_t num_agents, int64_t capacity) {
  if (net.config().embed_dim > exec_internal::kMaxEmbed) {
    return absl::InvalidArgumentError(absl::StrCat(
        "SableExecutor supports embed_dim <= ", exec_internal::kMaxEmbed));
  }
  if (num_agents < 1 || capacity < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("SableExecutor: num_agents (", num_agents,
                     ") and capacity (", capacity, ") must be >= 1"));
  }
  const torch::Tensor p0 = net.parameters().front();
  if (!p0.device().is_cpu() || p0.scalar_type() != torch::kFloat32) {
    return absl::InvalidArgumentError(
        "SableExecutor runs float32 models on the CPU only; use the net's "
        "recurrent API on other devices");
  }
  torch::NoGradGuard no_grad;
  std::unique_ptr<SableExecutor> ex(new SableExecutor());
  const ModelConfig& c = net.config();
  ex->config_ = c;
  ex->n_ = num_agents;
  ex->cap_ = capacity;
  ex->d_ = c.embed_dim;
  ex->h_ = c.heads;
  ex->hs_ = c.embed_dim / c.heads;
  ex->o_ = c.obs_width;
  ex->a_ = c.num_actions;
  const int64_t d = ex->d_;
  ex->obs_norm_ = ToVector(net.obs_norm->scale);
  ex->enc_norm_ = ToVector(net.enc_norm->scale);
  ex->dec_norm_ = ToVector(net.dec_norm->scale);
  ex->obs_proj_ = Snapshot(net.obs_proj->weight);

  auto retention = [&](MultiScaleRetention& m, bool qkvg, bool cross) {
    Retention r;
    if (qkvg) {
      r.w_fused = Snapshot(torch::cat(
          {m->w_q->weight, m->w_k->weight, m->w_v->weight, m->w_g->weight}));
    } else {
      r.w_fused = Snapshot(
          torch::cat({m->w_k->weight, m->w_v->weight, m->w_g->weight}));
    }
    if (cross) r.w_q = Snapshot(m->w_q->weight);
    r.w_o = Snapshot(m->w_o->weight);
    // The GroupNorm affine (size hs, shared by the heads) tiled to [D].
    r.gn_scale = ToVector(m->gn_scale.repeat({m->num_heads()}));
    r.gn_bias = ToVector(m->gn_bias.repeat({m->num_heads()}));
    r.kappa = ToVector(m->decay());
    return r;
  };
  for (int64_t blk = 0; blk < c.blocks; ++blk) {
    EncodeBlock eb(net.enc_blocks->ptr<EncodeBlockImpl>(blk));
    DecodeBlock db(net.dec_blocks->ptr<DecodeBlockImpl>(blk));
    Block b;
    b.enc = retention(eb->retention, true, false);
    b.self = retention(db->self_retention, true, false);
    b.cross = retention(db->cross_retention, false, true);
    b.enc_norm1 = ToVector(eb->norm1->scale);
    b.enc_norm2 = ToVector(eb->norm2->scale);
    b.dec_norm1 = ToVector(db->norm1->scale);
    b.dec_norm2 = ToVector(db->norm2->scale);
    b.dec_norm3 = ToVector(db->norm3->scale);
    if (!c.ffn_zero_init) {
      b.enc_ffn[0] = Snapshot(eb->ffn->w_gate->weight);
      b.enc_ffn[1] = Snapshot(eb->ffn->w_lin->weight);
      b.enc_ffn[2] = Snapshot(eb->ffn->w_out->weight);
      b.dec_ffn[0] = Snapshot(db->ffn->w_gate->weight);
      b.dec_ffn[1] = Snapshot(db->ffn->w_lin->weight);
      b.dec_ffn[2] = Snapshot(db->ffn->w_out->weight);
    }
    ex->blocks_.push_back(std::move(b));
  }
  // Token tables: u0(token) = dec_norm(gelu(W_act[:, token])) and, for the
  // first block, its Q|K|V|G projection.
  {
    const int64_t na = c.num_actions + 1;
    auto w_act = Snapshot(net.act_proj->weight);  // [D, A + 1]
    ex->token_u_.assign(static_cast<size_t>(na) * d, 0.f);
    const float* w = w_act.data_ptr<float>();
    std::vector<float> row(d);
    for (int64_t t = 0; t < na; ++t) {
      for (int64_t j = 0; j < d; ++j) row[j] = GeluTanh(w[j * na + t]);
      RmsNormRow(row.data(), ex->dec_norm_.data(), d,
                 ex->token_u_.data() + t * d);
    }
    ex->token_qkvg_.assign(static_cast<size_t>(na) * 4 * d, 0.f);
    c10::InferenceMode inference;
    Gemm(ex->token_u_.data(), na, ex->blocks_[0].self.w_fused, nullptr,
         ex->token_qkvg_.data());
  }
  auto head = [&](Head& h) {
    HeadW w;
    w.w1 = Snapshot(h->hidden->weight);
    w.b1 = Snapshot(h->hidden->bias);
    w.norm = ToVector(h->norm->scale);
    w.w2 = Snapshot(h->out->weight);
    w.b2 = Snapshot(h->out->bias);
    w.out = w.w2.size(0);
    return w;
  };
  if (!net.policy_head.is_empty()) ex->policy_ = head(net.policy_head);
  if (!net.q_head.is_empty()) ex->q_ = head(net.q_head);
  if (c.q_head == QHeadKind::kHlGauss) {
    ex->bin_centres_ = ToVector(net.bin_centres());
  }

  const size_t cap = static_cast<size_t>(capacity);
  const size_t tok = cap * static_cast<size_t>(num_agents);
  const size_t state = cap * ex->h_ * ex->hs_ * ex->hs_;
  ex->s_enc_.assign(c.blocks, std::vector<float>(state));
  ex->s_self_.assign(c.blocks, std::vector<float>(state));
  ex->s_cross_.assign(c.blocks, std::vector<float>(state));
  ex->x_obs_.resize(tok * ex->o_);
  ex->rep_.resize(tok * d);
  ex->enc_x_.resize(tok * d);
  ex->enc_p_.resize(tok * 4 * d);
  ex->enc_r_.resize(tok * d);
  ex->enc_t_.resize(tok * d);
  ex->cross_q_.assign(c.blocks, std::vector<float>(tok * d));
  ex->u_.resize(cap * d);
  ex->p_.resize(cap * 4 * d);
  ex->r_.resize(cap * d);
  ex->t_.resize(cap * d);
  ex->x1_.resize(cap * d);
  ex->kvg_.resize(cap * 3 * d);
  ex->head_h_.resize(cap * d);
  ex->head_out_.resize(cap * std::max<int64_t>(ex->q_.out, 1));
  ex->vals_.resize(cap * ex->a_);
  ex->cdf_.resize(ex->a_);
  ex->token_.resize(cap);
  return ex;
}

void SableExecutor::Reset(int64_t rows) {
  TORCH_CHECK(rows >= 0 && rows <= cap_, "SableExecutor::Reset: ", rows,
              " rows, capacity ", cap_);
  rows_ = rows;
  for (auto* group : {&s_enc_, &s_self_, &s_cross_}) {
    for (auto& s : *group) std::fill(s.begin(), s.end(), 0.f);
  }
}

void SableExecutor::KeepRows(const std::vector<int64_t>& keep) {
  const size_t per = static_cast<size_t>(h_ * hs_ * hs_);
  for (size_t k = 0; k < keep.size(); ++k) {
    TORCH_CHECK(keep[k] >= static_cast<int64_t>(k) && keep[k] < rows_ &&
                    (k == 0 || keep[k] > keep[k - 1]),
                "SableExecutor::KeepRows: indices must increase within rows");
    if (keep[k] == static_cast<int64_t>(k)) continue;
    for (auto* group : {&s_enc_, &s_self_, &s_cross_}) {
      for (auto& s : *group) {
        std::memmove(s.data() + k * per, s.data() + keep[k] * per,
                     per * sizeof(float));
      }
    }
  }
  rows_ = static_cast<int64_t>(keep.size());
}

void SableExecutor::Ffn(const torch::Tensor* w, float* x, int64_t rows) {
  // x += w_out(silu(w_gate x) * (w_lin x)) — only for ffn_zero_init = false.
  auto xt = torch::from_blob(x, {rows, d_});
  auto y = torch::silu(torch::mm(xt, w[0].t())) * torch::mm(xt, w[1].t());
  xt.add_(torch::mm(y, w[2].t()));
}

void SableExecutor::Step(const ExecStepIo& io, ExecActionRule rule) {
  c10::InferenceMode inference;
  const int64_t e = rows_, n = n_, d = d_, h = h_, hs = hs_, o = o_;
  const int64_t tok = e * n;
  if (e == 0) return;
  const int64_t per = h * hs * hs;
  // Rows per task on the intra-op threads (inline with one thread).
  const int64_t grain = std::max<int64_t>(8, 256 / n);

  // ---- encoder over the N agents of the step ----
  ForRows(e, grain, [&](int64_t k0, int64_t k1) {
    for (int64_t k = k0; k < k1; ++k) {
      const float* src = io.obs + io.source_rows[k] * io.obs_row_stride;
      for (int64_t i = 0; i < n; ++i) {
        RmsNormRow(src + i * o, obs_norm_.data(), o,
                   x_obs_.data() + (k * n + i) * o);
      }
    }
  });
  Gemm(x_obs_.data(), tok, obs_proj_, nullptr, rep_.data());
  for (size_t blk = 0; blk < blocks_.size(); ++blk) {
    Block& b = blocks_[blk];
    const bool first = blk == 0;
    ForRows(e, grain, [&](int64_t k0, int64_t k1) {
      if (first) GeluSpan(rep_.data() + k0 * n * d, (k1 - k0) * n * d);
      for (int64_t j = k0 * n; j < k1 * n; ++j) {
        RmsNormRow(rep_.data() + j * d, enc_norm_.data(), d,
                   enc_x_.data() + j * d);
      }
    });
    Gemm(enc_x_.data(), tok, b.enc.w_fused, nullptr, enc_p_.data());
    float* states = s_enc_[blk].data();
    ForRows(e, grain, [&](int64_t k0, int64_t k1) {
      for (int64_t k = k0; k < k1; ++k) {
        EncoderRetentionRow(states + k * per, enc_p_.data() + k * n * 4 * d,
                            b.enc.kappa.data(), n, d, h, hs,
                            enc_r_.data() + k * n * d);
        for (int64_t j = k * n; j < (k + 1) * n; ++j) {
          GroupNormGateRow(enc_r_.data() + j * d,
                           enc_p_.data() + j * 4 * d + 3 * d,
                           b.enc.gn_scale.data(), b.enc.gn_bias.data(), h, hs,
                           d, enc_r_.data() + j * d);
        }
      }
    });
    Gemm(enc_r_.data(), tok, b.enc.w_o, nullptr, enc_t_.data());
    ForRows(e, grain, [&](int64_t k0, int64_t k1) {
      for (int64_t j = k0 * n; j < k1 * n; ++j) {
        AddRmsNormRow(enc_x_.data() + j * d, enc_t_.data() + j * d,
                      b.enc_norm1.data(), d, rep_.data() + j * d);
      }
    });
    if (!config_.ffn_zero_init) Ffn(b.enc_ffn, rep_.data(), tok);
    ForRows(e, grain, [&](int64_t k0, int64_t k1) {
      for (int64_t j = k0 * n; j < k1 * n; ++j) {
        RmsNormRow(rep_.data() + j * d, b.enc_norm2.data(), d,
                   rep_.data() + j * d);
      }
    });
  }
  for (size_t blk = 0; blk < blocks_.size(); ++blk) {
    Gemm(rep_.data(), tok, blocks_[blk].cross.w_q, nullptr,
         cross_q_[blk].data());
  }

  // ---- decoder, autoregressive over agents ----
  std::fill(token_.begin(), token_.begin() + e, 0);
  const int64_t dgrain = 32;
  for (int64_t i = 0; i < n; ++i) {
    for (size_t blk = 0; blk < blocks_.size(); ++blk) {
      Block& b = blocks_[blk];
      const bool first = blk == 0;
      if (!first) Gemm(u_.data(), e, b.self.w_fused, nullptr, p_.data());
      // Self-retention (the env step's decay is applied with agent 0).
      float* s_self = s_self_[blk].data();
      const float* self_decay = i == 0 ? b.self.kappa.data() : nullptr;
      ForRows(e, dgrain, [&](int64_t k0, int64_t k1) {
        for (int64_t k = k0; k < k1; ++k) {
          const float* p = first ? token_qkvg_.data() + token_[k] * 4 * d
                                 : p_.data() + k * 4 * d;
          RetentionTokenRow(s_self + k * per, p, p + d, p + 2 * d, self_decay,
                            h, hs, r_.data() + k * d);
          GroupNormGateRow(r_.data() + k * d, p + 3 * d, b.self.gn_scale.data(),
                           b.self.gn_bias.data(), h, hs, d, r_.data() + k * d);
        }
      });
      Gemm(r_.data(), e, b.self.w_o, nullptr, t_.data());
      ForRows(e, dgrain, [&](int64_t k0, int64_t k1) {
        for (int64_t k = k0; k < k1; ++k) {
          const float* u =
              first ? token_u_.data() + token_[k] * d : u_.data() + k * d;
          AddRmsNormRow(u, t_.data() + k * d, b.dec_norm1.data(), d,
                        x1_.data() + k * d);
        }
      });
      // Cross-retention: key/value/gate from x1, query from obs_rep_i.
      Gemm(x1_.data(), e, b.cross.w_fused, nullptr, kvg_.data());
      float* s_cross = s_cross_[blk].data();
      const float* cross_decay = i == 0 ? b.cross.kappa.data() : nullptr;
      ForRows(e, dgrain, [&](int64_t k0, int64_t k1) {
        for (int64_t k = k0; k < k1; ++k) {
          const float* q = cross_q_[blk].data() + (k * n + i) * d;
          const float* p = kvg_.data() + k * 3 * d;
          RetentionTokenRow(s_cross + k * per, q, p, p + d, cross_decay, h, hs,
                            r_.data() + k * d);
          GroupNormGateRow(r_.data() + k * d, p + 2 * d,
                           b.cross.gn_scale.data(), b.cross.gn_bias.data(), h,
                           hs, d, r_.data() + k * d);
        }
      });
      Gemm(r_.data(), e, b.cross.w_o, nullptr, t_.data());
      ForRows(e, dgrain, [&](int64_t k0, int64_t k1) {
        for (int64_t k = k0; k < k1; ++k) {
          AddRmsNormRow(rep_.data() + (k * n + i) * d, t_.data() + k * d,
                        b.dec_norm2.data(), d, u_.data() + k * d);
          if (config_.ffn_zero_init) {
            RmsNormRow(u_.data() + k * d, b.dec_norm3.data(), d,
                       u_.data() + k * d);
          }
        }
      });
      if (!config_.ffn_zero_init) {
        Ffn(b.dec_ffn, u_.data(), e);
        for (int64_t k = 0; k < e; ++k) {
          RmsNormRow(u_.data() + k * d, b.dec_norm3.data(), d,
                     u_.data() + k * d);
        }
      }
    }
    RunHeadAndChoose(io, rule, i);
  }
}

void SableExecutor::RunHeadAndChoose(const ExecStepIo& io, ExecActionRule rule,
                                     int64_t agent) {
  const int64_t e = rows_, d = d_, a = a_;
  const bool use_q = rule == ExecActionRule::kGreedyQ;
  HeadW& w = use_q ? q_ : policy_;
  TORCH_CHECK(w.out > 0, "SableExecutor: the model has no ",
              use_q ? "Q" : "policy", " head");
  Gemm(u_.data(), e, w.w1, &w.b1, head_h_.data());
  ForRows(e, 32, [&](int64_t k0, int64_t k1) {
    for (int64_t k = k0; k < k1; ++k) {
      GeluRmsNormRow(head_h_.data() + k * d, w.norm.data(), d);
    }
  });
  const bool hl_gauss = use_q && config_.q_head == QHeadKind::kHlGauss;
  // Policy logits / scalar Q go straight to vals_ [E, A]; HL-Gauss bin
  // logits [E, A * K] to head_out_, reduced to expected values below.
  Gemm(head_h_.data(), e, w.w2, &w.b2,
       hl_gauss ? head_out_.data() : vals_.data());
  const int64_t bins = static_cast<int64_t>(bin_centres_.size());
  for (int64_t k = 0; k < e; ++k) {
    float* row = vals_.data() + k * a;
    if (hl_gauss) {
      for (int64_t act = 0; act < a; ++act) {
        const float* lg = head_out_.data() + (k * a + act) * bins;
        float m = lg[0];
        for (int64_t j = 1; j < bins; ++j) m = std::max(m, lg[j]);
        float z = 0.f, ev = 0.f;
        for (int64_t j = 0; j < bins; ++j) {
          const float p = std::exp(lg[j] - m);
          z += p;
          ev += p * bin_centres_[j];
        }
        row[act] = ev / z;
      }
    }
    const int src = io.source_rows[k];
    const uint8_t* legal = io.legal + src * io.legal_row_stride + agent * a;
    int act = 0;
    if (rule == ExecActionRule::kSamplePolicy) {
      // Inverse CDF of the masked softmax (unnormalised: u is scaled by the
      // total mass); illegal actions have zero mass and are never drawn.
      float m = -std::numeric_limits<float>::infinity();
      for (int64_t j = 0; j < a; ++j)
        if (legal[j]) m = std::max(m, row[j]);
      float total = 0.f;
      for (int64_t j = 0; j < a; ++j) {
        total += legal[j] ? std::exp(row[j] - m) : 0.f;
        cdf_[j] = total;
      }
      const float u = io.uniforms[agent * e + k] * total;
      int count = 0;
      for (int64_t j = 0; j < a; ++j) count += cdf_[j] < u;
      act = std::min<int>(count, static_cast<int>(a) - 1);
    } else {
      // First maximum over the legal actions (torch argmax's tie rule).
      float best = -std::numeric_limits<float>::infinity();
      for (int64_t j = 0; j < a; ++j) {
        if (legal[j] && row[j] > best) {
          best = row[j];
          act = static_cast<int>(j);
        }
      }
    }
    io.actions[src * io.action_row_stride + agent] = act;
    if (io.values != nullptr) {
      std::memcpy(io.values + (k * n_ + agent) * a, row, sizeof(float) * a);
    }
    token_[k] = act + 1;
  }
}

}  // namespace mtmarl::model
