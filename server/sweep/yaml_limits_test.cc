// YAML limits: an alias bomb, deep nesting, long scalars and non-UTF-8 input
// are refused from the event stream, with a position, before any node tree
// is built; ordinary sweep files pass.
#include "server/sweep/yaml_limits.h"

#include <sys/resource.h>

#include <chrono>
#include <string>

#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/sweep/sweep.h"

namespace mtmarl::sweep {
namespace {

using ::mtmarl::testing::StatusIs;
using ::testing::HasSubstr;

// ~1 KB: 12 levels of 9 aliases each denote 9^12 (2.8e11) scalars.
std::string AliasBomb(const std::string& top_key) {
  std::string s = "name: bomb\nenv: lbf\n" + top_key + ":\n";
  s += "  a0: &a0 [x, x, x, x, x, x, x, x, x]\n";
  for (int i = 1; i <= 12; ++i) {
    const std::string p = "*a" + std::to_string(i - 1);
    s += "  a" + std::to_string(i) + ": &a" + std::to_string(i) + " [" + p;
    for (int k = 1; k < 9; ++k) s += ", " + p;
    s += "]\n";
  }
  return s;
}

int64_t MaxRssKb() {
  struct rusage u;
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss;
}

TEST(YamlLimitsTest, AliasBombIsRefusedWithItsPosition) {
  const std::string bomb = AliasBomb("extra");
  ASSERT_LT(bomb.size(), 1500u);
  auto s = CheckYamlLimits(bomb, "bomb.yaml");
  EXPECT_THAT(
      s, StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("bomb.yaml:")));
  EXPECT_THAT(s.message(), HasSubstr("expands to more than 200000 nodes"));
}

// The whole parser, under the key that expands (`extra:`) and under an
// unknown one: refused quickly and without the memory growing.
TEST(YamlLimitsTest, SweepParserRefusesAliasBombsInBoundedTimeAndMemory) {
  const StaticTaskCatalog catalog(
      std::vector<CatalogTask>{{"lbf/8x8-2p-2f", "train"}});
  const int64_t rss_before = MaxRssKb();
  const auto start = std::chrono::steady_clock::now();
  for (const char* key : {"extra", "unknown_key"}) {
    auto r = ParseAndExpandSweep(AliasBomb(key), "bomb.yaml", catalog);
    EXPECT_THAT(r.status(), StatusIs(absl::StatusCode::kInvalidArgument,
                                     HasSubstr("expands to more than")))
        << key;
    EXPECT_THAT(r.status().message(), HasSubstr("nothing was created"));
  }
  const double secs =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start)
          .count();
  // Generous bounds (a shared CI machine); the unbounded parser needs
  // minutes and gigabytes for this input.
  EXPECT_LT(secs, 5.0);
  EXPECT_LT(MaxRssKb() - rss_before, 64 * 1024);
}

TEST(YamlLimitsTest, ExpandedSizeCountsNestedAliasesExactly) {
  // The root map 1; a0: key 1 + seq 1 + 3 scalars = 5; a1: key 1 + seq 1 +
  // two aliases of the 4-node seq = 10. Total 16.
  const std::string text =
      "a0: &a [x, y, z]\n"
      "a1: [*a, *a]\n";
  YamlLimits limits;
  limits.max_expanded_nodes = 16;
  EXPECT_EQ(FindYamlLimitProblem(text, limits), std::nullopt);
  limits.max_expanded_nodes = 15;
  auto p = FindYamlLimitProblem(text, limits);
  ASSERT_TRUE(p.has_value());
  EXPECT_EQ(p->line, 2);
}

