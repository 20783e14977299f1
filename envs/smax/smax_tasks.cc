#include "envs/smax/smax_tasks.h"

#include <memory>
#include <string>

#include "common/logging.h"
#include "envs/smax/smax_env.h"
#include "envs/smax/smax_planner.h"

namespace mtmarl::envs {

Task MakeSmaxTask(const std::string& scenario, Split split,
                  const SmaxConfig& config) {
  MT_CHECK(ValidateSmaxConfig(config).ok());
  Task task;
  task.name = "smax/" + scenario;
  task.family = "smax";
  task.scenario = scenario;
  task.split = split;
  task.config = SmaxConfigToJson(config);
  task.spec = MakeSmaxSpec(config);
  task.descriptor = {{"allies", static_cast<double>(config.num_allies)},
                     {"enemies", static_cast<double>(config.num_enemies)}};
  task.value_min = -0.5f;
  task.value_max = 2.5f;
  task.make_env = [config](uint64_t seed,
                           uint64_t instance) -> std::unique_ptr<Env> {
    auto env = SmaxEnv::Create(config);
    MT_CHECK(env.ok());
    (*env)->Seed(seed, instance);
    (*env)->Reset();
    return std::move(env).value();
  };
  task.make_expert = []() -> std::unique_ptr<Policy> {
    return MakeSmaxPlanner();
  };
  return task;
}

std::vector<Task> SmaxTasks() {
  struct Row {
    const char* name;
    Split split;
    int allies, enemies;
  };
  static constexpr Row kRows[] = {
      {"3m", Split::kTrain, 3, 3},
      {"6m", Split::kTrain, 6, 6},
      {"5m_vs_6m", Split::kTrain, 5, 6},
      {"10m", Split::kTrain, 10, 10},
      {"7m_vs_8m", Split::kTrain, 7, 8},
      {"4m", Split::kTest, 4, 4},
      {"5m", Split::kTest, 5, 5},
      {"9m_vs_10m", Split::kTest, 9, 10},
      {"8m_vs_9m", Split::kTest, 8, 9},
      {"10m_vs_11m", Split::kTest, 10, 11},
      {"10m_vs_12m", Split::kTest, 10, 12},
      {"13m_vs_15m", Split::kTest, 13, 15},
  };
  std::vector<Task> tasks;
  for (const Row& row : kRows) {
    SmaxConfig config;
    config.num_allies = row.allies;
    config.num_enemies = row.enemies;
    tasks.push_back(MakeSmaxTask(row.name, row.split, config));
  }
  return tasks;
}

}  // namespace mtmarl::envs
