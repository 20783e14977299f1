#include "client/report/report.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <regex>

#include "client/results/stats.h"
#include "common/file_util.h"
#include "common/status_matchers.h"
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
  EXPECT_THAT(table.markdown, HasSubstr("n = 3 seeds, 320 episodes per task"));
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
  // Both grow with k, so the largest k is also the best k >= 2.
  EXPECT_NEAR(summary["st_mt_ratio"]["lbf"]["headline"].get<double>(),
              (0.66 / 0.26 + 3.0) / 2, 1e-9);
  EXPECT_NEAR(summary["st_mt_ratio"]["lbf"]["best_k"].get<double>(),
              (0.66 / 0.26 + 3.0) / 2, 1e-9);
  EXPECT_EQ(summary["st_mt_ratio"]["lbf"]["largest_k"].get<double>(), 3);
  ASSERT_OK_AND_ASSIGN(std::string html,
                       ReadFile(config.out_dir + "/index.html"));
  EXPECT_THAT(html, HasSubstr("task_diversity_lbf.svg"));
  ASSERT_OK(RemoveAll(dir));
}

// One algorithm on lbf test tasks: per seed s (0, 1, 2) the return at k is
// mean_by_k[k] + (s - 1) * spread_by_k[k]; one task, 320 episodes.
std::vector<ctl::EvalRow> CurveRows(const std::map<int, double>& mean_by_k,
                                    const std::map<int, double>& spread_by_k) {
  std::vector<ctl::EvalRow> rows;
  for (const auto& [k, mean] : mean_by_k) {
    for (int seed = 0; seed < 3; ++seed) {
      ctl::EvalRow row;
      row.env = "lbf";
      row.algo = "oryx";
      row.seed = seed;
      row.task = "t1";
      row.split = "test";
      row.episodes = 320;
      row.normalized = mean + (seed - 1) * spread_by_k.at(k);
      row.params["train_tasks"] = k;
      rows.push_back(row);
    }
  }
  return rows;
}

TEST(ReportTest, HeadlineRatioFallsBelowOneWhenMtIsWorse) {
  // ST 0.5; MT 0.6 at k = 2 but 0.3 at the largest k = 3.
  const auto rows = CurveRows({{1, 0.5}, {2, 0.6}, {3, 0.3}},
                              {{1, 0.02}, {2, 0.0}, {3, 0.01}});
  const std::vector<StMtRatio> ratios = StMtRatios(rows);
  ASSERT_EQ(ratios.size(), 1u);
  const StMtRatio& r = ratios[0];
  EXPECT_EQ(r.env, "lbf");
  EXPECT_EQ(r.largest_k, 3);
  EXPECT_NEAR(r.headline, 0.3 / 0.5, 1e-9);
  EXPECT_LT(r.headline, 1.0);
  EXPECT_NEAR(r.best_k, 0.6 / 0.5, 1e-9);  // k = 2, labelled apart
  EXPECT_EQ(r.n_min, 3);
  EXPECT_EQ(r.n_max, 3);
  EXPECT_EQ(r.episodes, 320);
  // Delta method by hand: seeds {0.48, 0.5, 0.52} and {0.29, 0.3, 0.31} have
  // std 0.02 and 0.01, stderr std / sqrt(3).
  const double se_st = 0.02 / std::sqrt(3.0), se_mt = 0.01 / std::sqrt(3.0);
  const double c_mt = se_mt * se_mt / 0.25;
  const double c_st = 0.36 * se_st * se_st / 0.25;
  const double var = c_mt + c_st;
  const double df = var * var / (c_mt * c_mt / 2 + c_st * c_st / 2);
  const double half = ctl::StudentTQuantile(0.975, df) * std::sqrt(var);
  EXPECT_NEAR(r.ci95_low, 0.6 - half, 1e-9);
  EXPECT_NEAR(r.ci95_high, 0.6 + half, 1e-9);
  EXPECT_LT(r.ci95_high, 1.0);  // significantly worse at this spread
  EXPECT_GT(r.ci95_low, 0.5);
}

TEST(ReportTest, BestKExcludesSingleTask) {
  // Every MT point is below ST: best k >= 2 is 0.4 / 0.5, not 1 (k = 1).
  const auto rows =
      CurveRows({{1, 0.5}, {2, 0.4}, {3, 0.3}}, {{1, 0.0}, {2, 0.0}, {3, 0.0}});
  const std::vector<StMtRatio> ratios = StMtRatios(rows);
  ASSERT_EQ(ratios.size(), 1u);
  EXPECT_NEAR(ratios[0].best_k, 0.8, 1e-9);
  EXPECT_NEAR(ratios[0].headline, 0.6, 1e-9);
  // No spread: the CI collapses onto the ratio.
  EXPECT_NEAR(ratios[0].ci95_low, 0.6, 1e-9);
  EXPECT_NEAR(ratios[0].ci95_high, 0.6, 1e-9);
}

TEST(ReportTest, RatioCiUndefinedForOneSeed) {
  auto rows = CurveRows({{1, 0.5}, {3, 0.3}}, {{1, 0.0}, {3, 0.0}});
  rows.erase(std::remove_if(rows.begin(), rows.end(),
                            [](const ctl::EvalRow& r) { return r.seed != 0; }),
             rows.end());
  const std::vector<StMtRatio> ratios = StMtRatios(rows);
  ASSERT_EQ(ratios.size(), 1u);
  EXPECT_NEAR(ratios[0].headline, 0.6, 1e-9);
  EXPECT_TRUE(std::isnan(ratios[0].ci95_low));
  EXPECT_TRUE(std::isnan(ratios[0].ci95_high));
}

