// libFuzzer target: scenario JSON loading (Env::FromJson) for every task.
// The first byte picks the task; the rest is JSON text. A scenario that loads
// must then render, serialise and step without crashing, and a failed load
// must leave the env unchanged.
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "envs/registry/registry.h"
#include "nlohmann/json.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  const auto& tasks = mtmarl::envs::AllTasks();
  if (tasks.empty()) return 0;
  const auto& task = tasks[data[0] % tasks.size()];
  nlohmann::json scenario =
      nlohmann::json::parse(data + 1, data + size, nullptr,
                            /*allow_exceptions=*/false);
  if (scenario.is_discarded()) return 0;
  auto env = task.make_env(1, 0);
  const nlohmann::json before = env->ToJson();
  const auto status = env->FromJson(scenario);
  if (!status.ok()) {
    if (env->ToJson() != before)
      __builtin_trap();  // failed load changed the env
    return 0;
  }
  const auto& spec = env->spec();
  std::vector<float> obs(static_cast<size_t>(spec.num_agents) * spec.obs_dim);
  std::vector<uint8_t> masks(static_cast<size_t>(spec.num_agents) *
                             spec.num_actions);
  std::vector<float> rewards(spec.num_agents);
  env->WriteObservations(absl::MakeSpan(obs));
  env->WriteActionMasks(absl::MakeSpan(masks));
  (void)env->Render();
  (void)env->ToJson();
  std::vector<int32_t> actions(spec.num_agents, 0);
  mtmarl::envs::StepResult result;
  env->Step(actions, absl::MakeSpan(rewards), &result);
  return 0;
}
