#include "envs/core/family_layout.h"

#include <vector>

#include "common/status_matchers.h"
#include "envs/core/toy_env_for_test.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl::envs {
namespace {

using ::mtmarl::testing::IsOk;
using ::mtmarl::testing::StatusIs;
using ::testing::ElementsAre;
using ::testing::ElementsAreArray;
using ::testing::HasSubstr;
using toy::MakeToyTask;

TEST(FamilyLayoutTest, WidthsAndMaxima) {
  Task small = MakeToyTask("s", 2, 3), big = MakeToyTask("b", 4, 5);
  std::vector<const Task*> tasks = {&small, &big};
  ASSERT_OK_AND_ASSIGN(FamilyLayout with_id, FamilyLayout::Create(tasks, true));
  EXPECT_EQ(with_id.max_agents(), 4);
  EXPECT_EQ(with_id.max_actions(), 5);
  EXPECT_EQ(with_id.obs_width(), 4 + 2 + 3);  // id + self + others(N_max - 1)
  EXPECT_EQ(with_id.IndexOf(&big), 1);
  Task other = MakeToyTask("o", 1, 1);
  EXPECT_EQ(with_id.IndexOf(&other), -1);
  ASSERT_OK_AND_ASSIGN(FamilyLayout no_id, FamilyLayout::Create(tasks, false));
  EXPECT_EQ(no_id.obs_width(), 2 + 3);
}

TEST(FamilyLayoutTest, PadsBlocksWithTheirAbsentValueAndPrependsOneHot) {
  Task small = MakeToyTask("s", 2, 3), big = MakeToyTask("b", 4, 5);
  std::vector<const Task*> tasks = {&small, &big};
  ASSERT_OK_AND_ASSIGN(FamilyLayout layout, FamilyLayout::Create(tasks, true));
  // Native rows of the small task: [step, id+1 | other]
  const std::vector<float> native = {7, 1, 30, 7, 2, 20};
  std::vector<float> out(4 * layout.obs_width(), 99.f);
  layout.PadObservations(0, native, absl::MakeSpan(out));
  const int w = layout.obs_width();
  EXPECT_THAT(std::vector<float>(out.begin(), out.begin() + w),
              ElementsAre(1, 0, 0, 0, 7, 1, 30, -1, -1));
  EXPECT_THAT(std::vector<float>(out.begin() + w, out.begin() + 2 * w),
              ElementsAre(0, 1, 0, 0, 7, 2, 20, -1, -1));
  // Absent agents: all-zero rows, including the id block.
  EXPECT_THAT(std::vector<float>(out.begin() + 2 * w, out.end()),
              ElementsAreArray(std::vector<float>(2 * w, 0.f)));
  // The big task needs no block padding.
  const std::vector<float> row = {3, 4, 5, 6, 7};
  std::vector<float> one(w);
  layout.PadObservation(1, 3, row, absl::MakeSpan(one));
  EXPECT_THAT(one, ElementsAre(0, 0, 0, 1, 3, 4, 5, 6, 7));
}

TEST(FamilyLayoutTest, PadsMasks) {
  Task small = MakeToyTask("s", 2, 3), big = MakeToyTask("b", 3, 5);
  std::vector<const Task*> tasks = {&small, &big};
  ASSERT_OK_AND_ASSIGN(FamilyLayout layout, FamilyLayout::Create(tasks, false));
  const std::vector<uint8_t> native = {1, 0, 1, 0, 1, 1};
  std::vector<uint8_t> out(3 * 5, 7);
  layout.PadActionMasks(0, native, absl::MakeSpan(out));
  EXPECT_THAT(out, ElementsAre(1, 0, 1, 0, 0,  //
                               0, 1, 1, 0, 0,  //
                               1, 0, 0, 0, 0));
}

TEST(FamilyLayoutTest, RejectsBadInput) {
  EXPECT_THAT(FamilyLayout::Create({}, true),
              StatusIs(absl::StatusCode::kInvalidArgument));
  Task a = MakeToyTask("a", 2, 3);
  Task b = MakeToyTask("b", 2, 3);
  b.family = b.spec.family = "other";
  std::vector<const Task*> mixed = {&a, &b};
  EXPECT_THAT(
      FamilyLayout::Create(mixed, true),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("family")));
  Task c = MakeToyTask("c", 2, 3);
  c.spec.blocks[1].width = 2;
  c.spec.blocks[1].pad = {-1, -1};
  c.spec.obs_dim = 4;
  std::vector<const Task*> widths = {&a, &c};
  EXPECT_THAT(FamilyLayout::Create(widths, true),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("width")));
  Task d = MakeToyTask("d", 2, 3);
  d.spec.obs_dim = 9;
  std::vector<const Task*> dims = {&d};
  EXPECT_THAT(
      FamilyLayout::Create(dims, true),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("obs_dim")));
  std::vector<const Task*> twice = {&a, &a};
  EXPECT_THAT(FamilyLayout::Create(twice, true),
              StatusIs(absl::StatusCode::kInvalidArgument));
}

}  // namespace
}  // namespace mtmarl::envs
