#include "client/report/report.h"

#include <filesystem>
#include <fstream>

#include "envs/common/file_util.h"
#include "envs/common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "nlohmann/json.hpp"

namespace mtmarl::report {
namespace {

using ::testing::HasSubstr;

// oryx: 0.2 N + 0.01 seed (+0.1 on task t2); bc: 0.1 N. Three seeds.
std::vector<ctl::EvalRow> SyntheticRows() {
  std::vector<ctl::EvalRow> rows;
  for (const std::string algo : {"oryx", "bc"}) {
    for (int n = 1; n <= 3; ++n) {
      for (int seed = 0; seed < 3; ++seed) {
        for (const std::string split : {"train", "test"}) {
          for (const std::string task : {"t1", "t2"}) {
            ctl::EvalRow row;
            row.env = "lbf";
            row.algo = algo;
            row.seed = seed;
            row.task = task;
            row.split = split;
            row.episodes = 320;
            row.normalized = algo == "oryx" ? 0.2 * n + 0.01 * seed +
                                                  (task == "t2" ? 0.1 : 0.0)
                                            : 0.1 * n;
            row.params["train_tasks"] = n;
            rows.push_back(row);
          }
        }
      }
    }
  }
  return rows;
}

TEST(ReportTest, AggregateTableValuesAndBold) {
  const AggregateTable table = MakeAggregateTable(SyntheticRows());
  ASSERT_EQ(table.envs, (std::vector<std::string>{"lbf", "combined"}));
  const SeedStat& oryx = table.value.at("oryx").at("lbf");
  EXPECT_EQ(oryx.n, 3);
  EXPECT_NEAR(oryx.mean, 0.66, 1e-9);  // at N = 3 (the largest)
  EXPECT_NEAR(oryx.stderr_, 0.01 / std::sqrt(3.0), 1e-9);
  EXPECT_NEAR(table.value.at("bc").at("lbf").mean, 0.3, 1e-9);
  EXPECT_THAT(table.markdown, HasSubstr("| oryx | **0.660 ± 0.006** |"));
  EXPECT_THAT(table.markdown, HasSubstr("| bc | 0.300 ± 0.000 |"));
  EXPECT_THAT(table.latex, HasSubstr("\\textbf{0.660 $\\pm$ 0.006}"));
}

TEST(ReportTest, AggregateByAxisAveragesTasksPerSeedFirst) {
  const auto series = AggregateByAxis(SyntheticRows(), "train_tasks");
  ASSERT_EQ(series.size(), 4u);  // {bc, oryx} x {test, train}
  for (const auto& s : series) {
    ASSERT_EQ(s.points.size(), 3u);
    if (s.algo == "oryx") {
      EXPECT_NEAR(s.points.at(1).mean, 0.26, 1e-9);
      EXPECT_EQ(s.points.at(1).n, 3);
      EXPECT_EQ(s.points.at(1).episodes, 320);
    }
  }
}

TEST(ReportTest, WritesEveryFileNonEmpty) {
  ASSERT_OK_AND_ASSIGN(std::string dir, MakeTempDir("mtmarl_report_test"));
  ReportConfig config;
  config.out_dir = dir + "/out";
  config.title = "synthetic";
  config.coverage["lbf"] = {{1, 0.5, 1.0, 0}, {2, 0.75, 1.5, 1}};
  ASSERT_OK_AND_ASSIGN(ReportFiles files, WriteReport(SyntheticRows(), config));
  for (const std::string name :
       {"task_diversity_lbf.png", "task_diversity_lbf.svg", "st_mt_ratio.png",
        "st_mt_ratio.svg", "coverage_lbf.png", "table.md", "table.tex",
        "summary.json", "index.html"}) {
    const std::string path = config.out_dir + "/" + name;
    ASSERT_TRUE(std::filesystem::exists(path)) << name;
    EXPECT_GT(std::filesystem::file_size(path), 100u) << name;
    EXPECT_NE(std::find(files.files.begin(), files.files.end(), name),
              files.files.end())
        << name;
  }
  ASSERT_OK_AND_ASSIGN(std::string png,
                       ReadFile(config.out_dir + "/st_mt_ratio.png"));
  EXPECT_EQ(png.substr(1, 3), "PNG");
  ASSERT_OK_AND_ASSIGN(std::string svg,
                       ReadFile(config.out_dir + "/task_diversity_lbf.svg"));
  EXPECT_THAT(svg, HasSubstr("n = 3 seeds, 320 episodes per task"));
  ASSERT_OK_AND_ASSIGN(std::string json_text,
                       ReadFile(config.out_dir + "/summary.json"));
  const auto summary = nlohmann::json::parse(json_text);
  // oryx: 0.66 / 0.26; bc: 0.3 / 0.1 = 3; averaged over the two algorithms.
  EXPECT_NEAR(summary["st_mt_ratio"]["lbf"].get<double>(),
              (0.66 / 0.26 + 3.0) / 2, 1e-9);
  ASSERT_OK_AND_ASSIGN(std::string html,
                       ReadFile(config.out_dir + "/index.html"));
  EXPECT_THAT(html, HasSubstr("task_diversity_lbf.svg"));
  ASSERT_OK(RemoveAll(dir));
}

TEST(ReportTest, RejectsEmptyInput) {
  ReportConfig config;
  config.out_dir = "/tmp/unused";
  EXPECT_THAT(WriteReport({}, config),
              mtmarl::testing::StatusIs(absl::StatusCode::kInvalidArgument));
}

}  // namespace
}  // namespace mtmarl::report
