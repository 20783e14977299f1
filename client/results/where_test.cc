#include "client/results/where.h"

#include <map>

#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl::ctl {
namespace {

using ::mtmarl::testing::StatusIs;
using ::testing::HasSubstr;

FieldLookup Record(std::map<std::string, nlohmann::json> fields) {
  return [fields](const std::string& f) -> std::optional<nlohmann::json> {
    auto it = fields.find(f);
    if (it == fields.end()) return std::nullopt;
    return it->second;
  };
}

bool Eval(const std::string& expr, const FieldLookup& r) {
  auto e = WhereExpr::Parse(expr);
  EXPECT_TRUE(e.ok()) << e.status();
  return e.ok() && e->Matches(r);
}

TEST(WhereTest, ComparisonsAndLogic) {
  const auto r = Record({{"algo", "oryx"},
                         {"seed", 2},
                         {"train.lr", 0.0003},
                         {"task", "17x17-6p-8f"}});
  EXPECT_TRUE(Eval("algo == oryx", r));
  EXPECT_TRUE(Eval("algo = 'oryx'", r));
  EXPECT_FALSE(Eval("algo != oryx", r));
  EXPECT_TRUE(Eval("seed >= 2 and seed < 3", r));
  EXPECT_TRUE(Eval("train.lr < 1e-3", r));
  EXPECT_FALSE(Eval("train.lr > 1e-3", r));
  EXPECT_TRUE(Eval("seed in (0, 2)", r));
  EXPECT_FALSE(Eval("seed not in (0, 2)", r));
  EXPECT_TRUE(Eval("task ~ 17x17", r));
  EXPECT_TRUE(Eval("not (algo == bc) && (seed == 0 || seed == 2)", r));
  EXPECT_FALSE(Eval("algo == bc or seed == 0", r));
  EXPECT_TRUE(Eval("", r));
  // Numbers compare numerically, not as text ("10" > "9").
  EXPECT_TRUE(Eval("seed < 10", r));
}

TEST(WhereTest, MissingFieldIsFalseExceptNotEqual) {
  const auto r = Record({{"algo", "bc"}});
  EXPECT_FALSE(Eval("seed == 1", r));
  EXPECT_TRUE(Eval("seed != 1", r));
}

TEST(WhereTest, ParseErrorsNameTheColumn) {
  EXPECT_THAT(
      WhereExpr::Parse("algo =="),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("missing value")));
  EXPECT_THAT(
      WhereExpr::Parse("(algo == bc"),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("missing ')'")));
  EXPECT_THAT(WhereExpr::Parse("algo & bc"),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("'&&'")));
  EXPECT_THAT(
      WhereExpr::Parse("algo oryx"),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("column 6")));
  EXPECT_THAT(
      WhereExpr::Parse("algo == 'x"),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("unterminated")));
}

TEST(WhereTest, UnknownFieldSuggestsClosest) {
  auto e = WhereExpr::Parse("alog == oryx and seed == 1");
  ASSERT_TRUE(e.ok());
  EXPECT_THAT(e->CheckFields({"algo", "seed", "task"}),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("did you mean 'algo'")));
  auto ok = WhereExpr::Parse("algo == oryx");
  EXPECT_TRUE(ok->CheckFields({"algo"}).ok());
}

}  // namespace
}  // namespace mtmarl::ctl
