#include "worker/algos/algorithm.h"

#include <algorithm>
#include <map>
#include <numeric>

#include "absl/strings/str_cat.h"
#include "worker/algos/hl_gauss.h"

namespace mtmarl::algos {

const char* ActionRuleName(ActionRule rule) {
  switch (rule) {
    case ActionRule::kSamplePolicy:
      return "sample";
    case ActionRule::kGreedyPolicy:
      return "greedy_policy";
    case ActionRule::kGreedyQ:
      return "greedy_q";
  }
  return "?";
}

absl::StatusOr<LossBatch> MakeLossBatch(const data::Batch& batch,
                                        const torch::Device& device) {
  const int64_t b = batch.batch_size, t = batch.seq_len, n = batch.num_agents,
                o = batch.obs_width, a = batch.num_actions;
  if (b <= 0 || t < 2 || n <= 0 || o <= 0 || a <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("batch: bad shape B=", b, " T=", t, " N=", n, " O=", o,
                     " A=", a, " (need B, N, O, A > 0 and T >= 2)"));
  }
  const size_t btn = static_cast<size_t>(b * t * n);
  auto check = [&](const char* field, size_t got, size_t want) -> absl::Status {
    if (got == want) return absl::OkStatus();
    return absl::InvalidArgumentError(absl::StrCat(
        "batch: field '", field, "' has ", got, " entries, expected ", want));
  };
  for (const absl::Status& s :
       {check("obs", batch.obs.size(), btn * o),
        check("actions", batch.actions.size(), btn),
        check("legal", batch.legal.size(), btn * a),
        check("rewards", batch.rewards.size(), btn),
        check("terminated", batch.terminated.size(), b * t),
        check("truncated", batch.truncated.size(), b * t),
        check("agent_mask", batch.agent_mask.size(), btn),
        check("task_index", batch.task_index.size(), b)}) {
    if (!s.ok()) return s;
  }
  int32_t max_task = 0;
  for (int64_t s = 0; s < b; ++s) {
    const int32_t k = batch.task_index[s];
    if (k < 0 || k >= 1 << 16) {
      return absl::InvalidArgumentError(absl::StrCat("batch: task_index ", k,
                                                     " of sequence ", s,
                                                     " is outside [0, 65536)"));
    }
    max_task = std::max(max_task, k);
  }
  for (size_t j = 0; j < btn; ++j) {
    const int32_t act = batch.actions[j];
    if (act < 0 || act >= a) {
      return absl::InvalidArgumentError(
          absl::StrCat("batch: action ", act, " at flat index ", j,
                       " is outside [0, ", a, ")"));
    }
    if (batch.agent_mask[j] && !batch.legal[j * a + act]) {
      return absl::InvalidArgumentError(absl::StrCat(
          "batch: dataset action ", act, " of a real agent at (b, t, i) = (",
          j / (t * n), ", ", (j / n) % t, ", ", j % n,
          ") is illegal under its legal mask"));
    }
  }
  auto copy = [&](const void* data, std::vector<int64_t> sizes,
                  torch::ScalarType from, torch::ScalarType to) {
    return torch::from_blob(const_cast<void*>(data), sizes, from)
        .to(device, to, /*non_blocking=*/false, /*copy=*/true);
  };
  LossBatch out;
  out.obs =
      copy(batch.obs.data(), {b, t, n, o}, torch::kFloat32, torch::kFloat32);
  out.actions =
      copy(batch.actions.data(), {b, t, n}, torch::kInt32, torch::kInt64);
  out.legal =
      copy(batch.legal.data(), {b, t, n, a}, torch::kUInt8, torch::kBool);
  out.rewards =
      copy(batch.rewards.data(), {b, t, n}, torch::kFloat32, torch::kFloat32);
  out.agent_mask =
      copy(batch.agent_mask.data(), {b, t, n}, torch::kUInt8, torch::kFloat32);
  out.terminated =
      copy(batch.terminated.data(), {b, t}, torch::kUInt8, torch::kFloat32);
  out.truncated =
      copy(batch.truncated.data(), {b, t}, torch::kUInt8, torch::kFloat32);
  out.task_onehot = torch::one_hot(copy(batch.task_index.data(), {b},
                                        torch::kInt32, torch::kInt64),
                                   max_task + 1)
                        .to(torch::kFloat32);
  // Shifted convention: step t starts an episode iff step t-1 ended one.
  auto ended = (out.terminated + out.truncated).clamp_max(1.0);
  out.resets = torch::cat(
      {torch::zeros({b, 1}, ended.options()), ended.slice(1, 0, t - 1)}, 1);
  return out;
}