TEST(YamlLimitsTest, DeepNestingIsRefusedWithTheLimitNamed) {
  std::string deep =
      "extra: " + std::string(1000, '[') + "1" + std::string(1000, ']') + "\n";
  auto p = FindYamlLimitProblem(deep);
  ASSERT_TRUE(p.has_value());
  EXPECT_THAT(p->message, HasSubstr("nested more than 64 deep"));
  EXPECT_EQ(p->line, 1);
  // Block style nests too.
  std::string block;
  for (int i = 0; i < 100; ++i)
    block += std::string(2 * i, ' ') + "k" + std::to_string(i) + ":\n";
  block += std::string(200, ' ') + "v: 1\n";
  p = FindYamlLimitProblem(block);
  ASSERT_TRUE(p.has_value());
  EXPECT_THAT(p->message, HasSubstr("nested more than 64 deep"));
}

TEST(YamlLimitsTest, LongScalarsAndAliasCountsAreBounded) {
  auto p = FindYamlLimitProblem("name: " + std::string(5000, 'n') + "\n");
  ASSERT_TRUE(p.has_value());
  EXPECT_THAT(p->message, HasSubstr("a scalar of 5000 bytes"));
  std::string many = "a: &a 1\nb: [";
  for (int i = 0; i < 1001; ++i) many += "*a, ";
  many += "1]\n";
  p = FindYamlLimitProblem(many);
  ASSERT_TRUE(p.has_value());
  EXPECT_THAT(p->message, HasSubstr("more than 1000 alias references"));
}

TEST(YamlLimitsTest, NonUtf8AndNulBytesAreRefusedWithOffsets) {
  // UTF-16LE "name: x" starts with a BOM and NULs.
  const std::string utf16("\xff\xfen\0a\0m\0e\0", 10);
  auto p = FindYamlLimitProblem(utf16);
  ASSERT_TRUE(p.has_value());
  EXPECT_THAT(p->message,
              HasSubstr("byte 0xff at offset 0 is not valid UTF-8"));
  p = FindYamlLimitProblem(std::string("name: a\nenv: l\0bf\n", 18));
  ASSERT_TRUE(p.has_value());
  EXPECT_EQ(p->line, 2);
  EXPECT_EQ(p->column, 7);
  EXPECT_THAT(p->message, HasSubstr("a NUL byte at offset 14"));
  // An overlong encoding and a lone surrogate are not UTF-8.
  EXPECT_TRUE(FindYamlLimitProblem("a: \xc0\xaf\n").has_value());
  EXPECT_TRUE(FindYamlLimitProblem("a: \xed\xa0\x80\n").has_value());
  // Real UTF-8 passes.
  EXPECT_EQ(FindYamlLimitProblem("note: \xc3\xa9t\xc3\xa9 \xe2\x82\xac\n"),
            std::nullopt);
}

TEST(YamlLimitsTest, OrdinaryFilesAndSyntaxErrorsPass) {
  EXPECT_EQ(FindYamlLimitProblem("name: a\nenv: lbf\nseeds: [0, 1, 2]\n"
                                 "base: &b {lr: 1}\ngrid: {x: *b}\n"),
            std::nullopt);
  // Syntax errors are the parser's to report.
  EXPECT_EQ(FindYamlLimitProblem("name: [unclosed\n"), std::nullopt);
}

TEST(YamlLimitsTest, SweepNameLengthAndControlBytesAreReported) {
  const StaticTaskCatalog catalog(
      std::vector<CatalogTask>{{"lbf/8x8-2p-2f", "train"}});
  const std::string rest =
      "env: lbf\nalgorithms: [bc]\nseeds: [0]\ntrain_tasks: [8x8-2p-2f]\n"
      "test_tasks: []\n";
  auto r = ParseAndExpandSweep("name: " + std::string(200, 'n') + "\n" + rest,
                               "s.yaml", catalog);
  EXPECT_THAT(r.status(),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("name is 200 characters; the limit is 128")));
  r = ParseAndExpandSweep("name: \"a\\x1b[31mb\"\n" + rest, "s.yaml", catalog);
  EXPECT_THAT(r.status().message(), HasSubstr("name 'a\\x1b[31mb'"));
  EXPECT_EQ(r.status().message().find('\x1b'), std::string::npos);
}

}  // namespace
}  // namespace mtmarl::sweep
