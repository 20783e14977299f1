#include "envs/lbf/lbf_tasks.h"

#include "absl/strings/str_cat.h"
#include "common/logging.h"
#include "envs/lbf/lbf_expert.h"

namespace mtmarl::envs {
namespace lbf {

Task MakeLbfTask(const std::string& scenario, Split split,
                 const LbfConfig& config) {
  Task t;
  t.family = "lbf";
  t.scenario = scenario;
  t.name = absl::StrCat("lbf/", scenario);
  t.split = split;
  t.config = LbfConfigToJson(config);
  t.spec = LbfEnv::MakeSpec(config);
  t.descriptor = {{"max_level", config.max_agent_level},
                  {"agents", config.num_agents}};
  t.value_min = -1.f;
  t.value_max = 1.f;
  const std::string name = t.name;
  t.make_env = [config, name](uint64_t seed,
                              uint64_t instance) -> std::unique_ptr<Env> {
    auto env = LbfEnv::Create(config, seed, instance);
    MT_CHECK(env.ok()) << name << ": " << env.status();
    (*env)->set_task_name(name);
    return std::move(env).value();
  };
  t.make_expert = [] { return MakeLbfExpert(); };
  return t;
}

Task GridObservationTask(const Task& task) {
  absl::StatusOr<LbfConfig> c = LbfConfigFromJson(task.config);
  MT_CHECK(task.family == "lbf" && c.ok()) << task.name;
  c->grid_observation = true;
  Task grid = MakeLbfTask(absl::StrCat(task.scenario, "-grid"), task.split, *c);
  grid.variant = "grid";
  return grid;
}

}  // namespace lbf

std::vector<Task> LbfTasks() {
  struct Row {
    const char* name;
    Split split;
    int g, p, f;
  };
  static const Row kRows[] = {
      {"8x8-2p-2f", Split::kTrain, 8, 2, 2},
      {"10x10-3p-3f", Split::kTrain, 10, 3, 3},
      {"15x15-3p-5f", Split::kTrain, 15, 3, 5},
      {"15x15-4p-5f", Split::kTrain, 15, 4, 5},
      {"16x16-5p-6f", Split::kTrain, 16, 5, 6},
      {"12x12-4p-5f", Split::kTest, 12, 4, 5},
      {"14x14-3p-3f", Split::kTest, 14, 3, 3},
      {"17x17-6p-8f", Split::kTest, 17, 6, 8},
      {"17x17-8p-10f", Split::kTest, 17, 8, 10},
  };
  std::vector<Task> tasks;
  for (const Row& row : kRows) {
    lbf::LbfConfig c;
    c.grid_size = row.g;
    c.num_agents = row.p;
    c.num_food = row.f;
    c.fov = 2;
    c.max_agent_level = 2;
    c.force_coop = false;
    c.time_limit = 100;
    tasks.push_back(lbf::MakeLbfTask(row.name, row.split, c));
  }
  return tasks;
}

}  // namespace mtmarl::envs