namespace {

// x [B, T, N, ...] gathered along the agent axis with idx [B, N].
torch::Tensor GatherAgents(const torch::Tensor& x, const torch::Tensor& idx) {
  std::vector<int64_t> view = {idx.size(0), 1, idx.size(1)};
  for (int64_t d = 3; d < x.dim(); ++d) view.push_back(1);
  return x.gather(2, idx.view(view).expand(x.sizes()));
}

}  // namespace

void PermuteAgents(PermutationMode mode, Rng& rng, LossBatch* batch) {
  if (mode == PermutationMode::kNone) return;
  const int64_t b = batch->obs.size(0), n = batch->obs.size(2);
  const auto device = batch->obs.device();
  auto apply =
      [&](const std::function<torch::Tensor(const torch::Tensor&)>& f) {
        batch->obs = f(batch->obs);
        batch->actions = f(batch->actions);
        batch->legal = f(batch->legal);
        batch->rewards = f(batch->rewards);
        batch->agent_mask = f(batch->agent_mask);
      };
  if (mode == PermutationMode::kAllSlots) {
    std::vector<int64_t> perm(n);
    std::iota(perm.begin(), perm.end(), 0);
    std::shuffle(perm.begin(), perm.end(), rng);
    auto idx = torch::tensor(perm, torch::kInt64).to(device);
    apply([&](const torch::Tensor& x) { return x.index_select(2, idx); });
    return;
  }
  // kPadsLast: per sequence.
  auto mask0 = batch->agent_mask.select(1, 0).to(torch::kCPU).contiguous();
  const float* m = mask0.data_ptr<float>();
  std::vector<int64_t> idx(b * n);
  for (int64_t s = 0; s < b; ++s) {
    std::vector<int64_t> real, pads;
    for (int64_t i = 0; i < n; ++i)
      (m[s * n + i] > 0 ? real : pads).push_back(i);
    std::shuffle(real.begin(), real.end(), rng);
    std::copy(real.begin(), real.end(), idx.begin() + s * n);
    std::copy(pads.begin(), pads.end(), idx.begin() + s * n + real.size());
  }
  auto index = torch::tensor(idx, torch::kInt64).view({b, n}).to(device);
  apply([&](const torch::Tensor& x) { return GatherAgents(x, index); });
}

