// Imported datasets in sweep files (`dataset.import`), and the pin that keeps
// the expansion of every sweep file that does not use them byte-identical.
#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <set>
#include <string>
#include <vector>

#include "common/file_util.h"
#include "common/sha256.h"
#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/sweep/sweep.h"

namespace mtmarl::sweep {
namespace {

using ::mtmarl::testing::StatusIs;
using ::testing::HasSubstr;

std::string SourceDir() {
  const char* dir = std::getenv("MTMARL_SOURCE_DIR");
  return dir != nullptr ? dir : ".";
}

// Every job of an expansion as text: id, kind, queue, dependencies, payload.
std::string JobsText(const ExpandedSweep& s) {
  std::string out = s.spec_hash + "\n";
  for (const auto& j : s.jobs) {
    out += j.id + " " + JobKindName(j.kind) + " " + j.queue + " " +
           nlohmann::json(j.depends_on).dump() + " " + j.axes.dump() + " " +
           j.payload.dump() + "\n";
  }
  for (const auto& c : s.cells) out += c.id + " " + c.params.dump() + "\n";
  return out;
}

// The example sweep files (with each of their scales) expand to exactly the
// jobs and payloads they expanded to before `dataset.import` existed: the
// digest below was computed at commit f6cf3d1 (before the import work).
TEST(SweepImportTest, ExampleFilesExpandAsBeforeImportsExisted) {
  auto catalog = RegistryTaskCatalog();
  if (!catalog.ok()) GTEST_SKIP() << catalog.status();
  std::vector<std::string> files = {
      SourceDir() + "/examples/quickstart.yaml",
      SourceDir() + "/tests/reliability/sweep_corpus_base.yaml"};
  for (const auto& e : std::filesystem::directory_iterator(
           SourceDir() + "/examples/paper")) {
    if (e.path().extension() == ".yaml") files.push_back(e.path().string());
  }
  std::sort(files.begin(), files.end());
  ASSERT_GE(files.size(), 19u);
  std::string all;
  for (const auto& f : files) {
    ASSERT_OK_AND_ASSIGN(std::string text, ReadFile(f));
    std::vector<std::string> variants = {text};
    for (const char* scale : {"cpu", "gpu"}) {
      auto scaled = ApplySweepScale(text, scale, f);
      if (scaled.ok()) variants.push_back(*scaled);
    }
    for (const auto& v : variants) {
      ASSERT_OK_AND_ASSIGN(ExpandedSweep s,
                           ParseAndExpandSweep(v, "f.yaml", **catalog));
      all += JobsText(s);
    }
  }
  EXPECT_EQ(Sha256Hex(all), "fd2fcd36322e7684b67a231c81c1be17ecdba74d972bfae7dd68257a01a60681") << all.size() << " bytes";
}

}  // namespace
}  // namespace mtmarl::sweep
