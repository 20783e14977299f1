#include "envs/core/json_util.h"

#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl::envs::json_util {
namespace {

using ::mtmarl::testing::IsOk;
using ::mtmarl::testing::StatusIs;
using nlohmann::json;
using ::testing::HasSubstr;

TEST(JsonUtilTest, IntRangeMessageNamesThePath) {
  json agent = {{"row", 9}, {"col", 1.0}, {"name", "x"}};
  int v = 0;
  EXPECT_THAT(
      GetInt(agent, IndexPath("agents", 1), "row", 0, 7, &v),
      StatusIs(absl::StatusCode::kInvalidArgument,
               "field 'agents[1].row': expected integer in [0, 7], got 9"));
  EXPECT_THAT(GetInt(agent, "agents[1]", "col", 0, 7, &v), IsOk());
  EXPECT_EQ(v, 1);
  EXPECT_THAT(GetInt(agent, "agents[1]", "name", 0, 7, &v),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("got string \"x\"")));
  EXPECT_THAT(
      GetInt(agent, "a", "missing", 0, 7, &v),
      StatusIs(absl::StatusCode::kInvalidArgument,
               "field 'a.missing': missing (expected integer in [0, 7])"));
  v = 5;
  EXPECT_THAT(OptInt(agent, "a", "missing", 0, 7, &v), IsOk());
  EXPECT_EQ(v, 5);
  json frac = {{"x", 1.5}};
  EXPECT_THAT(GetInt(frac, "", "x", 0, 7, &v),
              StatusIs(absl::StatusCode::kInvalidArgument));
}

TEST(JsonUtilTest, KeysArraysBoolsEnvelope) {
  json obj = {{"row", 1}, {"lvl", 2}};
  EXPECT_THAT(
      CheckKeys(obj, "s.agents[0]", {"row", "level"}),
      StatusIs(
          absl::StatusCode::kInvalidArgument,
          HasSubstr(
              "unknown field 's.agents[0].lvl' (known fields: row, level)")));
  json s = {{"a", {1, 2}}, {"b", true}};
  const json* arr = nullptr;
  EXPECT_THAT(GetArray(s, "state", "a", 3, &arr),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       "field 'state.a': expected array of 3 elements, got "
                       "array of 2 elements"));
  EXPECT_THAT(GetArray(s, "state", "a", 2, &arr), IsOk());
  bool b = false;
  EXPECT_THAT(GetBool(s, "", "b", &b), IsOk());
  EXPECT_TRUE(b);
  EXPECT_THAT(GetBool(s, "", "a", &b),
              StatusIs(absl::StatusCode::kInvalidArgument));
  EXPECT_THAT(Parse("{\"a\": ", "x.json"),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("malformed JSON in x.json")));
  const json *config = nullptr, *state = nullptr;
  json env = {{"family", "rware"},
              {"config", json::object()},
              {"state", json::object()}};
  EXPECT_THAT(
      ReadEnvelope(env, "lbf", &config, &state),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("'family'")));
  env["family"] = "lbf";
  EXPECT_THAT(ReadEnvelope(env, "lbf", &config, &state), IsOk());
  env["extra"] = 1;
  EXPECT_THAT(ReadEnvelope(env, "lbf", &config, &state),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("unknown field 'extra'")));
}

}  // namespace
}  // namespace mtmarl::envs::json_util
