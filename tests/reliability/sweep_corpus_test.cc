// R3: a corpus of malformed sweep files (tests/reliability/sweep_corpus/,
// one kind of mistake each). Every file must be rejected as a whole with
// INVALID_ARGUMENT, every problem located as file:line:col, and the message
// must name the mistake (the file's "# expect:" line).
#include <algorithm>
#include <cctype>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_split.h"
#include "common/file_util.h"
#include "common/status_matchers.h"
#include "common/test_dirs.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/sweep/sweep.h"
#include "server/sweep/task_catalog.h"

namespace mtmarl {
namespace {

using ::mtmarl::testing::SourceDir;

std::vector<std::string> CorpusFiles() {
  std::vector<std::string> files;
  const std::string dir = SourceDir() + "/tests/reliability/sweep_corpus";
  std::error_code ec;
  for (const auto& entry : std::filesystem::directory_iterator(dir, ec)) {
    if (entry.path().extension() == ".yaml")
      files.push_back(entry.path().string());
  }
  std::sort(files.begin(), files.end());
  return files;
}

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(),
                 [](unsigned char c) { return std::tolower(c); });
  return s;
}

TEST(SweepCorpusTest, CorpusHasAtLeastFiftyKinds) {
  EXPECT_GE(CorpusFiles().size(), 50u);
}

TEST(SweepCorpusTest, BaseSweepIsValid) {
  ASSERT_OK_AND_ASSIGN(const sweep::TaskCatalog* catalog,
                       sweep::RegistryTaskCatalog());
  ASSERT_OK_AND_ASSIGN(
      std::string text,
      ReadFile(SourceDir() + "/tests/reliability/sweep_corpus_base.yaml"));
  ASSERT_OK_AND_ASSIGN(sweep::ExpandedSweep expanded,
                       sweep::ParseAndExpandSweep(text, "base.yaml", *catalog));
  EXPECT_EQ(expanded.num_train, 2 * 2 * 2);  // algorithms x seeds x counts
}

class SweepCorpusFileTest : public ::testing::TestWithParam<std::string> {};

TEST_P(SweepCorpusFileTest, RejectedWithLocatedProblems) {
  ASSERT_OK_AND_ASSIGN(const sweep::TaskCatalog* catalog,
                       sweep::RegistryTaskCatalog());
  const std::string path = GetParam();
  ASSERT_OK_AND_ASSIGN(std::string text, ReadFile(path));
  const std::string first_line = text.substr(0, text.find('\n'));
  ASSERT_TRUE(absl::StartsWith(first_line, "# expect: ") ||
              first_line == "# expect:")
      << path << " must start with '# expect: <substring>'";
  const std::string expect =
      first_line.size() > 10 ? first_line.substr(10) : "";
  const std::string name = std::filesystem::path(path).filename().string();

  std::vector<sweep::SweepProblem> problems;
  const auto result =
      sweep::ParseAndExpandSweep(text, name, *catalog, {}, &problems);
  ASSERT_THAT(result, testing::StatusIs(absl::StatusCode::kInvalidArgument))
      << name;
  const std::string message(result.status().message());
  ASSERT_FALSE(problems.empty()) << name;
  for (const auto& p : problems) {
    EXPECT_GE(p.line, 1) << name << ": " << p.message;
    EXPECT_GE(p.column, 1) << name << ": " << p.message;
  }
  // After the one-line summary, every line is "file:line:col: text".
  const std::vector<std::string> lines =
      absl::StrSplit(message, '\n', absl::SkipEmpty());
  ASSERT_GE(lines.size(), 1 + problems.size()) << message;
  EXPECT_THAT(lines[0], ::testing::HasSubstr("nothing was created"));
  for (size_t i = 1; i < lines.size(); ++i) {
    const std::string& line = lines[i];
    EXPECT_TRUE(absl::StartsWith(line, name + ":")) << line;
    const std::vector<std::string> parts =
        absl::StrSplit(line, absl::MaxSplits(':', 3));
    ASSERT_EQ(parts.size(), 4u) << line;
    EXPECT_GT(std::atoi(parts[1].c_str()), 0) << line;
    EXPECT_GT(std::atoi(parts[2].c_str()), 0) << line;
  }
  EXPECT_THAT(Lower(message), ::testing::HasSubstr(Lower(expect))) << name;
}

INSTANTIATE_TEST_SUITE_P(
    Corpus, SweepCorpusFileTest, ::testing::ValuesIn(CorpusFiles()),
    [](const ::testing::TestParamInfo<std::string>& info) {
      return std::filesystem::path(info.param).stem().string();
    });

}  // namespace
}  // namespace mtmarl
