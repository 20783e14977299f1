// File: envs/connector/connector_tasks.cc
#include "envs/connector/connector_tasks.h"

#include <string>
#include <utility>

#include "absl/strings/str_cat.h"
#include "common/logging.h"
#include "envs/connector/connector_expert.h"

namespace mtmarl::envs {

Task MakeConnectorTask(const std::string& scenario, Split split,
                       const ConnectorConfig& config) {
  MT_CHECK(config.Validate().ok()) << config.Validate();
  Task task;
  task.family = "connector";
  task.scenario = scenario;
  task.name = "connector/" + scenario;
  task.split = split;
  task.config = config.ToJson();
  // The spec is a pure function of the config; build it from a throwaway env.
  auto probe = ConnectorEnv::Create(config);
  MT_CHECK(probe.ok()) << probe.status();
  task.spec = (*probe)->spec();
  const double g = config.grid_size;
  task.descriptor = {{"agent_density", config.num_agents / (g * g)},
                     {"grid_size", g}};
  task.value_min = -1.f;
  task.value_max = 1.f;
  task.make_env = [config](uint64_t seed,
                           uint64_t instance) -> std::unique_ptr<Env> {
    auto env = ConnectorEnv::Create(config);
    MT_CHECK(env.ok()) << env.status();
    (*env)->Seed(seed, instance);
    (*env)->Reset();
    return std::move(*env);
  };
  task.make_expert = []() { return MakeConnectorExpert(); };
  return task;
}

std::vector<Task> ConnectorTasks() {
  struct Row {
    int g, n;
    Split split;
  };
  static const Row kRows[] = {
      {12, 4, Split::kTrain},  {15, 3, Split::kTrain},  {18, 4, Split::kTrain},
      {21, 5, Split::kTrain},  {24, 6, Split::kTrain},  {27, 7, Split::kTrain},
      {30, 10, Split::kTrain}, {33, 11, Split::kTrain}, {36, 12, Split::kTrain},
      {39, 13, Split::kTrain}, {42, 18, Split::kTest},  {45, 23, Split::kTest},
      {48, 20, Split::kTest},  {51, 28, Split::kTest},  {54, 30, Split::kTest},
      {57, 32, Split::kTest},  {60, 33, Split::kTest},  {63, 35, Split::kTest},
      {66, 40, Split::kTest},  {69, 43, Split::kTest},  {72, 45, Split::kTest},
  };
  std::vector<Task> tasks;
  for (const Row& row : kRows) {
    ConnectorConfig config;
    config.grid_size = row.g;
    config.num_agents = row.n;
    config.time_limit =
        row.g *
        row.g;  // T = G² (docs/envs-connector.md, 'Config'), written explicitly
    config.fov = 2;
    tasks.push_back(MakeConnectorTask(
        absl::StrCat(row.g, "x", row.g, "x", row.n, "a"), row.split, config));
  }
  return tasks;
}

}  // namespace mtmarl::envs
