// The 21 paper tasks of docs/envs-connector.md, 'Behaviour'.
#include "envs/connector/connector_tasks.h"

#include <set>

#include "envs/connector/connector_env.h"
#include "envs/core/vec_env_test_util.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl::envs {
namespace {

TEST(ConnectorTasksTest, TheScenarioTable) {
  const std::vector<Task> tasks = ConnectorTasks();
  ASSERT_EQ(tasks.size(), 21u);
  int train = 0, test = 0;
  std::set<std::string> names;
  for (const Task& t : tasks) {
    EXPECT_TRUE(names.insert(t.name).second) << t.name;
    EXPECT_EQ(t.family, "connector");
    EXPECT_EQ(t.name, "connector/" + t.scenario);
    const int g = t.config.at("grid_size").get<int>();
    const int n = t.config.at("num_agents").get<int>();
    EXPECT_EQ(t.scenario, std::to_string(g) + "x" + std::to_string(g) + "x" +
                              std::to_string(n) + "a");
    EXPECT_EQ(t.spec.family, "connector");
    EXPECT_EQ(t.spec.num_agents, n);
    EXPECT_EQ(t.spec.obs_dim, 54);
    EXPECT_EQ(t.spec.num_actions, 5);
    EXPECT_EQ(t.spec.time_limit, g * g) << t.name;
    ASSERT_EQ(t.spec.blocks.size(), 1u);
    EXPECT_EQ(t.spec.blocks[0].name, "features");
    EXPECT_EQ(t.spec.blocks[0].count, 1);
    EXPECT_EQ(t.spec.blocks[0].width, 54);
    EXPECT_EQ(t.spec.blocks[0].pad.size(), 54u);
    ASSERT_EQ(t.descriptor.size(), 2u);
    EXPECT_EQ(t.descriptor[0].first, "agent_density");
    EXPECT_DOUBLE_EQ(t.descriptor[0].second, static_cast<double>(n) / (g * g));
    EXPECT_EQ(t.descriptor[1].first, "grid_size");
    EXPECT_DOUBLE_EQ(t.descriptor[1].second, g);
    EXPECT_EQ(t.value_min, -1.f);
    EXPECT_EQ(t.value_max, 1.f);
    (t.split == Split::kTrain ? train : test)++;
  }
  EXPECT_EQ(train, 10);
  EXPECT_EQ(test, 11);
  EXPECT_EQ(tasks.front().name, "connector/12x12x4a");
  EXPECT_EQ(tasks[9].name, "connector/39x39x13a");
  EXPECT_EQ(tasks[10].name, "connector/42x42x18a");
  EXPECT_EQ(tasks.back().name, "connector/72x72x45a");
  EXPECT_EQ(tasks.back().split, Split::kTest);
}

TEST(ConnectorTasksTest, FactoriesMakeSeededEnvsAndExperts) {
  for (const Task& t : ConnectorTasks()) {
    auto a = t.make_env(5, 1);
    auto b = t.make_env(5, 1);
    auto c = t.make_env(5, 2);
    ASSERT_NE(a, nullptr);
    EXPECT_EQ(a->spec().obs_dim, t.spec.obs_dim);
    EXPECT_EQ(a->step_count(), 0);
    EXPECT_EQ(a->ToJson(), b->ToJson()) << t.name;
    EXPECT_NE(a->ToJson()["state"]["grid"], c->ToJson()["state"]["grid"])
        << t.name;
    auto expert = t.make_expert();
    ASSERT_NE(expert, nullptr);
    expert->Reset(*a);
    std::vector<int32_t> actions(t.spec.num_agents);
    std::vector<uint8_t> masks(t.spec.num_agents * t.spec.num_actions);
    Rng rng(0, 0);
    expert->Act(*a, rng, absl::MakeSpan(actions));
    a->WriteActionMasks(absl::MakeSpan(masks));
    for (int k = 0; k < t.spec.num_agents; ++k) {
      EXPECT_TRUE(masks[k * t.spec.num_actions + actions[k]]) << t.name;
    }
  }
}

// VecEnv (mixed tasks of the family, 1 and 3 threads, with and without
// buffers_persist) gives bit for bit the rows of raw envs stepped alone and
// padded by FamilyLayout: pins the env's PaddedObservationWriter and the
// direct mask/reward writes to the plain Env interface.
TEST(ConnectorVecEnvTest, VecEnvRowsEqualRawEnvsSteppedAlone) {
  vec_env_test::ExpectFamilyVecEnvMatchesRawEnvs(ConnectorTasks(), 200);
}

}  // namespace
}  // namespace mtmarl::envs
