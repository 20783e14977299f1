#include "envs/registry/registry.h"

#include <set>

#include "envs/common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl::envs {
namespace {

using ::mtmarl::testing::StatusIs;
using ::testing::HasSubstr;

std::vector<std::string> MissingFamilies() {
  std::vector<std::string> missing;
  for (const std::string& f : Families()) {
    if (TasksOf(f).empty()) missing.push_back(f);
  }
  return missing;
}

TEST(RegistryTest, NamesAreUniqueAndConsistent) {
  std::set<std::string> names;
  for (const Task& t : AllTasks()) {
    EXPECT_TRUE(names.insert(t.name).second) << "duplicate " << t.name;
    EXPECT_EQ(t.name, t.family + "/" + t.scenario);
    EXPECT_EQ(t.spec.family, t.family);
    EXPECT_TRUE(t.make_env != nullptr) << t.name;
    EXPECT_TRUE(t.make_expert != nullptr) << t.name;
    EXPECT_LT(t.value_min, t.value_max) << t.name;
    ASSERT_OK_AND_ASSIGN(const Task* found, FindTask(t.name));
    EXPECT_EQ(found, &t);
  }
}

TEST(RegistryTest, GroupedByFamilyInOrder) {
  int last = -1;
  for (const Task& t : AllTasks()) {
    const auto& f = Families();
    const int idx =
        static_cast<int>(std::find(f.begin(), f.end(), t.family) - f.begin());
    ASSERT_LT(idx, 4) << t.family;
    EXPECT_GE(idx, last) << t.name;
    last = idx;
  }
}

TEST(RegistryTest, LbfTable) {
  if (TasksOf("lbf").empty()) GTEST_SKIP() << "lbf not built";
  EXPECT_EQ(TasksOf("lbf").size(), 9u);
  EXPECT_EQ(TasksOf("lbf", Split::kTrain).size(), 5u);
  EXPECT_EQ(TasksOf("lbf", Split::kTest).size(), 4u);
  EXPECT_TRUE(TasksOf("nope").empty());
}

TEST(RegistryTest, UnknownNamesGetSuggestions) {
  if (TasksOf("lbf").empty()) GTEST_SKIP() << "lbf not built";
  EXPECT_THAT(FindTask("lbf/8x8-2p-3f"),
              StatusIs(absl::StatusCode::kNotFound,
                       HasSubstr("did you mean lbf/8x8-2p-2f")));
  EXPECT_THAT(FindTask("8x8-2p-2f"), StatusIs(absl::StatusCode::kNotFound,
                                              HasSubstr("lbf/8x8-2p-2f")));
  EXPECT_THAT(FindTask("zzzzzzzzzzzzzzzzzzzzzzzzzzzzzzzzzzzzzz"),
              StatusIs(absl::StatusCode::kNotFound,
                       ::testing::Not(HasSubstr("did you mean"))));
}

TEST(RegistryTest, PaperCatalogueHas62Tasks) {
  const std::vector<std::string> missing = MissingFamilies();
  if (!missing.empty()) {
    std::string list;
    for (const std::string& m : missing) list += " " + m;
    GTEST_SKIP() << "families not built yet:" << list;
  }
  int train = 0, test = 0;
  for (const Task& t : AllTasks()) (t.split == Split::kTrain ? train : test)++;
  EXPECT_EQ(AllTasks().size(), 62u);
  EXPECT_EQ(train, 28);
  EXPECT_EQ(test, 34);
  EXPECT_EQ(TasksOf("rware").size(), 20u);
  EXPECT_EQ(TasksOf("connector").size(), 21u);
  EXPECT_EQ(TasksOf("smax").size(), 12u);
}

}  // namespace
}  // namespace mtmarl::envs