std::vector<LossBatch> PackByTask(const LossBatch& batch) {
  const int64_t b = batch.obs.size(0), n = batch.obs.size(2);
  auto used = (batch.agent_mask.amax(1) > 0).to(torch::kCPU).contiguous();
  auto task = batch.task_onehot.argmax(1).to(torch::kCPU).contiguous();
  const bool* u = used.data_ptr<bool>();
  const int64_t* k = task.data_ptr<int64_t>();
  const int64_t num_tasks = batch.task_onehot.size(1);
  std::vector<std::vector<bool>> slots(num_tasks, std::vector<bool>(n));
  std::vector<bool> present(num_tasks);
  for (int64_t s = 0; s < b; ++s) {
    present[k[s]] = true;
    for (int64_t i = 0; i < n; ++i) {
      if (u[s * n + i]) slots[k[s]][i] = true;
    }
  }
  // Tasks with the same slot set run as one part (fewer, larger passes).
  std::map<std::vector<bool>, std::vector<bool>> tasks_of;  // slots -> tasks
  for (int64_t t = 0; t < num_tasks; ++t) {
    if (!present[t]) continue;
    auto& tasks = tasks_of[slots[t]];
    tasks.resize(num_tasks);
    tasks[t] = true;
  }
  if (tasks_of.size() == 1 && std::find(slots[k[0]].begin(), slots[k[0]].end(),
                                        false) == slots[k[0]].end()) {
    return {batch};  // one part at full width: nothing to drop
  }
  const auto device = batch.obs.device();
  std::vector<LossBatch> parts;
  for (const auto& [slot_set, tasks] : tasks_of) {
    std::vector<int64_t> rows, cols;
    for (int64_t s = 0; s < b; ++s) {
      if (tasks[k[s]]) rows.push_back(s);
    }
    for (int64_t i = 0; i < n; ++i) {
      if (slot_set[i]) cols.push_back(i);
    }
    // A task without any real agent keeps one (pad) slot: its terms count
    // nothing, as in the padded batch, and its tensors stay well-formed.
    if (cols.empty()) cols.push_back(0);
    auto r = torch::tensor(rows, torch::kInt64).to(device);
    auto c = torch::tensor(cols, torch::kInt64).to(device);
    auto agents = [&](const torch::Tensor& x) {
      return x.index_select(0, r).index_select(2, c);
    };
    LossBatch p;
    p.obs = agents(batch.obs);
    p.actions = agents(batch.actions);
    p.legal = agents(batch.legal);
    p.rewards = agents(batch.rewards);
    p.agent_mask = agents(batch.agent_mask);
    p.terminated = batch.terminated.index_select(0, r);
    p.truncated = batch.truncated.index_select(0, r);
    p.resets = batch.resets.index_select(0, r);
    p.task_onehot = batch.task_onehot.index_select(0, r);
    parts.push_back(std::move(p));
  }
  return parts;
}

absl::StatusOr<std::unique_ptr<Algorithm>> MakeAlgorithm(
    const AlgoConfig& config, const model::ModelConfig& model) {
  const bool has_q = model.q_head != model::QHeadKind::kNone;
  switch (config.kind) {
    case AlgorithmKind::kOryx:
      if (!has_q || !model.policy_head) {
        return absl::InvalidArgumentError(
            "MT Oryx needs both a policy head and a Q head");
      }
      return MakeOryx(config, model);
    case AlgorithmKind::kCql:
      if (!has_q)
        return absl::InvalidArgumentError("MT CQL-Sable needs a Q head");
      return MakeCql(config, model);
    case AlgorithmKind::kBc:
      if (!model.policy_head) {
        return absl::InvalidArgumentError("MT BC-Sable needs a policy head");
      }
      return MakeBc(config, model);
  }
  return absl::InvalidArgumentError("unknown algorithm");
}

torch::Tensor MaskedMean(const torch::Tensor& x, const torch::Tensor& m) {
  return MaskedMean(std::vector<torch::Tensor>{x},
                    std::vector<torch::Tensor>{m});
}

torch::Tensor MaskedMean(const std::vector<torch::Tensor>& x,
                         const std::vector<torch::Tensor>& m) {
  torch::Tensor sum, n;
  for (size_t p = 0; p < x.size(); ++p) {
    auto s = (x[p] * m[p]).sum();
    auto c = m[p].sum();
    sum = p == 0 ? s : sum + s;
    n = p == 0 ? c : n + c;
  }
  return sum / n.clamp_min(1.0);
}

torch::Tensor TaskMaskedMean(const torch::Tensor& x, const torch::Tensor& m,
                             const torch::Tensor& groups) {
  return TaskMaskedMean(std::vector<torch::Tensor>{x},
                        std::vector<torch::Tensor>{m},
                        std::vector<torch::Tensor>{groups});
}

