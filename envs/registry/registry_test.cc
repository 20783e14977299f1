#include "envs/registry/registry.h"

#include <set>

#include "absl/strings/str_split.h"
#include "common/status_matchers.h"
#include "envs/core/family_layout.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl::envs {
namespace {

using ::mtmarl::testing::StatusIs;
using ::testing::HasSubstr;

// The families this build compiled in, as CMake knows them (not as the
// registry reports them: an empty registry in a full build must fail).
std::set<std::string> BuiltFamilies() {
  return absl::StrSplit(MTMARL_BUILT_FAMILIES, ',', absl::SkipEmpty());
}

bool Built(const std::string& family) {
  return BuiltFamilies().count(family) > 0;
}

TEST(RegistryTest, EveryBuiltFamilyIsRegistered) {
  for (const std::string& f : BuiltFamilies()) {
    EXPECT_FALSE(TasksOf(f).empty())
        << "this build has the " << f << " family but the registry has none "
        << "of its tasks";
  }
  for (const std::string& f : Families()) {
    if (!Built(f)) {
      EXPECT_TRUE(TasksOf(f).empty()) << f;
    }
  }
  EXPECT_EQ(AllTasks().empty(), BuiltFamilies().empty());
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
  if (!Built("lbf")) GTEST_SKIP() << "this build has no lbf family";
  EXPECT_EQ(TasksOf("lbf").size(), 9u);
  EXPECT_EQ(TasksOf("lbf", Split::kTrain).size(), 5u);
  EXPECT_EQ(TasksOf("lbf", Split::kTest).size(), 4u);
  EXPECT_TRUE(TasksOf("nope").empty());
}

TEST(RegistryTest, UnknownNamesGetSuggestions) {
  if (!Built("lbf")) GTEST_SKIP() << "this build has no lbf family";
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
  std::string missing;
  for (const std::string& f : Families())
    if (!Built(f)) missing += " " + f;
  if (!missing.empty())
    GTEST_SKIP() << "this build lacks the families" << missing;
  int train = 0, test = 0;
  for (const Task& t : AllTasks()) (t.split == Split::kTrain ? train : test)++;
  EXPECT_EQ(AllTasks().size(), 62u);
  EXPECT_EQ(train, 28);
  EXPECT_EQ(test, 34);
  EXPECT_EQ(TasksOf("rware").size(), 20u);
  EXPECT_EQ(TasksOf("connector").size(), 21u);
  EXPECT_EQ(TasksOf("smax").size(), 12u);
}

// Observation variants: found by name with the base task's split, never
// listed, and each is its own layout family (LBF grid: 9 twins of 3 channels
// of (2 fov + 1)^2 = 75 columns, without agent ids).
TEST(RegistryTest, GridObservationTwinsAreFoundButNotListed) {
  if (!Built("lbf")) GTEST_SKIP() << "this build lacks lbf";
  ASSERT_OK_AND_ASSIGN(const Task* grid, FindTask("lbf/12x12-4p-5f-grid"));
  EXPECT_EQ(grid->variant, "grid");
  EXPECT_EQ(grid->split, Split::kTest);
  EXPECT_TRUE(grid->config.value("grid_observation", false));
  ASSERT_OK_AND_ASSIGN(const Task* paper, FindTask("lbf/12x12-4p-5f"));
  EXPECT_EQ(paper->variant, "");
  for (const Task& t : AllTasks()) EXPECT_EQ(t.variant, "") << t.name;
  EXPECT_EQ(VariantTasks().size(), 9u);
  const std::vector<const Task*> grid_layout = LayoutTasksFor(*grid);
  ASSERT_EQ(grid_layout.size(), 9u);
  for (const Task* t : grid_layout) EXPECT_EQ(t->variant, "grid") << t->name;
  EXPECT_EQ(LayoutTasksFor(*paper), TasksOf("lbf"));
  ASSERT_OK_AND_ASSIGN(FamilyLayout layout,
                       FamilyLayout::Create(grid_layout, false));
  EXPECT_EQ(layout.obs_width(), 3 * 25);
  EXPECT_FALSE(FindTask("lbf/12x12-4p-5f-grdi").ok());
}

}  // namespace
}  // namespace mtmarl::envs
