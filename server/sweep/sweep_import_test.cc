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
#include "common/test_dirs.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/sweep/sweep.h"

namespace mtmarl::sweep {
namespace {

using ::mtmarl::testing::StatusIs;
using ::testing::HasSubstr;

using ::mtmarl::testing::SourceDir;

const TaskCatalog& Catalog() {
  static const StaticTaskCatalog catalog({
      {"lbf/8x8-2p-2f", "train", {}, 50},
      {"lbf/10x10-3p-3f", "train", {}, 50},
      {"lbf/15x15-3p-5f", "train", {}, 50},
      {"lbf/12x12-4p-5f", "test", {}, 50},
  });
  return catalog;
}

const std::string kDigestA = "sha256:" + std::string(64, 'a');
const std::string kDigestB = "sha256:" + std::string(64, 'b');

// Two cells: 8x8 alone, and 8x8 + 10x10; `dataset_line` is line 5.
std::string TwoCells(const std::string& dataset_line) {
  return "name: imp\n"
         "env: lbf\n"
         "algorithms: bc\n"
         "train_tasks: {subsets: [[8x8-2p-2f], [8x8-2p-2f, 10x10-3p-3f]]}\n" +
         dataset_line + "\n" + "train: {batch_size: 8}\n";
}

const ExpandedJob* FindJob(const ExpandedSweep& s, JobKind kind,
                           const std::string& task = "") {
  for (const auto& j : s.jobs) {
    if (j.kind == kind && (task.empty() || j.payload.value("task", "") == task))
      return &j;
  }
  return nullptr;
}

std::string Problems(const std::string& text) {
  auto r = ParseAndExpandSweep(text, "f.yaml", Catalog());
  return r.ok() ? "" : std::string(r.status().message());
}

TEST(SweepImportTest, MappingImportsOneTaskAndCollectsTheOther) {
  ASSERT_OK_AND_ASSIGN(
      ExpandedSweep s,
      ParseAndExpandSweep(
          TwoCells("dataset: {rollouts: 3, import: {8x8-2p-2f: " + kDigestA +
                   "}}"),
          "f.yaml", Catalog()));
  EXPECT_EQ(s.num_import, 1);
  EXPECT_EQ(s.num_collect, 1);  // 10x10 only
  EXPECT_EQ(s.num_train, 2);
  const ExpandedJob* imp = FindJob(s, JobKind::kImport);
  ASSERT_NE(imp, nullptr);
  EXPECT_EQ(s.jobs[0].id, imp->id);  // imports come first (topological)
  EXPECT_EQ(imp->id.substr(0, 2), "i-");
  EXPECT_TRUE(imp->depends_on.empty());
  EXPECT_EQ(imp->payload, (nlohmann::json{{"schema", 1},
                                          {"kind", "import"},
                                          {"env", "lbf"},
                                          {"task", "lbf/8x8-2p-2f"},
                                          {"split", "train"},
                                          {"artifact", kDigestA},
                                          {"job_id", imp->id}}));
  EXPECT_EQ(FindJob(s, JobKind::kCollect, "lbf/8x8-2p-2f"), nullptr);
  const ExpandedJob* col = FindJob(s, JobKind::kCollect, "lbf/10x10-3p-3f");
  ASSERT_NE(col, nullptr);
  EXPECT_FALSE(col->payload["dataset"].contains("import"));
  for (const auto& t : s.jobs) {
    if (t.kind != JobKind::kTrain) continue;
    EXPECT_THAT(t.depends_on, ::testing::Contains(imp->id));
    EXPECT_EQ(t.payload["datasets"][0],
              (nlohmann::json{{"task", "lbf/8x8-2p-2f"},
                              {"import_job", imp->id},
                              {"input", "dataset/lbf/8x8-2p-2f"}}));
    // The cell names the data it trains on: its imported tasks only.
    EXPECT_EQ(t.payload["dataset"]["import"],
              (nlohmann::json{{"lbf/8x8-2p-2f", kDigestA}}));
  }
  const ExpandedJob* two = nullptr;
  for (const auto& t : s.jobs) {
    if (t.kind == JobKind::kTrain && t.depends_on.size() == 2) two = &t;
  }
  ASSERT_NE(two, nullptr);
  EXPECT_EQ(two->payload["datasets"][1]["collect_job"], col->id);
}

// Importing one task's dataset keeps every other task's collect job as it
// was; the cells that train on the imported data are new cells.
TEST(SweepImportTest, OtherTasksKeepTheirCollectJobs) {
  ASSERT_OK_AND_ASSIGN(ExpandedSweep before,
                       ParseAndExpandSweep(TwoCells("dataset: {rollouts: 3}"),
                                           "f.yaml", Catalog()));
  ASSERT_OK_AND_ASSIGN(
      ExpandedSweep after,
      ParseAndExpandSweep(
          TwoCells("dataset: {rollouts: 3, import: {8x8-2p-2f: " + kDigestA +
                   "}}"),
          "f.yaml", Catalog()));
  const ExpandedJob* b = FindJob(before, JobKind::kCollect, "lbf/10x10-3p-3f");
  const ExpandedJob* a = FindJob(after, JobKind::kCollect, "lbf/10x10-3p-3f");
  ASSERT_NE(b, nullptr);
  ASSERT_NE(a, nullptr);
  EXPECT_EQ(a->id, b->id);
  EXPECT_EQ(a->payload, b->payload);
  std::set<std::string> cells_before;
  for (const auto& c : before.cells) cells_before.insert(c.id);
  for (const auto& c : after.cells) EXPECT_FALSE(cells_before.count(c.id));
  // Another digest is another import job and other cells.
  ASSERT_OK_AND_ASSIGN(
      ExpandedSweep other,
      ParseAndExpandSweep(
          TwoCells("dataset: {rollouts: 3, import: {8x8-2p-2f: " + kDigestB +
                   "}}"),
          "f.yaml", Catalog()));
  EXPECT_NE(FindJob(other, JobKind::kImport)->id,
            FindJob(after, JobKind::kImport)->id);
  EXPECT_NE(other.cells[0].id, after.cells[0].id);
}

TEST(SweepImportTest, RolloutsAreOptionalOnlyWhenEveryTaskIsImported) {
  // Every train task of every cell imported: no rollouts needed.
  ASSERT_OK_AND_ASSIGN(
      ExpandedSweep s,
      ParseAndExpandSweep(TwoCells("dataset: {import: {8x8-2p-2f: " + kDigestA +
                                   ", 10x10-3p-3f: " + kDigestB + "}}"),
                          "f.yaml", Catalog()));
  EXPECT_EQ(s.num_collect, 0);
  EXPECT_EQ(s.num_import, 2);
  EXPECT_FALSE(s.cells[0].params["dataset"].contains("rollouts"));
  // One task still collected: rollouts is required, at the dataset section.
  EXPECT_THAT(
      Problems(TwoCells("dataset: {import: {8x8-2p-2f: " + kDigestA + "}}")),
      HasSubstr("f.yaml:5:10: 'dataset.rollouts' is required: task "
                "'lbf/10x10-3p-3f' is collected"));
  // Without imports the message is the one it always was.
  EXPECT_THAT(
      Problems(TwoCells("dataset: {quality: all}")),
      ::testing::EndsWith("f.yaml:5:10: 'dataset.rollouts' is required"));
}

TEST(SweepImportTest, ScalarFormNeedsOneTrainTaskPerCell) {
  const std::string one_task =
      "name: imp\nenv: lbf\nalgorithms: [bc, oryx]\n"
      "train_tasks: [8x8-2p-2f]\ndataset: {import: " +
      kDigestA + "}\ntrain: {batch_size: 8}\n";
  ASSERT_OK_AND_ASSIGN(ExpandedSweep s,
                       ParseAndExpandSweep(one_task, "f.yaml", Catalog()));
  EXPECT_EQ(s.num_import, 1);  // shared by both cells
  EXPECT_EQ(s.num_collect, 0);
  EXPECT_EQ(s.num_train, 2);
  EXPECT_EQ(FindJob(s, JobKind::kImport)->payload["task"], "lbf/8x8-2p-2f");
  EXPECT_THAT(
      Problems(TwoCells("dataset: {rollouts: 3, import: " + kDigestA + "}")),
      HasSubstr("f.yaml:5:32: dataset.import: one PATH is the dataset "
                "of a cell's one train task, but a cell trains on 2 "
                "tasks; give a mapping task: PATH"));
}

TEST(SweepImportTest, MistakesAreReportedAtTheirLineAndColumn) {
  // A task no cell trains on (a test task here).
  EXPECT_THAT(
      Problems(TwoCells("dataset: {rollouts: 3, import: {8x8-2p-2f: " +
                        kDigestA + ", 12x12-4p-5f: " + kDigestB + "}}")),
      HasSubstr("f.yaml:5:117: dataset.import: 'lbf/12x12-4p-5f' is "
                "not a train task of any cell (they train on: "
                "lbf/10x10-3p-3f, lbf/8x8-2p-2f)"));
  // Unknown task names, bad digests, paths reaching the coordinator.
  EXPECT_THAT(
      Problems(TwoCells(
          "dataset: {rollouts: 3, import: {9x9-2p-2f: " + kDigestA + "}}")),
      HasSubstr("f.yaml:5:33: dataset.import: unknown task '9x9-2p-2f'"));
  EXPECT_THAT(Problems(TwoCells(
                  "dataset: {rollouts: 3, import: {8x8-2p-2f: sha256:abc}}")),
              HasSubstr("f.yaml:5:44: dataset.import.8x8-2p-2f: 'sha256:abc' "
                        "is not an artifact digest"));
  EXPECT_THAT(Problems(TwoCells(
                  "dataset: {rollouts: 3, import: {8x8-2p-2f: /data/ds}}")),
              HasSubstr("f.yaml:5:44: dataset.import.lbf/8x8-2p-2f: "
                        "'/data/ds' is a path on the submitting machine"));
  EXPECT_THAT(
      Problems(TwoCells("dataset: {rollouts: 3, import: [a, b]}")),
      HasSubstr("f.yaml:5:32: dataset.import: expected a mapping task: PATH"));
  EXPECT_THAT(Problems(TwoCells("dataset: {rollouts: 3}\ngrid: "
                                "{dataset.import: [a, b]}")),
              HasSubstr("f.yaml:6:8: dataset.import cannot be a sweep axis"));
  EXPECT_THAT(
      Problems(TwoCells("dataset: {rollouts: 3, import: {8x8-2p-2f: " +
                        kDigestA + ", lbf/8x8-2p-2f: " + kDigestB + "}}")),
      HasSubstr("task 'lbf/8x8-2p-2f' is given twice"));
}

// `mtctl submit` replaces each path by its digest in the text: the values'
// extents are found for plain and quoted scalars, block and flow style.
TEST(SweepImportTest, PathsAreFoundAndReplacedInTheText) {
  const std::string text =
      "name: imp\nenv: lbf\nalgorithms: bc\n"
      "train_tasks: [8x8-2p-2f, 10x10-3p-3f, 15x15-3p-5f]\n"
      "dataset:\n"
      "  import:\n"
      "    8x8-2p-2f: /data/a b   # a comment\n"
      "    lbf/10x10-3p-3f: {q}\n"
      "    15x15-3p-5f: " +
      kDigestA +
      "\n"
      "train: {batch_size: 8}\n";
  std::string quoted = text;
  quoted.replace(quoted.find("{q}"), 3, "'it''s here'");
  ASSERT_OK_AND_ASSIGN(auto refs, FindDatasetImports(quoted, "f.yaml"));
  ASSERT_EQ(refs.size(), 3u);
  EXPECT_EQ(refs[0].task, "lbf/8x8-2p-2f");
  EXPECT_EQ(refs[0].ref, "/data/a b");
  EXPECT_TRUE(refs[0].is_path);
  EXPECT_EQ(refs[0].line, 7);
  EXPECT_EQ(refs[0].column, 16);
  EXPECT_EQ(quoted.substr(refs[0].offset, refs[0].length), "/data/a b");
  EXPECT_EQ(refs[1].task, "lbf/10x10-3p-3f");
  EXPECT_EQ(refs[1].ref, "it's here");
  EXPECT_EQ(quoted.substr(refs[1].offset, refs[1].length), "'it''s here'");
  EXPECT_FALSE(refs[2].is_path);
  const std::string replaced =
      ReplaceDatasetImports(quoted, {{refs[0], kDigestB}, {refs[1], kDigestA}});
  ASSERT_OK_AND_ASSIGN(ExpandedSweep s,
                       ParseAndExpandSweep(replaced, "f.yaml", Catalog()));
  EXPECT_EQ(s.num_import, 3);  // one per task, even with one digest
  EXPECT_EQ(s.cells[0].params["dataset"]["import"],
            (nlohmann::json{{"lbf/8x8-2p-2f", kDigestB},
                            {"lbf/10x10-3p-3f", kDigestA},
                            {"lbf/15x15-3p-5f", kDigestA}}));
  // Lines are kept: a problem further down is reported where it was.
  EXPECT_EQ(std::count(replaced.begin(), replaced.end(), '\n'),
            std::count(quoted.begin(), quoted.end(), '\n'));
  // Double quotes, flow style, and the scalar form.
  ASSERT_OK_AND_ASSIGN(
      refs, FindDatasetImports(
                TwoCells(R"(dataset: {import: {8x8-2p-2f: "/x\"y"}})"), "f"));
  ASSERT_EQ(refs.size(), 1u);
  EXPECT_EQ(refs[0].ref, "/x\"y");
  EXPECT_EQ(refs[0].length, 7u);
  ASSERT_OK_AND_ASSIGN(
      refs, FindDatasetImports(TwoCells("dataset: {import: rel/dir}"), "f"));
  ASSERT_EQ(refs.size(), 1u);
  EXPECT_EQ(refs[0].task, "");
  EXPECT_EQ(refs[0].length, 7u);
  // A multi-line path has no clear extent.
  EXPECT_THAT(FindDatasetImports(
                  TwoCells("dataset:\n  import:\n    8x8-2p-2f: /a\n      b"),
                  "f.yaml"),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("f.yaml:7:16: dataset.import.lbf/8x8-2p-2f: "
                                 "write the path as one plain or quoted")));
  // No imports, or text that does not parse: nothing to replace.
  ASSERT_OK_AND_ASSIGN(refs, FindDatasetImports("a: [", "f"));
  EXPECT_TRUE(refs.empty());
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
  for (const auto& e :
       std::filesystem::directory_iterator(SourceDir() + "/examples/paper")) {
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
  EXPECT_EQ(Sha256Hex(all),
            "fd2fcd36322e7684b67a231c81c1be17ecdba74d972bfae7dd68257a01a60681")
      << all.size() << " bytes";
}

}  // namespace
}  // namespace mtmarl::sweep
