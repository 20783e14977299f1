// File: envs/rware/rware_tasks.cc
#include "envs/rware/rware_tasks.h"

#include <cstring>
#include <memory>
#include <string>

#include "absl/strings/str_cat.h"
#include "common/logging.h"
#include "envs/rware/rware_expert.h"

namespace mtmarl::envs {
namespace {

struct SizeRow {
  const char* name;
  int shelf_rows;
  int shelf_columns;
};
// docs/envs-rware.md, 'Rules': tiny..xlarge from the original RWARE / Mava;
// giant, colossal, titanic are this project's decision (docs/envs-rware.md,
// 'Rules').
constexpr SizeRow kSizes[] = {
    {"tiny", 1, 3},   {"small", 2, 3}, {"medium", 2, 5},   {"large", 3, 5},
    {"xlarge", 4, 5}, {"giant", 4, 7}, {"colossal", 5, 7}, {"titanic", 5, 9}};

struct TaskRow {
  const char* size;
  int agents;
  Split split;
};
constexpr TaskRow kTasks[] = {
    {"tiny", 2, Split::kTrain},    {"tiny", 4, Split::kTrain},
    {"tiny", 8, Split::kTrain},    {"small", 2, Split::kTrain},
    {"small", 4, Split::kTrain},   {"medium", 2, Split::kTrain},
    {"medium", 8, Split::kTrain},  {"xlarge", 8, Split::kTrain},
    {"tiny", 16, Split::kTest},    {"small", 16, Split::kTest},
    {"small", 32, Split::kTest},   {"medium", 16, Split::kTest},
    {"medium", 32, Split::kTest},  {"large", 16, Split::kTest},
    {"xlarge", 16, Split::kTest},  {"xlarge", 32, Split::kTest},
    {"giant", 32, Split::kTest},   {"colossal", 32, Split::kTest},
    {"titanic", 16, Split::kTest}, {"titanic", 32, Split::kTest},
};

}  // namespace

RwareConfig RwarePaperConfig(const char* size, int num_agents) {
  for (const SizeRow& row : kSizes) {
    if (std::strcmp(row.name, size) == 0) {
      RwareConfig c;
      c.shelf_rows = row.shelf_rows;
      c.shelf_columns = row.shelf_columns;
      c.column_height = 8;
      c.num_agents = num_agents;
      c.sensor_range = 1;
      c.request_queue_size = num_agents;
      c.time_limit = 500;
      return c;
    }
  }
  MT_CHECK(false) << "unknown RWARE size " << size;
  return {};
}

std::vector<Task> RwareTasks() {
  std::vector<Task> tasks;
  for (const TaskRow& row : kTasks) {
    const RwareConfig config = RwarePaperConfig(row.size, row.agents);
    const absl::Status valid = config.Validate();
    MT_CHECK(valid.ok()) << valid;
    Task t;
    t.scenario = absl::StrCat(row.size, "-", row.agents, "ag");
    t.family = "rware";
    t.name = absl::StrCat("rware/", t.scenario);
    t.split = row.split;
    t.config = config.ToJson();
    {
      auto env = RwareEnv::Create(config);
      MT_CHECK(env.ok()) << env.status();
      t.spec = (*env)->spec();
    }
    t.descriptor = {{"shelves", static_cast<double>(config.NumShelves())},
                    {"agents", static_cast<double>(config.num_agents)}};
    t.value_min = -20.f;
    t.value_max = 20.f;
    t.make_env = [config](uint64_t seed,
                          uint64_t instance) -> std::unique_ptr<Env> {
      auto env = RwareEnv::Create(config, seed, instance);
      MT_CHECK(env.ok()) << env.status();
      return std::move(env).value();
    };
    t.make_expert = []() -> std::unique_ptr<Policy> {
      return MakeRwareExpert();
    };
    tasks.push_back(std::move(t));
  }
  return tasks;
}

}  // namespace mtmarl::envs