TEST(ReportTest, ReadingSaysSideAndSignificance) {
  StMtRatio r;
  r.env = "lbf";
  r.algos = 2;
  r.largest_k = 5;
  r.headline = 0.85;
  r.ci95_low = 0.7, r.ci95_high = 1.0;
  r.best_k = 0.95;
  r.n_min = r.n_max = 3;
  r.episodes = 320;
  EXPECT_EQ(StMtReading(r),
            "lbf: multi-task / single-task on held-out test tasks = 0.85 at "
            "k = 5 (95% CI 0.70-1.00; best k >= 2: 0.95), 2 algorithms, 3 "
            "seeds, 320 episodes per task: below 1, not significant at this "
            "scale (the CI contains 1)");
  r.headline = 1.3, r.ci95_low = 1.1, r.ci95_high = 1.5;
  EXPECT_THAT(StMtReading(r),
              HasSubstr("above 1, significant at this scale (the CI "
                        "excludes 1)"));
  r.ci95_low = r.ci95_high = std::nan("");
  EXPECT_THAT(StMtReading(r), HasSubstr("no CI: fewer than 2 seeds"));
}

TEST(ReportTest, EveryCaptionStatesSeedsAndEpisodes) {
  ASSERT_OK_AND_ASSIGN(std::string dir, MakeTempDir("mtmarl_report_test"));
  ReportConfig config;
  config.out_dir = dir + "/out";
  auto rows = SyntheticRows();
  for (int rollouts : {10, 20}) {  // a dataset-size axis too
    for (int seed = 0; seed < 3; ++seed) {
      ctl::EvalRow row;
      row.env = "lbf";
      row.algo = "bc";
      row.seed = seed;
      row.task = "t1";
      row.split = "test";
      row.episodes = 320;
      row.normalized = 0.01 * rollouts;
      row.params["dataset.rollouts"] = rollouts;
      rows.push_back(row);
    }
  }
  ASSERT_OK(WriteReport(rows, config).status());
  ASSERT_OK_AND_ASSIGN(std::string html,
                       ReadFile(config.out_dir + "/index.html"));
  // Figure captions: <h2>caption</h2><img src='name.svg' ...>.
  const std::regex caption("<h2>([^<]*)</h2><img src='([^']*)\\.svg'");
  std::set<std::string> names;
  for (auto it = std::sregex_iterator(html.begin(), html.end(), caption);
       it != std::sregex_iterator(); ++it) {
    const std::string text = (*it)[1], name = (*it)[2];
    names.insert(name);
    EXPECT_THAT(text, HasSubstr("n = 3 seeds")) << name;
    EXPECT_THAT(text, HasSubstr("320 episodes per task")) << name;
  }
  EXPECT_EQ(names, (std::set<std::string>{"task_diversity_lbf", "st_mt_ratio",
                                          "dataset_size"}));
  // The headline and the labelled best-k line, with their CI and counts.
  EXPECT_THAT(html, HasSubstr("headline (largest k = 3)"));
  EXPECT_THAT(html, HasSubstr("best k ≥ 2"));
  // The aggregate table's caption too.
  EXPECT_THAT(html, HasSubstr("aggregate table); n = 3 seeds, 320 episodes "
                              "per task"));
  ASSERT_OK_AND_ASSIGN(std::string svg,
                       ReadFile(config.out_dir + "/st_mt_ratio.svg"));
  EXPECT_THAT(svg, HasSubstr("n = 3 seeds, 320 episodes per task"));
  ASSERT_OK(RemoveAll(dir));
}

// Every table and figure is followed by the code that produced its rows,
// and rows from two commits are called out.
TEST(ReportTest, ProvenanceIsPrintedUnderEveryTableAndFigure) {
  ASSERT_OK_AND_ASSIGN(std::string dir, MakeTempDir("mtmarl_report_test"));
  ReportConfig config;
  config.out_dir = dir + "/out";
  auto rows = SyntheticRows();
  for (auto& r : rows) {
    r.provenance = {{"commit", "0123456789abcdef0123"},
                    {"build_type", "Release"},
                    {"compiler", "GNU 12.2.0"}};
  }
  EXPECT_EQ(ProvenanceLine(rows), "code: commit 0123456789ab (" +
                                      std::to_string(rows.size()) +
                                      " rows), Release, GNU 12.2.0");
  ASSERT_OK(WriteReport(rows, config).status());
  ASSERT_OK_AND_ASSIGN(std::string html,
                       ReadFile(config.out_dir + "/index.html"));
  // Each figure, the aggregate table and the ratio list: one line each.
  const std::regex figure("\\.svg' width='100%'><p class='provenance'>code: ");
  const auto figures =
      std::distance(std::sregex_iterator(html.begin(), html.end(), figure),
                    std::sregex_iterator());
  const std::regex img("<img ");
  const auto images =
      std::distance(std::sregex_iterator(html.begin(), html.end(), img),
                    std::sregex_iterator());
  EXPECT_GT(images, 0);
  EXPECT_EQ(figures, images);
  EXPECT_THAT(html, HasSubstr("</table><p>"));
  ASSERT_OK_AND_ASSIGN(std::string md, ReadFile(config.out_dir + "/table.md"));
  EXPECT_THAT(md, HasSubstr("code: commit 0123456789ab"));
  rows[0].provenance["commit"] = "fedcba9876543210fedc";
  EXPECT_THAT(ProvenanceLine(rows), HasSubstr("; MIXED COMMITS"));
  rows[1].provenance = nlohmann::json::object();
  EXPECT_THAT(ProvenanceLine(rows), HasSubstr("commit unknown (1 rows)"));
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
