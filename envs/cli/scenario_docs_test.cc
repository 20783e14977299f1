// Integration test: runs every example of docs/scenario-json*.md with the
// real mtenv binary and checks the output the document shows
// (docs/scenario-json.md, 'The examples are tested'). Each ```json block
// must carry a name (<!-- scenario: NAME --> above it) and is written to a
// scratch folder under that name; each ```console block lists commands
// ("$ mtenv ARGS") each followed by its shown output. A shown line starting
// with '{' must be a subset of the real JSON line (numbers to ~6 significant
// digits); any other line must match exactly; "mtenv: error:" lines mean
// exit status 2.
#include <sys/wait.h>

#include <cmath>
#include <cstdlib>
#include <fstream>
#include <map>
#include <string>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"
#include "common/file_util.h"
#include "gtest/gtest.h"
#include "nlohmann/json.hpp"

namespace mtmarl::envs {
namespace {

using nlohmann::json;

struct Command {
  std::string args;                   // after "$ mtenv "
  std::vector<std::string> expected;  // shown output lines
  int line = 0;                       // in the document
};

struct Doc {
  std::map<std::string, std::string> scenarios;  // name -> JSON text
  std::vector<Command> commands;
  std::vector<std::string> problems;  // untagged JSON, empty console blocks
};

Doc ParseDoc(const std::string& text) {
  Doc doc;
  std::vector<std::string> lines = absl::StrSplit(text, '\n');
  std::string pending;
  for (size_t i = 0; i < lines.size(); ++i) {
    const std::string& l = lines[i];
    absl::string_view rest = l;
    if (absl::ConsumePrefix(&rest, "<!-- scenario: ") &&
        absl::ConsumeSuffix(&rest, " -->")) {
      pending = std::string(rest);
      continue;
    }
    if (l == "```json") {
      std::string body;
      for (++i; i < lines.size() && lines[i] != "```"; ++i)
        absl::StrAppend(&body, lines[i], "\n");
      if (pending.empty()) {
        doc.problems.push_back(absl::StrCat("line ", i + 1,
                                            ": a ```json block without a "
                                            "<!-- scenario: NAME --> tag"));
      } else {
        doc.scenarios[pending] = body;
      }
      pending.clear();
      continue;
    }
    if (l == "```console") {
      const size_t first = doc.commands.size();
      for (++i; i < lines.size() && lines[i] != "```"; ++i) {
        absl::string_view c = lines[i];
        if (absl::ConsumePrefix(&c, "$ mtenv ")) {
          doc.commands.push_back(
              Command{std::string(c), {}, static_cast<int>(i + 1)});
        } else if (doc.commands.size() > first) {
          doc.commands.back().expected.push_back(lines[i]);
        } else {
          doc.problems.push_back(absl::StrCat(
              "line ", i + 1, ": console output before any '$ mtenv' line"));
        }
      }
      if (doc.commands.size() == first) {
        doc.problems.push_back(absl::StrCat("line ", i + 1,
                                            ": a ```console block without a "
                                            "'$ mtenv' command"));
      }
    }
  }
  return doc;
}

// `want` (shown in the doc) is a subset of `got`: objects by the keys shown,
// arrays element by element, numbers to a relative 1e-5.
bool Subset(const json& want, const json& got, const std::string& path,
            std::string* why) {
  if (want.is_number() && got.is_number()) {
    const double w = want.get<double>(), g = got.get<double>();
    if (std::abs(w - g) <= 1e-5 * std::max(1.0, std::abs(w))) return true;
  } else if (want.is_object() && got.is_object()) {
    for (auto it = want.begin(); it != want.end(); ++it) {
      if (!got.contains(it.key())) {
        *why = absl::StrCat(path, ".", it.key(), ": missing in the output");
        return false;
      }
      if (!Subset(it.value(), got[it.key()], absl::StrCat(path, ".", it.key()),
                  why))
        return false;
    }
    return true;
  } else if (want.is_array() && got.is_array()) {
    if (want.size() == got.size()) {
      for (size_t k = 0; k < want.size(); ++k) {
        if (!Subset(want[k], got[k], absl::StrCat(path, "[", k, "]"), why))
          return false;
      }
      return true;
    }
  } else if (want == got) {
    return true;
  }
  *why = absl::StrCat(path, ": shown ", want.dump(), ", got ",
                      got.dump().substr(0, 200));
  return false;
}

class ScenarioDocsTest : public ::testing::TestWithParam<const char*> {};

TEST_P(ScenarioDocsTest, EveryExampleRunsAndShowsItsRealOutput) {
  const char* src = std::getenv("MTMARL_SOURCE_DIR");
  const char* bin = std::getenv("MTMARL_BINARY_DIR");
  ASSERT_NE(src, nullptr) << "run through ctest";
  ASSERT_NE(bin, nullptr) << "run through ctest";
  const std::string path = absl::StrCat(src, "/docs/", GetParam());
  absl::StatusOr<std::string> text = ReadFile(path);
  ASSERT_TRUE(text.ok()) << text.status();
  const Doc doc = ParseDoc(*text);
  for (const std::string& p : doc.problems) ADD_FAILURE() << path << ": " << p;
  ASSERT_FALSE(doc.commands.empty()) << path << " has no console examples";
  absl::StatusOr<std::string> dir = MakeTempDir("scenario_docs_test");
  ASSERT_TRUE(dir.ok()) << dir.status();
  for (const auto& [name, body] : doc.scenarios) {
    std::ofstream(*dir + "/" + name) << body;
    bool used = false;
    for (const Command& c : doc.commands)
      used = used || absl::StrContains(c.args, name);
    EXPECT_TRUE(used) << path << ": scenario " << name
                      << " is not run by any console example";
  }
  const std::string mtenv = absl::StrCat(bin, "/bin/mtenv");
  for (const Command& c : doc.commands) {
    SCOPED_TRACE(absl::StrCat(path, ":", c.line, ": mtenv ", c.args));
    const std::string out = *dir + "/out.txt";
    const std::string cmd = absl::StrCat("cd ", *dir, " && ", mtenv, " ",
                                         c.args, " >", out, " 2>&1");
    const int status = std::system(cmd.c_str());
    const int code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    bool error = false;
    for (const std::string& e : c.expected)
      error = error || absl::StartsWith(e, "mtenv: error:");
    const std::string got_text = ReadFile(out).value_or("");
    EXPECT_EQ(code, error ? 2 : 0) << got_text;
    std::vector<std::string> got =
        absl::StrSplit(got_text, '\n', absl::SkipEmpty());
    ASSERT_EQ(got.size(), c.expected.size()) << got_text;
    for (size_t k = 0; k < got.size(); ++k) {
      const std::string& want = c.expected[k];
      if (!absl::StartsWith(want, "{")) {
        EXPECT_EQ(got[k], want) << "output line " << k + 1;
        continue;
      }
      json w = json::parse(want, nullptr, false);
      json g = json::parse(got[k], nullptr, false);
      ASSERT_FALSE(w.is_discarded())
          << "shown line " << k + 1 << " is not JSON";
      ASSERT_FALSE(g.is_discarded())
          << "output line " << k + 1 << ": " << got[k];
      std::string why;
      EXPECT_TRUE(Subset(w, g, "line", &why))
          << "output line " << k + 1 << ": " << why;
    }
  }
  (void)RemoveAll(*dir);
}

INSTANTIATE_TEST_SUITE_P(Docs, ScenarioDocsTest,
                         ::testing::Values("scenario-json.md",
                                           "scenario-json-rware.md",
                                           "scenario-json-connector.md",
                                           "scenario-json-smax.md"));

}  // namespace
}  // namespace mtmarl::envs
