#include "client/results/output.h"

#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl::ctl {
namespace {

using ::mtmarl::testing::StatusIs;

Table Sample() {
  Table t;
  t.columns = {"algo", "n", "mean", "note"};
  t.AddRow({"oryx", 3, 0.71234, "a, \"b\""});
  t.AddRow({"bc", 2, nullptr, ""});
  return t;
}

TEST(OutputTest, TextTableAlignsAndRounds) {
  const std::string text = Render(Sample(), Format::kTable);
  EXPECT_EQ(text,
            "algo  n   mean  note\n"
            "----  -  -----  ------\n"
            "oryx  3  0.712  a, \"b\"\n"
            "bc    2      -\n");
}

TEST(OutputTest, JsonKeepsColumnOrderTypesAndNulls) {
  const std::string text = Render(Sample(), Format::kJson);
  const nlohmann::json j = nlohmann::json::parse(text);
  ASSERT_EQ(j.size(), 2u);
  EXPECT_EQ(j[0]["algo"], "oryx");
  EXPECT_EQ(j[0]["n"], 3);
  EXPECT_DOUBLE_EQ(j[0]["mean"].get<double>(), 0.71234);
  EXPECT_TRUE(j[1]["mean"].is_null());
  EXPECT_LT(text.find("\"algo\""), text.find("\"n\""));
  EXPECT_LT(text.find("\"n\""), text.find("\"mean\""));
  EXPECT_EQ(Render(Table{{"a"}, {}}, Format::kJson), "[]\n");
}

TEST(OutputTest, CsvQuotesAndKeepsPrecision) {
  EXPECT_EQ(Render(Sample(), Format::kCsv),
            "algo,n,mean,note\n"
            "oryx,3,0.71234,\"a, \"\"b\"\"\"\n"
            "bc,2,,\n");
  EXPECT_EQ(CsvEscape("x\ny"), "\"x\ny\"");
}

TEST(OutputTest, ParseFormat) {
  EXPECT_EQ(*ParseFormat("JSON"), Format::kJson);
  EXPECT_EQ(*ParseFormat("csv"), Format::kCsv);
  EXPECT_THAT(ParseFormat("yaml"),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       ::testing::HasSubstr("table, json or csv")));
}

}  // namespace
}  // namespace mtmarl::ctl