torch::Tensor TaskMaskedMean(const std::vector<torch::Tensor>& x,
                             const std::vector<torch::Tensor>& m,
                             const std::vector<torch::Tensor>& groups) {
  torch::Tensor task_sum, task_n;  // [K]
  for (size_t p = 0; p < x.size(); ++p) {
    const int64_t b = x[p].size(0);
    auto g = groups[p].to(x[p].dtype());
    auto per_seq_sum = (x[p] * m[p]).reshape({b, -1}).sum(1);  // [B_p]
    auto per_seq_n = m[p].to(x[p].dtype()).reshape({b, -1}).sum(1);
    auto s = torch::matmul(per_seq_sum, g);
    auto n = torch::matmul(per_seq_n, g);
    task_sum = p == 0 ? s : task_sum + s;
    task_n = p == 0 ? n : task_n + n;
  }
  auto present = (task_n > 0).to(task_sum.dtype());
  auto per_task = task_sum / task_n.clamp_min(1.0);
  return (per_task * present).sum() / present.sum().clamp_min(1.0);
}

torch::Tensor MaxOver(const std::vector<torch::Tensor>& x) {
  if (x.size() == 1) return x[0].max();
  std::vector<torch::Tensor> maxes;
  for (const auto& t : x) maxes.push_back(t.max());
  return torch::stack(maxes).max();
}

torch::Tensor BatchSoftmaxWeights(const torch::Tensor& x,
                                  const torch::Tensor& m) {
  auto valid = m > 0;
  auto logits = x.masked_fill(valid.logical_not(),
                              -std::numeric_limits<float>::infinity());
  auto soft = torch::softmax(logits, 0);
  auto n_valid = m.sum(0, /*keepdim=*/true);
  return torch::where(valid, n_valid * soft, torch::zeros_like(soft));
}

torch::Tensor BatchSoftmaxWeights(const torch::Tensor& x,
                                  const torch::Tensor& m,
                                  const torch::Tensor& groups) {
  // [K, B, ...]: group k's entries, the others invalid for it.
  std::vector<int64_t> view = {groups.size(1), groups.size(0)};
  for (int64_t d = 1; d < x.dim(); ++d) view.push_back(1);
  auto in_group = groups.t().reshape(view).to(m.dtype());
  auto mk = m.unsqueeze(0) * in_group;
  auto valid = mk > 0;
  auto logits = x.unsqueeze(0).expand_as(mk).masked_fill(
      valid.logical_not(), -std::numeric_limits<float>::infinity());
  auto soft = torch::softmax(logits, 1);
  auto n_valid = mk.sum(1, /*keepdim=*/true);
  // Each sequence is valid in at most one group: the sum picks its own.
  return torch::where(valid, n_valid * soft, torch::zeros_like(soft)).sum(0);
}

torch::Tensor TdMask(const LossBatch& batch) {
  const int64_t t = batch.obs.size(1);
  auto m = batch.agent_mask;
  auto not_trunc = (1.0 - batch.truncated.slice(1, 0, t - 1)).unsqueeze(-1);
  return m.slice(1, 0, t - 1) * m.slice(1, 1, t) * not_trunc;
}

torch::Tensor CriticLoss(const model::SableOutput& out,
                         const torch::Tensor& q_data, const torch::Tensor& y,
                         const torch::Tensor& actions,
                         const model::ModelConfig& model) {
  const int64_t t = actions.size(1);
  auto target = y.detach();
  if (model.q_head == model::QHeadKind::kHlGauss) {
    auto logits = out.q_logits.slice(1, 0, t - 1);  // [B, T-1, N, A, K]
    auto idx = actions.slice(1, 0, t - 1).unsqueeze(-1).unsqueeze(-1);
    std::vector<int64_t> sizes = logits.sizes().vec();
    sizes[3] = 1;
    auto row = logits.gather(3, idx.expand(sizes)).squeeze(3);  // [.., K]
    HlGaussSupport support{model.value_min, model.value_max,
                           model.hl_gauss_bins, model.hl_gauss_sigma_ratio};
    return HlGaussCrossEntropy(row, HlGaussProject(target, support));
  }
  return 0.5 * (target - q_data.slice(1, 0, t - 1)).square();
}

}  // namespace mtmarl::algos
