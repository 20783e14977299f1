#include "jobspec/sweep_keys.h"

#include <map>

#include "jobspec/algo_config.h"
#include "jobspec/collect_spec.h"
#include "jobspec/eval_spec.h"
#include "jobspec/model_config.h"
#include "jobspec/train_config.h"

namespace mtmarl::jobspec {

const std::vector<KeySpec>& JobSweepKeys(const std::string& section) {
  using V = ValueType;
  static const model::ModelConfig m;
  static const train::TrainConfig t;
  static const algos::AlgoConfig a;
  static const train::Ablations ab;
  static const CollectSpec c;
  static const EvalSpec e;
  static const std::map<std::string, std::vector<KeySpec>> keys = {
      {"dataset",
       {{"rollouts", V::kInt, nullptr, 1, {}, true},
        {"quality", V::kString, c.quality, 0, {"all", "low", "high"}},
        // Sweep-level: `{<train task>: <ref>}` or one `<ref>` (an artifact
        // digest or a dataset directory), read by the sweep parser; each
        // cell's payload holds its imported tasks' digests. With it,
        // `rollouts` is required only when some task is still collected.
        {"import", V::kString, nullptr}}},
      {"collect",
       {{"episodes_per_rollout", V::kInt, c.episodes_per_rollout, 1},
        // No default, so files without it keep their job ids.
        {"steps_per_rollout", V::kInt, nullptr, 0},
        {"seed", V::kInt, c.seed, 0}}},
      {"model",
       {{"embed_dim", V::kInt, m.embed_dim, 1},
        {"heads", V::kInt, m.heads, 1},
        {"blocks", V::kInt, m.blocks, 1},
        {"decay_scaling", V::kNumber, m.decay_scaling, 0, {}, false, true}}},
      {"train",
       {{"updates", V::kInt, t.updates, 1},
        {"batch_size", V::kInt, t.batch_size, 1},
        {"seq_len", V::kInt, t.seq_len, 1},
        {"eval_every", V::kInt, t.eval_every, 1},
        {"eval_episodes", V::kInt, t.eval_episodes, 1},
        {"checkpoint_every", V::kInt, t.checkpoint_every, 1},
        {"lr", V::kNumber, t.lr, 0, {}, false, true},
        {"gamma", V::kNumber, a.gamma, 0},
        {"tau", V::kNumber, a.tau, 0},
        {"max_grad_norm", V::kNumber, t.max_grad_norm, 0, {}, false, true},
        {"value_temp", V::kNumber, a.value_temp, 0, {}, false, true},
        {"policy_temp", V::kNumber, a.policy_temp, 0, {}, false, true},
        {"critic_coef", V::kNumber, a.critic_coef, 0},
        {"cql_alpha", V::kNumber, a.cql_alpha, 0},
        // No default, so files without it keep their job ids.
        {"execution", V::kString, nullptr, 0, {"auto", "packed", "padded"}}}},
      {"ablations",
       {{"hl_gauss", V::kBool, ab.hl_gauss},
        {"shuffle_agents", V::kBool, ab.shuffle_agents},
        {"balanced_batching", V::kBool, ab.balanced_batching},
        // No default, so files without them keep their job ids.
        {"agent_id", V::kBool, nullptr},
        {"obs_standardisation", V::kBool, nullptr},
        {"zero_token_after_pad", V::kBool, nullptr},
        {"task_sampling",
         V::kString,
         nullptr,
         0,
         {"balanced", "one_task", "proportional"}}}},
      {"eval",
       {{"episodes", V::kInt, e.episodes, 1},
        {"checkpoint", V::kString, e.checkpoint, 0, {"best", "latest"}},
        {"seed", V::kInt, e.eval_seed, 0},
        // Sweep-level: which splits to evaluate (a list that is not an
        // axis) and a consistency check of the env.
        {"on", V::kString, nullptr},
        {"env", V::kString, nullptr}}},
  };
  static const std::vector<KeySpec> none;
  auto it = keys.find(section);
  return it == keys.end() ? none : it->second;
}

}  // namespace mtmarl::jobspec
